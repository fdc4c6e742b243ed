"""The synthetic generator: face, layouts, names, expressions, captures.

Figures are checked against their definitions (anthropometry, spacing,
mirror symmetry, the naming conventions' rules), not against stored outputs.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from facemesh.surface import check_surface
from facemesh.synthetic import (
    EXPRESSIONS,
    LAYOUTS,
    NAMINGS,
    Face,
    Subject,
    Synthetic,
    expression_field,
    make_layout,
    preset,
    synthesize,
)
from facemesh.synthetic.face import LANDMARKS, MM, in_openings
from facemesh.synthetic.layouts import SITES, custom_layout, relabel
from facemesh.template import load_template
from facemesh.template import check_template

COUNTS = (10, 17, 41, 60, 105)
SPARSE = ("min10", "lower17", "full41", "upper")
GENERIC = [(n, r) for r in ("full", "lower", "upper") for n in COUNTS]


def nn_mm(X):
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    np.fill_diagonal(D, np.inf)
    return D.min(1) / MM


def surface_point(name, face=None):
    x, y = LANDMARKS[name]
    return (face or Face()).surface([[x * MM, y * MM]])[0]


# --------------------------------------------------------------------------
# the face
# --------------------------------------------------------------------------
def test_canonical_face_has_adult_proportions():
    f = Face()
    pupils = f.surface([[31.5 * MM, 30 * MM], [-31.5 * MM, 30 * MM]])
    assert np.linalg.norm(pupils[0] - pupils[1]) / MM == pytest.approx(63, abs=1.0)
    corners = f.surface([[25 * MM, -37 * MM], [-25 * MM, -37 * MM]])
    assert np.linalg.norm(corners[0] - corners[1]) / MM == pytest.approx(50, abs=1.5)
    nose = np.linalg.norm(surface_point("nasion") - surface_point("subnasale")) / MM
    assert 48 <= nose <= 56  # the chord over the dorsum is a little longer than the 50 mm height
    height = abs(surface_point("nasion")[1] - surface_point("menton")[1]) / MM
    assert height == pytest.approx(120, abs=1.0)
    tip, cheek = surface_point("pronasale"), f.surface([[40 * MM, 0.0]])[0]
    assert cheek[2] - tip[2] > 0.02  # the nose stands forward (toward -Z) of the cheeks


def test_subject_scales_and_reproportions_the_face():
    a, b = surface_point("nasion"), surface_point("menton")
    big = Face(Subject(scale=1.15))
    assert np.linalg.norm(surface_point("nasion", big) - surface_point("menton", big)) == pytest.approx(
        1.15 * np.linalg.norm(a - b))
    wide = Face(Subject(mouth_width=1.1))
    w0 = np.linalg.norm(np.subtract(*Face().surface([[25 * MM, -37 * MM], [-25 * MM, -37 * MM]])))
    w1 = np.linalg.norm(np.subtract(*wide.surface([[25 * MM, -37 * MM], [-25 * MM, -37 * MM]])))
    assert w1 / w0 == pytest.approx(1.1, abs=0.02)
    pupils = [[31.5 * MM, 30 * MM], [-31.5 * MM, 30 * MM]]
    assert np.linalg.norm(np.subtract(*wide.surface(pupils))) == pytest.approx(
        np.linalg.norm(np.subtract(*Face().surface(pupils))), rel=1e-3)  # the eyes stay
    long = Face(Subject(nose_length=1.1))
    n0 = surface_point("nasion")[1] - surface_point("subnasale")[1]
    n1 = surface_point("nasion", long)[1] - surface_point("subnasale", long)[1]
    assert n1 / n0 == pytest.approx(1.1, abs=0.01)


def test_normals_are_unit_and_point_out_of_the_face():
    f = Face()
    xy = np.array([[0, -8], [45, 0], [-45, 0], [0, 60], [30, -60]]) * MM
    n = f.normals(xy)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    assert (n[:, 2] < -0.3).all()  # toward the viewer
    assert n[1, 0] > 0.2 and n[2, 0] < -0.2  # the cheeks turn toward their own side
    # outward: a step along the normal leaves the surface toward the front
    p = f.surface(xy[:1])[0]
    assert (p + 0.001 * n[0])[2] < p[2]


# --------------------------------------------------------------------------
# layouts
# --------------------------------------------------------------------------
@pytest.mark.parametrize("name", SPARSE + ("dense60", "dense105"))
def test_preset_spacing_is_that_of_real_layouts(name):
    t = make_layout(name)
    d = nn_mm(t.neutral)
    assert d.min() >= 8.0 and d.max() <= 15.0, (t.labels[int(d.argmin())], d.min(), t.labels[int(d.argmax())], d.max())
    if name.startswith("dense"):
        assert np.median(d) <= 10.0


@pytest.mark.parametrize("name", ["dense60", "dense105", "full41"])
def test_a_subject_keeps_its_markers_apart(name):
    """Where each marker was stuck varies from subject to subject, but no
    two are stuck closer than half the layout's nearest-neighbour distance:
    dense60's 10 mm spacing had come down to 3 mm between CBrow1 and LNose1
    for a whole take (seed 58)."""
    from facemesh.synthetic.layouts import KEEP_APART

    t = make_layout(name)
    X = t.neutral
    D0 = np.linalg.norm(X[:, None] - X[None], axis=2)
    np.fill_diagonal(D0, np.inf)
    limit = KEEP_APART * np.maximum(D0.min(1)[:, None], D0.min(1)[None])
    worst = []
    for seed in range(50, 62):
        syn = synthesize(name, frames=2, rate=90.0, seed=seed, expressions=(), head_motion=0.0, blinks=False)
        D = np.linalg.norm(syn.neutral[:, None] - syn.neutral[None], axis=2)
        np.fill_diagonal(D, np.inf)
        worst.append(float((D / limit).min()))
    # the sites keep apart on the face chart; on the surface, within a tenth
    assert min(worst) >= 0.9, worst


@pytest.mark.parametrize("n,region", GENERIC)
def test_generic_layouts_have_the_count_and_spacing(n, region):
    t = make_layout(n, region=region)
    assert t.n_labels == n
    d = nn_mm(t.neutral)
    assert d.min() >= 8.0 and d.max() <= 15.0
    X = t.neutral / MM
    if region == "lower":
        assert X[:, 1].max() < 5.0  # nose tip down
    if region == "upper":
        assert X[:, 1].min() > 15.0  # eyes up


def _mirror_ok(t):
    X = t.neutral
    pairs = t.symmetry_indices()
    assert np.allclose(X[pairs[:, 1]], X[pairs[:, 0]] * [-1, 1, 1], atol=1e-9)
    assert (X[pairs[:, 0], 0] > 0).all()  # right is +X
    mid = np.setdiff1d(np.arange(t.n_labels), pairs.reshape(-1))
    assert np.allclose(X[mid, 0], 0.0, atol=1e-9)


@pytest.mark.parametrize("spec", list(LAYOUTS) + [n for n, _ in GENERIC[:5]])
def test_layouts_are_mirror_symmetric(spec):
    _mirror_ok(make_layout(spec))


@pytest.mark.parametrize("n,region", GENERIC)
def test_generic_layouts_are_mirror_symmetric(n, region):
    _mirror_ok(make_layout(n, region=region))


@pytest.mark.parametrize("name", LAYOUTS)
def test_preset_templates_are_valid(name):
    t = make_layout(name)
    report = check_template(t)
    assert report.ok, report.problems
    lips = [l for l in t.labels if "Lip" in l or "Mouth" in l]
    if lips:
        assert any(set(lips) <= set(h) for h in t.holes)  # the mouth is open


@pytest.mark.parametrize("n,region", GENERIC)
def test_generic_templates_are_valid_surfaces(n, region):
    t = make_layout(n, region=region)
    report = check_surface(t.neutral, t.triangles, holes=t.holes, labels=t.labels)
    assert report.ok, report.problems
    assert (t.rigid_weights() > 0).sum() >= 3


def test_eyes_ringed_by_four_markers_are_holes():
    t = make_layout("full41")
    eyes = {frozenset(h) for h in t.holes if any("Eye" in l for l in h)}
    assert eyes == {frozenset(f"{s}Eye{q}" for q in ("In", "Up", "Out", "Low")) for s in "RL"}
    assert len(make_layout("face19").holes) == 1  # one marker by each eye: no hole


def test_no_marker_sits_in_an_opening():
    for spec in list(LAYOUTS) + [105]:
        xy = preset(spec).xy if isinstance(spec, str) else make_layout(spec).extra["synthetic"]["sites"]
        xy = np.asarray(xy) / MM
        assert not in_openings(xy[:, 0], xy[:, 1]).any(), spec


def test_stock_presets_have_the_stock_labels():
    for name in ("face14", "face19"):
        assert make_layout(name).labels == load_template(name).labels


def test_full41_has_the_animface_parts():
    m = [tuple(x) for x in make_layout("full41").extra["synthetic"]["markers"]]
    parts = [p for _, p, _, _ in m]
    count = {k: parts.count(k) for k in set(parts)}
    assert count["Forehead"] == 3 and count["Brow"] == 7 and count["Eye"] == 8 and count["Chin"] == 5
    assert count["Nose"] + count["Nostril"] == 4 and count["Cheek"] == 6
    assert count["Lip"] + count["Mouth"] == 8 and count["Mouth"] == 2


def test_partial_layouts_keep_to_their_region():
    lower = {p for _, p, _, _ in make_layout("lower17").extra["synthetic"]["markers"]}
    assert lower == {"Nose", "Nostril", "Lip", "Mouth", "Cheek"}
    upper = {p for _, p, _, _ in make_layout("upper").extra["synthetic"]["markers"]}
    assert upper == {"Forehead", "Brow", "Eye", "Nose"}


def test_head_pose_weights_follow_the_anatomy():
    t = make_layout("full41")
    w = dict(zip(t.labels, t.rigid_weights()))
    for lab in ("NoseBridge", "CForehead", "RForehead", "REyeOut", "LEyeOut", "REyeIn"):
        assert w[lab] == 1.0, lab
    for lab in ("RBrowIn", "LBrowMid", "RBrowOut"):
        assert w[lab] == 0.3
    assert 0 < w["RCheekLow"] <= 0.2 and w["REyeUp"] < w["REyeLow"] < 1
    for lab in ("CLipUp", "RLipLow", "RMouthCorner", "CChin", "LChin2"):
        assert w[lab] == 0.0
    mouth_only = make_layout("min10").rigid_weights()
    assert (mouth_only > 0).sum() >= 3  # no bone: the cheeks carry head pose


def test_seeded_placement_moves_markers_a_little():
    a, b = make_layout("full41"), make_layout("full41", seed=4)
    d = np.linalg.norm(a.neutral - b.neutral, axis=1) / MM
    assert 0.3 < np.median(d) < 3.0 and d.max() < 4.5
    assert np.array_equal(a.triangles, b.triangles)


def test_custom_layouts_from_named_sites():
    lay = custom_layout(list(SITES), lips=2, chin=2, jaw=3, name="all_sites")
    t = make_layout(lay)
    right = sum(1 for v in SITES.values() if v[0] == "R")
    mid = len(SITES) - right
    lips = 2 + 2 * 2 * 2  # a midline marker and two pairs on each lip; the corners are sites
    assert t.n_labels == mid + 2 * right + lips + 2 * 2 + 2 * 3  # two chin pairs (the chin is a site), three jaw
    assert check_template(t).ok
    _mirror_ok(t)
    with pytest.raises(ValueError, match="unknown site 'ear'"):
        custom_layout(["ear"])


def test_relabel_keeps_the_meaning():
    t = make_layout("full41", seed=2)
    r = relabel(t, "words", case="upper")
    assert r.labels[0] == "FOREHEAD" and np.array_equal(r.neutral, t.neutral)
    m = dict(zip(t.labels, r.labels))
    assert r.symmetry == [(m[a], m[b]) for a, b in t.symmetry]
    with pytest.raises(ValueError, match="was not made by make_layout"):
        relabel(load_template("face19"), "digit")


# --------------------------------------------------------------------------
# names
# --------------------------------------------------------------------------
def side_by_convention(name: str, convention: str) -> str:
    """The side a name encodes under ``convention``, from its definition
    (letter case never matters): 'R', 'L' or '' (midline)."""
    low = name.lower()
    if convention in ("facemesh", "prefix_lower"):
        return low[0].upper() if low[0] in "rl" else ""
    if convention == "underscore_prefix":
        m = re.match(r"([rl])_", low)
    elif convention == "suffix":
        m = re.search(r"_([rl])$", low)
    elif convention == "digit":
        m = re.search(r"([rl])\d+$", low)
    elif convention == "words":
        m = re.match(r"(right|left)_", low)
        return {"right": "R", "left": "L"}[m.group(1)] if m else ""
    return m.group(1).upper() if m else ""


@pytest.mark.parametrize("convention", NAMINGS)
@pytest.mark.parametrize("case", [None, "lower", "upper", "title"])
@pytest.mark.parametrize("layout", ["full41", "lower17", "dense60", "face19"])
def test_every_naming_convention_encodes_the_sides(convention, case, layout):
    t = make_layout(layout, naming=convention, case=case)
    assert len({l.lower() for l in t.labels}) == t.n_labels
    truth = [m[0] for m in t.extra["synthetic"]["markers"]]
    got = [side_by_convention(l, convention) or "C" for l in t.labels]
    assert got == truth, [(l, g, s) for l, g, s in zip(t.labels, got, truth) if g != s][:5]
    for r, l in t.symmetry:
        assert side_by_convention(r, convention) == "R" and side_by_convention(l, convention) == "L"


def test_names_are_those_labs_use():
    names = {n: set(make_layout("full41", naming=n).labels) for n in NAMINGS}
    assert {"Leyebrow_M", "Reye_Up", "Lcheek_Up", "Leyebrow_Inside", "Mouth_Up"} <= names["prefix_lower"]
    assert {"Chin_R1", "Chin_L2", "Mouth_UpL1", "Mouth_DownR1"} <= names["digit"]
    assert {"CheekUp_R", "BrowIn_L", "LipUp"} <= names["suffix"]
    assert {"L_cheek_up", "R_brow_in", "lip_up"} <= names["underscore_prefix"]
    assert {"left_cheek_upper", "right_brow_inner", "lip_upper"} <= names["words"]
    assert {"RCheekUp", "LBrowIn", "CLipUp", "NoseTip"} <= names["facemesh"]


def test_a_naming_renames_the_whole_template():
    a, b = make_layout("lower17"), make_layout("lower17", naming="suffix")
    m = dict(zip(a.labels, b.labels))
    assert np.array_equal(a.neutral, b.neutral) and np.array_equal(a.triangles, b.triangles)
    assert [tuple(m[x] for x in p) for p in a.symmetry] == [tuple(p) for p in b.symmetry]
    assert [[m[x] for x in h] for h in a.holes] == b.holes
    assert {m[k]: v for k, v in a.rigid.items()} == b.rigid


# --------------------------------------------------------------------------
# expressions
# --------------------------------------------------------------------------
def _gap(t, d=None, a=1.0):
    X = t.neutral + (0 if d is None else a * d)
    return np.linalg.norm(X[t.index("CLipUp")] - X[t.index("CLipLow")]) / MM


@pytest.mark.parametrize("layout", ["full41", "lower17", "min10", "dense60", "dense105", 60])
def test_jaw_open_doubles_the_lip_gap_up_to_45_mm(layout):
    t = make_layout(layout)
    d = expression_field(t, "open")
    rest, full = _gap(t), _gap(t, d)
    assert 18 <= rest <= 24
    assert 40 <= full <= 50
    assert 1.8 <= full / rest <= 2.6
    assert _gap(t, d, 0.5) == pytest.approx((rest + full) / 2, abs=1.5)
    X = t.neutral / MM
    upper_face = X[:, 1] > 15  # eyes and up
    assert not upper_face.any() or np.abs(d[upper_face]).max() / MM < 0.2  # the jaw moves the lower face only
    assert np.linalg.norm(d[t.index("CLipUp")]) / MM < 3


def test_expressions_move_markers_as_far_as_faces_do():
    t = make_layout("full41")
    f = {e: expression_field(t, e) / MM for e in EXPRESSIONS}
    rc, lc = t.index("RMouthCorner"), t.index("LMouthCorner")
    smile = f["smile"][rc]
    assert 10 <= np.linalg.norm(smile) <= 15 and smile[0] > 0 and smile[1] > 0 and smile[2] > 0  # out, up, back
    assert f["smile"][lc][0] < 0
    pout = f["pout"]
    assert -12 <= pout[t.index("CLipUp"), 2] <= -8 and pout[rc, 0] < -4 and pout[lc, 0] > 4  # forward; corners in
    brows = f["brows"][[t.index(x) for x in ("RBrowIn", "RBrowMid", "LBrowOut")], 1]
    assert ((8 <= brows) & (brows <= 12)).all()
    frown = f["frown"][t.index("RBrowIn")]
    assert frown[1] < -3 and frown[0] < -3  # down and in toward the midline
    assert f["blink"][t.index("REyeUp"), 1] < -7
    cheek = make_layout("lower17")
    puff = expression_field(cheek, "puff_right") / MM
    r, l = cheek.index("RCheekLow"), cheek.index("LCheekLow")
    assert 5 <= np.linalg.norm(puff[r]) <= 10 and np.linalg.norm(puff[l]) < 0.5
    assert (Face().normals([cheek.extra["synthetic"]["sites"][r]])[0] @ puff[r]) > 5  # outward
    both = expression_field(cheek, "puff") / MM
    assert np.linalg.norm(both[l]) > 5


def test_stock_templates_keep_their_role_based_expressions():
    tpl = load_template("face19")
    d = expression_field(tpl, "open") / MM
    assert d[tpl.index("CLipLow")].tolist() == [0, -20, 0] and d[tpl.index("Chin")].tolist() == [0, -21, 3]
    assert {"smile", "open", "brows", "pout", "frown", "puff_right", "puff_left"} <= set(EXPRESSIONS)
    with pytest.raises(ValueError, match="expression must be one of"):
        expression_field(tpl, "sneeze")


# --------------------------------------------------------------------------
# captures
# --------------------------------------------------------------------------
def test_synthesize_a_layout_with_another_naming():
    syn = synthesize("full41", frames=900, rate=60.0, seed=3, naming="prefix_lower", start_expression="open")
    assert isinstance(syn, Synthetic) and syn.truth.shape == (900, 41)
    assert "Leyebrow_M" in syn.template.labels and syn.capture.rate == 60.0
    t = syn.template
    P = syn.positions[0]
    gap = np.linalg.norm(P[t.index("Mouth_Up")] - P[t.index("Mouth_Down")]) / MM
    assert 38 <= gap <= 52  # the take starts with the jaw open about 45 mm
    later = np.linalg.norm(syn.positions[:, t.index("Mouth_Up")] - syn.positions[:, t.index("Mouth_Down")], axis=1)
    assert later.min() / MM < 25  # and closes


def test_capture_is_fragmented_like_motive():
    syn = synthesize(60, frames=600, seed=2, occlusion=0.05, far_ghosts=2)
    seen = syn.capture.seen
    starts = np.diff(np.vstack([np.zeros((1, seen.shape[1]), int), seen.astype(int)]), axis=0) == 1
    assert (starts.sum(0) == 1).all()  # every column is one contiguous run
    f, n = np.nonzero(syn.truth >= 0)
    assert seen[f, syn.truth[f, n]].all()
    assert len(np.unique(f * 10**6 + syn.truth[f, n])) == len(f)  # a column holds one label at a time
    assert (syn.truth < 0).mean() == pytest.approx(0.05, abs=0.01)
    assert seen.sum() > (syn.truth >= 0).sum()  # the ghosts


def test_labelled_capture_names_columns_by_label():
    syn = synthesize("lower17", frames=1500, seed=5, naming="digit", occlusion=0.03)
    cap = syn.labelled_capture()
    assert cap.names == syn.template.labels and cap.rate == syn.capture.rate
    assert np.array_equal(cap.points, syn.observed(), equal_nan=True)
    obs = cap.points[syn.truth >= 0]
    assert np.allclose(obs, syn.capture.points[np.nonzero(syn.truth >= 0)[0], syn.truth[syn.truth >= 0]])
    more = syn.labelled_capture(occlusion=0.1, seed=1)
    hidden = np.isnan(more.points).any(2).mean() - np.isnan(cap.points).any(2).mean()
    assert 0.07 < hidden < 0.11
    ghosts = synthesize("lower17", frames=100, seed=5, far_ghosts=2).labelled_capture(unlabelled=True)
    assert any(n.startswith("Unlabeled:") for n in ghosts.names)


def test_subject_options_change_the_face():
    small = synthesize("full41", frames=5, seed=1, subject_scale=0.85, expressions=(), head_motion=0, noise=0,
                       subject_variation=0, proportions=0.0)
    big = synthesize("full41", frames=5, seed=1, subject_scale=1.15, expressions=(), head_motion=0, noise=0,
                     subject_variation=0, proportions=0.0)
    spread = [np.linalg.norm(s.neutral - s.neutral.mean(0), axis=1).mean() for s in (small, big)]
    assert spread[1] / spread[0] == pytest.approx(1.15 / 0.85, rel=1e-6)
    assert small.subject.scale == 0.85
    odd = synthesize("full41", frames=5, seed=1, subject=Subject(mouth_width=1.15), expressions=(), head_motion=0,
                     noise=0, subject_variation=0)
    t = odd.template
    w = lambda s: np.linalg.norm(s.neutral[t.index("RMouthCorner")] - s.neutral[t.index("LMouthCorner")])
    base = synthesize("full41", frames=5, seed=1, subject=Subject(), expressions=(), head_motion=0, noise=0,
                      subject_variation=0)
    assert w(odd) / w(base) == pytest.approx(1.15, abs=0.02)


def test_synthetic_normals_and_head_pose_describe_the_face():
    syn = synthesize("full41", frames=200, seed=4, expressions=(), noise=0.0, blinks=False)
    world = np.einsum("fij,nj->fni", syn.head_rotation, syn.neutral) + syn.head_translation[:, None]
    assert np.allclose(world, syn.positions, atol=1e-12)
    assert np.allclose(np.linalg.norm(syn.normals, axis=1), 1.0) and (syn.normals[:, 2] < 0).all()


def _still(**kw):
    return dict(expressions=(), head_motion=0, noise=0, subject_variation=0, proportions=0.0, **kw)


def test_eyes_blink_every_few_seconds():
    syn = synthesize("full41", frames=1800, seed=6, **_still())
    t = syn.template
    lid = syn.positions[:, t.index("REyeUp"), 1] - syn.positions[0, t.index("REyeUp"), 1]
    low = lid < -0.006
    blinks = np.flatnonzero(np.diff(low.astype(int)) == 1)
    assert 3 <= len(blinks) <= 10 and lid.min() < -0.007
    assert low.sum() / len(blinks) < 0.3 * 90  # each under 0.3 s
    still = synthesize("full41", frames=300, seed=6, **_still(blinks=False))
    assert np.ptp(still.positions, axis=0).max() < 1e-12
    assert np.ptp(synthesize("lower17", frames=300, seed=6, **_still()).positions, axis=0).max() < 1e-12  # no lids


def test_one_side_of_the_face_can_do_more():
    def corners(a):
        syn = synthesize("full41", frames=900, seed=8, expressions=("smile",), head_motion=0, noise=0,
                         subject_variation=0, proportions=0.0, blinks=False, asymmetry=a)
        t, P = syn.template, syn.positions - syn.positions[:1]
        return (np.linalg.norm(P[:, t.index("RMouthCorner")], axis=1), np.linalg.norm(P[:, t.index("LMouthCorner")], axis=1))

    r, l = corners(0.3)
    moving = np.maximum(r, l) > 0.005
    assert moving.any() and np.abs(r - l)[moving].max() / np.maximum(r, l)[moving].max() > 0.1
    r, l = corners(0.0)
    assert np.allclose(r, l, atol=1e-12)


def test_stock_names_keep_animating_the_stock_template():
    syn = synthesize("face19", frames=3, seed=1, expressions=(), head_motion=0, noise=0, subject_variation=0)
    tpl = load_template("face19")
    assert syn.template.source == tpl.source and syn.normals is None
    X, Y = syn.neutral - syn.neutral.mean(0), tpl.neutral - tpl.neutral.mean(0)
    s = np.linalg.norm(X) / np.linalg.norm(Y)
    assert 0.95 <= s <= 1.05 and np.allclose(X, s * Y, atol=1e-12)
    assert synthesize("face19", frames=3, seed=1, naming="words").template.labels[0] == "right_brow_outer"
    with pytest.raises(ValueError, match="need a synthetic layout"):
        synthesize(tpl, frames=3, naming="digit")


def test_generator_is_deterministic_per_seed():
    a = synthesize("dense105", frames=300, seed=7, occlusion=0.05, far_ghosts=1)
    b = synthesize("dense105", frames=300, seed=7, occlusion=0.05, far_ghosts=1)
    c = synthesize("dense105", frames=300, seed=8, occlusion=0.05, far_ghosts=1)
    assert np.array_equal(a.capture.points, b.capture.points, equal_nan=True) and np.array_equal(a.truth, b.truth)
    assert not np.array_equal(a.positions, c.positions)


def test_import_needs_neither_pandas_nor_scipy_optimize():
    code = (
        "import sys, types, pathlib\n"
        "for m in ('pandas', 'scipy.optimize'): sys.modules[m] = None\n"
        f"pkg = types.ModuleType('facemesh'); pkg.__path__ = [{str(Path(__file__).resolve().parents[1] / 'facemesh')!r}]\n"
        "sys.modules['facemesh'] = pkg\n"
        "import facemesh.synthetic, facemesh.synthetic.faults\n"
        "s = facemesh.synthetic.synthesize('full41', frames=10)\n"
        "print(s.truth.shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(10, 41)"
