"""Gap-filling benchmark on the complete shared takes (issue 6).

Every complete take of ``../shared/data/optitrack-face-2020`` (a take with
ground truth in which every marker is seen in every frame, once the empty
frames at its start and end are dropped), of both layouts, is corrupted
``--copies`` times (default 30): gaps of 10 to 300 frames (uniform) on 1 to 4
markers at once, never more than 4 markers hidden in a frame, until 10 % of
the samples are hidden.  Each gap has a measured frame on both sides (no gap
touches the take's start or end, nor another gap of the same marker).  The
markers of a gap are drawn at random (``--pattern random``, the default) or
as a marker and its nearest neighbours, as when a hand covers part of the
face (``--pattern cluster``).

In the same run, on the same copies, three fillers are scored on the hidden
samples against the positions that were measured there:

* ``facemesh`` - :func:`facemesh.fill.fill_gaps` with ``max_gap=None`` (the
  gaps go up to 3.3 s; the command line's default limit is 1 s);
* ``PCHIP`` - PCHIP interpolation of each marker alone, in capture
  coordinates (:class:`scipy.interpolate.PchipInterpolator`);
* ``copy-last`` - the thesis tool: the last measured position of the marker.

Errors are Euclidean distances in mm; the table gives the RMSE and the 95th
percentile per gap length, in four bins named after the lengths 10, 50, 100
and 300 frames (each bin holds the lengths nearest to its name on a log
scale: 10-22, 23-70, 71-173, 174-300), then overall.  The target is an
overall RMSE of at most 1.5 mm and a p95 of at most 3 mm.

Then the filling time for 1x, 4x and 16x the length of a take: the take is
repeated (forwards, backwards, forwards...) so the motion stays continuous,
corrupted the same way, and filled; the time per frame should stay flat.

Usage::

    python benchmarks/fill_gaps.py                   # 30 copies, 2 processes
    python benchmarks/fill_gaps.py --copies 5        # quicker
    python benchmarks/fill_gaps.py --pattern cluster --json results.json
"""

from __future__ import annotations

import os

# one BLAS thread per process: the --jobs processes share the cores
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np  # noqa: E402
from scipy.interpolate import PchipInterpolator  # noqa: E402

from facemesh import io  # noqa: E402
from facemesh.fill import fill_gaps  # noqa: E402
from facemesh.template import load_template  # noqa: E402

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "optitrack-face-2020"
BINS = (("10", 10, 22), ("50", 23, 70), ("100", 71, 173), ("300", 174, 300))
METHODS = ("facemesh", "PCHIP", "copy-last")
TARGET_RMSE, TARGET_P95 = 1.5, 3.0


# ------------------------------------------------------------------ data
def load_take(data: Path, take: str):
    """(F, N, 3) labelled positions of a take (ground truth order), its
    template name and rate; frames where nothing is seen are dropped."""
    truth = json.loads((data / "labels" / f"{take}.json").read_text())
    tpl = load_template(f"face{truth['layout']}")
    cap = io.read_capture(data / f"{take}.csv")
    cols = np.array([truth["columns"][l] for l in tpl.labels], dtype=np.int64).T
    F, N = cols.shape
    X = np.full((F, N, 3), np.nan)
    f, n = np.nonzero(cols >= 0)
    X[f, n] = cap.points[f, cols[f, n]]
    return X[(cols >= 0).any(1)], tpl.name, cap.rate


def complete_takes(data: Path) -> list[str]:
    """Takes with ground truth where every marker is seen in every (non-empty) frame."""
    out = []
    for p in sorted((data / "labels").glob("*.json")):
        cols = np.array(list(json.loads(p.read_text())["columns"].values())).T
        cols = cols[(cols >= 0).any(1)]
        if len(cols) and (cols >= 0).all():
            out.append(p.stem)
    return out


# ------------------------------------------------------------ corruption
def corrupt(F: int, N: int, rng, *, fraction=0.10, lengths=(10, 300), per_gap=(1, 4), at_once=4,
            neighbours=None) -> np.ndarray:
    """(F, N) bool, True = hidden: interior gaps covering ``fraction`` of the samples.

    Each draw hides 1-4 markers for the same ``L`` frames; a draw is refused
    when it would touch another gap of the same marker or the take's ends, or
    hide more than ``at_once`` markers in a frame.  ``neighbours`` (N, N) int,
    each row a marker and the others by distance, picks a marker's nearest
    neighbours instead of random markers.
    """
    hidden = np.zeros((F, N), bool)
    target = int(round(fraction * F * N))
    for _ in range(200000):
        if hidden.sum() >= target:
            break
        L = int(rng.integers(lengths[0], lengths[1] + 1))
        c = int(rng.integers(per_gap[0], per_gap[1] + 1))
        s = int(rng.integers(1, F - L))  # frames 0 and F-1 stay measured
        ks = neighbours[rng.integers(N), :c] if neighbours is not None else rng.choice(N, c, replace=False)
        near = hidden[s - 1: s + L + 1]
        if near[:, ks].any() or (near.sum(1) + c > at_once).any():
            continue
        hidden[s: s + L, ks] = True
    return hidden


def gap_length(hidden: np.ndarray) -> np.ndarray:
    """(F, N) int: the length of the gap each hidden sample is in (0 elsewhere)."""
    F, N = hidden.shape
    pad = np.zeros((1, N), np.int8)
    d = np.diff(np.concatenate([pad, hidden.astype(np.int8), pad]), axis=0).T
    col, start = np.nonzero(d == 1)
    _, stop = np.nonzero(d == -1)
    out = np.zeros((N, F), np.int64)
    run = np.repeat(np.arange(len(col)), stop - start)
    frames = np.arange(len(run)) - np.repeat(np.cumsum(stop - start) - (stop - start), stop - start) + start[run]
    out[col[run], frames] = (stop - start)[run]
    return out.T


# ------------------------------------------------------------- baselines
def pchip_alone(X: np.ndarray) -> np.ndarray:
    """Each marker's gaps by PCHIP of its own track (capture coordinates)."""
    out = X.copy()
    seen = ~np.isnan(X).any(2)
    frames = np.arange(len(X))
    for k in np.flatnonzero(~seen.all(0)):
        s = seen[:, k]
        out[~s, k] = PchipInterpolator(frames[s], X[s, k], axis=0)(frames[~s])
    return out


def copy_last(X: np.ndarray) -> np.ndarray:
    """Each marker's gaps by its last measured position (the thesis tool)."""
    seen = ~np.isnan(X).any(2)
    F = len(X)
    last = np.maximum.accumulate(np.where(seen, np.arange(F)[:, None], -1), axis=0)
    first = seen.argmax(0)
    last = np.where(last < 0, first[None, :], last)
    return np.take_along_axis(X, last[..., None], 0)


# ------------------------------------------------------------------ runs
def run_take(job):
    """Score every method on ``copies`` corrupted copies of one take."""
    data, take, copies, seed, index, pattern = job
    X0, tname, rate = load_take(Path(data), take)
    tpl = load_template(tname)
    F, N, _ = X0.shape
    neighbours = None
    if pattern == "cluster":
        d = np.linalg.norm(tpl.neutral[:, None] - tpl.neutral[None], axis=2)
        neighbours = np.argsort(d, axis=1)
    errors = {m: [] for m in METHODS}
    lengths = []
    seconds = 0.0
    for c in range(copies):
        rng = np.random.default_rng([seed, index, c])
        hide = corrupt(F, N, rng, neighbours=neighbours)
        X = X0.copy()
        X[hide] = np.nan
        t0 = time.perf_counter()
        filled = fill_gaps(X, tpl, rate=rate, max_gap=None).points
        seconds += time.perf_counter() - t0
        for name, out in (("facemesh", filled), ("PCHIP", pchip_alone(X)), ("copy-last", copy_last(X))):
            errors[name].append(np.linalg.norm(out[hide] - X0[hide], axis=1) * 1000)
        lengths.append(gap_length(hide)[hide])
    return {"take": take, "template": tname, "frames": F, "lengths": np.concatenate(lengths),
            "errors": {m: np.concatenate(v) for m, v in errors.items()}, "seconds": seconds}


def stats(e: np.ndarray) -> dict:
    if not len(e):
        return {"n": 0, "rmse": float("nan"), "p95": float("nan")}
    return {"n": int(len(e)), "rmse": float(np.sqrt(np.mean(e**2))), "p95": float(np.percentile(e, 95))}


def table(results: list[dict]) -> tuple[str, dict]:
    lengths = np.concatenate([r["lengths"] for r in results])
    errs = {m: np.concatenate([r["errors"][m] for r in results]) for m in METHODS}
    rows = [(f"~{name} ({lo}-{hi})", (lengths >= lo) & (lengths <= hi)) for name, lo, hi in BINS]
    for tname in sorted({r["template"] for r in results}):
        sel = np.concatenate([np.full(len(r["lengths"]), r["template"] == tname) for r in results])
        rows.append((f"all, {tname}", sel))
    rows.append(("all", np.ones(len(lengths), bool)))
    head = f"{'gap length, frames':<20} {'samples':>9}" + "".join(f" {m:>18}" for m in METHODS)
    sub = f"{'':<20} {'':>9}" + "".join(f" {'RMSE':>8} {'p95':>9}" for _ in METHODS) + "   (mm)"
    lines = [head, sub]
    summary = {}
    for i, (label, sel) in enumerate(rows):
        s = {m: stats(errs[m][sel]) for m in METHODS}
        summary[label] = s
        if i == len(BINS):
            lines.append("")
        lines.append(f"{label:<20} {int(sel.sum()):>9}" + "".join(f" {s[m]['rmse']:>8.2f} {s[m]['p95']:>9.2f}"
                                                                   for m in METHODS))
    return "\n".join(lines), summary


def tiled(X: np.ndarray, times: int) -> np.ndarray:
    """The take repeated ``times`` times, every other copy backwards (no jumps)."""
    parts = [X if i % 2 == 0 else X[::-1] for i in range(times)]
    return np.concatenate(parts)


def timing(data: Path, take: str, seed: int) -> list[tuple[int, int, float, float]]:
    """(times, frames, wall seconds, CPU seconds) of filling the take repeated 1, 4 and 16 times
    (best of 3; CPU time of this process, which other work on a shared machine does not inflate)."""
    X0, tname, rate = load_take(data, take)
    tpl = load_template(tname)
    out = []
    for times in (1, 4, 16):
        X = tiled(X0, times)
        F, N, _ = X.shape
        X[corrupt(F, N, np.random.default_rng([seed, times]))] = np.nan
        wall = cpu = np.inf
        for _ in range(3):
            t0, c0 = time.perf_counter(), time.process_time()
            fill_gaps(X, tpl, rate=rate, max_gap=None)
            wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
        out.append((times, F, wall, cpu))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the optitrack-face-2020 folder")
    p.add_argument("--copies", type=int, default=30, help="corrupted copies per take (default 30)")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="processes (default 2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pattern", choices=("random", "cluster"), default="random",
                   help="markers of a gap: random, or a marker and its nearest neighbours")
    p.add_argument("--takes", nargs="*", help="only these takes")
    p.add_argument("--no-timing", action="store_true", help="skip the 1x/4x/16x timing")
    p.add_argument("--json", type=Path, help="also write the figures to this file")
    args = p.parse_args(argv)
    if not (args.data / "labels").is_dir():
        print(f"fill_gaps.py: no shared data at {args.data}", file=sys.stderr)
        return 2
    takes = complete_takes(args.data)
    if args.takes:
        takes = [t for t in takes if t in args.takes]
    jobs = [(str(args.data), t, args.copies, args.seed, i, args.pattern) for i, t in enumerate(takes)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results = list(pool.map(run_take, jobs))
    wall = time.perf_counter() - t0
    layouts = {}
    for r in results:
        layouts.setdefault(r["template"], []).append(r["take"])
    print(f"gap filling: {len(takes)} complete shared takes ("
          + "; ".join(f"{k}: {len(v)}" for k, v in sorted(layouts.items()))
          + f"), {args.copies} corrupted copies each, gaps of 10-300 frames on 1-4 markers at once "
          f"({args.pattern}), 10 % of samples hidden")
    text, summary = table(results)
    print(text)
    overall = summary["all"]["facemesh"]
    met = overall["rmse"] <= TARGET_RMSE and overall["p95"] <= TARGET_P95
    print(f"\ntarget: overall RMSE <= {TARGET_RMSE} mm and p95 <= {TARGET_P95} mm: "
          f"{'met' if met else 'NOT met'} (RMSE {overall['rmse']:.2f} mm, p95 {overall['p95']:.2f} mm)")
    fills = args.copies * len(results)
    print(f"facemesh fill: {sum(r['seconds'] for r in results) / max(fills, 1):.2f} s per take on average "
          f"({fills} fills, {wall:.0f} s wall time for the benchmark on {args.jobs} processes)")
    times = []
    if not args.no_timing and takes:
        take = max(results, key=lambda r: (r["frames"], r["take"]))["take"]
        times = timing(args.data, take, args.seed)
        print(f"\nfilling time vs take length ({take}, repeated):")
        print(f"{'length':>7} {'frames':>8} {'wall s':>8} {'CPU s':>8} {'CPU ms / 1000 frames':>21}")
        for k, F, s, c in times:
            print(f"{k:>6}x {F:>8} {s:>8.2f} {c:>8.2f} {1e6 * c / F:>21.1f}")
    if args.json:
        args.json.write_text(json.dumps({"summary": summary, "met": met, "copies": args.copies,
                                         "pattern": args.pattern, "takes": takes,
                                         "timing": [{"times": k, "frames": F, "wall_s": s, "cpu_s": c}
                                                    for k, F, s, c in times]},
                                        indent=1))
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
