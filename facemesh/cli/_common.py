"""Helpers shared by the subcommands: progress bars, summaries, option parsers."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from facemesh.errors import FacemeshError

#: Arguments that name a command's input files (``-t/--template`` when it is a file).
INPUT_ARGS = ("capture", "labelled", "neutral", "template")
#: Arguments that name a command's output files.
OUTPUT_ARGS = ("output", "screenshot", "movie", "json", "record")
#: Output extensions whose writers also write (or remove) the status sidecar ``<stem>.status.csv``.
SIDECAR_EXTENSIONS = (".csv", ".trc")


def capture_files(*, writable: bool = False) -> str:
    """The capture formats facemesh reads (writes), for help strings, from
    :data:`facemesh.io.FORMATS`: ``"Motive CSV export, ... or wide CSV; .csv .c3d .trc"``."""
    from facemesh import io

    return f"{io.describe(writable=writable)}; {' '.join(io.extensions(writable=writable))}"


def add_labelled_arguments(parser) -> None:
    """The ``labelled`` input and ``-t/--template`` of the commands that read a
    labelled capture (fill, export, view, report): one help, since one rule
    (:mod:`facemesh.labelled`) finds the template."""
    parser.add_argument("labelled", help=f"labelled capture, as facemesh writes it ({capture_files()}), "
                                         "with its status sidecar if any")
    parser.add_argument("-t", "--template", default=None,
                        help="face14, face19 or a template file (default: the marker set the capture's "
                             "names give, else the stock template sharing the most labels)")


def format_choices(*, writable: bool = True) -> tuple:
    """The ``--format`` names of :data:`facemesh.io.FORMATS`."""
    from facemesh import io

    return tuple(f.name for f in io.FORMATS if not writable or f.writer is not None)


def size_arg(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` (an argparse ``type``) -> ``(width, height)``."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 640x480; got {text!r}") from None
    return w, h


def wants_progress(args) -> bool:
    """Whether to draw progress bars: stderr is a terminal and ``-q`` was not given."""
    return sys.stderr.isatty() and not getattr(args, "quiet", False)


def progress(enabled: bool, desc: str, *, unit: str = "step"):
    """A progress callback ``(done, total)`` drawing a tqdm bar on stderr, and
    the function that closes it; ``(None, no-op)`` when not ``enabled``."""
    if not enabled:
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=1, desc=desc, unit=unit, leave=False, file=sys.stderr, dynamic_ncols=True)

    def update(done, total):
        bar.total = total
        bar.n = done
        bar.refresh()

    return update, bar.close


def refuse_options(given: dict, applies: str) -> None:
    """Refuse options that do not apply, in one line.

    Parameters
    ----------
    given : dict of str to bool
        Option (as typed, ``"--fps"``) -> whether it was given.
    applies : str
        When they do apply, e.g. ``"with --movie only"``.

    Raises
    ------
    FacemeshError
        ``--fps, --start apply with --movie only; drop them``.
    """
    bad = [name for name, on in given.items() if on]
    if len(bad) == 1:
        raise FacemeshError(f"{bad[0]} applies {applies}; drop it")
    if bad:
        raise FacemeshError(f"{', '.join(bad)} apply {applies}; drop them")


def _sidecars(path: Path) -> list[Path]:
    """The files written (or removed) beside an output: its status sidecar
    for the text formats, its quality report."""
    from facemesh.io.status import status_path
    from facemesh.quality import quality_path

    out = [status_path(path)] if path.suffix.lower() in SIDECAR_EXTENSIONS else []
    return out + [quality_path(path)]


def _same(a: Path, b: Path) -> bool:
    """Whether two paths are one file: the same resolved path, or the same inode (a hard link)."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_not_input(args) -> None:
    """Refuse a command line whose output would write over one of its inputs.

    The inputs are the files named by :data:`INPUT_ARGS` (and the status
    sidecar of a text capture); the outputs, those named by
    :data:`OUTPUT_ARGS` with the files written beside them (status sidecar,
    quality report).  Paths are compared resolved (symbolic links, ``..``)
    and by inode (hard links).

    Raises
    ------
    FacemeshError
        ``OUT: is the input capture IN; facemesh does not write over its input ...``
    """
    from facemesh.io.status import status_path

    inputs = []
    for name in INPUT_ARGS:
        value = getattr(args, name, None)
        if isinstance(value, (str, os.PathLike)) and (name != "template" or Path(value).is_file()):
            p = Path(value)
            inputs.append((p, p, name))
            if p.suffix.lower() in SIDECAR_EXTENSIONS:
                inputs.append((status_path(p), p, name))
    outputs = [Path(v) for name in OUTPUT_ARGS
               if isinstance(v := getattr(args, name, None), (str, os.PathLike))]
    for out in outputs:
        for written in [out] + _sidecars(out):
            for source, main_file, role in inputs:
                if not _same(written, source):
                    continue
                if source == main_file:
                    problem = ("is also the input" if str(written) == str(source) else
                               f"is the input {'capture' if role != 'template' else 'template'} {source} "
                               "(the same file)")
                else:
                    problem = f"would replace {source}, the status file of the input {main_file}"
                where = out if written == out else f"{out} (its {written.name})"
                raise FacemeshError(f"{where}: {problem}; facemesh does not write over its input: give "
                                    "another output name")


#: Commands whose output gets a quality report beside it (``label`` removes a stale one).
QUALITY_COMMANDS = ("label", "fill")
#: Point caches whose writers put the rest frame beside them as ``<stem>.obj``.
CACHE_EXTENSIONS = (".pc2", ".mdd")


def sidecar_owner(side: Path) -> str | None:
    """The name of the file a status sidecar, quality report or point cache's
    rest-frame OBJ describes, from its own header (the ``capture`` cell of a
    status file, the ``"capture"`` key of a quality report, ``for NAME (`` on
    the OBJ's first line); None when it does not say or cannot be read."""
    import json
    import re

    from facemesh.io.text import split_cells

    try:
        if side.name.endswith(".status.csv"):
            with open(side, encoding="utf-8", errors="replace") as f:
                head = split_cells(f.readline().rstrip("\r\n"))
            return head[head.index("capture") + 1] if "capture" in head[:-1] else None
        if side.suffix == ".obj":
            with open(side, encoding="utf-8", errors="replace") as f:
                m = re.match(r"# facemesh .* rest frame -?\d+ for (.+?) \(", f.readline())
            return m.group(1) if m else None
        value = json.loads(side.read_text(encoding="utf-8")).get("capture")
        return value if isinstance(value, str) else None
    except (OSError, ValueError, AttributeError):
        return None


def _companions(out: Path, command) -> list[tuple[Path, str]]:
    """The files a command writes (or removes) beside ``out``, named by its stem."""
    from facemesh import io
    from facemesh.io.status import status_path
    from facemesh.quality import quality_path

    ext = out.suffix.lower()
    if ext in CACHE_EXTENSIONS:
        return [(out.with_suffix(".obj"), "rest-frame OBJ")]
    if ext not in io.extensions(writable=True):
        return []  # no companion (an unknown extension is refused by the command itself)
    sides = [(status_path(out), "status file")] if ext in SIDECAR_EXTENSIONS else []
    return sides + ([(quality_path(out), "quality report")] if command in QUALITY_COMMANDS else [])


def check_sidecars_owned(args) -> None:
    """Refuse an output whose companion file (status sidecar, quality report,
    the rest-frame OBJ of a point cache) would replace or remove the one of
    another file beside it.

    ``x.trc`` and ``x.csv`` share ``x.status.csv`` and ``x.quality.json``:
    writing one after the other would silently take the first one's flags away
    (its filled samples then read back as measured); ``x.pc2`` and ``x.mdd``
    share ``x.obj``.

    Raises
    ------
    FacemeshError
        ``OUT: would replace x.status.csv, the status file of x.csv ...``
    """
    outs = getattr(args, "output", None)
    outs = outs if isinstance(outs, list) else [outs]
    claimed = {}
    for out in (Path(o) for o in outs if isinstance(o, (str, os.PathLike))):
        for side, kind in _companions(out, getattr(args, "command", None)):
            first = claimed.setdefault(os.path.realpath(side), out)
            if first != out:  # facemesh drive -o x.pc2 -o x.mdd
                raise FacemeshError(f"{first} and {out} would both write {side}; give them different stems",
                                    path=out)
            owner = sidecar_owner(side) if side.is_file() else None
            if owner is None or owner == out.name:
                continue
            other = side.with_name(Path(owner).name)
            if other.is_file() and not _same(other, out):
                raise FacemeshError(f"would replace {side}, the {kind} of {other} (facemesh names it by the "
                                    f"stem); give another output name", path=out)


def format_summary(result, out=None) -> str:
    s = result.summary()
    # the labelling's confidence (result.confidence: below 0.5 is refused), apart from the seed registration's
    conf = "" if s["confidence"] is None else f", confidence {s['confidence']:.2f}"
    w = max([12] + [len(n) for n in s["labels"]])       # the label column fits the longest name
    lines = [
        f"template {s['template']}: {s['frames']} frames{conf}; seed frame {s['seed_frame']} "
        f"(registration {s['registration_rms_mm']:.2f} mm rms, registration confidence "
        f"{s['registration_confidence']:.2f})",
        f"ghost points kept unassigned: {s['ghost_samples']}; re-identifications: {s['reidentified']}; "
        f"swaps repaired: {s['swaps_repaired']}",
        "",
        f"{'label':<{w}} {'seen %':>7} {'gaps':>5} {'longest':>8} {'re-id':>6} {'swaps':>6} {'resid mm':>9}",
    ]
    for name, d in s["labels"].items():
        r = "-" if d["residual_mm"] is None else f"{d['residual_mm']:.2f}"
        lines.append(
            f"{name:<{w}} {d['seen_pct']:>7.2f} {d['gaps']:>5} {d['longest_gap']:>8} "
            f"{d['reidentified']:>6} {d['swaps_repaired']:>6} {r:>9}"
        )
    if out is not None:
        lines.append(f"\nwrote {out}")
    return "\n".join(lines)


def write_output(path, capture, fmt: str | None = None):
    """Write a labelled capture: the extension of ``path`` picks the writer
    (:func:`facemesh.io.write_capture`); ``fmt`` (a format name) must fit it.
    The wide layout has plain ``<Label>X`` columns."""
    from facemesh import io
    from facemesh.labelled import without_marker_set

    if fmt == "wide":
        capture = without_marker_set(capture)
    return io.write_capture(Path(path), capture, format=fmt)


def write_labelled(result, path: Path, fmt: str | None = None):
    """Write a labelling's capture (see :func:`write_output`); ``fmt`` ``"motive"``
    or ``"wide"`` picks the layout of a ``.csv``."""
    return write_output(path, result.to_capture(), fmt)
