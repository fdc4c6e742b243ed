"""Fuzz the capture reader: at least 100,000 inputs, no unhandled exception.

Every input is written to a file and read with :func:`facemesh.io.read_capture`.
The reader must either return a capture that keeps the invariants (finite or
NaN positions within the absurd-value limit, increasing frames, a positive
rate) or raise :class:`facemesh.errors.FacemeshError` with one line naming the
file.  Anything else is a crash: the input is saved and the run fails.

Inputs are mutations of a seed corpus of valid files (synthetic Motive exports
in several format versions and units, with rigid bodies, a wide CSV, and the
head of a real take when ``../shared`` is there, read in memory only): CSV-aware
edits (cut, delete, insert tokens such as ``nan``, ``1e400``, ``;``, NUL,
duplicate or drop lines, re-encode) and, with atheris, libFuzzer's own
coverage-guided byte mutations.

Engines: ``atheris`` (coverage-guided, when it installs for this Python),
else ``hypothesis`` (``fuzz_one_input`` driven at volume), else ``random``.

usage: python benchmarks/fuzz_reader.py [--count 100000] [--jobs 2] [--engine auto]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: Where the inputs that crashed the reader are saved.
CRASHES = Path(tempfile.gettempdir()) / "facemesh-fuzz-crashes"
SHARED_TAKE = HERE.parent.parent / "shared" / "data" / "optitrack-face-2020" / "alzar_cejas1.csv"

TOKENS = [b",", b"\n", b"\r\n", b"", b"nan", b"NaN", b"inf", b"-inf", b"1e400", b"1e308",
          b"-", b"\"", b"Frame", b"Time", b"Time (Seconds)", b"X", b"W", b"Marker", b"Position",
          b"Rotation", b";", b"\t", b"\x00", b"\xff", b"\xef\xbb\xbf", b"\xe9", b"Format Version",
          b"Length Units,Millimeters", b"Length Units,Inches", b"Export Frame Rate,0",
          b"Total Exported Frames,99999", b"0", b"-1", b"9" * 30, b"Unlabeled:1", b"e", b".",
          b"+", b" ", b"Rigid Body", b"Name", b"ID", b"Type", b"Parent", b"1,2,3", b",,,,,,",
          b"facemesh status,1"]


# ------------------------------------------------------------------ the seeds


def seed_corpus() -> list[bytes]:
    """Valid files to mutate (small: the fuzzer's time goes into the reader)."""
    import numpy as np

    from facemesh import io
    from facemesh.capture import Capture
    from facemesh.synthetic import synthesize

    seeds = []
    with tempfile.TemporaryDirectory() as d:
        for k, (tpl, frames) in enumerate([("face14", 4), ("face19", 3), ("face14", 8)]):
            syn = synthesize(tpl, frames=frames, seed=k, occlusion=0.2, far_ghosts=1)
            p = Path(d) / f"s{k}.csv"
            io.write_motive_csv(p, syn.capture)
            seeds.append(p.read_bytes())
            io.write_wide_csv(p, syn.capture)
            seeds.append(p.read_bytes())
        cap = synthesize("face14", frames=3, seed=9).capture
        mm = Capture(cap.points * 1000, cap.rate, names=cap.names)
        io.write_motive_csv(Path(d) / "mm.csv", mm)
        seeds.append((Path(d) / "mm.csv").read_bytes().replace(b"Meters", b"Millimeters"))
        st = Capture(cap.points, cap.rate, names=cap.names,
                     status=np.ones(cap.points.shape[:2], np.uint8))
        io.write_motive_csv(Path(d) / "st.csv", st)
        seeds.append((Path(d) / "st.status.csv").read_bytes())
    # Motive 1.1x style: no ID row, column B empty; a rigid body; CRLF line ends
    seeds.append(
        b"Format Version,1.1,Take Name,old,Export Frame Rate,120,Length Units,Centimeters\r\n\r\n"
        b",,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Marker,Marker,Marker\r\n"
        b",,Head,Head,Head,Head,Nose,Nose,Nose\r\n"
        b",,Rotation,Rotation,Rotation,Rotation,Position,Position,Position\r\n"
        b"Frame,Time,X,Y,Z,W,X,Y,Z\r\n"
        b"0,0.000000,0,0,0,1,10.5,20.25,-3\r\n1,0.008333,0,0,0,1,,,\r\n2,0.016667,0,0,0,1,10.6,20.2,-3.1\r\n")
    if SHARED_TAKE.is_file():
        with open(SHARED_TAKE, "rb") as fh:  # the head of a real export, in memory only
            head = b"".join(fh.readline() for _ in range(30))
        seeds.append(head.replace(b"Total Exported Frames,3181", b"Total Exported Frames,23"))
    return seeds


# ---------------------------------------------------------------- mutations


def mutate(data: bytes, rng: random.Random) -> bytes:
    """A few CSV-aware edits of ``data``."""
    b = bytearray(data)
    for _ in range(rng.randint(1, 6)):
        n = len(b)
        p = rng.randrange(n + 1)
        op = rng.randrange(10)
        if op == 0 and n:
            del b[p:p + rng.randint(1, 64)]
        elif op == 1:
            b[p:p] = rng.choice(TOKENS)
        elif op == 2 and n:
            b[p:p + rng.randint(1, 8)] = rng.choice(TOKENS)
        elif op == 3:
            del b[p:]
        elif op == 4 and n:
            b[rng.randrange(n)] = rng.randrange(256)
        elif op in (5, 6):
            lines = bytes(b).split(b"\n")
            i = rng.randrange(len(lines))
            if op == 5:
                lines.insert(rng.randrange(len(lines) + 1), lines[i])
            else:
                del lines[i]
            b = bytearray(b"\n".join(lines))
        elif op == 7:
            old, new = rng.choice([(b",", b";"), (b",", b"\t"), (b".", b","), (b"\n", b"\r"),
                                   (b"-", b""), (b"0", b"")])
            b = bytearray(bytes(b).replace(old, new, rng.choice([1, 3, -1])))
        elif op == 8:
            try:
                b = bytearray(bytes(b).decode("utf-8").encode(rng.choice(["utf-16", "latin-1", "cp1252"])))
            except (UnicodeError, LookupError):
                pass
        elif op == 9 and n:
            lines = bytes(b).split(b"\n")
            i = rng.randrange(len(lines))
            cells = lines[i].split(b",")
            cells[rng.randrange(len(cells))] = rng.choice(
                [b"nan", b"inf", b"1e9", b"-1e400", b"", b"x", b"1.5.5", b"0x10", b"\"1,2\""])
            lines[i] = b",".join(cells)
            b = bytearray(b"\n".join(lines))
    return bytes(b)


# ------------------------------------------------------------------- harness


class Harness:
    """Reads one input and counts the outcome.  An unexpected exception, or a
    result that breaks the invariants, is a crash: its input is saved under
    :data:`CRASHES` and the run goes on, so that one run lists them all."""

    def __init__(self, folder: Path, target: int, report_every: int = 10000):
        self.path = folder / "input.csv"
        self.count = 0
        self.outcomes = {"read": 0, "FacemeshError": 0}
        self.crashes: dict[str, str] = {}  # kind -> saved input
        self.target = target
        self.every = report_every
        self.t0 = time.perf_counter()
        from facemesh import io
        from facemesh.errors import FacemeshError
        from facemesh.io.motive import MAX_ABS_METRES

        self.io, self.error, self.limit = io, FacemeshError, MAX_ABS_METRES

    def check(self, data: bytes) -> str:
        """The outcome of one input: ``read``, ``FacemeshError``, or raise."""
        import numpy as np

        self.path.write_bytes(data)
        try:
            cap = self.io.read_capture(self.path)
        except self.error as exc:
            msg = str(exc)
            if "\n" in msg or not msg.startswith(f"{self.path}: "):
                raise AssertionError(f"not a one-line message naming the file: {msg!r}") from None
            return "FacemeshError"
        pts = cap.points[~np.isnan(cap.points)]
        assert np.isfinite(pts).all() and (np.abs(pts) <= self.limit).all(), "bad positions"
        assert (np.diff(cap.frames) > 0).all() and cap.rate > 0, "bad frames or rate"
        return "read"

    def __call__(self, data: bytes) -> None:
        try:
            self.outcomes[self.check(data)] += 1
        except Exception as exc:  # the fuzzer's job: record any unhandled exception
            kind = f"{type(exc).__name__}: {str(exc)[:200]}"
            if kind not in self.crashes:
                CRASHES.mkdir(parents=True, exist_ok=True)
                saved = CRASHES / f"crash-{len(self.crashes)}-{os.getpid()}.bin"
                saved.write_bytes(data)
                self.crashes[kind] = str(saved)
        self.count += 1
        if self.count % self.every == 0 or self.count == self.target:
            self.report(final=self.count == self.target)

    def report(self, final: bool = False) -> dict:
        s = time.perf_counter() - self.t0
        out = {"count": self.count, "seconds": round(s, 2), **self.outcomes,
               "crashes": self.crashes}
        print(("FINAL " if final else "progress ") + json.dumps(out), flush=True)
        return out


def run_atheris(count: int, seed: int, folder: Path) -> None:
    import atheris

    with atheris.instrument_imports(include=["facemesh"]):
        import facemesh.io  # noqa: F401
        import facemesh.io.motive  # noqa: F401
        import facemesh.io.wide  # noqa: F401
    corpus = folder / "corpus"
    corpus.mkdir()
    for k, s in enumerate(seed_corpus()):
        (corpus / f"seed{k}").write_bytes(s)
    harness = Harness(folder, count)

    def custom_mutator(data, max_size, mseed):
        rng = random.Random(mseed)
        if rng.random() < 0.4:
            return atheris.Mutate(data, max_size)
        return mutate(data, rng)[:max_size]

    atheris.Setup([sys.argv[0], f"-runs={count}", f"-seed={seed + 1}", "-max_len=40000",
                   "-rss_limit_mb=4096", "-print_final_stats=0",
                   f"-artifact_prefix={folder}/", str(corpus)],
                  harness, custom_mutator=custom_mutator)
    atheris.Fuzz()  # exits when -runs are done (the harness printed the FINAL line)


def run_hypothesis(count: int, seed: int, folder: Path) -> None:
    from hypothesis import given, settings
    from hypothesis import strategies as st

    seeds = seed_corpus()
    harness = Harness(folder, count)

    @settings(database=None, deadline=None)
    @given(st.sampled_from(seeds), st.randoms(use_true_random=False), st.integers(1, 3))
    def target(seed_bytes, rnd, rounds):
        data = seed_bytes
        for _ in range(rounds):
            data = mutate(data, rnd)
        harness(data)

    rng = random.Random(seed)
    while harness.count < count:
        target.hypothesis.fuzz_one_input(rng.randbytes(64))


def run_random(count: int, seed: int, folder: Path) -> None:
    seeds = seed_corpus()
    harness = Harness(folder, count)
    rng = random.Random(seed)
    while harness.count < count:
        data = rng.choice(seeds)
        for _ in range(rng.randint(1, 3)):
            data = mutate(data, rng)
        harness(data)


ENGINES = {"atheris": run_atheris, "hypothesis": run_hypothesis, "random": run_random}


def pick_engine(name: str) -> str:
    if name != "auto":
        return name
    for engine, module in (("atheris", "atheris"), ("hypothesis", "hypothesis")):
        try:
            __import__(module)
            return engine
        except ImportError:
            continue
    return "random"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=100_000, help="inputs in all (default 100000)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel processes")
    ap.add_argument("--engine", choices=["auto", *ENGINES], default="auto")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    engine = pick_engine(args.engine)
    if args.child:
        with tempfile.TemporaryDirectory(dir="/dev/shm" if os.path.isdir("/dev/shm") else None) as d:
            ENGINES[engine](args.count, args.seed, Path(d))
        return 0
    jobs = max(1, min(args.jobs, args.count))
    shares = [args.count // jobs + (k < args.count % jobs) for k in range(jobs)]
    print(f"fuzz_reader: engine {engine}, {args.count} inputs in {jobs} process(es)", flush=True)
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, __file__, "--child", "--engine", engine,
                               "--count", str(n), "--seed", str(args.seed * 1000 + k)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for k, n in enumerate(shares)]
    total, outcomes, crashes, failed = 0, {"read": 0, "FacemeshError": 0}, {}, []
    for k, p in enumerate(procs):
        out, err = p.communicate()
        final = [l for l in out.splitlines() if l.startswith("FINAL ")]
        if not final:
            failed.append((k, p.returncode, (err or out)[-3000:]))
            continue
        res = json.loads(final[-1][6:])
        total += res["count"]
        for key in outcomes:
            outcomes[key] += res[key]
        crashes.update(res["crashes"])
    seconds = time.perf_counter() - t0
    print(f"inputs: {total}  time: {seconds:.1f} s  rate: {total / seconds:.0f} inputs/s "
          f"({jobs} process(es), start-up included)")
    print(f"outcomes: read as captures {outcomes['read']}, FacemeshError {outcomes['FacemeshError']}, "
          f"unhandled exceptions {len(crashes)} kind(s)")
    for kind, saved in crashes.items():
        print(f"  crash {kind}  (input saved in {saved})")
    for k, code, tail in failed:
        print(f"--- process {k} exited {code} before the end:\n{tail}")
    ok = not failed and not crashes and total >= args.count
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
