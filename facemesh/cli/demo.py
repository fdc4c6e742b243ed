"""``facemesh demo``: label a synthetic capture made on the spot."""

from __future__ import annotations

from pathlib import Path

import sys

from facemesh.cli._common import format_summary, progress, wants_progress, write_labelled


def cmd_demo(args) -> int:
    from facemesh import io
    from facemesh.label import label_capture
    from facemesh.synthetic import synthesize

    outdir = Path(args.output)
    outdir.mkdir(parents=True, exist_ok=True)
    syn = synthesize(
        args.template, frames=args.frames, seed=args.seed, occlusion=0.05, far_ghosts=2, start_expression="smile"
    )
    raw = io.write_motive_csv(outdir / "demo_raw.csv", syn.capture)
    capture = io.read_capture(raw)
    update, close = progress(wants_progress(args), "labelling")
    try:
        result = label_capture(capture, None, progress=update)
    finally:
        close()
    out = write_labelled(result, outdir / "demo_labelled.csv", "motive")
    truth = syn.truth
    a = result.assignment
    if result.template.name == syn.template.name:
        obs = truth >= 0
        ok = int(((a == truth) & obs).sum())
        wrong = int(((a >= 0) & (a != truth)).sum())
        print(f"synthetic capture: {raw}")
        print(f"against the generator's ground truth: {ok} of {int(obs.sum())} marker samples right, {wrong} wrong")
    print(format_summary(result, out))
    _fill(outdir, result, syn, wants_progress(args))
    _extras(outdir, result, wants_progress(args))
    return 0


def _fill(outdir: Path, result, syn, show: bool) -> None:
    """Fill the gaps, write the filled capture with its flags and quality
    report (as ``label --fill`` does), and score the filled samples against
    the generator's clean positions."""
    import numpy as np

    from facemesh import io
    from facemesh.cli.fill import fill_line, write_filled
    from facemesh.fill import fill_labelled

    update, close = progress(show, "filling")
    try:
        filled = fill_labelled(result, progress=update)
    finally:
        close()
    out, quality, _ = write_filled(filled, outdir / "demo_filled.csv", "motive", labelling=result)
    f = filled.fill
    line = fill_line(filled)
    if result.template.name == syn.template.name and f.filled.any():
        err = np.linalg.norm(f.points[f.filled] - syn.positions[f.filled], axis=1) * 1000
        line += f"; {np.sqrt(np.mean(err ** 2)):.2f} mm RMSE against the generator's clean positions"
    print(f"{line}\nwrote {out}, flags in {io.status_path(out).name}, quality in {quality.name}")


def _dense(outdir: Path, result, show: bool):
    """The package's dense head driven by the labelling, written as ``demo_dense.glb``; the driven mesh."""
    from facemesh.drive import dense_head, drive
    from facemesh.errors import MissingExtraError
    from facemesh.export import export

    driven = drive(result, dense_head())
    print(f"dense head: {driven.fit.summary()}")
    update, close = progress(show, "writing .glb", unit="step")
    try:
        print(export(outdir / "demo_dense.glb", driven, progress=update).summary())
    except MissingExtraError as exc:
        print(f".glb of the dense head not written: {exc}")
    finally:
        close()
    return driven


def _extras(outdir: Path, result, show: bool) -> None:
    """The demo's exports, the driven dense head and the QA report; a missing optional extra is said, not fatal."""
    from facemesh.errors import MissingExtraError
    from facemesh.export import export_demo

    files = export_demo(outdir, result, stem="demo_labelled")
    for line in files.lines():
        print(line)
    driven = _dense(outdir, result, show)
    try:
        from facemesh.report import write_report
        from facemesh.view import load_take

        update, close = progress(show, "report")
        try:
            rep = write_report(outdir / "report.html", load_take(result, dense=driven), progress=update)
        finally:
            close()
    except MissingExtraError as exc:
        print(f"skipped the QA report: {exc}")
    else:
        print(f"wrote {rep.path}")
        for warning in rep.warnings:
            print(f"facemesh: warning: {warning}", file=sys.stderr)


def add_parser(sub):
    d = sub.add_parser("demo", help="label a synthetic capture made on the spot",
                       description="Write a synthetic capture, label it and print the summary; fill it, export it "
                                   "(.glb, .c3d), drive the package's dense head with it (demo_dense.glb) and "
                                   "write a QA report.")
    d.add_argument("-o", "--output", default="facemesh-demo", help="output folder (default: ./facemesh-demo)")
    d.add_argument("-t", "--template", default="face19", help="template the capture is made from (default face19)")
    d.add_argument("--frames", type=int, default=1800, help="number of frames (default 1800, 20 s at 90 Hz)")
    d.add_argument("--seed", type=int, default=0, help="random seed")
    d.set_defaults(func=cmd_demo)
