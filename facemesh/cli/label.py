"""``facemesh label``: label an unlabelled capture."""

from __future__ import annotations

import sys
from pathlib import Path

from facemesh.cli._common import format_summary, progress, write_labelled


def cmd_label(args) -> int:
    from facemesh import io
    from facemesh.label import label_capture

    capture = io.read_capture(args.capture)
    update, close = progress(sys.stderr.isatty() and not args.quiet, "labelling")
    try:
        result = label_capture(capture, args.template, progress=update)
    finally:
        close()
    out = write_labelled(result, Path(args.output), args.format)
    if not args.quiet:
        print(format_summary(result, out))
    return 0



def add_parser(sub):
    q = sub.add_parser("label", help="label an unlabelled capture", description="Label every frame of a capture.")
    q.add_argument("capture", help="capture file (Motive CSV)")
    q.add_argument("-t", "--template", default=None, help="face14, face19 or a template file (default: the best fit)")
    q.add_argument("-o", "--output", required=True, help="labelled output CSV")
    q.add_argument("--format", choices=("motive", "wide"), default="motive",
                   help="motive: Motive-layout CSV (default); wide: Frame, Time, <Label>X, <Label>Y, <Label>Z, ...")
    q.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    q.set_defaults(func=cmd_label)
