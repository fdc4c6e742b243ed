import numpy as np
import pytest

import facemesh
import stress
from facemesh.capture import Capture
from facemesh.errors import FacemeshError
from facemesh.label import OnlineLabeller, label_forward
from facemesh.synthetic import synthesize


def test_stream_equals_offline_forward_pass():
    syn = synthesize("face19", frames=900, seed=4, occlusion=0.08, far_ghosts=2)
    offline = label_forward(syn.capture, "face19")
    live = OnlineLabeller("face19", rate=syn.capture.rate)
    rng = np.random.default_rng(0)
    for f in range(syn.capture.n_frames):
        pts = syn.capture.points[f]
        perm = rng.permutation(len(pts))  # a stream has no column order
        r = live.push(pts[perm], syn.capture.times[f])
        got = np.where(r.assignment >= 0, perm[np.maximum(r.assignment, 0)], -1)
        np.testing.assert_array_equal(got, offline.assignment[f])
        np.testing.assert_array_equal(np.isnan(r.positions).any(1), offline.assignment[f] < 0)


@pytest.mark.parametrize("name", ["face14", "face19"])
def test_online_labels_occluded_rotated_takes(name):
    syn = synthesize(name, frames=2000, seed=12, occlusion=0.10, far_ghosts=1)
    pts, truth = stress.rotate(syn.capture.points, syn.truth, np.random.default_rng(1))
    res = label_forward(Capture(pts, 90.0), name)
    assert stress.f1_score(res.assignment, truth)["f1"] >= 0.995


def test_ghosts_and_unregistered_frames_are_reported():
    lab = facemesh.OnlineLabeller("face14")
    r = lab.push(np.full((5, 3), np.nan))
    assert not r.registered and (r.assignment == -1).all() and r.frame == 0
    syn = synthesize("face14", frames=5, seed=2, far_ghosts=1)
    pts = syn.capture.points[2]
    extra = np.vstack([pts[~np.isnan(pts).any(1)], [[9.0, 9.0, 9.0]]])
    r = lab.push(extra)
    assert r.registered
    assert len(extra) - 1 in r.ghosts


def test_push_validates_its_input():
    lab = OnlineLabeller("face19")
    with pytest.raises(FacemeshError, match=r"points must be a \(N, 3\) float array; got shape \(19,\)"):
        lab.push(np.zeros(19))
