"""Replay a capture as a live stream through facemesh.OnlineLabeller.

    python examples/online_stream.py [CAPTURE.csv] [--template face19] [--realtime]

Without a capture it streams a synthetic one made by the package.  Each frame
is pushed as a bare (K, 3) array in shuffled order, as a NatNet client would
receive it; the labeller answers with the labels of that frame.  The script
prints a running line and the latency percentiles at the end.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import facemesh
from facemesh import io
from facemesh.synthetic import synthesize


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("capture", nargs="?", help="Motive CSV (default: a synthetic take)")
    ap.add_argument("--template", default="face19")
    ap.add_argument("--realtime", action="store_true", help="sleep between frames at the capture rate")
    args = ap.parse_args()
    if args.capture:
        capture = io.read_capture(args.capture)
    else:
        capture = synthesize(args.template, frames=900, seed=1, occlusion=0.05, far_ghosts=1).capture
    labeller = facemesh.OnlineLabeller(args.template, rate=capture.rate)
    rng = np.random.default_rng(0)
    latency = []
    for f in range(capture.n_frames):
        pts = capture.points[f]
        pts = pts[~np.isnan(pts).any(1)]
        pts = pts[rng.permutation(len(pts))]  # a stream carries no column identity
        t0 = time.perf_counter()
        labels = labeller.push(pts, capture.times[f])
        latency.append(time.perf_counter() - t0)
        if f % 90 == 0:
            seen = int((labels.assignment >= 0).sum())
            print(f"t={labels.time:7.2f} s  labelled {seen:2d}/{labeller.template.n_labels}  ghosts {len(labels.ghosts)}")
        if args.realtime:
            time.sleep(max(0.0, 1 / capture.rate - latency[-1]))
    ms = np.array(latency[1:]) * 1000  # the first frame registers the template
    print(f"{len(ms)} frames: latency p50 {np.percentile(ms, 50):.3f} ms, p99 {np.percentile(ms, 99):.3f} ms, "
          f"max {ms.max():.3f} ms (first frame, with registration: {latency[0] * 1000:.1f} ms)")


if __name__ == "__main__":
    main()
