"""What each labelling mechanism is for: switch it off, label again, compare.

Every mechanism of the offline labeller has a switch in
:class:`facemesh.label.LabelOptions`.  This script labels a set of stress
takes with all of them on (the baseline, in the same run) and then with each
switched off in turn, and prints, per mechanism, the worst and mean F1 over the
takes and on how many takes it made things worse.  A mechanism that changes
nothing anywhere does not earn its place.

The takes are the real labelled 2020 captures in ``../shared`` (when present)
and synthetic captures of several layouts, each under the stress kinds of
:data:`facemesh.synthetic.faults.STRESS` that the mechanism is about.

Usage: python benchmarks/ablation.py [--quick] [--json out.json]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"  # one core, before numpy is imported

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

from facemesh.errors import FacemeshError
from facemesh.label import LabelOptions, label_capture
from facemesh.synthetic import synthesize
from facemesh.synthetic.faults import apply_stress, load_take
from facemesh.template import load_template

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "optitrack-face-2020"

#: mechanism -> the options that switch it off
SWITCHES = {
    "several seeds": dict(seeds=1),
    "motion-compensated linking": dict(compensate=False),
    "gap bridging": dict(bridge=0),
    "linking across dropped frames": dict(across=0),
    "cuts where two points touch": dict(contact=0.0),
    "robust head pose": dict(robust_pose=False),
    "anchored predictions": dict(anchor=False),
    "per-label gates": dict(gate_growth=1.0),
    "unambiguous tracklets beyond the gate": dict(relaxed=1.0),
    "cut where a marker leaves the face": dict(leave=float("inf")),
    "no cut where a marker is at home": dict(home=False),
    "swap split": dict(swap_split=False),
    "slivers cut out of a long tracklet's label": dict(contest=False),
    "handover to a replaced marker": dict(handover=0.0),
    "correction by the rest shape": dict(correct=False),
    "registering again where the face came back": dict(reseed=0),
    "registering again after a break": dict(breaks=False),
}

REAL_KINDS = ("occlusion_ghosts", "extra_markers", "fall_off_replaced", "head_shake", "leave_and_return",
              "lip_merge", "turn_away", "dropped_frames")
SYNTHETIC = (("min10", "head_shake"), ("lower17", "occlusion_ghosts"), ("full41", "occlusion_ghosts"),
             ("full41", "leave_and_return"), ("dense60", "occlusion_ghosts"), ("dense105", "extra_markers"),
             ("face19", "fall_off_replaced"), ("face14", "extra_markers"), ("lower17", "dropped_frames"),
             ("upper", "dropped_frames"))


def takes(quick: bool):
    """(name, StressTake, template) of every take of the benchmark."""
    out = []
    if DATA.is_dir():
        names = sorted(p.stem for p in (DATA / "labels").glob("*.json"))
        for take in names[:: 5 if quick else 2]:
            layout = json.loads((DATA / "labels" / f"{take}.json").read_text())["layout"]
            tpl = load_template(f"face{layout}")
            data = load_take(DATA / f"{take}.csv", DATA / "labels" / f"{take}.json", labels=tpl.labels)
            for kind in REAL_KINDS[: 3 if quick else None]:
                out.append((f"{take}/{kind}", apply_stress(kind, data, seed=1), tpl))
    for layout, kind in (SYNTHETIC[:4] + SYNTHETIC[-2:] if quick else SYNTHETIC):
        syn = synthesize(layout, frames=1800, rate=60.0, seed=201)
        out.append((f"{layout}/{kind}", apply_stress(kind, syn, seed=1), syn.template))
    return out


def f1_of(st, tpl, options) -> float:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = label_capture(st.capture(), tpl, options=options, force=True)
        except FacemeshError:
            return 0.0
    return float(st.score(res.assignment)["f1"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer takes")
    ap.add_argument("--json", help="write the table here")
    args = ap.parse_args(argv)
    cases = takes(args.quick)
    print(f"{len(cases)} takes; baseline: every mechanism on")
    t0 = time.perf_counter()
    base = {name: f1_of(st, tpl, LabelOptions()) for name, st, tpl in cases}
    print(f"baseline: worst F1 {min(base.values()):.4f}, mean {np.mean(list(base.values())):.4f} "
          f"({time.perf_counter() - t0:.0f} s)\n")
    rows = []
    print(f"{'switched off':<46} {'worst F1':>9} {'mean F1':>8} {'worse on':>9}  worst take")
    for mech, off in SWITCHES.items():
        opts = LabelOptions().updated(**off)
        f1 = {name: f1_of(st, tpl, opts) for name, st, tpl in cases}
        worse = {n: f for n, f in f1.items() if f < base[n] - 1e-4}
        worst = min(f1, key=f1.get)
        rows.append(dict(mechanism=mech, off=off, worst=min(f1.values()), mean=float(np.mean(list(f1.values()))),
                         worse=len(worse), worst_take=worst, f1=f1))
        print(f"{mech:<46} {min(f1.values()):>9.4f} {np.mean(list(f1.values())):>8.4f} "
              f"{len(worse):>5}/{len(cases):<3}  {worst} ({f1[worst]:.4f} vs {base[worst]:.4f})", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(dict(baseline=base, rows=rows), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
