"""Labelling speed on the real shared takes, against baselines in the same run.

Prints:

* frames/s of ``label_capture`` on every 19-marker take, as exported and with
  the points shuffled in every frame, on one core, next to a bare
  frame-to-frame ``scipy.optimize.linear_sum_assignment`` loop on the same
  points (the thesis tool's core, without its freezing);
* frames/s on synthetic takes of 41 and 105 markers (5 % bursty occlusion,
  points shuffled every frame), next to the bare loop on the same points.
  Targets: >= 10,000 frames/s at 41 markers, >= 2,500 at 105;
* the wall time of ``facemesh label secuencia_completa1.csv -o OUT`` end to end
  (a fresh process: imports, reading, template choice, labelling, writing)
  over that of a minimal script that reads the CSV with pandas, runs the bare
  loop and writes a CSV.  Target: at most 1.5x.

* with ``--baseline-tree DIR`` (a checkout of an earlier facemesh, e.g.
  ``git worktree add ../base baseline-0.1``): that version's frames/s on the
  same real takes, timed in a subprocess in the same run, next to this one's
  (the two in turn, ``--rounds`` times, the best of each kept).

Usage: python benchmarks/label_speed.py [--repeat 5] [--baseline-tree DIR [--rounds 3]]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"  # one core, before numpy is imported

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # time this checkout's facemesh, not whichever is installed
DATA = HERE.parent.parent / "shared" / "data" / "optitrack-face-2020"

BARE_LOOP = r'''
import sys, numpy as np, pandas as pd
from scipy.optimize import linear_sum_assignment
raw, out = sys.argv[1], sys.argv[2]
df = pd.read_csv(raw, skiprows=[0, 1, 2, 4, 5, 6], header=0, low_memory=False)
P = df.iloc[:, 2:].to_numpy(float)
P = P.reshape(len(P), -1, 3)
def loop(P, N):
    F = len(P)
    out = np.full((F, N, 3), np.nan)
    first = P[0][~np.isnan(P[0]).any(1)][:N]
    prev = first.copy()
    out[0, :len(first)] = first
    for f in range(1, F):
        pts = P[f][~np.isnan(P[f]).any(1)]
        if len(pts) == 0:
            continue
        d = ((prev[:, None] - pts[None]) ** 2).sum(-1)
        r, c = linear_sum_assignment(d)
        out[f, r] = pts[c]
        prev[r] = pts[c]
    return out
N = int(sys.argv[3]) if len(sys.argv) > 3 else 14
X = loop(P, N)
cols = [f"M{k}{a}" for k in range(N) for a in "XYZ"]
pd.DataFrame(X.reshape(len(X), -1), columns=cols).to_csv(out, float_format="%.6f")
'''


def bare_loop_fps(P, N):
    from scipy.optimize import linear_sum_assignment

    t = time.perf_counter()
    prev = P[0][~np.isnan(P[0]).any(1)][:N].copy()
    for f in range(1, len(P)):
        pts = P[f][~np.isnan(P[f]).any(1)]
        if len(pts) == 0:
            continue
        d = ((prev[:, None] - pts[None]) ** 2).sum(-1)
        r, c = linear_sum_assignment(d)
        prev[r] = pts[c]
    return len(P) / (time.perf_counter() - t)


TREE_TIMER = r'''
import os, sys, time
os.environ["OPENBLAS_NUM_THREADS"] = "1"
sys.path.insert(0, sys.argv[1])
import numpy as np
from facemesh import io
from facemesh.capture import Capture
from facemesh.label import label_capture
repeat = int(sys.argv[2])
for path in sys.argv[3:]:
    cap = io.read_capture(path)
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        label_capture(cap, "face19")
        ts.append(time.perf_counter() - t)
    print(path, cap.n_frames / min(ts), flush=True)
'''


def tree_fps(tree: str, paths, repeat: int) -> dict:
    """frames/s of ``label_capture`` of the facemesh in ``tree`` on ``paths``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", TREE_TIMER, str(tree), str(repeat), *map(str, paths)],
                         check=True, capture_output=True, text=True, env=env).stdout
    return {Path(p).stem: float(v) for p, v in (line.rsplit(" ", 1) for line in out.splitlines())}


def best_time(fn, repeat):
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return min(ts)


def wall(cmd, repeat):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(HERE.parent), os.environ.get("PYTHONPATH")])))
    return best_time(lambda: subprocess.run(cmd, check=True, capture_output=True, env=env), repeat)


def synthetic_layouts(repeat: int) -> None:
    """frames/s at 41 and 105 markers against the bare loop, same points."""
    from facemesh.label import label_capture
    from facemesh.synthetic import synthesize
    from facemesh.synthetic.faults import apply_stress, bursty_occlusion

    print(f"{'synthetic take':32} {'frames':>6} {'label fps':>10} {'bare LSA fps':>12} {'target':>8} {'F1':>7}")
    for layout, target in (("full41", 10000), ("dense105", 2500)):
        syn = synthesize(layout, frames=3600, rate=60.0, seed=7)
        st = apply_stress(lambda p, t, rng: bursty_occlusion(p, t, rng, fraction=0.05), syn, seed=3)
        cap = st.capture()
        res = []
        t = best_time(lambda: res.append(label_capture(cap, syn.template, force=True)), repeat)
        bare = bare_loop_fps(cap.points, syn.template.n_labels)
        f1 = st.score(res[-1].assignment)["f1"]
        print(f"{layout:32} {cap.n_frames:>6} {cap.n_frames / t:>10.0f} {bare:>12.0f} {target:>8} {f1:>7.4f}")
    print()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--baseline-tree", help="a checkout of an earlier facemesh to time on the same takes")
    ap.add_argument("--no-synthetic", action="store_true", help="skip the 41/105-marker synthetic takes")
    ap.add_argument("--rounds", type=int, default=3, help="alternate the two trees this many times (with --baseline-tree)")
    args = ap.parse_args()
    if not args.no_synthetic:
        synthetic_layouts(min(args.repeat, 2))
    if not DATA.is_dir():
        sys.exit(f"the rest of the benchmark needs the shared takes in {DATA}")
    from facemesh import io
    from facemesh.capture import Capture
    from facemesh.label import label_capture

    rng = np.random.default_rng(0)
    print(f"{'take':32} {'frames':>6} {'label fps':>10} {'shuffled fps':>12} {'bare LSA fps':>12}")
    rows, names = [], []
    for path in sorted(DATA.glob("*2.csv")) + [DATA / "inflar_cachete_izquierdo.csv"]:
        cap = io.read_capture(path)
        if cap.seen.sum(1).max() < 19:
            continue
        F = cap.n_frames
        t = best_time(lambda: label_capture(cap, "face19"), args.repeat)
        perm = rng.permuted(np.tile(np.arange(cap.n_points), (F, 1)), axis=1)
        shuffled = Capture(np.take_along_axis(cap.points, perm[..., None], 1), cap.rate)
        ts = best_time(lambda: label_capture(shuffled, "face19"), args.repeat)
        bare = bare_loop_fps(cap.points, 19)
        rows.append((F / t, F / ts, bare))
        names.append(path.stem)
        print(f"{path.stem:32} {F:>6} {F / t:>10.0f} {F / ts:>12.0f} {bare:>12.0f}")
    if args.baseline_tree:
        paths = [DATA / f"{name}.csv" for name in names]
        # the two trees in turn, best of every round: a shared machine's load
        # changes over a minute, and would otherwise favour whichever ran first
        base, ours = {}, {}
        for _ in range(args.rounds):
            for tree, best in ((args.baseline_tree, base), (str(HERE.parent), ours)):
                for name, fps in tree_fps(tree, paths, args.repeat).items():
                    best[name] = max(best.get(name, 0.0), fps)
        print(f"\n{'take (as exported)':32} {'baseline fps':>12} {'this fps':>10} {'ratio':>6}")
        for n in names:
            print(f"{n:32} {base[n]:>12.0f} {ours[n]:>10.0f} {ours[n] / base[n]:>6.2f}")
        ratio = np.median([ours[n] / base[n] for n in names])
        print(f"{'median ratio':32} {'':>12} {'':>10} {ratio:>6.2f}   (target: >= 1, the speed does not drop)\n")
    r = np.array(rows)
    print(f"{'median':32} {'':>6} {np.median(r[:, 0]):>10.0f} {np.median(r[:, 1]):>12.0f} {np.median(r[:, 2]):>12.0f}")
    print(f"{'slowest':32} {'':>6} {r[:, 0].min():>10.0f} {r[:, 1].min():>12.0f} {r[:, 2].min():>12.0f}")
    print("targets: >= 20000 frames/s as exported, >= 10000 shuffled (one core)\n")

    raw = DATA / "secuencia_completa1.csv"
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "bare.py"
        script.write_text(BARE_LOOP)
        base = wall([sys.executable, str(script), str(raw), str(Path(tmp) / "bare.csv"), "14"], args.repeat)
        cli = [sys.executable, "-m", "facemesh.cli", "label", str(raw), "-o", str(Path(tmp) / "out.csv"), "-q"]
        ours = wall(cli, args.repeat)
    print(f"end to end on {raw.name} (8,585 frames), best of {args.repeat}:")
    print(f"  minimal pandas + bare LSA loop + CSV write: {base:6.2f} s")
    print(f"  facemesh label (auto template):             {ours:6.2f} s")
    print(f"  ratio: {ours / base:.2f}x  (target <= 1.5x)")


if __name__ == "__main__":
    main()
