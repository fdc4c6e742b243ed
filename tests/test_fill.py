"""Gap filling (facemesh.fill), its flags, the quality report and ``facemesh fill``."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

from conftest import DATA, load_truth, shared_takes
from facemesh import io
from facemesh.capture import Capture
from facemesh.cli import main
from facemesh.errors import FacemeshError, TemplateError
from facemesh.fill import fill_capture, fill_gaps, fill_labelled
from facemesh.labelled import template_of
from facemesh.io import INTERPOLATED, MEASURED, MISSING, PREDICTED
from facemesh.label import label_capture
from facemesh.quality import format_quality, label_quality, quality_path, write_quality
from facemesh.synthetic import synthesize
from facemesh.template import load_template

RATE = 90.0


def labelled_points(syn) -> np.ndarray:
    """(F, N, 3) positions of the synthetic capture's markers, NaN where hidden."""
    return syn.observed()


def labelled_capture(X, template, *, extra=None) -> Capture:
    """A labelled capture (``face19:Nose`` columns), optionally with extra unlabelled columns."""
    names = [f"{template.name}:{l}" for l in template.labels]
    pts = X
    if extra is not None:
        pts = np.concatenate([X, extra], axis=1)
        names += [f"Unlabeled:{900 + k}" for k in range(extra.shape[1])]
    return Capture(pts, RATE, names=names, metadata={"Take Name": "synthetic"})


def pchip_alone(X):
    out = X.copy()
    seen = ~np.isnan(X).any(2)
    fr = np.arange(len(X))
    for k in np.flatnonzero(~seen.all(0)):
        s = seen[:, k]
        out[~s, k] = PchipInterpolator(fr[s], X[s, k], axis=0)(fr[~s])
    return out


@pytest.fixture(scope="module")
def clean19():
    """A synthetic face19 take with every marker seen."""
    return synthesize("face19", frames=900, seed=11, occlusion=0.0)


@pytest.fixture(scope="module")
def planted(clean19):
    """Gaps of known lengths planted in a complete take: (X, {name: (label, start, stop)})."""
    X = labelled_points(clean19)
    L = clean19.template.labels
    gaps = {
        "short": (L.index("RCheekLow"), 100, 106),   # 6 frames: interpolated
        "long": (L.index("CLipLow"), 200, 260),      # 60 frames: predicted
        "rigid": (L.index("Nose"), 300, 380),        # 80 frames of a near-rigid marker
        "too_long": (L.index("LLipUp"), 400, 560),   # 160 frames > 1 s: left empty
        "start": (L.index("Chin"), 0, 40),           # take start, one-sided
        "end": (L.index("REye"), 850, 900),          # take end, one-sided
    }
    for k, a, b in gaps.values():
        X[a:b, k] = np.nan
    return X, gaps


@pytest.fixture(scope="module")
def planted_fill(clean19, planted):
    X, _ = planted
    return fill_gaps(X, clean19.template, rate=RATE)


# ------------------------------------------------------------------ fill_gaps
def test_measured_samples_are_never_changed(planted, planted_fill):
    X, _ = planted
    seen = ~np.isnan(X).any(2)
    assert np.array_equal(planted_fill.points[seen], X[seen])  # bit for bit
    assert (planted_fill.status[seen] == MEASURED).all()


def test_status_codes_say_how_each_sample_was_filled(planted, planted_fill):
    X, gaps = planted
    st = planted_fill.status
    expect = {"short": INTERPOLATED, "long": PREDICTED, "rigid": PREDICTED, "too_long": MISSING,
              "start": PREDICTED, "end": PREDICTED}
    for name, (k, a, b) in gaps.items():
        assert (st[a:b, k] == expect[name]).all(), name
    hidden = np.isnan(X).any(2)
    assert int(hidden.sum()) == sum(b - a for _, a, b in gaps.values())
    # NaN exactly where the status is missing
    assert np.array_equal(np.isnan(planted_fill.points).any(2), st == MISSING)
    methods = {(g.label, g.start, g.stop): (g.method, g.edge) for g in planted_fill.gaps}
    L = planted_fill.labels
    assert methods[(L[gaps["short"][0]], 100, 106)] == ("interpolated", False)
    assert methods[(L[gaps["too_long"][0]], 400, 560)] == ("unfilled", False)
    assert methods[(L[gaps["start"][0]], 0, 40)] == ("predicted", True)
    assert planted_fill.interpolated.sum() == 6
    assert planted_fill.unfilled.sum() == 160
    assert planted_fill.predicted.sum() == 60 + 80 + 40 + 50


def test_filled_samples_are_close_to_the_truth(clean19, planted, planted_fill):
    X, gaps = planted
    filled = planted_fill.filled
    err = np.linalg.norm(planted_fill.points[filled] - clean19.positions[filled], axis=1)
    assert np.sqrt(np.mean(err**2)) < 1.0e-3
    assert err.max() < 3.0e-3


def test_no_step_at_the_edges_of_a_gap(clean19, planted, planted_fill):
    """Entering and leaving a gap, the fill moves as the true marker does (within noise)."""
    X, gaps = planted
    P, T = planted_fill.points, clean19.positions
    for name in ("short", "long", "rigid"):
        k, a, b = gaps[name]
        for f0, f1 in ((a - 1, a), (b - 1, b)):
            step = (P[f1, k] - P[f0, k]) - (T[f1, k] - T[f0, k])
            assert np.linalg.norm(step) < 1.0e-3, (name, f0)


def test_extrapolation_at_take_start_and_end_is_bounded(clean19, planted, planted_fill):
    X, gaps = planted
    for name in ("start", "end"):
        k, a, b = gaps[name]
        err = np.linalg.norm(planted_fill.points[a:b, k] - clean19.positions[a:b, k], axis=1)
        assert err.max() < 3.0e-3, name


def test_max_gap_is_respected(clean19, planted):
    X, gaps = planted
    tpl = clean19.template
    none = fill_gaps(X, tpl, rate=RATE, max_gap=0)
    assert np.array_equal(np.isnan(none.points), np.isnan(X))
    assert set(np.unique(none.status)) == {MISSING, MEASURED}
    everything = fill_gaps(X, tpl, rate=RATE, max_gap=None)
    assert not np.isnan(everything.points).any()
    k, a, b = gaps["too_long"]
    assert (everything.status[a:b, k] == PREDICTED).all()
    # a limit of 0.5 s (45 frames) keeps the 6- and 40-frame gaps only
    half = fill_gaps(X, tpl, rate=RATE, max_gap=0.5)
    for name, (k, a, b) in gaps.items():
        assert (half.status[a:b, k] != MISSING).all() == (b - a <= 45), name
    # the ends of the take can be limited on their own
    no_edges = fill_gaps(X, tpl, rate=RATE, max_edge=0)
    for name, (k, a, b) in gaps.items():
        assert (no_edges.status[a:b, k] == MISSING).all() == (name in ("start", "end", "too_long")), name


@pytest.mark.parametrize("name,seed", [("face19", 3), ("face14", 4)])
def test_accuracy_against_the_clean_positions(name, seed):
    """10 % of samples hidden in gaps of 5-300 frames, up to 4 markers at once."""
    syn = synthesize(name, frames=1800, seed=seed, occlusion=0.10)
    X = labelled_points(syn)
    hidden = np.isnan(X).any(2)
    res = fill_gaps(X, syn.template, rate=RATE, max_gap=None)
    assert not np.isnan(res.points).any()
    err = np.linalg.norm(res.points[hidden] - syn.positions[hidden], axis=1)
    rmse, p95 = np.sqrt(np.mean(err**2)), np.percentile(err, 95)
    base = np.linalg.norm(pchip_alone(X)[hidden] - syn.positions[hidden], axis=1)
    assert rmse <= 1.5e-3 and p95 <= 3.0e-3, (rmse, p95)
    assert rmse < 0.5 * np.sqrt(np.mean(base**2))
    # the model's own cross-validated error is at the level of the noise
    assert np.all(res.model_rms < 1.0e-3)


def test_an_earlier_fill_is_redone_not_trusted(clean19, planted, planted_fill):
    X, _ = planted
    measured = planted_fill.status == MEASURED
    again = fill_gaps(planted_fill.points, clean19.template, rate=RATE, measured=measured)
    assert np.array_equal(again.status, planted_fill.status)
    ok = ~np.isnan(again.points)
    assert np.allclose(again.points[ok], planted_fill.points[ok], atol=1e-9)


@pytest.mark.slow
def test_time_grows_linearly_with_take_length():
    """Per frame, a take 4x as long costs no more (within 1.75x, for noise);
    a cost growing with the square of the length would be 4x.  CPU time of
    this process, so other work on the machine does not count."""
    import time

    syn = synthesize("face14", frames=8000, seed=5, occlusion=0.0)
    X = labelled_points(syn)
    rng = np.random.default_rng(0)
    hide = np.zeros(X.shape[:2], bool)
    for s in rng.integers(10, 7700, 320):
        hide[s: s + rng.integers(10, 200), rng.integers(14)] = True
    X[hide] = np.nan
    per_frame = []
    for F in (2000, 8000):
        best = np.inf
        for _ in range(2):
            t0 = time.process_time()
            fill_gaps(X[:F], syn.template, rate=RATE, max_gap=None)
            best = min(best, time.process_time() - t0)
        per_frame.append(best / F)
    assert per_frame[1] < 1.75 * per_frame[0], per_frame


@pytest.mark.parametrize(
    "kwargs,error,match",
    [
        (dict(points=np.zeros((10, 3))), FacemeshError, r"points must be a \(F, M, 3\) float array; got shape \(10, 3\)"),
        (dict(points=np.zeros((10, 5, 3))), TemplateError, r"one column per label of template 'face19' \(19\); got 5"),
        (dict(rate=0), FacemeshError, r"rate must be a positive number of Hz; got 0"),
        (dict(max_gap=-1), FacemeshError, r"max_gap must be a non-negative number of seconds; got -1"),
        (dict(max_gap="long"), FacemeshError, r"max_gap must be a number of seconds or None; got 'long'"),
        (dict(measured=np.ones((5, 19), bool)), FacemeshError, r"measured must be a \(900, 19\) bool array"),
        (dict(rigid=np.zeros(19)), FacemeshError, r"rigid must be 19 non-negative weights, not all 0"),
    ],
)
def test_bad_arguments_raise_clear_errors(planted, kwargs, error, match):
    X, _ = planted
    args = dict(points=X, template="face19", rate=RATE)
    args.update(kwargs)
    with pytest.raises(error, match=match):
        fill_gaps(args.pop("points"), args.pop("template"), **args)


def test_no_pose_without_near_rigid_markers(clean19):
    X = labelled_points(clean19)
    w = clean19.template.rigid_weights()
    X[:, w > 0] = np.nan
    with pytest.raises(FacemeshError, match=r"no frame has 3 near-rigid markers measured"):
        fill_gaps(X, clean19.template, rate=RATE)


# ------------------------------------------------------------------ captures and flags
def test_fill_capture_keeps_other_columns_and_flags_them(clean19, planted):
    X, gaps = planted
    extra = np.full((X.shape[0], 2, 3), np.nan)
    extra[::3, 0] = [0.5, 0.5, 0.5]
    cap = labelled_capture(X, clean19.template, extra=extra)
    filled = fill_capture(cap)
    assert filled.template.name == "face19"
    out = filled.capture
    assert out.names == cap.names
    assert np.array_equal(out.points[:, 19:], extra, equal_nan=True)
    assert np.array_equal(out.status[:, 19:], np.where(cap.seen[:, 19:], MEASURED, MISSING))
    assert np.array_equal(out.status[:, :19], filled.fill.status)


def test_flags_round_trip_through_the_csv_status_sidecar(clean19, planted, tmp_path):
    X, _ = planted
    raw = tmp_path / "labelled.csv"
    io.write_motive_csv(raw, labelled_capture(X, clean19.template))
    filled = fill_capture(io.read_capture(raw))
    for writer, name in ((io.write_motive_csv, "filled.csv"), (io.write_wide_csv, "wide.csv")):
        path = writer(tmp_path / name, filled.capture)
        assert io.status_path(path).is_file()
        back = io.read_capture(path)
        assert np.array_equal(back.status, filled.capture.status)
        assert set(np.unique(back.status)) == {MISSING, MEASURED, INTERPOLATED, PREDICTED}
        assert np.array_equal(np.isnan(back.points), np.isnan(filled.capture.points))
        assert np.allclose(back.points, filled.capture.points, atol=5e-7, equal_nan=True)
    # filling the filled file again redoes the fills from the measured samples only
    again = fill_capture(io.read_capture(tmp_path / "filled.csv"))
    assert np.array_equal(again.capture.status, filled.capture.status)
    assert np.allclose(again.capture.points, filled.capture.points, atol=1e-6, equal_nan=True)


def test_flags_round_trip_through_c3d_residuals(clean19, planted, tmp_path):
    """C3D residuals: 0 for filled, positive for measured, -1 for missing; read
    back, the filled samples are flagged (interpolated) and refilled, not trusted."""
    pytest.importorskip("ezc3d")
    X, _ = planted
    filled = fill_capture(labelled_capture(X, clean19.template))
    path = io.write_c3d(tmp_path / "filled.c3d", filled.capture)
    back = io.read_c3d(path)
    assert [n.split(":")[-1] for n in back.names] == clean19.template.labels
    st = filled.capture.status
    assert np.array_equal(back.status == MEASURED, st == MEASURED)
    assert np.array_equal(back.status == MISSING, st == MISSING)
    assert np.array_equal(back.status == INTERPOLATED, (st == INTERPOLATED) | (st == PREDICTED))
    assert np.allclose(back.points, filled.capture.points, atol=1e-6, equal_nan=True)
    again = fill_capture(back)
    assert np.array_equal(again.fill.status, filled.fill.status)
    assert np.allclose(again.capture.points, filled.capture.points, atol=1e-5, equal_nan=True)


def test_template_of_and_column_errors(clean19, planted):
    X, _ = planted
    cap14 = labelled_capture(labelled_points(synthesize("face14", frames=50, seed=1)), load_template("face14"))
    assert template_of(cap14).name == "face14"
    assert template_of(labelled_capture(X, clean19.template)).name == "face19"
    with pytest.raises(TemplateError, match=r"no stock template matches the capture's labels"):
        template_of(clean19.capture)
    cap = labelled_capture(X, clean19.template)
    cap.names[1] = cap.names[0]
    with pytest.raises(TemplateError, match=r"label 'RBrowOut' is in two columns"):
        fill_capture(cap)
    with pytest.raises(TemplateError, match=r"has none of the labels of template 'face14'"):
        fill_capture(clean19.capture, "face14")


# ------------------------------------------------------------------ quality
def test_quality_report_counts_what_the_fill_did(clean19, planted, planted_fill, tmp_path):
    X, gaps = planted
    report = label_quality(filled=planted_fill)
    assert report["format"] == "facemesh-quality" and report["frames"] == 900
    L = planted_fill.labels
    k, a, b = gaps["too_long"]
    d = report["labels"][L[k]]
    assert d["unfilled"] == 160 and d["gaps"] == 1 and d["longest_gap"] == 160
    assert d["longest_gap_s"] == pytest.approx(160 / RATE, abs=1e-3)
    assert d["seen_pct"] == pytest.approx(100 * (900 - 160) / 900, abs=0.01)
    assert d["reidentified"] is None and d["residual_mm"] is None
    assert report["labels"][L[gaps["short"][0]]]["interpolated"] == 6
    full = report["labels"]["LBrowOut"]
    assert full["gaps"] == 0 and full["seen_pct"] == 100.0 and full["confidence"] == 1.0
    assert d["confidence"] < full["confidence"]
    path = write_quality(report, tmp_path / "take.csv")
    assert path == quality_path(tmp_path / "take.csv") == tmp_path / "take.quality.json"
    assert json.loads(path.read_text()) == {**report, "capture": "take.csv"}  # and the file it describes
    table = format_quality(report)
    assert table.splitlines()[0].split()[:3] == ["label", "seen", "%"]
    assert len(format_quality(report, legend=False).splitlines()) == 1 + 19
    assert "conf: share of frames" in table and "model mm:" in table
    long = {**report, "labels": {("Leyebrow_Outside" if k == "LBrowOut" else k): v for k, v in report["labels"].items()}}
    rows = format_quality(long, legend=False).splitlines()
    e = rows[0].index("seen %") + len("seen %")                     # a long name does not push the columns
    assert [r[:e].split()[-1] for r in rows[1:]] == [f"{d['seen_pct']:.2f}" for d in long["labels"].values()]


def test_quality_with_a_labelling(tmp_path):
    syn = synthesize("face14", frames=900, seed=21, occlusion=0.08)
    res = label_capture(syn.capture, "face14")
    filled = fill_labelled(res)
    report = label_quality(labelling=res, filled=filled)
    assert report["registration"]["confidence"] == pytest.approx(res.registration.confidence, abs=1e-3)
    for k, label in enumerate(res.labels):
        d = report["labels"][label]
        assert d["reidentified"] == int(res.stats.reidentified[k])
        assert d["swaps_repaired"] == int(res.stats.swaps_repaired[k])
        assert d["seen_pct"] == pytest.approx(100 * res.stats.seen[k], abs=0.01)
        assert 0.0 <= d["confidence"] <= 1.0
    # the labelled points are the measured samples, untouched
    P = res.positions()
    seen = ~np.isnan(P).any(2)
    assert np.array_equal(filled.capture.points[:, :14][seen], P[seen])
    with pytest.raises(FacemeshError, match=r"needs a labelling, a fill or both"):
        label_quality()


# ------------------------------------------------------------------ command line
def clean19_labels():
    return list(load_template("face19").labels)


@pytest.fixture
def labelled_file(clean19, planted, tmp_path):
    X, _ = planted
    return io.write_motive_csv(tmp_path / "take.csv", labelled_capture(X, clean19.template))


def test_fill_command_writes_output_status_and_quality(labelled_file, tmp_path, capsys):
    out = tmp_path / "out" / "filled.csv"
    out.parent.mkdir()
    assert main(["fill", str(labelled_file), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "template face19" in text and "seen %" in text
    back = io.read_capture(out)
    src = io.read_capture(labelled_file)
    seen = src.seen
    assert np.array_equal(back.points[seen], src.points[seen])
    assert (back.status[seen] == MEASURED).all()
    assert (back.status[~seen] != MEASURED).all()
    assert (back.status == INTERPOLATED).sum() == 6
    report = json.loads((tmp_path / "out" / "filled.quality.json").read_text())
    assert report["labels"]["LLipUp"]["unfilled"] == 160
    # --max-gap none fills every gap
    assert main(["fill", str(labelled_file), "-o", str(out), "--max-gap", "none", "-q"]) == 0
    assert capsys.readouterr().out == ""
    assert not np.isnan(io.read_capture(out).points).any()
    # a wide CSV has plain <Label>X columns, its status sidecar and can be filled again
    wide = tmp_path / "out" / "wide.csv"
    assert main(["fill", str(labelled_file), "-o", str(wide), "--format", "wide", "-q"]) == 0
    w = io.read_capture(wide)
    assert w.names == clean19_labels() and np.array_equal(w.status, back.status)
    assert main(["fill", str(wide), "-o", str(tmp_path / "out" / "again.csv"), "-q"]) == 0
    assert np.array_equal(io.read_capture(tmp_path / "out" / "again.csv").status, back.status)


def test_fill_command_writes_c3d(labelled_file, tmp_path, capsys):
    pytest.importorskip("ezc3d")
    out = tmp_path / "filled.c3d"
    assert main(["fill", str(labelled_file), "-o", str(out)]) == 0
    assert "filled.quality.json" in capsys.readouterr().out
    back = io.read_capture(out)
    src = io.read_capture(labelled_file)
    assert np.array_equal(back.status == MEASURED, src.seen)
    assert (back.status == INTERPOLATED).sum() == 6 + 60 + 80 + 40 + 50  # every filled sample: residual 0
    assert (tmp_path / "filled.quality.json").is_file()


@pytest.mark.parametrize(
    "argv,match",
    [
        (["{missing}", "-o", "{out}"], r"^facemesh: error: .*missing\.csv: no such file$"),
        (["{raw}", "-o", "{out}"], r"^facemesh: error: .*raw\.csv: no stock template matches the capture's labels"),
        (["{take}", "-o", "{out}", "--max-gap", "soon"], r"^facemesh: error: --max-gap must be a number of seconds or 'none'; got 'soon'$"),
        (["{take}", "-o", "{out}", "--max-gap", "-2"], r"^facemesh: error: --max-gap must be a non-negative number"),
        (["{take}", "-o", "{out}", "-t", "face99"], r"^facemesh: error: no stock template named 'face99'"),
        (["{take}", "-o", "{nodir}"], r"^facemesh: error: .*filled\.csv: cannot write"),
    ],
)
def test_fill_command_errors_in_one_line(argv, match, labelled_file, clean19, tmp_path, capsys):
    raw = io.write_motive_csv(tmp_path / "raw.csv", clean19.capture)
    paths = dict(missing=tmp_path / "missing.csv", raw=raw, take=labelled_file, out=tmp_path / "filled.csv",
                 nodir=tmp_path / "no" / "such" / "filled.csv")
    code = main(["fill"] + [a.format(**paths) for a in argv])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert re.match(match, err.strip()), err
    assert not (tmp_path / "filled.csv").exists()


# ------------------------------------------------------------------ real takes
def _layout_takes():
    """One complete take (every marker seen in every frame) per layout."""
    out = {}
    for take in shared_takes(with_labels=True):
        d = json.loads((DATA / "labels" / f"{take}.json").read_text())
        cols = np.array(list(d["columns"].values())).T
        cols = cols[(cols >= 0).any(1)]
        if (cols >= 0).all():
            out.setdefault(d["layout"], take)
    return [out[k] for k in sorted(out)]


@pytest.mark.shared
@pytest.mark.parametrize("take", shared_takes(with_labels=True) or ["(no shared data)"])
def test_filling_keeps_labelling_f1_on_shared_takes(take, shared_data, scorer, tmp_path):
    """``--fill``-style: label, fill, write; F1 stays 1.000 and every
    measured sample is where it was."""
    raw = shared_data / f"{take}.csv"
    truth = json.loads((shared_data / "labels" / f"{take}.json").read_text())
    res = label_capture(io.read_capture(raw))
    lab = io.write_motive_csv(tmp_path / "labelled.csv", res.to_capture())
    filled = fill_labelled(res)
    out = io.write_motive_csv(tmp_path / "filled.csv", filled.capture)
    before, after = scorer.score(str(raw), truth, str(lab)), scorer.score(str(raw), truth, str(out))
    assert after["f1"] == before["f1"] == 1.0, (before, after)
    assert after["wrong"] == 0 and after["missed"] == 0
    a, b = io.read_capture(lab), io.read_capture(out)
    assert np.array_equal(b.points[a.seen], a.points[a.seen])
    assert np.array_equal(b.status == MEASURED, a.seen)


@pytest.mark.shared
@pytest.mark.parametrize("take", _layout_takes() or ["(no shared data)"])
def test_fill_command_on_a_corrupted_take(take, shared_data, scorer, tmp_path):
    """Hide 10 % of a complete take in gaps of 10-90 frames, then ``facemesh
    label`` and ``facemesh fill``: F1 unchanged, fills within the targets."""
    cap = io.read_capture(shared_data / f"{take}.csv")
    truth = json.loads((shared_data / "labels" / f"{take}.json").read_text())
    labels = truth["labels"]
    cols = load_truth(take, labels)
    F, N = cols.shape
    clean = np.full((F, N, 3), np.nan)
    f, n = np.nonzero(cols >= 0)
    clean[f, n] = cap.points[f, cols[f, n]]
    rng = np.random.default_rng(6)
    hide = np.zeros((F, N), bool)
    while hide.mean() < 0.10:
        L, s, k = int(rng.integers(10, 91)), int(rng.integers(1, F - 100)), int(rng.integers(N))
        near = hide[s - 1: s + L + 1]
        if not near[:, k].any() and (near.sum(1) < 4).all():
            hide[s: s + L, k] = True
    hide &= cols >= 0
    pts = cap.points.copy()
    f, n = np.nonzero(hide)
    pts[f, cols[f, n]] = np.nan
    raw = io.write_motive_csv(tmp_path / "raw.csv", Capture(pts, cap.rate, frames=cap.frames, times=cap.times,
                                                            names=cap.names, metadata=cap.metadata))
    t = dict(truth, columns={l: np.where(hide[:, k], -1, cols[:, k]).tolist() for k, l in enumerate(labels)},
             truth=clean)
    lab, out = tmp_path / "labelled.csv", tmp_path / "filled.csv"
    assert main(["label", str(raw), "-o", str(lab), "-q"]) == 0
    assert main(["fill", str(lab), "-o", str(out), "-q"]) == 0
    before, after = scorer.score(str(raw), t, str(lab)), scorer.score(str(raw), t, str(out))
    assert before["f1"] >= 0.999
    assert after["f1"] == before["f1"] and after["wrong"] == before["wrong"]
    assert after["filled"] > 0.9 * hide.sum()
    assert after["fill_rmse_mm"] <= 1.5 and after["fill_p95_mm"] <= 3.0, after
