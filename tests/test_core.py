"""The bottom layer: atomic writes (one implementation for every writer), numerics."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from facemesh.core import atomic
from facemesh.core.atomic import Staging, replacing, sweep_temps, temp_path, write_atomic
from facemesh.core.numerics import in_polygon, nearest_valid, runs, similarity_fit_batch
from facemesh.core.shape import ShapeModel, quaternions, rest_frame_index
from facemesh.errors import FacemeshError


def test_temporary_names_are_unique_and_keep_the_suffix(tmp_path):
    out = tmp_path / "take.csv"
    names = {temp_path(out).name for _ in range(50)}
    assert len(names) == 50
    assert all(n.startswith(f".take.{os.getpid()}.") and n.endswith(".tmp.csv") for n in names)


def test_an_error_while_writing_pieces_leaves_the_old_file_and_no_temporary(tmp_path):
    out = tmp_path / "take.csv"
    out.write_text("old")

    def pieces():
        yield "new, "
        raise RuntimeError("the writer broke")

    with pytest.raises(RuntimeError, match="the writer broke"):
        write_atomic(out, pieces())
    assert out.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["take.csv"]
    assert write_atomic(out, (f"{k}\n" for k in range(3))).read_text() == "0\n1\n2\n"


def test_refusals_read_the_same_everywhere(tmp_path):
    missing = tmp_path / "nope" / "a.csv"
    for write in (lambda p: write_atomic(p, "x"), Staging, lambda p: replacing(p).__enter__()):
        with pytest.raises(FacemeshError, match=rf"^{missing}: cannot write: the folder does not exist$"):
            write(missing)
        with pytest.raises(FacemeshError, match=rf"^{tmp_path}: cannot write: is a folder$"):
            write(tmp_path)


def test_a_failed_rename_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    def refuse(src, dst):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(atomic.os, "replace", refuse)
    with pytest.raises(FacemeshError, match=r"a\.bin: cannot write: Permission denied$"):
        write_atomic(tmp_path / "a.bin", b"\x00\x01")
    assert list(tmp_path.iterdir()) == []


def test_sweep_removes_only_the_temporaries_of_dead_writers(tmp_path):
    out = tmp_path / "take.csv"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = out.with_name(temp_path(out).name.replace(f".{os.getpid()}.", f".{dead.pid}."))
    live = temp_path(out)
    other = temp_path(tmp_path / "other.csv").with_name(stale.name.replace(".take.", ".other."))
    for p in (stale, live, other):
        p.write_text("half")
    assert sweep_temps(out) == [stale]
    assert not stale.exists() and live.exists() and other.exists()


def test_runs_finds_every_run_of_every_column():
    m = np.array([[1, 0], [1, 1], [0, 1], [1, 0]], bool)
    col, start, stop = runs(m)
    assert list(zip(col, start, stop)) == [(0, 0, 2), (0, 3, 4), (1, 1, 3)]
    assert [len(a) for a in runs(np.zeros((3, 2), bool))] == [0, 0, 0]


def test_nearest_valid_of_a_mask_is_each_column_on_its_own():
    rng = np.random.default_rng(4)
    for _ in range(100):
        mask = rng.random((int(rng.integers(1, 30)), 4)) < rng.random()
        got = nearest_valid(mask)
        for n in range(4):
            want = nearest_valid(mask[:, n]) if mask[:, n].any() else np.arange(len(mask))
            assert np.array_equal(got[:, n], want)


def _kabsch_by_svd(source, target):
    """The textbook Kabsch/Umeyama rotation, translation and scale, one pair at a time."""
    a, b = source - source.mean(0), target - target.mean(0)
    U, S, Vt = np.linalg.svd(b.T @ a / len(a))
    d = np.sign(np.linalg.det(U @ Vt))
    R = U @ np.diag([1.0, 1.0, d]) @ Vt
    s = (S * [1.0, 1.0, d]).sum() / (a * a).sum(1).mean()
    return R, target.mean(0) - s * R @ source.mean(0), s


def test_similarity_fit_batch_of_many_is_the_svd_solution_even_near_reflections():
    # many batches take Newton's polar iteration; the near-mirror, planar and
    # two-point ones the SVD: every one must be the Kabsch/Umeyama answer
    rng = np.random.default_rng(5)
    B, N = 300, 12
    src = rng.normal(size=(N, 3)) * 0.05 + [0.2, 1.6, -0.3]
    R = np.linalg.qr(rng.normal(size=(B, 3, 3)))[0]
    R *= np.sign(np.linalg.det(R))[:, None, None]
    tgt = 1.1 * np.einsum("bij,nj->bni", R, src) + rng.normal(size=(B, 1, 3)) + rng.normal(size=(B, N, 3)) * 1e-3
    tgt[:30] = (src * [1, 1, -1])[None] + rng.normal(size=(30, N, 3)) * 0.01   # a mirror image is nearest
    tgt[30:40] = rng.normal(size=(10, N, 3))                                   # no fit at all
    Rb, tb, sb = similarity_fit_batch(src, tgt)
    for b in range(B):
        Rw, tw, sw = _kabsch_by_svd(src, tgt[b])
        assert np.allclose(Rb[b], Rw, atol=1e-9) and np.allclose(tb[b], tw, atol=1e-9) and np.isclose(sb[b], sw)
    assert np.allclose(np.linalg.det(Rb), 1.0)
    assert np.allclose(Rb[40:], R[40:], atol=0.05)


def test_in_polygon_even_odd_with_a_hole_shape():
    c_shape = np.array([[0, 0], [3, 0], [3, 1], [1, 1], [1, 2], [3, 2], [3, 3], [0, 3]], float)
    pts = np.array([[0.5, 1.5], [2.0, 1.5], [2.0, 0.5], [2.0, 2.5], [4.0, 1.0]])
    assert in_polygon(pts, c_shape).tolist() == [True, False, True, True, False]


def _quat_matrix(q):
    x, y, z, w = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def test_quaternions_round_trip_with_continuous_signs():
    rng = np.random.default_rng(2)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[:4] = [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, -1]]  # half turns: w = 0, each pivot
    R = _quat_matrix(q)
    got = quaternions(R)
    assert np.abs(_quat_matrix(got) - R).max() < 1e-12
    assert np.allclose(np.linalg.norm(got, axis=1), 1)
    assert (np.einsum("fi,fi->f", got[1:], got[:-1]) >= 0).all()  # the short way between frames
    one = quaternions(R[7])
    assert one.shape == (4,) and one[3] >= 0 and np.abs(_quat_matrix(one[None])[0] - R[7]).max() < 1e-12


def test_rest_frame_is_nearest_the_rest_shape_among_fully_measured_frames():
    rng = np.random.default_rng(0)
    d = rng.normal(0, 1e-3, (30, 5, 3))
    d[12] *= 0.01  # nearest the rest shape
    d[20] *= 0.001  # nearer still, but one marker not measured there
    measured = np.ones((30, 5), bool)
    measured[20, 2] = False
    assert rest_frame_index(d, measured) == 12
    measured[:, 4] = False  # no frame has every marker: those with the most
    measured[20, 4] = True
    measured[20, 2] = True
    assert rest_frame_index(d, measured) == 20
    with pytest.raises(ValueError, match="must match"):
        rest_frame_index(d, measured[:, :3])


def test_read_text_file_names_the_file_and_what_it_is(tmp_path):
    from facemesh.core.reading import read_text_file
    from facemesh.errors import TemplateError

    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbfNose\n")
    assert read_text_file(tmp_path / "bom.csv", what="layout file", encoding="utf-8-sig") == "Nose\n"
    assert read_text_file(tmp_path / "bom.csv", what="layout file") == "\ufeffNose\n"
    with pytest.raises(TemplateError, match=rf"^{tmp_path / 'none.csv'}: no such layout file$"):
        read_text_file(tmp_path / "none.csv", what="layout file", error=TemplateError)
    with pytest.raises(FacemeshError, match=rf"^{tmp_path}: is a folder, not a label list$"):
        read_text_file(tmp_path, what="label list")
    (tmp_path / "latin1.txt").write_bytes(b"Jo\xe9\n")
    with pytest.raises(FacemeshError, match=r"latin1\.txt: cannot read the list: UnicodeDecodeError$"):
        read_text_file(tmp_path / "latin1.txt", what="label list", unreadable="the list")


def test_read_json_says_where_the_json_breaks(tmp_path):
    from facemesh.core.reading import read_json

    p = tmp_path / "a.json"
    p.write_text('{"Nose": 12,\n "Chin": }')
    with pytest.raises(FacemeshError, match=r"a\.json: not valid JSON \(line 2: Expecting value\)$"):
        read_json(p, what="landmarks file")
    p.write_text('{"Nose": 12}')
    assert read_json(p, what="landmarks file") == {"Nose": 12}


def test_quaternion_of_one_matrix_is_the_batched_one():
    """The one-matrix path (the live head pose) picks the same way and gives
    the same quaternion as the batched form, half turns included."""
    from scipy.spatial.transform import Rotation

    from facemesh.core.shape import quaternions

    Rs = np.concatenate([Rotation.random(500, random_state=3).as_matrix(),
                         [np.eye(3), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1]), np.diag([1.0, -1, -1])]])
    one = np.array([quaternions(R) for R in Rs])
    batched = np.array([quaternions(R[None])[0] for R in Rs])
    assert one.shape == (len(Rs), 4)
    np.testing.assert_allclose(one, batched, atol=1e-12)
    assert (one[:, 3] >= 0).all()


def test_row_helpers_are_the_numpy_reductions_they_replace():
    """``seen_rows``, ``row_norms`` and ``group_sums`` give exactly what the
    slow numpy forms give (the labeller's results rest on their sums)."""
    from facemesh.core.numerics import group_sums, row_norms, seen_rows

    rng = np.random.default_rng(5)
    v = rng.normal(size=(40, 7, 3))
    v[rng.random((40, 7, 3)) < 0.1] = np.nan
    np.testing.assert_array_equal(seen_rows(v), ~np.isnan(v).any(-1))
    np.testing.assert_array_equal(row_norms(v), np.linalg.norm(v, axis=-1))
    np.testing.assert_array_equal(row_norms(v, squared=True), (v**2).sum(-1))
    idx, vals = rng.integers(0, 9, 500), rng.normal(size=(500, 3))
    expected = np.zeros((9, 3))
    np.add.at(expected, idx, vals)
    np.testing.assert_array_equal(group_sums(idx, vals, 9), expected)


def test_a_shape_seen_only_while_a_marker_is_hidden_is_in_the_shape_model():
    """300 frames of a 10-marker face, one mode moving markers 0-2; in 40 of
    them markers 7-9 (a jaw) drop 15 mm while marker 3 is hidden.  The
    complete frames never show the drop, so a model of them alone predicts
    the jaw at rest, one marker spacing off; the near-complete frames they
    do not span put the drop in the model."""
    rng = np.random.default_rng(4)
    rest = rng.normal(size=(10, 3)) * 0.04
    F = 300
    shapes = rest + rng.normal(size=(F, 10, 3)) * 1e-4
    shapes[:, :3, 0] += np.sin(np.arange(F) / 9.0)[:, None] * 0.004
    opened = np.arange(100, 140)
    shapes[opened, 7:, 1] -= 0.015 * np.sin(np.linspace(0, np.pi, len(opened)))[:, None]
    shapes[opened, 3] = np.nan
    model = ShapeModel(shapes)
    loo = model.predict(shapes)
    err = np.linalg.norm(loo[opened, 7:] - shapes[opened, 7:], axis=2)
    assert err.max() < 0.002
    assert not model.unspanned(shapes[opened]).any()
    # the complete frames alone do not span the drop
    alone = ShapeModel(np.delete(shapes, opened, axis=0))
    deep = opened[10:-10]
    assert alone.unspanned(shapes[deep]).all()
    assert np.linalg.norm(alone.predict(shapes)[deep, 7:] - shapes[deep, 7:], axis=2).min() > 0.005
