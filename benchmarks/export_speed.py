"""Export speed on the 8,585-frame take ``secuencia_completa1``, every format.

Labels the take once (not timed), then times ``facemesh.export.export`` end to
end (completion of missing markers, conversion, writing, the atomic move into
place) for every output format, each into a fresh folder, best of
``--repeat`` runs.  Prints wall and CPU seconds, files and bytes written, and
whether the format meets its target: at most 2 s, except USD (no target).
Two baselines from the same run calibrate the machine: ``numpy.save`` of the
positions (one file) and 8,585 small files written with plain ``open``.  BLAS
runs on one thread.

Usage: python benchmarks/export_speed.py [--take secuencia_completa1] [--repeat 3] [--check]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"  # one core, before numpy is imported: threaded BLAS on a shared 2-core machine
    # spins and makes the small solves of the gap filler several times slower

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "optitrack-face-2020"
LIMIT = 2.0

#: (label, file name, export options); USD has no target.
CASES = [
    ("glb (auto: compact)", "face.glb", {}),
    ("glb exact", "face.glb", {"mode": "exact"}),
    ("gltf + bin", "face.gltf", {}),
    ("pc2 + obj", "face.pc2", {}),
    ("mdd + obj", "face.mdd", {}),
    ("pvd + vtp", "face.pvd", {}),
    ("obj sequence", "face.obj", {}),
    ("ply sequence", "face.ply", {}),
    ("c3d", "markers.c3d", {}),
    ("trc", "markers.trc", {}),
    ("csv (Motive)", "markers.csv", {}),
    ("usdc", "face.usd", {}),
    ("usda", "face.usda", {}),
]


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - w, time.process_time() - c, out


def _size(files) -> int:
    return sum(os.path.getsize(f) for f in files)


def _baselines(capture, root: Path, repeat: int):
    P = capture.points
    rows = []
    for name, fn in [
        ("baseline: numpy.save", lambda d: [np.save(d / "p.npy", P) or d / "p.npy"]),
        ("baseline: 8585 open()", lambda d: _many_files(d, P)),
    ]:
        walls, cpus, files = [], [], []
        for _ in range(repeat):
            d = Path(tempfile.mkdtemp(dir=root))
            w, c, files = _timed(lambda: fn(d))
            walls.append(w)
            cpus.append(c)
        rows.append((name, len(files), _size(files), min(walls), statistics.median(walls), min(cpus), None))
    return rows


def _many_files(folder: Path, P):
    out = []
    for k, frame in enumerate(P):
        p = folder / f"f_{k:05d}.bin"
        with open(p, "wb") as fh:
            fh.write(frame.tobytes())
        out.append(p)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--take", default="secuencia_completa1")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--check", action="store_true", help="exit 1 when a format misses its target")
    args = ap.parse_args(argv)

    from facemesh.errors import MissingExtraError
    from facemesh.export import export, mesh_animation
    from facemesh.io import read_capture
    from facemesh.label import label_capture

    src = DATA / f"{args.take}.csv"
    if not src.is_file():
        print(f"{src} is absent: the benchmark needs ../shared", file=sys.stderr)
        return 2
    w, _, result = _timed(lambda: label_capture(read_capture(src)))
    capture = result.to_capture()
    print(f"{args.take}: {capture.n_frames} frames, {capture.n_points} columns, template {result.template.name} "
          f"(labelled in {w:.1f} s, not timed below)")
    w, c, anim = _timed(lambda: mesh_animation(capture))
    print(f"completion of missing markers (in every mesh export): {anim.n_filled} samples, "
          f"{' + '.join(anim.methods) or 'none'}, {w:.3f} s wall, {c:.3f} s CPU")
    root = Path(tempfile.mkdtemp(prefix="facemesh-export-bench."))
    rows = []
    try:
        rows += _baselines(capture, root, args.repeat)
        for label, name, options in CASES:
            walls, cpus, res = [], [], None
            try:
                for _ in range(args.repeat):
                    d = Path(tempfile.mkdtemp(dir=root))
                    w, c, res = _timed(lambda: export(d / name, capture, **options))
                    walls.append(w)
                    cpus.append(c)
                    shutil.rmtree(d)  # the next run writes a fresh folder, as the first did
            except MissingExtraError as exc:
                print(f"{label}: skipped ({exc})")
                continue
            d = Path(tempfile.mkdtemp(dir=root))
            res = export(d / name, capture, **options)
            limit = None if name.startswith("face.usd") else LIMIT
            rows.append((label, len(res.files), _size(res.files), min(walls), statistics.median(walls),
                         min(cpus), limit))
            if "mode" in res.details:
                rows[-1] = rows[-1] + (f"{res.details['mode']}, {res.details['targets']} targets, "
                                       f"max error {res.details['max_error_m'] * 1000:.4f} mm",)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"\n{'format':<24} {'files':>6} {'MB':>8} {'best s':>7} {'median':>7} {'CPU s':>6}  target")
    bad = []
    for row in rows:
        label, n, size, best, med, cpu, limit = row[:7]
        verdict = "-" if limit is None else ("ok" if best <= limit else "MISSED")
        if verdict == "MISSED":
            bad.append(label)
        note = f"  {row[7]}" if len(row) > 7 else ""
        print(f"{label:<24} {n:>6} {size / 1e6:>8.2f} {best:>7.3f} {med:>7.3f} {cpu:>6.3f}  "
              f"{'' if limit is None else f'<= {limit:g} s '}{verdict}{note}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\nload average at the end: {load:.2f} on {os.cpu_count()} cores; "
          f"{'every format met its target' if not bad else 'missed: ' + ', '.join(bad)}")
    return 1 if bad and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
