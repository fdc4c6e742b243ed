"""Long takes and live labelling: time, peak memory, latency.

Prints, for a real 19-marker take tiled to 1x, 4x and 16x its length and to a
30-minute 120 Hz take (216,000 frames), the wall time and peak RSS of
``facemesh label`` end to end (read, label, write) in a fresh process, the
frames per second, and how time grows with length; then the
``OnlineLabeller`` latency per frame (p50, p99) on the real take, and its F1
against the ground truth.

Usage: python benchmarks/scale.py [--take sonreir2] [--skip-long]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "optitrack-face-2020"


def tiled(capture, frames, rng):
    """The take repeated with a small random offset per tile, cut to ``frames``."""
    from facemesh.capture import Capture

    reps = -(-frames // capture.n_frames)
    tiles = [capture.points + rng.normal(0, 0.001, 3) for _ in range(reps)]
    pts = np.concatenate(tiles)[:frames]
    meta = dict(capture.metadata, **{"Capture Frame Rate": "120.000000", "Export Frame Rate": "120.000000"})
    return Capture(pts, 120.0, metadata=meta)


def run(cmd):
    """Wall time and peak RSS (MB) of one child process."""
    t = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t
    err = p.stderr.read().decode()
    p.stderr.close()
    if status != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {err}")
    return wall, usage.ru_maxrss / 1024


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--take", default="sonreir2")
    ap.add_argument("--skip-long", action="store_true", help="leave out the 216,000-frame take")
    args = ap.parse_args()
    if not DATA.is_dir():
        sys.exit(f"benchmark needs the shared takes in {DATA}")
    from facemesh import io, load_template
    from facemesh.label import OnlineLabeller

    src = io.read_capture(DATA / f"{args.take}.csv")
    rng = np.random.default_rng(0)
    sizes = [("1x", src.n_frames), ("4x", 4 * src.n_frames), ("16x", 16 * src.n_frames)]
    if not args.skip_long:
        sizes.append(("30 min @ 120 Hz", 216_000))
    print(f"{'take':>16} {'frames':>8} {'wall s':>8} {'frames/s':>9} {'peak RSS MB':>12} {'s per 1k frames':>16}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, frames in sizes:
            raw = Path(tmp) / f"tiled_{frames}.csv"
            io.write_motive_csv(raw, tiled(src, frames, rng))
            cmd = [sys.executable, "-m", "facemesh.cli", "label", str(raw), "-t", "face19", "-o",
                   str(Path(tmp) / "out.csv"), "-q"]
            wall, rss = run(cmd)
            print(f"{name:>16} {frames:>8} {wall:>8.2f} {frames / wall:>9.0f} {rss:>12.0f} {wall / frames * 1000:>16.3f}")
            raw.unlink()
    print("target: peak RSS <= 1024 MB on the 216,000-frame take; time linear in length\n")

    tpl = load_template("face19")
    truth_path = DATA / "labels" / f"{args.take}.json"
    lab = OnlineLabeller(tpl, rate=src.rate)
    lat, A = [], np.full((src.n_frames, tpl.n_labels), -1)
    for f in range(src.n_frames):
        pts = src.points[f]
        t = time.perf_counter()
        r = lab.push(pts, src.times[f])
        lat.append(time.perf_counter() - t)
        A[f] = r.assignment
    ms = np.array(lat[1:]) * 1000
    line = f"OnlineLabeller on {args.take} ({src.n_frames} frames, 19 markers): p50 {np.percentile(ms, 50):.3f} ms, " \
           f"p99 {np.percentile(ms, 99):.3f} ms (target p99 <= 1 ms); first frame (registers) {lat[0] * 1000:.1f} ms"
    print(line)
    if truth_path.exists():
        d = json.loads(truth_path.read_text())
        T = np.array([d["columns"][l] for l in tpl.labels]).T
        obs = T >= 0
        ok, wrong = int(((A == T) & obs).sum()), int(((A >= 0) & (A != T)).sum())
        p, rc = ok / max(ok + wrong, 1), ok / obs.sum()
        print(f"OnlineLabeller F1 against labels/{args.take}.json: {2 * p * rc / (p + rc):.4f} ({wrong} wrong)")


if __name__ == "__main__":
    main()
