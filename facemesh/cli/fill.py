"""``facemesh fill``: fill the gaps of a labelled capture and flag them."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

from facemesh.errors import FacemeshError

#: Values of ``--max-gap`` that mean "fill every gap".
NO_LIMIT = ("none", "all", "inf", "infinity")


def parse_max_gap(text) -> float | None:
    """``--max-gap`` as seconds, or None (no limit) for ``none``/``all``/``inf``."""
    if text is None or str(text).strip().lower() in NO_LIMIT:
        return None
    try:
        value = float(text)
    except ValueError:
        raise FacemeshError(f"--max-gap must be a number of seconds or 'none'; got {text!r}") from None
    if math.isnan(value) or value < 0:
        raise FacemeshError(f"--max-gap must be a non-negative number of seconds or 'none'; got {text!r}")
    return None if math.isinf(value) else value


#: Output formats of ``facemesh fill``.
FORMATS = ("motive", "wide", "c3d")


def output_format(path, fmt: str | None) -> str:
    """The format to write: ``fmt``, or ``c3d`` for a ``.c3d`` path, else ``motive``."""
    if fmt is not None:
        return fmt
    return "c3d" if Path(path).suffix.lower() == ".c3d" else "motive"


def write_filled(filled, path, fmt: str | None = None, *, labelling=None):
    """Write a filled capture with its flags, and its quality report.

    Parameters
    ----------
    filled : facemesh.fill.FilledCapture
    path : str or os.PathLike
        The output file.  CSVs get the status sidecar ``<stem>.status.csv``;
        C3D files carry the flags in the residuals (0 = filled, -1 =
        missing).  The quality report goes to ``<stem>.quality.json`` beside it.
    fmt : {"motive", "wide", "c3d"}, optional
        Default: from the extension (see :func:`output_format`).
    labelling : facemesh.label.LabelResult, optional
        Adds re-identifications, swaps and residuals to the report.

    Returns
    -------
    out : pathlib.Path
    quality : pathlib.Path
    report : dict
    """
    from facemesh import io
    from facemesh.quality import label_quality, write_quality

    fmt = output_format(path, fmt)
    cap = filled.capture
    if fmt == "wide":  # plain <Label>X columns, as facemesh label writes them
        cap = replace(cap, names=[n if n.startswith("Unlabeled") else n.split(":")[-1] for n in cap.names])
    writer = {"motive": io.write_motive_csv, "wide": io.write_wide_csv, "c3d": io.write_c3d}[fmt]
    out = writer(Path(path), cap)
    report = label_quality(labelling=labelling, filled=filled)
    return out, write_quality(report, out), report


def cmd_fill(args) -> int:
    from facemesh import io
    from facemesh.fill import fill_capture
    from facemesh.quality import format_quality

    max_gap = parse_max_gap(args.max_gap)
    capture = io.read_capture(args.labelled)
    filled = fill_capture(capture, args.template, max_gap=max_gap)
    out, qpath, report = write_filled(filled, args.output, args.format)
    if not args.quiet:
        f = filled.fill
        limit = "no limit" if f.max_gap is None else f"max gap {f.max_gap:g} s"
        print(f"template {filled.template.name}: {capture.n_frames} frames at {capture.rate:g} Hz, {limit}; "
              f"filled {int(f.interpolated.sum())} samples by interpolation, {int(f.predicted.sum())} by the "
              f"shape model; {int(f.unfilled.sum())} left missing")
        print()
        print(format_quality(report))
        side = "" if output_format(out, args.format) == "c3d" else f", {io.status_path(out).name}"
        print(f"\nwrote {out}{side}, {qpath.name}")
    return 0


def add_parser(sub):
    p = sub.add_parser(
        "fill", help="fill the gaps of a labelled capture",
        description="Fill the gaps of a labelled capture (the output of facemesh label). Every sample is flagged "
                    "measured, interpolated, predicted or missing in <OUT stem>.status.csv (in a C3D output: "
                    "residual 0 = filled, -1 = missing); a per-label quality report goes to "
                    "<OUT stem>.quality.json.")
    p.add_argument("labelled", help="labelled capture (Motive-layout or wide CSV, C3D)")
    p.add_argument("-o", "--output", required=True, help="filled output (.csv, or .c3d)")
    p.add_argument("--max-gap", default="1", metavar="S",
                   help="longest gap filled, seconds (default 1); 'none' fills every gap")
    p.add_argument("-t", "--template", default=None,
                   help="face14, face19 or a template file (default: the one whose labels the capture has)")
    p.add_argument("--format", choices=FORMATS, default=None,
                   help="motive: Motive-layout CSV (default); wide: Frame, Time, <Label>X, ...; "
                        "c3d (default for a .c3d output): filled samples get residual 0")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=cmd_fill)
