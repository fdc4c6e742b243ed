"""The bad-input matrix: the real command line on every kind of bad input.

Each case of ``tests/test_bad_input.py`` (:data:`CASES`) is laid out in a
temporary folder, with an existing output where the new one would go, and run
as ``python -m facemesh.cli label ...`` and ``python -m facemesh.cli batch ...``
in a subprocess.  A row is handled when the exit code is 2, stderr is one line
``facemesh: error: FILE: problem`` naming the file, with no traceback, no new
file is left in the output folder and the existing output is unchanged.

usage: python benchmarks/bad_input_matrix.py [--commands label,batch] [--only NAME,...]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from test_bad_input import CASES, check_outcome, label_has_checks, prepare  # noqa: E402


def run(case, command: str, timeout: float):
    """(Outcome, seconds) of one case, or (None, reason) when it cannot be set up here."""
    with tempfile.TemporaryDirectory() as d:
        prep = prepare(case, command, Path(d))
        if prep is None:
            return None, "cannot make a read-only folder on this machine"
        try:
            before = prep.snapshot()
            t0 = time.perf_counter()
            try:
                p = subprocess.run([sys.executable, "-m", "facemesh.cli", *prep.argv],
                                   capture_output=True, text=True, timeout=timeout)
                code, err = p.returncode, p.stderr
            except subprocess.TimeoutExpired:
                code, err = -1, f"timed out after {timeout:.0f} s"
            seconds = time.perf_counter() - t0
            got = check_outcome(prep, before, code, err)
            named = prep.named(case.names) if case.names else None
            return (got, named), seconds
        finally:
            if prep.undo:
                prep.undo()


def handled(case, got, named) -> bool:
    line = got.lines[0] if got.lines else ""
    return (got.code == 2 and len(got.lines) == 1 and line.startswith("facemesh: error: ")
            and not got.traceback and case.message in line
            and (named is None or str(named) in line)
            and not got.new_files and got.intact)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--commands", default="label,batch")
    ap.add_argument("--only", default=None, help="comma-separated case names")
    ap.add_argument("--timeout", type=float, default=180.0)
    args = ap.parse_args(argv)
    commands = args.commands.split(",")
    only = set(args.only.split(",")) if args.only else None
    pending = not label_has_checks()
    rows = []
    for case in CASES:
        if only and case.name not in only:
            continue
        for command in commands:
            if command not in case.commands:
                continue
            res, extra = run(case, command, args.timeout)
            if res is None:
                rows.append((case, command, None, None, extra))
                continue
            got, named = res
            rows.append((case, command, got, handled(case, got, named), f"{extra:.1f}"))
    w = max(len(c.name) for c, *_ in rows)
    print(f"{'case':<{w}}  {'command':<7} {'exit':>4}  {'handled':<7} {'traceback':<9} "
          f"{'output left':<11} {'existing output intact':<22} {'s':>5}  message")
    bad = 0
    for case, command, got, ok, extra in rows:
        if got is None:
            print(f"{case.name:<{w}}  {command:<7} {'-':>4}  {'skipped':<7} {'':<9} {'':<11} "
                  f"{'':<22} {'':>5}  {extra}")
            continue
        note = ""
        if not ok:
            bad += 1
            if command == "label" and case.checks and pending:
                note = "  [pending: label_capture does not call facemesh.checks yet]"
        msg = got.lines[0] if len(got.lines) == 1 else " | ".join(got.lines)[:300]
        print(f"{case.name:<{w}}  {command:<7} {got.code:>4}  {'yes' if ok else 'NO':<7} "
              f"{'yes' if got.traceback else 'no':<9} "
              f"{('yes: ' + ', '.join(got.new_files)) if got.new_files else 'no':<11} "
              f"{'yes' if got.intact else 'NO':<22} {extra:>5}  {msg}{note}")
    total = sum(got is not None for _, _, got, _, _ in rows)
    print(f"\n{total - bad} of {total} rows handled; {len(rows) - total} skipped")
    print("\n".join(f"  {c.name}: {c.problem}" for c in CASES if not only or c.name in only))
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
