import numpy as np
import pytest

import stress
from facemesh.capture import Capture
from facemesh.errors import LabellingError
from facemesh.label import label_capture, link_tracklets
from facemesh.synthetic import synthesize


def _labelled(syn, variant, seed):
    rng = np.random.default_rng(seed)
    pts, truth = stress.VARIANTS[variant](syn.capture.points, syn.truth, rng)
    rate = syn.capture.rate / stress.RATE_DIVISOR.get(variant, 1)
    return label_capture(Capture(pts, rate), syn.template.name), truth


@pytest.mark.parametrize("variant", sorted(stress.VARIANTS))
@pytest.mark.parametrize("name", ["face14", "face19"])
def test_stress_variants_on_synthetic_captures(name, variant):
    for seed in range(2):
        syn = synthesize(name, frames=2700, seed=100 + seed, far_ghosts=1)
        res, truth = _labelled(syn, variant, seed)
        score = stress.f1_score(res.assignment, truth)
        assert score["f1"] >= 0.999, (seed, score)


def test_markers_that_return_get_their_label_back():
    syn = synthesize("face19", frames=2000, seed=7, occlusion=0.10)
    res = label_capture(syn.capture, "face19")
    score = stress.f1_score(res.assignment, syn.truth)
    assert score["f1"] >= 0.999
    # every gap is followed by the same label again, not a new one
    assert res.stats.reidentified.sum() > 10
    assert res.stats.reidentified.sum() == sum(
        max(0, int((np.diff(np.r_[0, (syn.truth[:, k] >= 0).astype(int)]) == 1).sum()) - 1)
        for k in range(syn.template.n_labels)
    )


def test_occluded_labels_stay_empty_never_stale():
    syn = synthesize("face19", frames=900, seed=8, occlusion=0.10)
    res = label_capture(syn.capture, "face19")
    P = res.positions()
    hidden = syn.truth < 0
    assert hidden.any()
    assert np.isnan(P[hidden]).all()


def test_template_is_picked_automatically(synthetic14, synthetic19):
    assert label_capture(synthetic19.capture).template.name == "face19"
    assert label_capture(synthetic14.capture).template.name == "face14"


def test_swapped_fragments_are_repaired():
    syn = synthesize("face19", frames=1200, seed=9)
    tpl = syn.template
    a, b = tpl.index("RLipLow"), tpl.index("CLipLow")
    pts = syn.capture.points.copy()
    truth = syn.truth.copy()
    ca, cb = truth[600, a], truth[600, b]
    # Motive-style swap: from frame 600 on, the two columns trade markers
    pts[600:, [ca, cb]] = pts[600:, [cb, ca]]
    truth[600:, [a, b]] = truth[600:, [b, a]]
    res = label_capture(Capture(pts, 90.0), "face19")
    assert stress.f1_score(res.assignment, truth)["f1"] == 1.0
    assert res.stats.swaps_repaired[[a, b]].sum() >= 2


def test_unassigned_points_are_kept(synthetic19):
    res = label_capture(synthetic19.capture, "face19")
    cap = res.to_capture()
    n_in = int(synthetic19.capture.seen.sum())
    n_out = int(cap.seen.sum())
    assert n_out == n_in
    assert res.ghost_samples > 0
    assert any(n.startswith("Unlabeled:") for n in cap.names)


def test_link_tracklets_breaks_when_ambiguous():
    F = 20
    t = np.linspace(0, 1, F)[:, None]
    a = np.hstack([t * 0.01, np.zeros((F, 2))])
    b = np.hstack([0.01 - t * 0.01, np.zeros((F, 2))])  # the two cross mid-way
    tr = link_tracklets(np.stack([a, b], axis=1))
    assert tr.n > 2  # broken at the crossing instead of silently swapping


def test_label_rejects_empty_capture():
    with pytest.raises(LabellingError, match="the capture has no seen points"):
        label_capture(Capture(np.full((5, 3, 3), np.nan), 90.0), "face19")


def test_long_takes_label_in_chunks_with_the_same_result():
    syn = synthesize("face19", frames=3000, seed=21, occlusion=0.05, far_ghosts=1)
    whole = label_capture(syn.capture, "face19")
    chunked = label_capture(syn.capture, "face19", chunk_frames=700, overlap=150)
    assert stress.f1_score(chunked.assignment, syn.truth)["f1"] >= 0.999
    agree = (chunked.assignment == whole.assignment).mean()
    assert agree >= 0.999


def test_progress_is_reported_to_the_end(synthetic14):
    calls = []
    label_capture(synthetic14.capture, "face14", progress=lambda d, t: calls.append((d, t)))
    assert calls and calls[-1][0] == calls[-1][1]
    assert all(b[0] >= a[0] for a, b in zip(calls, calls[1:]))


@pytest.mark.parametrize("chunk", [20000, 300])
def test_markers_are_found_again_after_the_face_left_the_view(chunk):
    syn = synthesize("face19", frames=900, seed=1, occlusion=0.05)
    pts = syn.capture.points.copy()
    truth = syn.truth.copy()
    pts[250:360] = np.nan  # the whole face out of view (across a window boundary when chunked)
    truth[250:360] = -1
    res = label_capture(Capture(pts, 90.0), "face19", chunk_frames=chunk, overlap=30)
    assert stress.f1_score(res.assignment, truth)["f1"] >= 0.999
