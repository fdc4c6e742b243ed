"""Following the points of an unlabelled take, to find its neutral frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from facemesh.capture import Capture
from facemesh.errors import FacemeshError, RegistrationError
from facemesh.template.format import Template

__all__ = ["Tracked", "track_points"]


@dataclass(frozen=True, eq=False)
class Tracked:
    """Points of an unlabelled capture followed through the take.

    Attributes
    ----------
    positions : (F, K, 3) float, NaN = not seen
        Each followed point in every frame.
    columns : (F, K) int
        The capture column holding it, or -1.
    seen : (K,) float
        Fraction of frames in which each point is seen.
    persistent : (K,) bool
        The points that make up the face: seen in at least half the frames.
    reference_frame : int
        Row of the frame whose points were followed.
    """

    positions: np.ndarray
    columns: np.ndarray
    seen: np.ndarray
    persistent: np.ndarray
    reference_frame: int


def _mode(values) -> int:
    vals, counts = np.unique(values, return_counts=True)
    return int(vals[np.argmax(counts)])


def _reference_row(capture: Capture, target: int) -> int:
    """The frame whose points belong to the longest tracklets and that shows
    ``target`` points: a frame with fewer loses a whole take's worth per
    missing point, one with more loses at least what an extra point can add
    (a quarter take), and a frame with no point is never chosen."""
    from facemesh.label import link_tracklets

    F = capture.n_frames
    counts = capture.seen.sum(1)
    tr = link_tracklets(capture.points)
    score = np.zeros(F)
    np.add.at(score, tr.frame, np.minimum(tr.length[tr.tracklet], F / 4))
    score -= np.maximum(target - counts, 0) * F + np.maximum(counts - target, 0) * (F / 4)
    score[counts == 0] = -np.inf
    return int(np.argmax(score))


def track_points(capture: Capture, *, n_markers: int | None = None) -> Tracked:
    """Follow the points of one frame through an unlabelled take.

    The frame whose points belong to the longest tracklets, and that shows
    the usual number of points, is taken as a provisional template (one label
    per point), and :func:`facemesh.label.label_capture` labels the take with
    it. Motive's columns are not trusted: a marker that is lost and comes back
    under a new column is still followed.

    Parameters
    ----------
    capture : Capture
        Points ``(F, M, 3)``, NaN = not seen.
    n_markers : int, optional
        How many markers the face has; the reference frame should show that
        many points. Default: the most common count.

    Returns
    -------
    Tracked

    Raises
    ------
    FacemeshError
        When the capture has fewer than 4 points in every frame, or the
        points cannot be followed.
    """
    from facemesh.label import label_capture

    F = capture.n_frames
    counts = capture.seen.sum(1)
    if F == 0 or counts.max(initial=0) < 4:
        raise FacemeshError("the capture has no frame with 4 or more points", path=capture.source)
    target = int(n_markers) if n_markers else _mode(counts[counts > 0])
    ref = _reference_row(capture, target)
    cols = np.flatnonzero(capture.seen[ref])
    P = capture.points[ref, cols]
    if F == 1:
        pos, col = P[None], cols[None]
    else:
        provisional = Template(
            name="followed", labels=[f"p{k}" for k in range(len(P))], neutral=P - P.mean(0),
            triangles=np.zeros((0, 3), dtype=np.int64),
        )
        try:
            res = label_capture(capture, provisional)
        except RegistrationError as exc:
            raise FacemeshError(
                f"cannot follow the points through the take: {exc.problem}", path=capture.source
            ) from None
        pos, col = res.positions(), res.assignment
    seen = np.isfinite(pos).all(2).mean(0)
    persistent = seen >= 0.5
    if n_markers and persistent.sum() < n_markers:
        persistent = np.zeros(len(seen), bool)
        persistent[np.argsort(-seen, kind="stable")[: int(n_markers)]] = True
    return Tracked(positions=pos, columns=col, seen=seen, persistent=persistent, reference_frame=ref)
