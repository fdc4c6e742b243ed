import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from facemesh.errors import FacemeshError, RegistrationError
from facemesh.register import assign, register, register_frames, similarity_fit
from facemesh.synthetic import synthesize
from facemesh.template import load_template


def test_similarity_fit_recovers_transform_and_never_mirrors():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(12, 3))
    R = Rotation.random(random_state=1).as_matrix()
    dst = 1.7 * src @ R.T + [1, 2, 3]
    T = similarity_fit(src, dst)
    np.testing.assert_allclose(T.rotation, R, atol=1e-9)
    assert T.scale == pytest.approx(1.7)
    np.testing.assert_allclose(T.apply(src), dst, atol=1e-9)
    mirrored = src * [-1, 1, 1]
    T = similarity_fit(src, mirrored)
    assert np.linalg.det(T.rotation) == pytest.approx(1.0)
    assert np.abs(T.apply(src) - mirrored).max() > 0.1


def test_similarity_fit_rejects_bad_shapes():
    with pytest.raises(FacemeshError, match=r"source must be a \(N, 3\) float array; got shape \(4, 2\)"):
        similarity_fit(np.zeros((4, 2)), np.zeros((4, 3)))


def test_assign_leaves_far_points_and_missing_markers_unassigned():
    pred = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])
    pts = np.array([[1.01, 0, 0], [5, 5, 5], [0.02, 0, 0]])
    a = assign(pred, pts, gate=0.1)
    np.testing.assert_array_equal(a, [2, 0, -1])


@pytest.mark.parametrize("name", ["face14", "face19"])
@pytest.mark.parametrize("seed", range(6))
def test_register_any_orientation_with_ghosts_and_missing(name, seed):
    syn = synthesize(name, frames=120, seed=seed, far_ghosts=2, start_expression=["smile", "brows", None][seed % 3])
    rng = np.random.default_rng(seed)
    f = 3
    pts = syn.capture.points[f]
    truth = syn.truth[f].copy()
    drop = rng.choice(syn.template.n_labels, 2, replace=False)  # two markers missing
    pts = pts.copy()
    pts[truth[drop]] = np.nan
    truth[drop] = -1
    R = Rotation.random(random_state=seed).as_matrix()
    perm = rng.permutation(len(pts))
    moved = (pts @ R.T)[perm]
    reg = register(name, moved)
    got = np.where(reg.assignment >= 0, perm[np.maximum(reg.assignment, 0)], -1)
    np.testing.assert_array_equal(got, truth)
    assert np.linalg.det(reg.transform.rotation) == pytest.approx(1.0)
    assert 0 < reg.confidence <= 1


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("expression", ["open", "pout", "smile"])
def test_register_strong_expression_in_any_orientation(expression, seed):
    syn = synthesize("face19", frames=60, seed=seed, start_expression=expression, far_ghosts=2)
    R = Rotation.random(random_state=100 + seed).as_matrix()
    reg = register("face19", syn.capture.points[0] @ R.T)
    np.testing.assert_array_equal(reg.assignment, syn.truth[0])


def test_register_strong_expression_first_frame():
    syn = synthesize("face19", frames=60, seed=11, start_expression="open")
    reg = register("face19", syn.capture.points[0])
    np.testing.assert_array_equal(reg.assignment, syn.truth[0])
    tpl = load_template("face19")
    jaw = tpl.index("CLipLow")
    assert np.abs(reg.offsets[jaw]).max() > 0.005


def test_register_refuses_to_guess():
    rng = np.random.default_rng(3)
    with pytest.raises(RegistrationError, match="need at least 4 points"):
        register("face19", rng.normal(size=(3, 3)))
    with pytest.raises(RegistrationError, match="no credible fit of template 'face19'"):
        register("face19", rng.uniform(-1, 1, size=(19, 3)))


def test_register_frames_is_register_on_each_frame():
    tpl = load_template("face19")
    rng = np.random.default_rng(8)
    frames = []
    for k in range(4):
        R = Rotation.random(random_state=k).as_matrix()
        pts = tpl.neutral @ R.T + rng.normal(size=3)
        frames.append(rng.permutation(np.vstack([pts[k:], rng.normal(size=(k, 3)) * 0.1 + pts.mean(0)])))
    frames.append(np.full((3, 3), 0.1))                      # too few points: an error, not a stop
    together = list(register_frames(tpl, frames))
    for pts, reg in zip(frames[:4], together[:4]):
        one = register(tpl, pts)
        assert np.array_equal(reg.assignment, one.assignment)
        assert np.allclose(reg.fitted, one.fitted, atol=1e-9)
    assert isinstance(together[4], RegistrationError)
    with pytest.raises(RegistrationError, match="need at least 4 points"):
        list(register_frames(tpl, frames[3:], raise_errors=True))
