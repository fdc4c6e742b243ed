"""The labeller is never confidently wrong: each mechanism on the scenario it
is for, switched off to show the scenario needs it, and the verdict on
templates and labellings that are wrong."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from conftest import DATA, ring10
from facemesh.core.numerics import to_head
from facemesh.errors import LabellingError
from facemesh.label import LabelOptions, label_capture, link_tracklets
from facemesh.label._verdict import MARGIN_SURE, RestModel
from facemesh.synthetic import make_layout, synthesize
from facemesh.synthetic.faults import Faulted, apply_stress, bursty_occlusion, load_take, refragment
from facemesh.template import load_template


def _score(st, tpl, **options):
    res = label_capture(st.capture(), tpl, force=True, **options)
    return res, st.score(res.assignment)["f1"]


def _occluded(syn, seed, fraction=0.05):
    return apply_stress(lambda p, t, rng: bursty_occlusion(p, t, rng, fraction=fraction), syn, seed=seed)


# ------------------------------------------------------------------ linking
def test_a_fast_head_shake_keeps_every_label():
    """350 degrees a second, one marker hidden: the shake moves the 10-marker
    face 10 mm and more a frame, more than its markers' spacing."""
    syn = synthesize("min10", frames=1800, rate=60.0, seed=201)
    st = apply_stress("head_shake", syn, seed=1)
    tr = link_tracklets(st.points)
    broken = link_tracklets(st.points, compensate=False)
    assert tr.n < broken.n / 3
    res, f1 = _score(st, syn.template)
    assert f1 >= 0.999 and res.confidence >= 0.5
    _, f1_off = _score(st, syn.template, compensate=False)
    assert f1_off < 0.99


def test_a_neighbour_coming_back_is_not_taken_for_a_hidden_marker():
    """Two markers 8 mm apart: A is hidden from frame 10 on; B, hidden since
    frame 3 (longer than the bridging gap), comes back at frame 20 near
    where A was heading.  10 frames is within the gap, but 8 mm is most of
    the spacing, so A's tracklet does not continue into B."""
    F = 40
    a = np.zeros((F, 3))
    b = np.zeros((F, 3)) + [0.008, 0, 0]
    others = np.array([[0.0, 0.02, 0], [0.008, 0.02, 0], [0.0, -0.02, 0]])
    pts = np.concatenate([a[:, None], b[:, None], np.broadcast_to(others, (F, 3, 3))], axis=1).copy()
    pts[10:, 0] = np.nan           # A hidden for good
    pts[3:20, 1] = np.nan          # B hidden longer than the bridging gap, back at frame 20
    tr = link_tracklets(pts, bridge=15)
    first_a = tr.tracklet[(tr.frame == 0) & (tr.column == 0)][0]
    assert tr.stop[first_a] == 10


def test_a_bridged_gap_joins_one_end_to_one_start():
    """A marker hidden at frame 10; at frame 12 a point appears 3 mm from
    where it was heading, at frame 15 another 0.4 mm from it, and both live
    on.  The nearer later start passes the ratio test against the earlier one,
    and the earlier has no earlier rival: joined to both, the tracklet would
    hold two points a frame.  It joins neither."""
    F = 30
    far = np.array([[0.0, 0.04, 0], [0.04, 0.0, 0], [-0.04, 0.0, 0]])
    pts = np.full((F, 6, 3), np.nan)
    pts[:, 3:] = far
    pts[:10, 0] = 0.0
    pts[12:, 1] = [0.003, 0, 0]
    pts[15:, 2] = [0.0004, 0, 0]
    tr = link_tracklets(pts, compensate=False, contact=0.0)
    same_frame = (tr.tracklet[1:] == tr.tracklet[:-1]) & (tr.frame[1:] == tr.frame[:-1])
    assert not same_frame.any()
    first = tr.tracklet[(tr.frame == 0) & (tr.column == 0)][0]
    assert tr.stop[first] == 10


def test_eyelids_keep_their_labels_after_a_blink_at_60_hz():
    """upper, 60 Hz: in a blink the eyelids broke their tracklets, and gap
    bridging joined the upper lid's end to both lids' starts; the lower lid's
    label then sat on a tracklet holding both lids for the rest of the take."""
    syn = synthesize("upper", frames=2000, rate=90.0, seed=50)
    st = apply_stress("rate_60hz", syn, seed=0)
    tr = link_tracklets(st.points)
    assert not ((tr.tracklet[1:] == tr.tracklet[:-1]) & (tr.frame[1:] == tr.frame[:-1])).any()
    res, f1 = _score(st, syn.template)
    assert f1 >= 0.999 and res.confidence >= 0.5


@pytest.mark.parametrize("layout", ["lower17", "upper"])
def test_labels_carry_across_dropped_frames(layout):
    """Runs of up to 12 frames with no points (dropped by the system): every
    tracklet ends there.  Unlinked, the tracklets after the longest run were
    labelled from the head pose carried stale over the rest of the take, one
    marker along; linked across the run with the head's motion taken out,
    they keep their labels."""
    syn = synthesize(layout, frames=2000, rate=90.0, seed=50)
    st = apply_stress("dropped_frames", syn, seed=0)
    empty = ~np.isfinite(st.points).all(2).any(1)
    runs = np.diff(np.r_[0, empty.astype(int), 0])
    assert (np.flatnonzero(runs < 0) - np.flatnonzero(runs > 0)).max() > LabelOptions().bridge
    tr = link_tracklets(st.points)
    crossing = (tr.start < np.flatnonzero(empty).min()) & (tr.stop > np.flatnonzero(empty).max())
    assert crossing.sum() >= 0.8 * syn.template.n_labels
    res, f1 = _score(st, syn.template, breaks=False)      # the linking alone
    assert f1 >= 0.999 and res.confidence >= 0.5
    _, f1_off = _score(st, syn.template, across=0, breaks=False)
    assert f1_off < 0.99


@pytest.mark.parametrize("layout", ["lower17", "upper"])
def test_the_template_is_registered_again_after_a_break(layout):
    """Dropped frames the linker does not cross (``across=0`` here; runs
    longer than ``across`` in a take): no labelled tracklet reaches the
    frames after the longest run, and the labeller's predictions there,
    from a head pose carried over the break, put a chain of labels one
    marker along for the rest of the take.  Registering the template again
    after the break gives them back."""
    syn = synthesize(layout, frames=2000, rate=90.0, seed=50)
    st = apply_stress("dropped_frames", syn, seed=0)
    res, f1 = _score(st, syn.template, across=0)
    assert f1 >= 0.999 and res.confidence >= 0.5
    _, f1_off = _score(st, syn.template, across=0, breaks=False)
    assert f1_off < 0.99


@pytest.fixture(scope="module")
def uncrossed_break():
    """A full-face take with dropped frames, labelled with neither linking
    across them nor registering again after them (``across=0,
    breaks=False``): the frames after the longest run are reached only by
    the rounds' head pose, predictions and cuts."""
    syn = synthesize("full41", frames=1500, rate=90.0, seed=70)
    return apply_stress("dropped_frames", syn, seed=0), syn.template


@pytest.mark.parametrize("off", [dict(robust_pose=False), dict(anchor=False), dict(swap_split=False)],
                         ids=["robust_pose", "anchor", "swap_split"])
def test_after_a_break_nothing_crosses_the_rounds_keep_the_labels(uncrossed_break, off):
    """What the rounds do after such a break, each mechanism on its own:
    the robust head pose (tracklets that start on the wrong label do not
    pull the pose over), the anchored predictions (each label predicted from
    its own track where the shape model has no evidence yet) and the swap
    split (a tracklet cut where another label fits its points clearly
    better than its own).  With any one
    switched off, a chain of labels stays one marker along."""
    st, tpl = uncrossed_break
    res, f1 = _score(st, tpl, across=0, breaks=False)
    assert f1 >= 0.999 and res.confidence >= 0.5
    _, f1_off = _score(st, tpl, across=0, breaks=False, **off)
    assert f1_off < 0.99


def test_labels_come_back_after_two_thirds_of_a_second_of_dropped_frames():
    """Three runs of 60 dropped frames (longer than the linker crosses):
    without registering again after each, the face is lost or shifted after
    them."""
    from facemesh.synthetic.faults import drop_frames

    syn = synthesize("upper", frames=2000, rate=90.0, seed=50)
    st = apply_stress(lambda p, t, rng: drop_frames(p, t, rng, count=3, length=(60, 60)), syn, seed=0)
    res, f1 = _score(st, syn.template)
    assert f1 >= 0.999 and res.confidence >= 0.5
    _, f1_off = _score(st, syn.template, breaks=False)
    assert f1_off < 0.99


def test_a_face_that_left_the_view_is_found_again_however_it_comes_back():
    """dense60: the face leaves the view and comes back; registering where it
    came back within 90 degrees of the pose last seen finds no credible fit
    (4 mm rms, the gate 3.9 mm), so the whole face after it went unlabelled
    (F1 0.74); registering there without that limit finds it."""
    syn = synthesize("dense60", frames=2000, rate=90.0, seed=50)
    st = apply_stress("leave_and_return", syn, seed=0)
    res, f1 = _score(st, syn.template)
    assert f1 >= 0.999 and res.confidence >= 0.5


# ------------------------------------------------------------ the verdict
def test_frames_turned_half_a_turn_from_the_seeds_are_counted():
    """Analytic: turns of 0, 30, 119, 121 and 180 degrees about a tilted
    axis; the unmeasured frame (turned, but not measured) is left out."""
    from scipy.spatial.transform import Rotation

    from facemesh.label._verdict import turned_frames

    axis = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
    angles = np.radians([0, 30, 119, 121, 180, 170])
    R = Rotation.from_rotvec(angles[:, None] * axis).as_matrix()
    valid = np.array([True, True, True, True, True, False])
    share, first = turned_frames(R, valid)
    assert share == pytest.approx(2 / 5) and first == 3
    assert turned_frames(R, valid, angle=25.0) == (pytest.approx(4 / 5), 1)


def test_a_stretch_posed_half_a_turn_from_the_seeds_is_not_sure(monkeypatch):
    """A stretch labelled mirrored (after the face came back into view, the
    left labels on the right markers) is posed half a turn from the seed
    frames: a face the cameras see is not.  The verdict of a correct
    labelling, given the same take with 300 of its frames' head pose
    turned 160 degrees, is unsure and says so.  (Its points there are then
    off their labels' places, which the mirrored labelling's are not: that
    measure is held at none misplaced.)"""
    from scipy.spatial.transform import Rotation

    import facemesh.label._verdict as verdict
    import facemesh.label.offline as offline
    from facemesh.label._verdict import judge

    got = {}

    def spy(result, first, seeds, **kw):
        got.update(result=result, first=first, seeds=seeds, kw=kw)
        return judge(result, first, seeds, **kw)

    monkeypatch.setattr(offline, "judge", spy)
    syn = synthesize("lower17", frames=1200, rate=90.0, seed=50)
    res = label_capture(syn.capture, syn.template)
    assert res.confidence >= 0.5 and (res.assignment == syn.truth).all()
    first = got["first"]
    R = first.rotation.copy()
    R[600:900] = Rotation.from_euler("y", 160, degrees=True).as_matrix() @ R[600:900]
    monkeypatch.setattr(verdict, "misplaced_share", lambda *a, **k: 0.0)
    assert judge(got["result"], first, got["seeds"], **got["kw"]).confidence >= 0.5
    turned = judge(got["result"], dataclasses.replace(first, rotation=R), got["seeds"], **got["kw"])
    assert turned.confidence < 0.5
    assert any("mirrored" in p for p in turned.problems), turned.problems


def _rest(tpl, rng, noise=0.0015):
    return tpl.neutral + rng.normal(0, noise, tpl.neutral.shape)


def test_a_row_shift_has_a_negative_margin():
    """The lower lip labelled one marker along (each label on its
    neighbour's marker, the last on a free point): the rest-shape model says
    another labelling fits better for those labels, and only those."""
    tpl = make_layout("full41")
    rng = np.random.default_rng(3)
    ref = _rest(tpl, rng)
    ok = np.ones(tpl.n_labels, bool)
    good = RestModel(ref, tpl, ok).margins(np.zeros((0, 3)))
    assert good.min() > MARGIN_SURE
    row = [tpl.index(l) for l in tpl.labels if "LipLow" in l or l.startswith(("CLipLow", "RLipLow", "LLipLow"))]
    row = sorted(set(row), key=lambda k: tpl.neutral[k, 0])
    assert len(row) >= 3
    shifted = ref.copy()
    shifted[row[:-1]] = ref[row[1:]]          # each takes its neighbour's marker
    free = ref[row[:1]]                        # the first one's marker left free
    bad = RestModel(shifted, tpl, ok).margins(free)
    assert (bad[row[:-1]] < 1.0).all()
    others = np.setdiff1d(np.arange(tpl.n_labels), row)
    assert np.median(bad[others]) > MARGIN_SURE


def test_a_stock_template_that_does_not_fit_is_refused():
    syn = synthesize("lower17", frames=900, rate=60.0, seed=5)
    st = _occluded(syn, 1)
    with pytest.raises(LabellingError, match=r"template 'face14' does not fit|unsure|never found"):
        label_capture(st.capture(), "face14")
    with pytest.raises(LabellingError, match=r"template create"):
        label_capture(st.capture(), "face19")
    forced = label_capture(st.capture(), "face14", force=True)
    assert any("labelled anyway" in n for n in forced.notes)
    assert forced.confidence < 0.5


def test_the_automatic_choice_refuses_when_no_stock_template_fits():
    syn = synthesize("full41", frames=900, rate=60.0, seed=6)
    with pytest.raises(LabellingError, match=r"does not fit|more markers than|unsure"):
        label_capture(_occluded(syn, 2).capture())


@pytest.mark.parametrize("layout", ["min10", "lower17", "full41", "dense60", "upper"])
def test_the_right_template_labels_every_layout_surely(layout):
    syn = synthesize(layout, frames=1200, rate=60.0, seed=7)
    res, f1 = _score(_occluded(syn, 3), syn.template)
    assert f1 >= 0.999
    assert res.confidence >= 0.5 and not res.verdict.problems


@pytest.mark.parametrize("layout", ["min10", "full41", "dense60"])
def test_a_first_frame_with_the_jaw_open_45_mm(layout):
    syn = synthesize(layout, frames=1200, rate=60.0, seed=8, start_expression="open")
    res, f1 = _score(_occluded(syn, 4), syn.template)
    assert f1 >= 0.999 and res.confidence >= 0.5


def _hidden_while_the_mouth_opens(syn, hidden):
    """A fault hiding the markers ``hidden`` in every frame where the jaw is
    open (the chin and lower-lip markers 1 mm and more below their median,
    head-fixed); returns it with the labels of those two rows."""
    L = syn.template.labels
    head = to_head(syn.positions, syn.head_rotation, syn.head_translation)
    chin = [L.index(l) for l in ("CChin", "RChin1", "LChin1")]
    lip = [L.index(l) for l in ("CLipLow", "RLipLow", "LLipLow")]
    drop = np.median(head[:, chin + lip, 1], axis=0) - head[:, chin + lip, 1]
    mask = np.zeros(syn.truth.shape, bool)
    mask[np.ix_(drop.mean(1) > 0.001, [L.index(l) for l in hidden])] = True

    def fault(points, truth, rng):
        hide = mask & (truth >= 0)
        out, t = points.copy(), truth.copy()
        f, n = np.nonzero(hide)
        out[f, t[f, n]] = np.nan
        t[hide] = -1
        return Faulted(out, t)

    return fault, chin, lip


def test_a_mouth_opened_only_while_an_eye_is_hidden_shifts_no_row():
    """full41, 30 s: the left eye's three markers are hidden whenever the jaw
    opens (a hand on the face).  No frame showing the jaw open 12-19 mm is
    complete, so a shape model of the complete frames alone has no jaw mode
    and predicts the jaw at rest: the chin row's prediction lies on the open
    lower lip, and the chin labels took the lower lip's markers for the whole
    opening (F1 0.995 at confidence 1.0)."""
    syn = synthesize("full41", frames=1800, rate=60.0, seed=5)
    fault, chin, lip = _hidden_while_the_mouth_opens(syn, ["LEyeIn", "LEyeUp", "LEyeLow"])
    st = apply_stress(fault, syn, seed=1)
    res, f1 = _score(st, syn.template)
    A, T = res.assignment, st.truth
    on_lip = [int(((A[:, c] == T[:, l]) & (T[:, l] >= 0)).sum()) for c, l in zip(chin, lip)]
    assert on_lip == [0, 0, 0]
    assert f1 >= 0.999 and res.confidence >= 0.5


# ---------------------------------------------------- whole-take corrections
def test_a_blink_does_not_cost_the_lower_eyelid_its_label():
    """full41: in a blink the eyelid markers come within 2.4 mm, and the
    linker can carry the upper lid's trajectory across to the lower lid for
    a frame or two.  Those slivers must not keep the lower lid's own
    two-second tracklet unlabelled: cutting tracklets where points touch
    prevents them, and a long tracklet takes its label back from slivers
    anyway; with neither, the lower lid loses a tenth of its samples."""
    syn = synthesize("full41", frames=1200, rate=60.0, seed=7)
    st = _occluded(syn, 3)
    k = syn.template.index("REyeLow")
    seen = st.truth[:, k] >= 0

    def lower_lid(**options):
        res, f1 = _score(st, syn.template, **options)
        return (res.assignment[seen, k] == st.truth[seen, k]).mean(), f1

    for options in ({}, dict(contest=False), dict(contact=0.0)):
        share, f1 = lower_lid(**options)
        assert share >= 0.995 and f1 >= 0.999, options
    share, f1 = lower_lid(contest=False, contact=0.0)
    assert share < 0.95 and f1 < 0.999


def test_eyelids_that_touched_in_a_blink_keep_their_own_labels():
    """upper (forehead, brows, eyes): after blinks the linker continued the
    upper lid's trajectory on the lower lid and the other way round, and the
    shape model took the swap in; cutting where the two points touch lets
    the labeller say which lid left the contact."""
    syn = synthesize("upper", frames=1800, rate=60.0, seed=401)
    st = _occluded(syn, 1)
    res, f1 = _score(st, syn.template)
    _, f1_off = _score(st, syn.template, contact=0.0)
    assert f1 >= 0.999 and res.confidence >= 0.5
    assert f1_off < 0.99


def test_a_layout_that_looks_the_same_turned_over_is_unsure():
    """On such a layout the take cannot say which way up the face is: the
    labeller says it is unsure (and ``label`` refuses) rather than pick a
    way, right or wrong.  min10 itself, with the cheeks above the corners,
    has no such turn."""
    from facemesh.label._verdict import template_symmetries

    ring = make_layout(ring10())
    assert len(template_symmetries(ring)) == 1 and not template_symmetries(make_layout("min10"))
    for seed in (300, 301):
        syn = synthesize(ring10(), frames=1200, rate=60.0, seed=seed)
        st = _occluded(syn, 0)
        with pytest.raises(LabellingError, match=r"looks nearly the same turned half a turn"):
            label_capture(st.capture(), syn.template)
        res, f1 = _score(st, syn.template)
        assert res.confidence < 0.5


@pytest.mark.shared
def test_an_extra_marker_that_took_two_labels_gives_them_back(shared_data):
    """sonreir1 (14 markers) with three extra markers 10 mm from the lips:
    every seed puts the upper lip's side labels on two of them."""
    tpl = load_template("face14")
    data = load_take(DATA / "sonreir1.csv", DATA / "labels" / "sonreir1.json", labels=tpl.labels)
    st = apply_stress("extra_markers", data, seed=0)
    res, f1 = _score(st, tpl)
    assert f1 == 1.0 and res.confidence >= 0.5
    off, f1_off = _score(st, tpl, correct=False)
    assert f1_off < 0.9 and off.confidence < 0.5  # wrong, but not confidently


def _slide_off(label, start, *, speed=0.0015, frames=60):
    """A fault: from ``start`` the marker of ``label`` slides straight down
    ``speed`` metres a frame (slowly enough for the linker to follow) for
    ``frames`` frames, then stays there, off the face, for the rest of the
    take; the label is not on the face from ``start`` on."""
    from facemesh.synthetic.faults import Faulted

    def fault(points, truth, rng, **context):
        out, t = points.copy(), truth.copy()
        col = int(t[start, label])
        steps = np.minimum(np.arange(len(out) - start) + 1, frames)[:, None]
        out[start:, col] = out[start, col] + steps * np.array([0.0, -speed, 0.0])
        t[start:, label] = -1
        return Faulted(out, t, info={"label": label, "start": start})

    return fault


def test_a_marker_sliding_off_the_face_loses_its_label():
    """face19: a cheek marker peels and slides 90 mm down, slowly enough
    that its trajectory never breaks, and stays there, seen.  Its label goes
    where the marker leaves the face, and stays on the marker before: without
    the cut, the whole trajectory loses it."""
    syn = synthesize("face19", frames=1200, rate=60.0, seed=9)
    k = syn.template.index("RCheekUp")
    st = apply_stress(_slide_off(k, 500), syn, seed=2, shuffled=False)

    def before_and_after(res):
        a, t = res.assignment[:, k], st.truth[:, k]
        return (a[:500] == t[:500]).mean(), int((a[515:] >= 0).sum())

    res, _ = _score(st, syn.template)
    kept, stuck = before_and_after(res)
    assert kept >= 0.9 and stuck == 0 and res.confidence >= 0.5
    off, _ = _score(st, syn.template, leave=float("inf"))
    kept_off, stuck_off = before_and_after(off)
    assert kept_off < 0.5 and stuck_off == 0


def test_a_falling_marker_loses_its_label_as_it_falls():
    """A marker that falls (under gravity) is no longer on the face: no
    point of its fall 1.5 widest gates (30 mm) below where it left the skin
    keeps the label (the face moves too, so a point one gate down may still
    be within its gate of the prediction)."""
    syn = synthesize("face19", frames=1200, rate=60.0, seed=9)
    st = apply_stress("fall_off", syn, seed=2)
    res, f1 = _score(st, syn.template)
    info = st.info["steps"][0][1]
    k, frames, path = info["label"], info["frames"], info["path"]
    drop = np.linalg.norm(path - path[0], axis=1)
    opts = LabelOptions()
    far = drop > 1.5 * opts.gate * opts.gate_growth
    assert far.sum() >= 3
    assert (res.assignment[frames[far], k] < 0).all()
    assert f1 >= 0.9995


@pytest.mark.parametrize("seed", [7, 8])
def test_dense105_labels_nearly_every_sample(seed):
    """105 markers 8-10 mm apart, 5 % bursty occlusion: F1 >= 0.99 (the
    issue's bar for a result that may carry confidence 0.5 or more; 0.999,
    its target, is not reached yet: neighbours 8 mm apart change places for
    a few hundred frames)."""
    syn = synthesize("dense105", frames=1200, rate=60.0, seed=seed)
    _, f1 = _score(_occluded(syn, 3), syn.template)
    assert f1 >= 0.99


@pytest.mark.shared
def test_a_labelling_most_seed_frames_disagree_with_is_unsure(shared_data):
    """fruncir_ceno2 under every fault at once: none of the five seed frames
    agrees with the labelling the window settled on, which is wrong on 6 %
    of the samples.  It must not come out with confidence 0.5 or more."""
    tpl = load_template("face19")
    data = load_take(DATA / "fruncir_ceno2.csv", DATA / "labels" / "fruncir_ceno2.json", labels=tpl.labels)
    st = apply_stress("everything", data, seed=0)
    with pytest.raises(LabellingError, match=r"unsure|does not fit"):
        label_capture(st.capture(), tpl)
    res, f1 = _score(st, tpl)
    assert f1 >= 0.999 or res.confidence < 0.5


@pytest.mark.shared
@pytest.mark.parametrize("take", ["boca_u2", "inflar_cachete_derecho2"])
def test_a_label_with_a_small_margin_is_not_sure(shared_data, take):
    """Every fault at once, seed 1: the Nose is absent, and an extra marker
    10 mm from CLipUp takes that label while the Nose label holds CLipUp's
    marker (boca_u2), or a like chain.  The rest shape prefers that
    labelling by a log-likelihood margin of only 2-2.5, which must not be
    sure: F1 < 0.99 here, so the confidence must stay under 0.5."""
    tpl = load_template("face19")
    data = load_take(DATA / f"{take}.csv", DATA / "labels" / f"{take}.json", labels=tpl.labels)
    st = apply_stress("everything", data, seed=1)
    res, f1 = _score(st, tpl)
    assert f1 >= 0.999 or res.confidence < 0.5, (f1, res.confidence)
    assert f1 >= 0.999 or res.verdict.label_margin.min() < MARGIN_SURE


# ------------------------------------------------- what each mechanism is for
# (the scenarios where benchmarks/ablation.py finds each switch matters)
@pytest.fixture(scope="module")
def full41_ghosts():
    syn = synthesize("full41", frames=1800, rate=60.0, seed=201)
    return apply_stress("occlusion_ghosts", syn, seed=1), syn.template


def test_several_seed_frames_beat_one(full41_ghosts):
    """full41 with bursty occlusion, ghosts and reflections: one seed frame
    puts a label or two wrong for good; five agree on the right labelling."""
    st, tpl = full41_ghosts
    res, f1 = _score(st, tpl)
    _, f1_one = _score(st, tpl, seeds=1)
    assert f1 >= 0.9995 and res.confidence >= 0.5
    assert f1_one < f1 - 0.001


def test_gap_bridging_keeps_labels_through_short_occlusions(full41_ghosts):
    st, tpl = full41_ghosts
    _, f1 = _score(st, tpl)
    _, f1_off = _score(st, tpl, bridge=0)
    assert f1 >= 0.9995 and f1_off < f1 - 0.002


def test_the_face_leaving_and_coming_back_is_registered_again():
    """full41: the face leaves the view for seconds and comes back turned
    and moved; without registering again there, most labels stay lost."""
    syn = synthesize("full41", frames=1800, rate=60.0, seed=201)
    st = apply_stress("leave_and_return", syn, seed=1)
    res, f1 = _score(st, syn.template)
    _, f1_off = _score(st, syn.template, reseed=0)
    assert f1 >= 0.999 and res.confidence >= 0.5
    assert f1_off < 0.9


@pytest.mark.shared
def test_the_stretch_before_a_break_is_registered_again_when_every_seed_lies_after_it(shared_data):
    """A real 19-marker take: the face leaves the view and comes back
    turned; every seed frame lies after the break.  The frames before it
    took their labels across the break backwards, from a pose carried over
    it, and came out mirrored (F1 0.81).  The stretch before the first
    break is registered again like those after it."""
    take = "mover_cachete_derecho2"
    tpl = load_template(f"face{json.loads((DATA / 'labels' / f'{take}.json').read_text())['layout']}")
    data = load_take(DATA / f"{take}.csv", DATA / "labels" / f"{take}.json", labels=tpl.labels)
    st = apply_stress("leave_and_return", data, seed=11)
    res, f1 = _score(st, tpl)
    leave = dict(st.info["steps"])["leave_view"]["start"]
    assert res.seed_frame > leave      # the scenario: the seeds came after the break
    assert f1 >= 0.999 and res.confidence >= 0.5
    _, f1_off = _score(st, tpl, breaks=False)
    assert f1_off < 0.9


def test_a_stretch_whose_seeds_were_overruled_is_registered_again():
    """full41: four seed frames before the face leaves the view, one after
    it.  Each side's labelling, carried across the break, is wrong on the
    other side; the window's fit chose the one seed's, so the four seeds'
    stretch held its labels from across the break, mirrored (F1 0.66).
    Seeds the labelling overruled do not vouch for their stretch: it is
    registered again."""
    syn = synthesize("full41", frames=2000, rate=90.0, seed=58)
    st = apply_stress("leave_and_return", syn, seed=8)
    res, f1 = _score(st, syn.template)
    assert f1 >= 0.999 and res.confidence >= 0.5
    _, f1_off = _score(st, syn.template, breaks=False)
    assert f1_off < 0.9


@pytest.mark.shared
def test_a_face_coming_back_is_registered_where_it_is_settled(shared_data):
    """A real 14-marker take: the face slides back into view.  In its first
    half second, registrations are unsure (confidence 0.2-0.6) and put the
    left lower face one marker along (F1 0.84 registering there).  Frames
    spread over the stretch, the most confident registration kept, find it.
    The head pose it starts from is taken half a second before the break:
    at the break's edge, from a few markers, it was half a turn off, and
    the face came out mirrored."""
    tpl = load_template("face14")
    data = load_take(DATA / "mover_cachete_izquierdo1.csv", DATA / "labels" / "mover_cachete_izquierdo1.json",
                     labels=tpl.labels)
    st = apply_stress("leave_and_return", data, seed=1)
    res, f1 = _score(st, tpl)
    assert f1 >= 0.999 and res.confidence >= 0.5
    _, f1_off = _score(st, tpl, breaks=False)
    assert f1_off < 0.9


@pytest.mark.shared
def test_a_replaced_marker_takes_its_label_back(shared_data):
    """A real take whose marker falls off and is stuck back 2 cm away a
    second or more later: the new marker gets the label."""
    tpl = load_template("face19")
    data = load_take(DATA / "fruncir_ceno2.csv", DATA / "labels" / "fruncir_ceno2.json", labels=tpl.labels)
    st = apply_stress("fall_off_replaced", data, seed=1)
    res, f1 = _score(st, tpl)
    _, f1_off = _score(st, tpl, handover=0.0)
    assert f1 >= 0.9995 and res.confidence >= 0.5
    assert f1_off < f1 - 0.005


def _pushed(syn, k, offset, *, hidden, seen):
    """A fault: label ``k``'s marker hidden over ``hidden`` ([start, stop)
    frames), except for the frames ``seen`` inside it, where it is moved by
    ``offset`` (metres, template axes) with the head; new trajectories, as
    Motive gives a point that comes back."""
    def fault(points, truth, rng, **context):
        out, tr = points.copy(), truth.copy()
        f = np.arange(*hidden)
        out[f, truth[f, k]] = np.nan
        tr[f, k] = -1
        g = np.arange(*seen)
        out[g, truth[g, k]] = points[g, truth[g, k]] + syn.head_rotation[g] @ np.asarray(offset)
        tr[g, k] = truth[g, k]
        return Faulted(*refragment(out, tr))
    return fault


@pytest.mark.parametrize("label, offset", [("RCheekLow", (0.005, -0.0075, 0.0)), ("LBrowOut", (0.0, 0.009, 0.0))])
def test_a_marker_back_a_little_beyond_its_gate_with_no_other_label_near_takes_its_label(label, offset):
    """face19: a hand presses the cheek (rubs the brow).  The marker is
    hidden as the hand comes, seen for 40 frames 9 mm from where the other
    markers put it (its gate is 8 mm: the take's shape model never saw that
    skin move on its own), hidden as the hand goes, then back in place.  No
    other label is near (its neighbours are 25 mm and more away), the
    tracklet is too short for a handover and the label is seen again after:
    only the relaxed gate for a free tracklet that clearly fits one label
    gives it the label; with ``relaxed=1`` its 40 samples go unlabelled."""
    syn = synthesize("face19", frames=900, rate=60.0, seed=1)
    k = syn.template.labels.index(label)
    st = apply_stress(_pushed(syn, k, offset, hidden=(300, 380), seen=(320, 360)), syn, seed=2)
    back = slice(320, 360)
    res, f1 = _score(st, syn.template)
    assert (res.assignment[back, k] == st.truth[back, k]).all()
    assert f1 >= 0.9995 and res.confidence >= 0.5
    res_off, f1_off = _score(st, syn.template, relaxed=1.0)
    assert not (res_off.assignment[back, k] == st.truth[back, k]).any()
    assert f1_off < f1


def test_labels_the_shape_model_predicts_less_well_get_wider_gates():
    """lower17 (lips, mouth corners, cheeks): a marker falls off and is
    replaced.  Each label's gate follows how well the shape model predicts
    it; with one gate for every label, labels are lost (F1 0.995)."""
    syn = synthesize("lower17", frames=1200, rate=60.0, seed=300)
    st = apply_stress("fall_off_replaced", syn, seed=0)
    res, f1 = _score(st, syn.template)
    _, f1_off = _score(st, syn.template, gate_growth=1.0)
    assert f1 >= 0.9995 and res.confidence >= 0.5
    assert f1_off < f1 - 0.002


def test_a_replaced_marker_nearer_a_neighbours_place_does_not_swap_the_neighbour_for_the_whole_take():
    """dense60: RCheek2 falls off at frame 1011 and is stuck back 2 cm away,
    where REyeLow's rest place (12 mm from RCheek2's) fits it better.  The
    swap repair may move REyeLow's label onto the new marker only if the
    tracklet that held REyeLow (the whole take, clearly REyeLow before the
    fall) fits RCheek2 better too; a swap judged on the two tracklets' summed
    fit gave REyeLow's marker RCheek2's label for all 2,000 frames, at
    confidence 1.0 (F1 0.968)."""
    syn = synthesize("dense60", frames=2000, rate=90.0, seed=51)
    st = apply_stress("fall_off_replaced", syn, seed=1)
    res, f1 = _score(st, syn.template)
    k = syn.template.labels.index("REyeLow")
    before = slice(0, 1000)
    assert (res.assignment[before, k] == st.truth[before, k]).all()
    assert f1 >= 0.999


@pytest.mark.parametrize("layout, kind", [("min10", "occlusion_ghosts"), ("dense60", "leave_and_return")])
def test_a_labelling_that_lost_the_face_says_so(layout, kind):
    """Takes on which the labeller loses the face for the last third (six of
    ten markers hidden at once among ghosts; a dense face coming back turned)
    and most points there carry no label: it must not come out sure."""
    syn = synthesize(layout, frames=2000, rate=90.0, seed=50)
    st = apply_stress(kind, syn, seed=0)
    res, f1 = _score(st, syn.template)
    assert f1 >= 0.999 or (res.confidence < 0.5 and any("lost the face" in p for p in res.verdict.problems))


# ------------------------------------------- another lab's real captures
ANIMFACE = DATA.parent / "animface-2019"
LOWER_PARTS = ("Nose", "cheek", "Mouth", "Chin")


def _animface(take: str, lower: bool):
    from facemesh import io
    from facemesh.capture import Capture

    if not (ANIMFACE / f"{take}.trc").is_file():
        pytest.skip("../shared/data/animface-2019 is absent")
    cap = io.read_capture(ANIMFACE / f"{take}.trc")
    keep = [k for k, n in enumerate(cap.names) if not lower or any(w in n for w in LOWER_PARTS)]
    return Capture(cap.points[:, keep], cap.rate, frames=cap.frames, names=[cap.names[k] for k in keep])


@pytest.mark.shared
@pytest.mark.parametrize("lower", [False, True], ids=["full41", "lower23"])
@pytest.mark.parametrize("source, target", [("eyebrows", "nose"), ("nose", "eyebrows")])
def test_another_labs_take_with_a_template_created_from_the_subjects_other_take(source, target, lower):
    """The held-out procedure on the AnimFace captures (41 markers, another
    lab's names, cm, the face toward +Z): ``template create`` of one take
    (no frame given), then the other take shuffled, turned and 5 % hidden in
    bursts is labelled right and surely; the stock templates are refused."""
    from facemesh.template import create_template

    tpl = create_template(_animface(source, lower), name="subject").template
    cap = _animface(target, lower)
    names = [n.split(":")[-1] for n in cap.names]
    pts = cap.points[:, [names.index(l) for l in tpl.labels]]
    truth = np.tile(np.arange(tpl.n_labels), (cap.n_frames, 1))
    st = apply_stress(lambda p, t, rng: bursty_occlusion(p, t, rng, fraction=0.05),
                      (pts, truth, tpl.labels, cap.rate), seed=1)
    res = label_capture(st.capture(), tpl)
    assert st.score(res.assignment)["f1"] >= 0.999 and res.confidence >= 0.5
    for stock in ("face14", "face19", None):
        with pytest.raises(LabellingError, match=r"does not fit|unsure|more markers than"):
            label_capture(st.capture(), stock)



@pytest.mark.shared
def test_a_marker_its_prediction_left_is_not_cut_off():
    """AnimFace nose take, 41 markers, near ghosts and bursty occlusion
    (``occlusion_ghosts`` seed 1).  The shape model is fitted on the frames
    with three labels hidden at most, and they miss a held jaw opening: the
    model extrapolates Eyebrow_Center 20-28 mm (2.5 gates) from its marker,
    which stays 7 mm from its mean place.  A prediction leaving the marker
    is not the marker leaving the face: without that check the `leave` cut
    took the label off its marker for 113 frames, at confidence 0.95."""
    from facemesh.template import create_template

    tpl = create_template(_animface("eyebrows", False), name="subject").template
    cap = _animface("nose", False)
    names = [n.split(":")[-1] for n in cap.names]
    pts = cap.points[:, [names.index(l) for l in tpl.labels]]
    truth = np.tile(np.arange(tpl.n_labels), (cap.n_frames, 1))
    st = apply_stress("occlusion_ghosts", (pts, truth, tpl.labels, cap.rate), seed=1)
    k = tpl.labels.index("Eyebrow_Center")

    def missed(res):
        return int(((st.truth[:, k] >= 0) & (res.assignment[:, k] < 0)).sum())

    res, f1 = _score(st, tpl)
    assert missed(res) == 0 and f1 >= 0.999
    off, _ = _score(st, tpl, home=False)
    assert missed(off) > 50


def test_a_chain_around_a_missing_marker_is_not_sure():
    """The Nose marker missing from the take, on a face whose nose sits 11 mm
    higher than the template's: the Nose label on CLipUp's marker and CLipUp
    on an extra marker halfway to the lower lip.  The rest shape puts CLipUp
    on the marker under Nose's label, so the labelling with Nose left out
    fits about as well: the margins of both must fall below zero (the price
    of a missing label, ``NULL_COST``, kept it sure before)."""
    tpl = load_template("face19")
    n, up, lo = tpl.index("Nose"), tpl.index("CLipUp"), tpl.index("CLipLow")
    face = _rest(tpl, np.random.default_rng(3), noise=0.002)
    face[n] += [0.0, 0.011, 0.0]
    extra = face[up] + 0.5 * (face[lo] - face[up])
    chain = face.copy()
    chain[n], chain[up] = face[up], extra
    model = RestModel(chain, tpl, np.ones(tpl.n_labels, bool))
    assert model.cost(np.array([up]), face[[up]])[0] < model.cost(np.array([up]), extra[None])[0] - 2.0
    margin = model.margins(np.zeros((0, 3)))
    assert margin[n] < 0 and margin[up] < 0
    others = np.setdiff1d(np.arange(tpl.n_labels), [n, up, lo])
    assert np.median(margin[others]) > MARGIN_SURE
    right = RestModel(face, tpl, np.ones(tpl.n_labels, bool)).margins(extra[None])
    assert right[[n, up]].min() > 2.5      # every marker there, the extra one free: still sure


@pytest.mark.shared
@pytest.mark.parametrize("seed", [3, 4, 5, 11])
def test_a_label_on_an_extra_marker_next_to_a_missing_or_broken_one_is_not_sure(shared_data, seed):
    """Every fault at once on mover_cachete_derecho2: seed 4, the absent
    Nose's label on CLipUp's marker and CLipUp on an extra marker (a chain
    around the missing marker); seeds 5 and 11, RLipUp or LEye on an extra
    marker while its own marker, lost and found a dozen times, is left
    unlabelled in pieces each shorter than a quarter of the take; seed 3,
    the absent RLipLow's label on CLipLow's marker for most of the take and
    CLipLow's on the same marker for the rest (one marker split between two
    labels in time: :func:`~facemesh.label._verdict.split_pairs`).  Wrong
    labellings must not be sure."""
    tpl = load_template("face19")
    take = "mover_cachete_derecho2"
    data = load_take(DATA / f"{take}.csv", DATA / "labels" / f"{take}.json", labels=tpl.labels)
    st = apply_stress("everything", data, seed=seed)
    res, f1 = _score(st, tpl)
    assert f1 >= 0.999 or res.confidence < 0.5, (f1, res.confidence)


def _static_refined(tpl, points, tlabel_of):
    """A Refined over a static face (head pose the identity), linked without
    bridging, each tracklet labelled by ``tlabel_of(first column)``."""
    from facemesh.label._hindsight import Refined

    tr = link_tracklets(points, bridge=0, contact=0)
    tlabel = np.array([tlabel_of(int(tr.column[tr.offsets[t]])) for t in range(tr.n)])
    F = len(points)
    lab = tlabel[tr.tracklet]
    rest = np.full((tpl.n_labels, 3), np.nan)
    for k in range(tpl.n_labels):
        if (lab == k).any():
            rest[k] = tr.position[lab == k].mean(0)
    return Refined(tracklets=tr, tlabel=tlabel, own=np.zeros(len(tr.frame), np.float32), reference=rest,
                   rotation=np.tile(np.eye(3), (F, 1, 1)), translation=np.zeros((F, 3)), iterations=1)


def test_one_marker_split_between_two_labels_in_time_is_found():
    """LCheekLow's marker missing from the whole take; LLipLow's marker,
    lost for a few frames halfway, labelled LLipLow before and LCheekLow
    after (5 mm on, as in an expression).  The two labels are never seen
    together and their rest positions lie far closer than the template's:
    :func:`split_pairs` names them.  The same take with both markers there
    (seen together) has no such pair, nor has one whose two labels are
    seen apart but sit where the template puts them."""
    from facemesh.label._verdict import split_pairs

    tpl = load_template("face19")
    a, b = tpl.index("LLipLow"), tpl.index("LCheekLow")
    rng = np.random.default_rng(5)
    F, h = 400, 200
    face = tpl.neutral + rng.normal(0, 0.0015, tpl.neutral.shape)
    pts = np.repeat(face[None], F, axis=0) + rng.normal(0, 0.0002, (F,) + face.shape)
    pts[h:, a] += [0.005, 0.0, 0.0]
    pts[h - 3 : h, a] = np.nan
    ok = np.ones(tpl.n_labels, bool)
    assert split_pairs(_static_refined(tpl, pts, lambda c: c), tpl, ok, min_frames=60) == []

    apart = pts.copy()                                   # both there, each seen in one half only
    apart[:h, b] = np.nan
    apart[h:, a] = np.nan
    assert split_pairs(_static_refined(tpl, apart, lambda c: c), tpl, ok, min_frames=60) == []

    pts[:, b] = np.nan                                   # LCheekLow's marker not there at all
    split = _static_refined(tpl, pts, lambda c: c)
    tr = split.tracklets
    late = (split.tlabel == a) & (tr.start >= h)
    assert late.sum() == 1
    split.tlabel[late] = b
    lab = split.tlabel[tr.tracklet]
    for k in (a, b):
        split.rest[k] = tr.position[lab == k].mean(0)
    assert [p[:2] for p in split_pairs(split, tpl, ok, min_frames=60)] == [tuple(sorted((a, b)))]

