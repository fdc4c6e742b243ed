"""Batch throughput: all 22 shared takes with 1 and with 2 workers, in one run.

Each configuration labels every take of ``../shared/data/optitrack-face-2020``
(read in place, never copied) into a fresh temporary folder with
:func:`facemesh.batch.run_batch`, scoring the 15 takes that have ground
truth.  The configurations are run in turn, ``--rounds`` times (interleaved,
so that a change in the load of the shared machine hits them alike), and the
fastest round of each is reported: takes/s, frames/s, the speed-up over 1
worker, the mean F1.  Then a resume over a finished folder is timed (every
take skipped).

usage: python benchmarks/batch_throughput.py [--workers 1,2] [--rounds 2] [--dask]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "optitrack-face-2020"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--dask", action="store_true",
                    help="also run on a 2-worker dask.distributed LocalCluster")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"skipped: {DATA} is absent")
        return 0
    from facemesh.batch import run_batch

    takes = sorted(DATA.glob("*.csv"))
    truth = DATA / "labels"
    configs = [(f"{n} worker{'s' if n != 1 else ''}", {"workers": n})
               for n in (int(x) for x in args.workers.split(","))]
    cluster = None
    if args.dask:
        import distributed

        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1,
                                           dashboard_address=None)
        configs.append(("dask LocalCluster, 2", {"dask": cluster.scheduler_address}))
    print(f"{len(takes)} takes in {DATA}; {args.rounds} round(s), the fastest of each reported")
    best, failures = {}, []
    with tempfile.TemporaryDirectory() as d:
        for k in range(args.rounds):
            for name, kw in configs:
                out = Path(d) / f"{name.replace(' ', '_')}-{k}"
                result = run_batch(takes, out, truth=truth, **kw)
                failures += result.failed
                print(f"  round {k + 1}: {name:<22} {result.seconds:6.1f} s", flush=True)
                if name not in best or result.seconds < best[name][0].seconds:
                    best[name] = (result, out)
        resume = run_batch(takes, best[configs[0][0]][1], truth=truth)
    if cluster is not None:
        cluster.close()
    base = best[configs[0][0]][0].seconds
    print(f"\n{'configuration':<22} {'seconds':>8} {'takes/s':>8} {'frames/s':>9} {'speed-up':>8}  "
          f"labelled/failed  mean F1 (takes)")
    for name, _ in configs:
        r = best[name][0]
        frames = sum(x.frames or 0 for x in r.rows)
        f1 = [x.f1 for x in r.rows if x.f1 is not None]
        print(f"{name:<22} {r.seconds:8.1f} {len(r.rows) / r.seconds:8.3f} {frames / r.seconds:9.0f} "
              f"{base / r.seconds:7.2f}x  {r.count('labelled'):>8}/{r.count('failed'):<6}  "
              f"{sum(f1) / len(f1):.4f} ({len(f1)})")
    print(f"{'resume (all done)':<22} {resume.seconds:8.3f} {len(resume.rows) / resume.seconds:8.0f} "
          f"{'-':>9} {'-':>8}  {resume.count('skipped')} of {len(resume.rows)} skipped")
    print(f"{sum(x.frames or 0 for x in resume.rows)} frames in all")
    for r in failures:
        print(f"failed: {r.error}")
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
