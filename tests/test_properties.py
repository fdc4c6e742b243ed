"""Property-based tests (hypothesis) of the CSV reader and the labeller.

* The reader, on generated Motive CSV texts, valid and corrupted, raises
  nothing but :class:`~facemesh.errors.FacemeshError` (with one line naming
  the file), and what it returns keeps the :class:`~facemesh.Capture`
  invariants; valid texts read back exactly.
* The labeller, on synthetic captures turned, shuffled in every frame and
  with extra dropouts, either raises a FacemeshError or returns an assignment
  that is consistent: each label holds at most one column per frame, each
  column at most one label per frame, and labels sit only on seen points.
"""

from __future__ import annotations

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import stress  # noqa: E402
from facemesh import io  # noqa: E402
from facemesh.capture import Capture  # noqa: E402
from facemesh.errors import FacemeshError  # noqa: E402
from facemesh.io.motive import MAX_ABS_METRES  # noqa: E402

COMMON = dict(database=None, deadline=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

UNITS = {"Meters": 1.0, "Centimeters": 0.01, "Millimeters": 0.001}

# ----------------------------------------------------------- Motive CSV texts

numbers = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False, allow_infinity=False)


@st.composite
def motive_takes(draw):
    """A valid Motive CSV export as text, and what reading it must give."""
    n_markers = draw(st.integers(0, 4))
    n_rigid = draw(st.integers(0, 1))
    frames = draw(st.integers(1, 6))
    units = draw(st.sampled_from(sorted(UNITS)))
    version = draw(st.sampled_from(["1.1", "1.21", "1.23", "1.25"]))
    labelled = version >= "1.23"
    id_row = version != "1.1"
    first = draw(st.integers(0, 1000))
    rate = draw(st.sampled_from([90, 120, 240]))
    names = [draw(st.sampled_from([f"Unlabeled:{k + 100}", f"face14:L{k}", f"M{k}"]))
             for k in range(n_markers)]
    cols = ([("Rigid Body", "Head", "1", "Rotation", a) for a in "XYZW"] * n_rigid
            + [("Marker", n, f"ID{k}", "Position", a) for k, n in enumerate(names) for a in "XYZ"])
    values = np.array(draw(st.lists(st.lists(numbers, min_size=3 * n_markers, max_size=3 * n_markers),
                                    min_size=frames, max_size=frames)), dtype=float).reshape(
        frames, n_markers, 3)
    hidden = np.array(draw(st.lists(st.booleans(), min_size=frames * n_markers,
                                    max_size=frames * n_markers)), dtype=bool).reshape(frames, n_markers)
    values[hidden] = np.nan
    meta = (f"Format Version,{version},Take Name,prop,Capture Frame Rate,{rate}.000000,"
            f"Export Frame Rate,{rate}.000000,Total Exported Frames,{frames},"
            f"Rotation Type,Quaternion,Length Units,{units},Coordinate Space,Global")

    def row(label, i):
        return "," + (label if labelled else "") + "".join("," + c[i] for c in cols)

    lines = [meta, "", row("Type", 0), row("Name", 1)]
    if id_row:
        lines.append(row("ID", 2))
    lines += [row("", 3), "Frame,Time" + "".join("," + c[4] for c in cols)]
    for f in range(frames):
        cells = [str(first + f), f"{(first + f) / rate:.6f}"] + ["0.5"] * (4 * n_rigid)
        cells += ["" if np.isnan(v) else f"{v:.6f}" for v in values[f].ravel()]
        lines.append(",".join(cells))
    text = "\n".join(lines) + "\n"
    expect = np.round(values, 6) * UNITS[units]
    return text, expect, names, np.arange(first, first + frames)


TOKENS = [",", "\n", "\r\n", "", "nan", "inf", "-inf", "1e400", "1e308", "-", '"', "Frame",
          "Time", "X", "Marker", "Position", ";", "\t", "\x00", "\ufeff", "\u00e9",
          "Format Version", "Length Units,Millimeters", "Export Frame Rate,0", "-1",
          "9" * 30, "Rigid Body", "Name", "ID", "Type", "0x1F", "1,2,3", "  "]


@st.composite
def corruptions(draw, text):
    """``text`` with a few random edits: cut, delete, insert, replace, duplicate."""
    for _ in range(draw(st.integers(1, 5))):
        n = len(text)
        op = draw(st.sampled_from(["cut", "delete", "insert", "replace", "dup_line", "drop_line"]))
        p = draw(st.integers(0, n))
        if op == "cut":
            text = text[:p]
        elif op == "delete":
            text = text[:p] + text[p + draw(st.integers(1, 40)):]
        elif op in ("insert", "replace"):
            tok = draw(st.sampled_from(TOKENS) | st.text(max_size=4))
            text = text[:p] + tok + text[p + (draw(st.integers(1, 6)) if op == "replace" else 0):]
        else:
            lines = text.split("\n")
            i = draw(st.integers(0, len(lines) - 1))
            if op == "dup_line":
                lines.insert(draw(st.integers(0, len(lines))), lines[i])
            else:
                del lines[i]
            text = "\n".join(lines)
    return text


@st.composite
def corrupted_takes(draw):
    text, *_ = draw(motive_takes())
    text = draw(corruptions(text))
    encoding = draw(st.sampled_from(["utf-8", "utf-8", "utf-8", "utf-8-sig", "latin-1", "utf-16"]))
    return text.encode(encoding, errors="replace")


def _read(path):
    """read_capture's result, or the FacemeshError it raised; anything else fails the test."""
    try:
        return io.read_capture(path)
    except FacemeshError as exc:
        return exc


def _assert_capture_invariants(cap: Capture):
    F, M, three = cap.points.shape
    assert three == 3 and cap.rate > 0 and np.isfinite(cap.rate)
    finite = cap.points[~np.isnan(cap.points)]
    assert np.isfinite(finite).all() and (np.abs(finite) <= MAX_ABS_METRES).all()
    assert len(cap.frames) == len(cap.times) == F and (np.diff(cap.frames) > 0).all()
    assert len(cap.names) == len(cap.ids) == M


@given(take=motive_takes())
@settings(max_examples=150, **COMMON)
def test_valid_motive_texts_read_back_exactly(tmp_path_factory, take):
    text, expect, names, frames = take
    p = tmp_path_factory.getbasetemp() / "valid.csv"
    p.write_text(text, encoding="utf-8", newline="")
    cap = io.read_capture(p)
    _assert_capture_invariants(cap)
    np.testing.assert_array_equal(cap.frames, frames)
    assert cap.names == names
    np.testing.assert_allclose(cap.points, expect, rtol=0, atol=1e-12)


@given(data=corrupted_takes())
@settings(max_examples=400, **COMMON)
def test_corrupted_motive_texts_raise_only_facemesh_errors(tmp_path_factory, data):
    p = tmp_path_factory.getbasetemp() / "corrupt.csv"
    p.write_bytes(data)
    got = _read(p)
    if isinstance(got, FacemeshError):
        assert "\n" not in str(got) and str(got).startswith(f"{p}: ")
        event("raised")
    else:
        event("read")
        _assert_capture_invariants(got)


@given(data=st.binary(max_size=600))
@settings(max_examples=200, **COMMON)
def test_arbitrary_bytes_raise_only_facemesh_errors(tmp_path_factory, data):
    p = tmp_path_factory.getbasetemp() / "bytes.csv"
    p.write_bytes(data)
    got = _read(p)
    if not isinstance(got, FacemeshError):
        _assert_capture_invariants(got)


# ------------------------------------------------------------------ labeller


def assert_consistent(result, capture: Capture):
    """The assignment's invariants."""
    A = result.assignment
    F, M = capture.n_frames, capture.n_points
    assert A.shape == (F, result.template.n_labels)  # one column (or -1) per label and frame
    assert ((A >= -1) & (A < M)).all()
    f, n = np.nonzero(A >= 0)
    cols = A[f, n]
    assert capture.seen[f, cols].all()  # labels only on seen points
    # each column at most one label per frame
    pairs = f * M + cols
    assert len(np.unique(pairs)) == len(pairs)


@given(template=st.sampled_from(["face14", "face19"]), seed=st.integers(0, 10**6),
       occlusion=st.sampled_from([0.0, 0.05, 0.2]), ghosts=st.integers(0, 3),
       dropout=st.sampled_from([0.0, 0.1, 0.5]), frames=st.integers(20, 120),
       choose=st.booleans())
@settings(max_examples=12, **COMMON)
def test_labeller_assignment_is_consistent_or_it_raises(template, seed, occlusion, ghosts,
                                                        dropout, frames, choose):
    from facemesh.label import label_capture
    from facemesh.synthetic import synthesize

    rng = np.random.default_rng(seed)
    syn = synthesize(template, frames=frames, seed=seed, occlusion=occlusion, far_ghosts=ghosts)
    pts, truth = stress.rotate(syn.capture.points, syn.truth, rng)
    pts, truth = stress.shuffle(pts, truth, rng)
    pts = pts.copy()
    pts[rng.random(pts.shape[:2]) < dropout] = np.nan
    cap = Capture(pts, syn.capture.rate)
    try:
        result = label_capture(cap, None if choose else template)
    except FacemeshError as exc:
        assert "\n" not in str(exc)
        event(f"raised {type(exc).__name__}")
        return
    event("labelled")
    assert_consistent(result, cap)
    assert result.to_capture().n_frames == frames


def test_labeller_on_an_empty_and_a_one_point_capture():
    from facemesh.label import label_capture

    for pts in (np.full((10, 3, 3), np.nan), np.zeros((10, 1, 3))):
        with pytest.raises(FacemeshError):
            label_capture(Capture(pts, 90.0), "face14")
