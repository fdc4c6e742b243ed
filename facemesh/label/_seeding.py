"""Seeding: register the template on frames of the take and give the labels
of a registered frame to the tracklets through it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from facemesh.core.numerics import pairwise_sq
from facemesh.errors import RegistrationError
from facemesh.label.tracklets import Tracklets
from facemesh.register import Registration, register, register_frames
from facemesh.template import Template


@dataclass(frozen=True)
class Seed:
    """The template registered on one frame of the take.

    Attributes
    ----------
    frame : int
        Frame within the window.
    points : (K,) int
        The tracklet points of that frame, in the order registered.
    registration : Registration
    tlabel : (T,) int
        The labels it gives the tracklets through that frame, -1 elsewhere.
    """

    frame: int
    points: np.ndarray
    registration: Registration
    tlabel: np.ndarray


def seed_frames(tr: Tracklets, F: int, N: int, count: int, *, near: float, within=None) -> np.ndarray:
    """Frames to register the template on, best first, spread over the take.

    A good seed frame shows the face whole and alone: its points belong to
    long tracklets, it has as many points as the take usually has, and no
    two of its points are closer than ``near`` metres (a ghost beside a
    marker).  Frames at least ``F / (2 count)`` apart are picked; with
    ``within = (a, b)``, only from frames ``a`` to ``b`` (``F`` is then
    their number).
    """
    ln = tr.length[tr.tracklet].astype(float)
    score = np.bincount(tr.frame, weights=np.minimum(ln, F / 4), minlength=len(tr.compact))   # as np.add.at's
    n = np.bincount(tr.frame, minlength=len(tr.compact))
    typical = int(np.median(n[n >= 4])) if (n >= 4).any() else N
    want = min(N, typical) if typical <= N else typical
    score -= np.abs(n - want) * (F / 8)  # prefer frames with the usual number of points
    a, b = (0, len(tr.compact)) if within is None else within
    order = a + np.argsort(-score[a:b], kind="stable")
    top = order[: max(8 * count, 64)]
    crowded = _crowded(tr, near, top)
    order = np.r_[top[~crowded], top[crowded], order[len(top):]]  # crowded frames last
    few = np.flatnonzero(n[order] < 4)
    order = order[: few[0]] if len(few) else order   # frames after the first with < 4 points are not tried
    picked = []
    while len(order) and len(picked) < count:
        picked.append(int(order[0]))
        order = order[np.abs(order - order[0]) > F / (2 * count)]
    return np.array(picked, dtype=int)


def _crowded(tr: Tracklets, near: float, frames: np.ndarray) -> np.ndarray:
    """Of the given frames, those with two points closer than ``near``."""
    Q = tr.compact[frames]
    K = Q.shape[1]
    if K < 2:
        return np.zeros(len(frames), bool)
    D = pairwise_sq(Q, Q)
    D[:, np.eye(K, dtype=bool)] = np.inf
    return D.min(axis=(1, 2)) < near * near


def frame_points(tr: Tracklets, f: int):
    idx = np.flatnonzero(tr.frame == f)
    return idx, tr.position[idx]


def register_seeds(tpl: Template, tr: Tracklets, F: int, *, count: int, extra: int = 2) -> list[Seed]:
    """Register the template independently on up to ``count`` seed frames
    (trying up to ``extra`` more where some fail).

    Raises
    ------
    RegistrationError
        When it fits none of them.
    """
    near = 0.5 * template_spacing(tpl)
    seeds, err = [], None
    frames = seed_frames(tr, F, tpl.n_labels, count + extra, near=near)
    points = [frame_points(tr, f) for f in frames]
    # the first ``count`` frames' coarse searches together, the extra ones only where those fail
    for part in (slice(0, count), slice(count, None)):
        regs = register_frames(tpl, [p for _, p in points[part]])
        for f, (idx, pts), reg in zip(frames[part], points[part], regs):
            if isinstance(reg, RegistrationError):
                err = reg
                continue
            seeds.append(Seed(int(f), idx, reg, seed_labels(tr, idx, reg)))
            if len(seeds) == count:
                break
        if len(seeds) == count:
            break
    if not seeds:
        raise err if err is not None else RegistrationError("no frame with points to register")
    return seeds


def template_spacing(tpl: Template) -> float:
    """Median distance of a template marker from its nearest neighbour, metres."""
    X = tpl.neutral
    D = np.sqrt(((X[:, None] - X[None]) ** 2).sum(-1))
    np.fill_diagonal(D, np.inf)
    return float(np.median(D.min(1)))


def agreement(a: np.ndarray, b: np.ndarray) -> tuple[int, int]:
    """Tracklets two labellings both label, and how many of them get the same label."""
    both = (a >= 0) & (b >= 0)
    return int((a[both] == b[both]).sum()), int(both.sum())


def merge_labels(tr: Tracklets, first: np.ndarray, second: np.ndarray, N: int) -> np.ndarray:
    """``first``, plus the labels of ``second`` on tracklets ``first`` leaves
    free, where the label is free over the tracklet's frames."""
    out = first.copy()
    F = len(tr.compact)
    busy = np.zeros((N, F), bool)
    lab = out[tr.tracklet]
    busy[lab[lab >= 0], tr.frame[lab >= 0]] = True
    for t in np.flatnonzero((out < 0) & (second >= 0)):
        fr = tr.frame[tr.offsets[t] : tr.offsets[t + 1]]
        k = second[t]
        if not busy[k, fr].any():
            out[t] = k
            busy[k, fr] = True
    return out


def seed_labels(tr: Tracklets, idx: np.ndarray, reg: Registration) -> np.ndarray:
    """(T,) int labels of the tracklets through a registered frame, -1 elsewhere;
    ``idx`` are the tracklet points of that frame, in the order registered."""
    tlabel = np.full(tr.n, -1, dtype=np.int64)
    ok = reg.assignment >= 0
    tlabel[tr.tracklet[idx[reg.assignment[ok]]]] = np.flatnonzero(ok)
    return tlabel


def reseed_frame(tr: Tracklets, tlabel: np.ndarray, N: int, tried: list, *, spacing: int = 30):
    """A frame where most of the points carry no label although a face is
    there: the one whose unlabelled points belong to the longest tracklets,
    away from frames already tried.  ``None`` when there is none."""
    F = len(tr.compact)
    lab = tlabel[tr.tracklet]
    n_pts = np.bincount(tr.frame, minlength=F)
    n_lab = np.bincount(tr.frame[lab >= 0], minlength=F)
    poor = (n_pts >= 4) & (n_lab < 0.5 * np.minimum(n_pts, N))
    for f in tried:
        poor[max(0, f - spacing) : f + spacing] = False
    if not poor.any():
        return None
    free = lab < 0
    score = np.bincount(tr.frame[free], weights=tr.length[tr.tracklet[free]], minlength=F)
    score[~poor] = -1
    return int(np.argmax(score))


def reseed_stretch(tr: Tracklets, tlabel: np.ndarray, tpl: Template, a: int, b: int, *, count: int = 3,
                   near=None) -> np.ndarray | None:
    """:func:`reseed` on frames ``a`` to ``b``: the template registered on up
    to ``count`` seed frames spread over them, the most confident
    registration giving its labels.  Right after the face comes back into
    view, a frame can show it in motion or half in: one frame is not
    trusted to decide.  Registrations within 90 degrees of ``near`` (the
    head's orientation on the other side of the break) are taken when there
    is one: a face turned half round can fit a nearly flat layout about as
    well, mirrored; free ones only where none is."""
    frames = seed_frames(tr, b - a, tpl.n_labels, count, near=0.5 * template_spacing(tpl), within=(a, b))
    points = [frame_points(tr, f) for f in frames]
    best = None
    for rotation in ([near] if near is not None else []) + [None]:
        regs = register_frames(tpl, [p for _, p in points], near=rotation)
        for (idx, _), reg in zip(points, regs):
            if not isinstance(reg, RegistrationError) and (best is None or reg.confidence > best[1].confidence):
                best = (idx, reg)
        if best is not None:
            break
    if best is None:
        return None
    new = merge_labels(tr, tlabel, seed_labels(tr, *best), tpl.n_labels)
    return None if np.array_equal(new, tlabel) else new


def reseed(tr: Tracklets, tlabel: np.ndarray, tpl: Template, f: int, *, near=None) -> np.ndarray | None:
    """Register the template at frame ``f`` (within 90 degrees of the
    rotation ``near`` when given: the head's orientation where it was last
    seen) and give its labels to unlabelled tracklets there, where the label
    is free over the tracklet's frames.  Returns the new labels, or ``None``
    when nothing was labelled."""
    idx, pts = frame_points(tr, f)
    try:
        reg = register(tpl, pts, near=near)
    except RegistrationError:
        return None
    new = merge_labels(tr, tlabel, seed_labels(tr, idx, reg), tpl.n_labels)
    return None if np.array_equal(new, tlabel) else new
