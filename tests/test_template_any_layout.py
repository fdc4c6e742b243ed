"""Templates for any layout: ``template create`` from any frame of a synthetic labelled take.

For every layout size (10, 17, 41, 60 and 105 markers) and every naming
convention of :mod:`facemesh.synthetic`, a template is created from about a
dozen frames of a labelled take (among them the frame with the jaw open
widest, and the same frames of the take turned to an arbitrary orientation),
and every one must pass ``template check`` and put every label on its side.

The truth is the layout's own neutral shape, in template axes: a label is on
the subject's right when its x is positive.  A naming that says nothing about
sides or heights (plain numbers) must be refused without ``--up``, and get
every side right with it.

Skipped until :mod:`facemesh.synthetic` has ``make_layout`` (another
engineer's work in progress).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from facemesh.capture import Capture
from facemesh.errors import TemplateError
from facemesh.template.create import create_template
from facemesh.template.names import height_pairs, lip_rows, sides_from_names

synthetic = pytest.importorskip("facemesh.synthetic")
if not hasattr(synthetic, "make_layout") or not hasattr(synthetic, "NAMINGS"):
    pytest.skip("facemesh.synthetic has no make_layout / NAMINGS yet", allow_module_level=True)

SIZES = (10, 17, 41, 60, 105)
#: Layout names to try for a size when the module lists none.
_GUESSES = ("lower{n}", "full{n}", "upper{n}", "dense{n}", "face{n}", "layout{n}", "sparse{n}", "minimal{n}")
MIDLINE = 0.003  # metres from the midline within which a marker counts as central


def _layout_names():
    listed = getattr(synthetic, "LAYOUTS", None)
    if listed is not None:
        return list(listed)
    return [g.format(n=n) for n in SIZES for g in _GUESSES]


def _layout_of_size(n):
    """A layout name with ``n`` markers (the lower-face one for 17)."""
    found = []
    for name in _layout_names():
        try:
            layout = synthetic.make_layout(name, seed=0)
        except (ValueError, KeyError, TypeError):
            continue
        if layout.n_labels == n:
            found.append(name)
    if not found:
        pytest.fail(f"facemesh.synthetic has no layout of {n} markers (tried {_layout_names()})")
    lower = [x for x in found if "lower" in x]
    return (lower or found)[0]


def _truth_sides(layout):
    x = layout.neutral[:, 0] - np.median(layout.neutral[:, 0])
    return {lab: (0 if abs(v) <= MIDLINE else int(np.sign(v))) for lab, v in zip(layout.labels, x)}


def _frames(cap, labels):
    """About a dozen rows: spread over the take, plus the widest-open jaw."""
    P = cap.marker_positions(labels)
    full = np.flatnonzero(np.isfinite(P).all((1, 2)))
    rows = set(full[np.linspace(0, len(full) - 1, 10).astype(int)].tolist())
    up, down = lip_rows(labels)
    if up and down:
        gap = np.linalg.norm(P[full][:, up].mean(1) - P[full][:, down].mean(1), axis=1)
        rows.add(int(full[int(np.argmax(gap))]))
    return sorted(rows)


def _informative(labels) -> bool:
    return any(sides_from_names(labels)) or bool(height_pairs(labels))


def _check(created, truth, where):
    t = created.template
    assert created.report.ok, (where, created.report.problems)
    wrong = [lab for lab in t.labels if truth[lab] and np.sign(t.neutral[t.index(lab), 0]) != truth[lab]]
    assert wrong == [], (where, wrong)
    sides = dict(zip(t.labels, created.sides.side.tolist()))
    assert {k: v for k, v in sides.items() if truth[k]} == {k: v for k, v in truth.items() if v}, where


@pytest.mark.slow
@pytest.mark.parametrize("naming", list(getattr(synthetic, "NAMINGS", ())))
@pytest.mark.parametrize("size", SIZES)
def test_create_from_any_frame_gets_every_side_right(size, naming):
    name = _layout_of_size(size)
    layout = synthetic.make_layout(name, naming=naming, seed=0)
    truth = _truth_sides(layout)
    cap = synthetic.synthesize(layout, seed=1).labelled_capture()
    labels = [lab for lab in cap.labels if lab is not None]
    assert sorted(labels) == sorted(layout.labels)
    R = Rotation.random(random_state=size).as_matrix()
    turned = Capture(cap.points @ R.T + 0.5, cap.rate, frames=cap.frames, names=cap.names, source="turned")
    rows = _frames(cap, labels)
    for take, up in ((cap, np.array([0.0, 1.0, 0.0])), (turned, R @ [0.0, 1.0, 0.0])):
        for row in rows:
            frame = int(take.frames[row])
            where = (name, naming, take.source, frame)
            if _informative(labels):
                _check(create_template(take, frame=frame, name="subject"), truth, where)
                continue
            with pytest.raises(TemplateError, match="cannot tell which way is up"):
                create_template(take, frame=frame, name="subject")
            _check(create_template(take, frame=frame, name="subject", up=up), truth, where)


def test_following_fewer_named_markers_than_the_face_has_starts_from_a_frame_with_points():
    """Given fewer names than markers (``template create --interactive`` with
    3 names), the followed frame is one that shows the face, not an empty
    frame at the take's start (which gave "got 0")."""
    import dataclasses

    from facemesh.synthetic import synthesize
    from facemesh.template import track_points

    syn = synthesize("face14", frames=300, seed=2)
    points = syn.capture.points.copy()
    points[:20] = np.nan  # the take starts before the subject is in view
    tracked = track_points(dataclasses.replace(syn.capture, points=points), n_markers=3)
    assert tracked.reference_frame >= 20
    assert tracked.persistent.sum() >= 3
