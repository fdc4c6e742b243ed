"""A new user's first day (issue 12): no silent surprises, one behaviour in every command.

Each test names the surprise it guards against: an output whose extension
lies, an input written over, options that do nothing, commands that disagree,
QA pictures that mislead, the Python API of a capture, silent long jobs and
the wording of messages.  The rendering tests are in ``tests/test_view.py``.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys

import numpy as np
import pytest

import facemesh
from facemesh import io
from facemesh.capture import Capture, UnknownLabelError
from facemesh.cli import main
from facemesh.core.status import MEASURED
from facemesh.errors import FacemeshError
from facemesh.synthetic import synthesize
from facemesh.template import load_template

HAS_MPL = importlib.util.find_spec("matplotlib") is not None


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("facemesh: error: "), err
    return err


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A raw face14 take with gaps, its labelled CSV, and a filled CSV with its status sidecar."""
    root = tmp_path_factory.mktemp("firstday")
    syn = synthesize("face14", frames=400, seed=16, occlusion=0.06, far_ghosts=1)  # gaps of 6 to 293 frames
    raw = root / "raw.csv"
    io.write_motive_csv(raw, syn.capture)
    lab = root / "lab.csv"
    assert main(["label", str(raw), "-o", str(lab), "-q"]) == 0
    filled = root / "filled.csv"
    assert main(["fill", str(lab), "-o", str(filled), "-q"]) == 0
    assert io.status_path(filled).is_file()
    return {"root": root, "raw": raw, "lab": lab, "filled": filled, "syn": syn}


def snapshot(*paths) -> dict:
    return {p: p.read_bytes() for p in paths if p.exists()}


# ---------------------------------------------------------------- 1. silent wrong output
def test_label_output_extension_picks_the_writer(files, tmp_path, capsys):
    trc = tmp_path / "out.trc"
    assert main(["label", str(files["raw"]), "-o", str(trc), "-q"]) == 0
    assert io.sniff_format(trc).name == "trc"
    back = io.read_capture(trc)
    assert back.label_columns(load_template("face14").labels).min() >= 0
    if importlib.util.find_spec("ezc3d"):
        c3d = tmp_path / "out.c3d"
        assert main(["label", str(files["raw"]), "-o", str(c3d), "--fill", "-q"]) == 0
        assert io.sniff_format(c3d).name == "c3d"
    for bad in ("out.xlsx", "out"):
        assert main(["label", str(files["raw"]), "-o", str(tmp_path / bad)]) == 2
        assert "unknown output type" in one_error_line(capsys)
        assert not (tmp_path / bad).exists()
    assert main(["label", str(files["raw"]), "--format", "wide", "-o", str(tmp_path / "w.trc")]) == 2
    assert "wide CSV files end in .csv" in one_error_line(capsys)


@pytest.mark.parametrize("case", ["same", "dotdot", "hardlink", "symlink", "fill", "export", "fill-sidecar",
                                  "export-sidecar", "label-sidecar"])
def test_no_command_writes_over_its_input(files, tmp_path, capsys, case):
    raw, lab, filled = files["raw"], files["lab"], files["filled"]
    side = io.status_path(filled)
    before = snapshot(raw, lab, filled, side)
    if case == "same":
        argv = ["label", str(raw), "-o", str(raw)]
    elif case == "dotdot":
        argv = ["label", str(raw), "-o", str(raw.parent / ".." / raw.parent.name / raw.name)]
    elif case == "hardlink":
        link = raw.parent / f"hard-{tmp_path.name}.csv"
        os.link(raw, link)
        argv = ["label", str(link), "-o", str(raw)]
    elif case == "symlink":
        link = tmp_path / "link.csv"
        link.symlink_to(raw)
        argv = ["label", str(raw), "-o", str(link)]
    elif case == "fill":
        argv = ["fill", str(lab), "-o", str(lab)]
    elif case == "export":
        argv = ["export", str(lab), "-o", str(lab)]
    elif case == "fill-sidecar":  # filled.trc's sidecar is filled.status.csv: the input's flags
        argv = ["fill", str(filled), "-o", str(filled.with_suffix(".trc"))]
    elif case == "export-sidecar":
        argv = ["export", str(filled), "-o", str(filled.with_suffix(".trc"))]
    else:  # a labelled .trc without status would remove filled.status.csv
        argv = ["label", str(filled), "-o", str(filled.with_suffix(".trc"))]
    assert main(argv) == 2
    err = one_error_line(capsys)
    assert "facemesh does not write over its input" in err
    assert snapshot(raw, lab, filled, side) == before
    assert not filled.with_suffix(".trc").exists()


@pytest.mark.parametrize("argv, message", [
    (["label", "{raw}", "-o", "{out}.csv", "--max-gap", "2"], "--max-gap applies with --fill only"),
    (["view", "{lab}", "--screenshot", "{out}.png", "--fps", "10", "--start", "3"],
     "--fps, --start apply with --movie only"),
    (["view", "{lab}", "--stop", "30"], "--stop applies with --movie only"),
    (["view", "{lab}", "--movie", "{out}.gif", "--peak"], "--frame, --peak and --rest pick one frame"),
])
def test_options_that_do_not_apply_are_refused(files, tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    argv = [a.format(raw=files["raw"], lab=files["lab"], out=out) for a in argv]
    assert main(argv) == 2
    assert message in one_error_line(capsys)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- 2. commands agree
def test_label_fill_always_prints_the_fill_line(tmp_path, capsys):
    clean = synthesize("face14", frames=200, seed=3, occlusion=0.0)
    raw = tmp_path / "clean.csv"
    io.write_motive_csv(raw, clean.capture)
    assert main(["label", str(raw), "--fill", "-o", str(tmp_path / "o.csv")]) == 0
    out = capsys.readouterr().out
    assert "gap filling: 0 samples filled (0 interpolated, 0 by the shape model), 0 left in gaps over 1 s" in out


def test_fill_line_is_the_same_in_label_fill_and_fill(files, tmp_path, capsys):
    for argv, name in ((["label", str(files["raw"]), "--fill"], "a"), (["fill", str(files["lab"])], "b")):
        assert main(argv + ["-o", str(tmp_path / f"{name}.csv")]) == 0
        lines = [l for l in capsys.readouterr().out.splitlines() if l.startswith("gap filling: ")]
        q = json.loads((tmp_path / f"{name}.quality.json").read_text())["labels"].values()
        n, i = sum(d["interpolated"] + d["predicted"] for d in q), sum(d["interpolated"] for d in q)
        left = sum(d["unfilled"] for d in q)
        assert lines == [f"gap filling: {n} samples filled ({i} interpolated, {n - i} by the shape model), "
                         f"{left} left in gaps over 1 s"], argv[0]
        assert n > 0


def test_conf_means_the_same_after_label_fill_and_after_fill(files, tmp_path, capsys):
    assert main(["label", str(files["raw"]), "--fill", "-o", str(tmp_path / "a.csv")]) == 0
    printed_a = capsys.readouterr().out
    assert main(["fill", str(files["lab"]), "-o", str(tmp_path / "b.csv")]) == 0
    printed_b = capsys.readouterr().out
    a = json.loads((tmp_path / "a.quality.json").read_text())
    b = json.loads((tmp_path / "b.quality.json").read_text())
    assert a["registration"] is not None and b["registration"] is None
    for label, d in a["labels"].items():
        assert d["confidence"] == pytest.approx(b["labels"][label]["confidence"], abs=0.01), label
        assert d["model_rms_mm"] == pytest.approx(b["labels"][label]["model_rms_mm"], abs=0.05), label
    assert any(d["confidence"] < 1 for d in a["labels"].values())
    for printed in (printed_a, printed_b):  # the legend says what conf and model mm are
        assert "conf: share of frames with a position to" in printed and "model mm: the shape model's" in printed


def test_relabelling_without_fill_leaves_no_stale_flags_or_report(files, tmp_path):
    out = tmp_path / "a.csv"
    assert main(["label", str(files["raw"]), "--fill", "-o", str(out), "-q"]) == 0
    assert io.status_path(out).exists() and (tmp_path / "a.quality.json").exists()
    assert main(["label", str(files["raw"]), "-o", str(out), "-q"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]


def test_batch_fill_writes_the_quality_report(files, tmp_path):
    from facemesh.batch import manifest_path, run_batch

    src = tmp_path / "in"
    src.mkdir()
    (src / "t.csv").write_bytes(files["raw"].read_bytes())
    result = run_batch(src, tmp_path / "out", fill=True)
    assert result.ok, result.failed
    q = tmp_path / "out" / "t.quality.json"
    report = json.loads(q.read_text())
    assert report["format"] == "facemesh-quality" and report["template"] == "face14"
    assert sum(d["interpolated"] + d["predicted"] for d in report["labels"].values()) == result.rows[0].filled
    assert "t.quality.json" in json.loads(manifest_path(tmp_path / "out" / "t.csv").read_text())["outputs"]
    plain = run_batch(src, tmp_path / "plain")
    assert plain.ok and not (tmp_path / "plain" / "t.quality.json").exists()


# ---------------------------------------------------------------- 3. QA pictures (numbers; renders in test_view)
def smile_with_gaps(gaps, *, frames=900):
    """A labelled face19 smile with the given (label, start, stop) gaps."""
    tpl = load_template("face19")
    syn = synthesize("face19", frames=frames, seed=4, expressions=("smile",), noise=0.0002)
    pts = syn.positions.copy()
    for label, a, b in gaps:
        pts[a:b, tpl.index(label)] = np.nan
    return Capture(pts, syn.capture.rate, names=[f"face19:{l}" for l in tpl.labels]), syn


def test_rest_and_peak_come_from_frames_with_every_marker_measured():
    from facemesh.strain import surface_strain
    from facemesh.view import load_take

    full, syn = smile_with_gaps([])
    m = surface_strain(full.points, "face19").magnitude
    peak, rest = int(np.argmax(m)), int(np.argmin(m))
    # hide a lip corner (> 1 s, so it stays missing) around the true peak and the true rest
    cap, _ = smile_with_gaps([("LLipUp", max(0, peak - 150), peak + 150), ("RCheekLow", max(0, rest - 150), rest + 150)])
    take = load_take(cap)
    for f in (take.rest_frame, take.peak_frame):
        assert (take.status[f] == MEASURED).all(), f"frame {f} has markers not measured"
    assert take.pick_note is None and take.complete[take.rest_frame]


def test_caption_says_so_when_no_frame_has_every_marker():
    from facemesh.view import load_take

    cap, _ = smile_with_gaps([("Chin", 0, 900)])
    take = load_take(cap)
    assert take.pick_note.startswith("no frame has all 19 markers measured")
    assert "18 measured" in take.pick_note
    assert (take.status[take.peak_frame] == MEASURED).sum() == 18
    if HAS_MPL:
        from facemesh.report import report_html

        text, _ = report_html(take, snapshots=False)
        assert "no frame has all 19 markers measured" in text


def test_colour_range_is_not_set_by_a_sliver_triangle():
    """A sliver triangle: one marker 1.5 mm from the line through two
    others, bobbing 3 mm, so that a millimetre there moves its strain by tens
    of percent.  The colour range must follow the rest of the face."""
    from facemesh.view import load_take

    tpl = load_template("face14")
    syn = synthesize("face14", frames=900, seed=5, expressions=("smile",), noise=0.0002)
    pts = syn.positions.copy()
    a, b, k = (int(v) for v in tpl.triangles[0])
    mid = 0.5 * (pts[:, a] + pts[:, b])
    off = pts[:, k] - mid
    off /= np.linalg.norm(off, axis=1, keepdims=True)
    pts[:, k] = mid + 0.0015 * off                          # the triangle a-b-k is a sliver
    pts[:, k, 1] += 0.003 * np.sin(np.arange(900) / 7.0)     # and its apex bobs 3 mm
    take = load_take(Capture(pts, 90.0, names=[f"face14:{l}" for l in tpl.labels]))
    sliver = np.array([0])
    others = np.arange(1, len(tpl.triangles))
    for key in ("stretch", "area"):
        v = np.abs(take.values[key])
        assert np.nanpercentile(v[:, sliver], 99) > 3 * np.nanpercentile(v[:, others], 99), "no sliver to test"
        assert take.limits[key] <= 1.05 * max(np.nanpercentile(v[:, others], 99.5), 2.0), key


def test_displacement_range_starts_at_zero():
    from facemesh.view import QUANTITIES, load_take

    cap, _ = smile_with_gaps([])
    take = load_take(cap)
    lo, hi = take.clim("displacement")
    assert lo == 0.0 and hi == take.limits["displacement"] > 0
    assert take.clim("stretch") == (-take.limits["stretch"], take.limits["stretch"])
    assert not QUANTITIES["displacement"].signed and QUANTITIES["displacement"].cmap != QUANTITIES["stretch"].cmap


def test_place_labels_keeps_them_inside_and_apart():
    from facemesh.view.labels import overlap_area, place_labels

    rng = np.random.default_rng(0)
    # a tight cluster, and markers at every edge and corner of a 400x300 image
    pts = np.vstack([rng.normal([200, 150], 8, (6, 2)),
                     [[1, 1], [399, 1], [1, 299], [399, 299], [200, 1], [200, 299], [1, 150], [399, 150]]])
    sizes = np.column_stack([rng.uniform(30, 60, len(pts)), np.full(len(pts), 12.0)])
    boxes = place_labels(pts, sizes, (400, 300), reserved=[[300, 190, 400, 260]])
    assert (boxes[:, :2] >= 0).all() and (boxes[:, 2] <= 400).all() and (boxes[:, 3] <= 300).all()
    np.testing.assert_allclose(boxes[:, 2:] - boxes[:, :2], sizes)
    ov = overlap_area(boxes[:, None], boxes[None])
    np.fill_diagonal(ov, 0)
    assert ov.max() == 0, "labels on top of each other"
    assert overlap_area(boxes, np.array([300, 190, 400, 260.0])).max() == 0, "a label over the reserved area"
    # each label stays next to its marker
    centre = 0.5 * (boxes[:, :2] + boxes[:, 2:])
    assert (np.linalg.norm(centre - pts, axis=1) < 2 * sizes[:, 0] + 40).all()


# ---------------------------------------------------------------- 5. the Python API
@pytest.fixture(scope="module")
def labelled_capture(files):
    return io.read_capture(files["lab"])


def test_capture_repr_is_short(labelled_capture):
    big = Capture(np.zeros((20000, 60, 3)), 240.0)
    for cap in (labelled_capture, big):
        text = repr(cap)
        assert len(text) < 250 and "\n" not in text and text.startswith("Capture(")
        assert f"{cap.n_frames} frames at {cap.rate:g} Hz" in text
    assert "face14: RBrowOut" in repr(labelled_capture) and "lab.csv" in repr(labelled_capture)


def test_capture_len_slicing_and_label_access(labelled_capture):
    cap = labelled_capture
    assert len(cap) == cap.n_frames == 400
    part = cap[100:200:2]
    assert isinstance(part, Capture) and len(part) == 50 and part.names == cap.names
    np.testing.assert_array_equal(part.frames, cap.frames[100:200:2])
    np.testing.assert_array_equal(part.times, cap.times[100:200:2])
    np.testing.assert_array_equal(part.points, cap.points[100:200:2])
    mask = cap.seen[:, cap.label_columns("Chin" if "Chin" in cap.labels else "CLipLow")]
    assert len(cap[mask]) == int(mask.sum())
    assert len(cap[[0, -1]]) == 2 and cap[[0, -1]].frames[-1] == cap.frames[-1]
    col = cap.label_columns("RLipUp")
    np.testing.assert_array_equal(cap["RLipUp"], cap.points[:, col])
    assert cap["RLipUp"].shape == (400, 3)
    both = cap[["RLipUp", "LLipUp"]]
    assert both.shape == (400, 2, 3)
    with pytest.raises(FacemeshError, match=r"capture\[5:6\] for one frame"):
        cap[5]


def test_marker_positions_takes_one_label_as_a_string(labelled_capture):
    cap = labelled_capture
    one = cap.marker_positions("RLipUp")
    assert one.shape == (400, 3)  # not (400, 6, 3): the letters of "RLipUp"
    np.testing.assert_array_equal(one, cap.marker_positions(["RLipUp"])[:, 0])
    assert int(cap.label_columns("RLipUp")) == int(cap.label_columns(["RLipUp"])[0]) >= 0


def test_unknown_labels_raise_with_did_you_mean(labelled_capture):
    cap = labelled_capture
    with pytest.raises(UnknownLabelError, match=r"no marker 'RLipUP'; did you mean 'RLipUp'\?"):
        cap.marker_positions(["RLipUP"])
    with pytest.raises(KeyError, match=r"did you mean 'CLipLow'"):
        cap["CLipLw"]
    with pytest.raises(UnknownLabelError, match=r"no marker 'Chin'.*its labels are RBrowOut"):
        cap["Chin"]  # face14 has no chin: nothing close, so the labels it has
    assert np.isnan(cap.marker_positions(["Chin"], missing="nan")).all()


def test_to_dataframe(labelled_capture):
    pd = pytest.importorskip("pandas")
    cap = labelled_capture
    df = cap.to_dataframe()
    assert isinstance(df, pd.DataFrame) and df.shape == (cap.n_frames, 3 * cap.n_points)
    assert list(df.index.names) == ["frame", "time"]
    np.testing.assert_array_equal(df["CLipUp"].to_numpy(), cap["CLipUp"])
    assert list(df["CLipUp"].columns) == ["X", "Y", "Z"]
    np.testing.assert_array_equal(df.index.get_level_values("time"), cap.times)
    assert any(str(m).startswith("Unlabeled") for m in df.columns.get_level_values("marker"))


def test_export_and_view_take_a_filled_capture(files, tmp_path):
    from facemesh.export import export
    from facemesh.fill import fill_labelled
    from facemesh.label import label_capture
    from facemesh.view import load_take

    result = label_capture(io.read_capture(files["raw"]), "face14")
    filled = fill_labelled(result)
    out = export(tmp_path / "f.trc", filled)
    back = io.read_capture(out.path)
    L = load_template("face14").labels
    np.testing.assert_allclose(back.marker_positions(L), filled.capture.marker_positions(L), atol=1e-6)
    assert back.status is not None and (back.status != MEASURED).any()
    if importlib.util.find_spec("pygltflib"):
        assert export(tmp_path / "f.glb", filled).frames == 400
    take = load_take(filled)
    assert take.template.name == "face14" and (take.status == filled.fill.status).all()
    assert len(repr(filled)) < 400 and "samples filled" in repr(filled)


# ---------------------------------------------------------------- 6. slow and silent
def as_terminal(monkeypatch) -> None:
    """Make the (captured) stderr say it is a terminal; call it in the test's body,
    where capsys has put its own stderr in place."""
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)


def _bars(err: str) -> set:
    return {d for d in ("labelling", "filling", "report", "rendering") if f"{d}:" in err and "%|" in err}


def test_fill_and_label_fill_draw_progress_bars_on_a_terminal(files, tmp_path, monkeypatch, capsys):
    as_terminal(monkeypatch)
    terminal = capsys
    assert main(["fill", str(files["lab"]), "-o", str(tmp_path / "f.csv")]) == 0
    assert "filling" in _bars(terminal.readouterr().err)
    assert main(["label", str(files["raw"]), "--fill", "-o", str(tmp_path / "l.csv")]) == 0
    assert {"labelling", "filling"} <= _bars(terminal.readouterr().err)
    assert main(["fill", str(files["lab"]), "-o", str(tmp_path / "q.csv"), "-q"]) == 0
    assert terminal.readouterr().err == ""


@pytest.mark.skipif(not HAS_MPL, reason="the report needs the view extra (matplotlib)")
def test_report_draws_a_progress_bar_on_a_terminal(files, tmp_path, monkeypatch, capsys):
    as_terminal(monkeypatch)
    terminal = capsys
    assert main(["report", str(files["lab"]), "-o", str(tmp_path / "r.html"), "--no-snapshots"]) == 0
    assert "report" in _bars(terminal.readouterr().err)


def test_fill_reports_progress_to_the_end(files):
    from facemesh.fill import fill_capture

    calls = []
    fill_capture(io.read_capture(files["lab"]), progress=lambda done, total: calls.append((done, total)))
    assert calls[0][0] == 0 and calls[-1][0] == calls[-1][1] and len(calls) >= 4
    assert all(b[0] >= a[0] for a, b in zip(calls, calls[1:]))


# ---------------------------------------------------------------- 7. messages
def test_label_of_a_folder_says_use_batch(tmp_path, capsys):
    (tmp_path / "takes").mkdir()
    assert main(["label", str(tmp_path / "takes"), "-o", str(tmp_path / "o.csv")]) == 2
    assert "takes: is a folder: to label every capture in it, use facemesh batch" in one_error_line(capsys)
    assert main(["fill", str(tmp_path / "takes"), "-o", str(tmp_path / "o.csv")]) == 2
    assert "takes: is a folder, not a capture file" in one_error_line(capsys)


def test_a_movie_range_backwards_says_what_is_wrong(files, tmp_path, capsys):
    assert main(["view", str(files["lab"]), "--movie", str(tmp_path / "m.gif"), "--start", "100", "--stop", "50"]) == 2
    assert "start 100 must come before stop 50" in one_error_line(capsys)
    assert main(["view", str(files["lab"]), "--movie", str(tmp_path / "m.gif"), "--start", "10", "--stop",
                 "5000"]) == 2
    assert "the take has 400 frames (0 to 399); got start 10, stop 5000" in one_error_line(capsys)
    assert not (tmp_path / "m.gif").exists()


@pytest.mark.skipif(not HAS_MPL, reason="the report needs the view extra (matplotlib)")
def test_report_command_prints_no_api_notes(files, tmp_path, capsys):
    out = tmp_path / "r.html"
    assert main(["report", str(files["lab"]), "-o", str(out), "--no-snapshots"]) == 0
    printed = capsys.readouterr()
    assert printed.err == "" and "no labelling result" not in printed.out
    assert "no labelling result was given" in out.read_text()  # the report itself still says it


def test_report_help_has_no_double_percent(capsys):
    with pytest.raises(SystemExit):
        main(["report", "--help"])
    text = capsys.readouterr().out
    assert "%%" not in text and "seen %" in text


@pytest.mark.parametrize("argv", [
    ["label", "{raw}", "-o", "{out}.csv"],
    ["label", "{raw}", "--fill", "-o", "{out}.csv"],
    ["fill", "{lab}", "-o", "{out}.csv"],
    ["export", "{lab}", "-o", "{out}.trc"],
    ["export", "{lab}", "-o", "{out}.pc2"],
    pytest.param(["report", "{lab}", "-o", "{out}.html", "--no-snapshots"],
                 marks=pytest.mark.skipif(not HAS_MPL, reason="needs matplotlib")),
])
def test_missing_output_folder_is_worded_once(files, tmp_path, capsys, argv):
    out = tmp_path / "no" / "such" / "out"
    assert main([a.format(raw=files["raw"], lab=files["lab"], out=out) for a in argv]) == 2
    assert "cannot write: the folder does not exist" in one_error_line(capsys)
    assert not (tmp_path / "no").exists()


def test_batch_of_a_folder_of_folders_says_how_to_reach_them(files, tmp_path, capsys):
    (tmp_path / "sessions" / "2020-06-26").mkdir(parents=True)
    (tmp_path / "sessions" / "2020-06-26" / "t.csv").write_bytes(files["raw"].read_bytes())
    assert main(["batch", str(tmp_path / "sessions"), "-o", str(tmp_path / "out")]) == 2
    err = one_error_line(capsys)
    assert "no capture files in this folder (folders are not searched below; it has 1 subfolder, e.g. 2020-06-26" in err
    assert "'" + str(tmp_path / "sessions" / "**" / "*.csv") + "'" in err


def test_label_force_reaches_a_labeller_that_takes_it(files, tmp_path, capsys, monkeypatch):
    """``--force`` is passed on (and result.notes printed as warnings) when the
    labeller takes ``force``; refused in one line when it does not."""
    import facemesh.label as label_module

    real = label_module.label_capture
    seen = {}

    def with_force(capture, template=None, *, progress=None, force=False):
        seen["force"] = force
        result = real(capture, template, progress=progress)
        result.notes = ["the template fits loosely"]
        return result

    def without_force(capture, template=None, *, progress=None):
        return real(capture, template, progress=progress)

    monkeypatch.setattr(label_module, "label_capture", with_force)
    assert main(["label", str(files["raw"]), "--force", "-o", str(tmp_path / "a.csv"), "-q"]) == 0
    assert seen == {"force": True}
    assert capsys.readouterr().err == "facemesh: warning: the template fits loosely\n"
    assert main(["label", str(files["raw"]), "-o", str(tmp_path / "b.csv"), "-q"]) == 0
    assert seen == {"force": False}
    capsys.readouterr()
    monkeypatch.setattr(label_module, "label_capture", without_force)
    assert main(["label", str(files["raw"]), "--force", "-o", str(tmp_path / "c.csv")]) == 2
    assert "drop --force" in one_error_line(capsys) and not (tmp_path / "c.csv").exists()


# ---------------------------------------------------------------- 8. re-run as a new user (README walk-through)
def test_an_output_never_takes_the_flags_or_report_of_another_file(files, tmp_path, capsys):
    """x.csv and x.trc (or x.c3d) share x.status.csv and x.quality.json: writing
    x.trc after ``label --fill -o x.csv`` would remove x.csv's flags, and its
    filled samples would then read back as measured, with exit 0."""
    x = tmp_path / "x.csv"
    assert main(["label", str(files["raw"]), "--fill", "-o", str(x), "-q"]) == 0
    side, report = io.status_path(x), tmp_path / "x.quality.json"
    assert json.loads(report.read_text())["capture"] == "x.csv"
    before = snapshot(x, side, report)
    for argv, kind in [(["label", str(files["raw"]), "-o", str(tmp_path / "x.trc")], "status file"),
                       (["export", str(files["lab"]), "-o", str(tmp_path / "x.trc")], "status file"),
                       (["label", str(files["raw"]), "--fill", "-o", str(tmp_path / "x.c3d")], "quality report"),
                       (["fill", str(files["lab"]), "-o", str(tmp_path / "x.c3d")], "quality report")]:
        assert main(argv) == 2
        assert f"the {kind} of {x}" in one_error_line(capsys)
        assert snapshot(x, side, report) == before
        assert sorted(p.name for p in tmp_path.iterdir()) == ["x.csv", "x.quality.json", "x.status.csv"]
    assert (io.read_capture(x).status != MEASURED).any()  # the fill's flags are still there
    # its own sidecar and report are x.csv's to replace
    assert main(["label", str(files["raw"]), "-o", str(x), "-q"]) == 0
    assert main(["label", str(files["raw"]), "-o", str(tmp_path / "x.trc"), "-q"]) == 0


def test_label_summary_prints_the_labellings_confidence(files, tmp_path, capsys):
    """The first line says the confidence ``label`` refuses below 0.5
    (``result.confidence``), not only the seed registration's."""
    import re

    result = facemesh.label_capture(io.read_capture(files["raw"]))
    assert main(["label", str(files["raw"]), "-o", str(tmp_path / "a.csv")]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert re.search(r"frames, confidence (\d\.\d\d);", first).group(1) == f"{result.confidence:.2f}"
    assert f"registration confidence {result.registration.confidence:.2f}" in first


@pytest.mark.parametrize("argv, says, not_says", [
    (["template", "create", "{missing}", "--interactive", "--labels", "{names}", "-o", "{out}.json"],
     "the picker (--interactive) needs a display", "--screenshot"),
    (["drive", "{lab}", "-m", "{missing}", "--pick", "-o", "{out}.glb"],
     "the picker (--pick) needs a display", "--screenshot"),
    (["template", "show", "face19"], "render offscreen with --screenshot", "--movie"),
])
def test_no_display_names_what_the_command_can_do_instead(files, tmp_path, capsys, monkeypatch, argv, says,
                                                          not_says):
    """Without a display, each command suggests its own options (template show
    has no --movie; the pickers have no offscreen render), and the pickers say
    so before any work (the capture or mesh is not even read)."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    names = tmp_path / "names.txt"
    names.write_text("\n".join(load_template("face14").labels) + "\n")
    argv = [a.format(missing=tmp_path / "missing.csv", names=names, lab=files["lab"], out=tmp_path / "out")
            for a in argv]
    assert main(argv) == 2
    err = one_error_line(capsys)
    assert says in err and not_says not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["names.txt"]


def test_output_into_a_closed_pipe_stops_quietly(files, tmp_path):
    """``facemesh label ... | head -1``: the reader goes away; no "error: Broken
    pipe" line (the output was written), the exit code a shell gives SIGPIPE."""
    import subprocess

    from facemesh.cli import EXIT_BROKEN_PIPE

    read, write = os.pipe()
    os.close(read)
    try:
        r = subprocess.run([sys.executable, "-m", "facemesh.cli", "label", str(files["raw"]), "-o",
                            str(tmp_path / "a.csv")], stdout=write, stderr=subprocess.PIPE, text=True,
                           timeout=300, env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    finally:
        os.close(write)
    assert (r.returncode, r.stderr) == (EXIT_BROKEN_PIPE, "")
    assert io.read_capture(tmp_path / "a.csv").n_frames == files["syn"].capture.n_frames


def test_a_point_cache_never_takes_the_rest_frame_obj_of_another(files, tmp_path, capsys):
    """x.pc2 and x.mdd share x.obj: an x.mdd written after ``x.pc2 --up z`` left
    x.pc2 beside a Y-up rest frame."""
    pc2, mdd, obj = tmp_path / "x.pc2", tmp_path / "x.mdd", tmp_path / "x.obj"
    assert main(["export", str(files["lab"]), "-o", str(pc2), "--up", "z", "-q"]) == 0
    before = snapshot(pc2, obj)
    assert main(["export", str(files["lab"]), "-o", str(mdd)]) == 2
    assert f"the rest-frame OBJ of {pc2}" in one_error_line(capsys)
    assert main(["drive", str(files["lab"]), "--builtin-head", "-o", str(tmp_path / "y.pc2"), "-o",
                 str(tmp_path / "y.mdd")]) == 2
    assert "would both write" in one_error_line(capsys)
    assert snapshot(pc2, obj) == before and sorted(p.name for p in tmp_path.iterdir()) == ["x.obj", "x.pc2"]
    assert main(["export", str(files["lab"]), "-o", str(pc2), "-q"]) == 0  # its own OBJ is x.pc2's to replace


def test_a_broken_pipe_that_is_not_stdout_is_an_error(files, tmp_path):
    """A ``BrokenPipeError`` from a socket or a child's pipe, with stdout
    still read, is an error line and exit 2, not the quiet exit of ``| head``."""
    import subprocess

    script = ("import sys, facemesh.live\n"
              "def gone(*a, **k): raise BrokenPipeError(32, 'Broken pipe')\n"
              "facemesh.live.ReplayServer = gone\n"
              "from facemesh.cli import main\n"
              "sys.exit(main(['replay', sys.argv[1]]))\n")
    r = subprocess.run([sys.executable, "-c", script, str(files["raw"])], stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE, text=True, timeout=300,
                       env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    assert r.returncode == 2
    assert r.stderr.strip() == "facemesh: error: Broken pipe"
