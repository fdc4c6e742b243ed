"""Hindsight rounds: head pose, shape model, predictions, scores, assignment.

Each round, over one window of frames: the head pose of every frame from the
labelled near-rigid markers (weighted Kabsch); a PCA shape model of the
take's own head-fixed shapes; leave-one-label-out predictions of every label
in every frame, anchored to the label's own nearest seen frame; a score of
every tracklet against every label; labels given to tracklets best score
first, never two per frame.  A labelled tracklet that another label fits
clearly better is split there (swap repair).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from facemesh.core.numerics import (
    from_head,
    group_sums,
    nearest_valid,
    row_norms,
    seen_rows,
    similarity_fit_batch,
    to_head,
)
from facemesh.core.shape import ShapeModel
from facemesh.label.tracklets import Tracklets, split_tracklets
from facemesh.template import Template


def labelled_positions(tr: Tracklets, tlabel: np.ndarray, F: int, N: int) -> np.ndarray:
    out = np.full((F, N, 3), np.nan)
    lab = tlabel[tr.tracklet]
    ok = lab >= 0
    out.reshape(F * N, 3)[tr.frame[ok] * N + lab[ok]] = tr.position[ok]
    return out


def greedy_labels(tr: Tracklets, pairs: "Pairs", gates: np.ndarray, F: int, N: int, *,
                  relaxed: float) -> np.ndarray:
    """Labels for tracklets, best score first, no label held twice in a frame.

    A tracklet within its label's gate (mean clipped distance) is a candidate.
    So is a free one up to ``relaxed`` gates away when the label is clearly its
    best (every other label at least twice as far): after the strict
    candidates, these are given nearest first, where the label is still free.
    """
    tlabel = np.full(tr.n, -1, dtype=np.int64)
    busy = np.zeros((N, F), bool)
    u = pairs.mean_d / gates[pairs.label]
    strict = np.flatnonzero((u < 1.0) & (pairs.score > 0))
    order = strict[np.argsort(-pairs.score[strict], kind="stable")]
    _take(tr, pairs.tracklet[order], pairs.label[order], tlabel, busy)
    loose = _clear_best(tr, pairs, u, tlabel, relaxed=relaxed)
    order = loose[np.argsort(u[loose], kind="stable")]
    _take(tr, pairs.tracklet[order], pairs.label[order], tlabel, busy)
    return tlabel


def _take(tr: Tracklets, ts: np.ndarray, ls: np.ndarray, tlabel: np.ndarray, busy: np.ndarray) -> None:
    """Give each (tracklet, label) pair in order, where both are still free."""
    for t, l in zip(ts.tolist(), ls.tolist()):
        if tlabel[t] >= 0:
            continue
        fr = tr.frame[tr.offsets[t] : tr.offsets[t + 1]]  # bridged gaps stay free
        if busy[l, fr].any():
            continue
        busy[l, fr] = True
        tlabel[t] = l


def contested_cuts(tr: Tracklets, pairs: "Pairs", tlabel: np.ndarray, gates: np.ndarray, F: int, N: int, *,
                   min_length: int, share: float = 0.1) -> np.ndarray:
    """Cuts that let a long unlabelled tracklet take the label it fits.

    :func:`greedy_labels` gives a tracklet a label only where no other
    tracklet holds that label in any of its frames.  Where two markers come
    within a few millimetres (the eyelids in a blink, the lips in a merge),
    the linker can carry a trajectory across to the other marker for a
    frame or two, and that sliver then blocks the label from the marker's own
    long tracklet.  Here a free tracklet of at least ``min_length`` points,
    within the gate of its nearest label, whose label other tracklets hold
    in at most ``share`` of its frames, has those points cut out of the
    holders (each one its own tracklet), so that the next assignment weighs
    the long tracklet against slivers rather than against whole trajectories.

    Returns
    -------
    (P,) bool
        Per point: start a new tracklet here (:func:`split_tracklets`).
    """
    cut = np.zeros(len(tr.frame), bool)
    if not len(pairs.tracklet):
        return cut
    lab = tlabel[tr.tracklet]
    held = np.flatnonzero(lab >= 0)
    owner = np.full((N, F), -1, dtype=np.int64)
    owner[lab[held], tr.frame[held]] = held
    u = pairs.mean_d / gates[pairs.label]
    cand = np.flatnonzero((tlabel[pairs.tracklet] < 0) & (u < 1.0) & (tr.count[pairs.tracklet] >= min_length))
    if not len(cand):
        return cut
    cand = cand[np.lexsort((u[cand], pairs.tracklet[cand]))]
    cand = cand[np.r_[True, pairs.tracklet[cand][1:] != pairs.tracklet[cand][:-1]]]   # nearest label each
    for i in cand.tolist():
        t, l = int(pairs.tracklet[i]), int(pairs.label[i])
        hold = owner[l, tr.frame[tr.offsets[t]: tr.offsets[t + 1]]]
        hold = hold[hold >= 0]
        if not len(hold) or len(hold) > share * tr.count[t]:
            continue
        cut[hold] = True
        after = hold + 1
        after = after[(after < len(tr.frame))]
        cut[after[tr.tracklet[after] == tr.tracklet[after - 1]]] = True
    return cut


def _clear_best(tr: Tracklets, pairs: "Pairs", u: np.ndarray, tlabel: np.ndarray, *, relaxed: float,
                min_length: int = 5) -> np.ndarray:
    """Indices of the pairs whose tracklet is free, at least ``min_length``
    frames long, and at least twice as far (in gates) from every other label
    as from the pair's label; an unscored label counts at ``relaxed`` gates
    (the clip of :func:`scores`), so the reach is ``relaxed / 2`` gates."""
    t = pairs.tracklet
    ok = (tlabel[t] < 0) & (tr.length[t] >= min_length)
    idx = np.flatnonzero(ok)
    if not len(idx):
        return idx
    order = idx[np.lexsort((u[idx], t[idx]))]          # by tracklet, nearest first
    first = np.r_[True, t[order][1:] != t[order][:-1]]
    best = order[first]
    nxt_same = np.r_[t[order][1:] == t[order][:-1], False]
    second = np.where(nxt_same[first], u[np.minimum(np.flatnonzero(first) + 1, len(order) - 1)], relaxed)
    keep = (u[best] < relaxed * 0.999) & (second >= 2 * u[best])
    return best[keep]


def anchored(H: np.ndarray, P: np.ndarray, *, tau: float) -> np.ndarray:
    """Anchor the model's predictions of unseen labels to the label's own
    nearest seen frame.

    Where a label is not seen, its prediction gets the model's error at the
    nearest frame where it was seen, fading with ``exp(-gap / tau)`` (frames).
    This keeps the take's own continuity: a marker that disappears for a few
    frames is expected back where it was, corrected by how the others moved.
    """
    F, N, _ = H.shape
    seen = seen_rows(H)
    count = seen.sum(0)
    miss = ~seen & ((count > 0) & (count < F))[None, :]      # labels seen in some frames only
    if not miss.any():
        return P.copy()
    f, n = np.nonzero(miss)
    near = nearest_valid(seen)[f, n]
    w = np.exp(-np.abs(near - f) / tau)[:, None]
    out = P.copy()
    out[f, n] = P[f, n] + w * (H[near, n] - P[near, n])
    return out


def own_distances(tr: Tracklets, pred: np.ndarray, lab: np.ndarray) -> np.ndarray:
    """(P,) float32 distance of every labelled point from its own label's
    prediction in its frame; inf for unlabelled points."""
    out = np.full(len(lab), np.inf, dtype=np.float32)
    idx = np.flatnonzero(lab >= 0)
    F, N, _ = pred.shape
    out[idx] = row_norms(tr.position[idx] - pred.reshape(F * N, 3)[tr.frame[idx] * N + lab[idx]])
    return out


def full_rows(tr: Tracklets, pred: np.ndarray, rows: np.ndarray, *, block: int = 16384) -> np.ndarray:
    """(R, N) float32 distance of the points ``rows`` from every label's
    prediction in their frames (inf where a label has no prediction)."""
    N = pred.shape[1]
    out = np.empty((len(rows), N), dtype=np.float32)
    for a in range(0, len(rows), block):
        r = rows[a : a + block]
        diff = pred[tr.frame[r]] - tr.position[r][:, None, :]
        d = np.sqrt(np.einsum("rnk,rnk->rn", diff, diff))
        out[a : a + block] = np.where(np.isnan(d), np.inf, d)
    return out


def pair_distances(tr: Tracklets, pred: np.ndarray, points: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(Q,) float32 distance of each point from the given label's prediction."""
    F, N, _ = pred.shape
    d = row_norms(tr.position[points] - pred.reshape(F * N, 3)[tr.frame[points] * N + labels])
    return np.where(np.isnan(d), np.inf, d).astype(np.float32)


@dataclass(frozen=True)
class Pairs:
    """Scores of the (tracklet, label) pairs worth scoring: a point of the
    tracklet is within the label's gate, or, for free tracklets, within
    ``relaxed`` gates.  Every other pair has no evidence and a mean clipped
    distance of ``relaxed`` gates.

    Attributes
    ----------
    tracklet, label : (G,) int
    score : (G,) float
        Sum over the tracklet's points of ``1 - (d / gate)^2``, floored at 0.
    mean_d : (G,) float
        Mean over its points of ``d`` clipped at ``relaxed * gate``, metres.
    """

    tracklet: np.ndarray
    label: np.ndarray
    score: np.ndarray
    mean_d: np.ndarray

    def lookup(self, tracklet: np.ndarray, label: np.ndarray, default: float) -> np.ndarray:
        """``mean_d`` of the given pairs, ``default`` where not scored."""
        if not len(self.tracklet):
            return np.full(len(tracklet), default, dtype=float)
        N = int(max(self.label.max(), label.max(initial=0))) + 1
        keys = self.tracklet * N + self.label
        order = np.argsort(keys)
        q = tracklet * N + label
        pos = np.searchsorted(keys[order], q).clip(max=len(keys) - 1)
        found = keys[order][pos] == q
        return np.where(found, self.mean_d[order][pos], default)


def scores(tr: Tracklets, pred: np.ndarray, gates: np.ndarray, tlabel: np.ndarray, rows: np.ndarray,
           D: np.ndarray, *, relaxed: float) -> Pairs:
    """Score the pairs worth scoring (see :class:`Pairs`).

    Each labelled tracklet is scored against its own label; the points
    ``rows`` (unlabelled, or outside their label's gate), whose distances
    from every label are ``D``, add the labels they come near.
    """
    N = pred.shape[1]
    g = gates.astype(np.float32)
    lab = tlabel[tr.tracklet]
    free = (lab[rows] < 0)[:, None]
    p, l = np.nonzero((D < g) | (free & (D < relaxed * g)))
    own = np.flatnonzero(tlabel >= 0)
    keys = np.unique(np.r_[tr.tracklet[rows[p]] * N + l, own * N + tlabel[own]])
    pt, pl = keys // N, keys % N
    if not len(keys):
        z = np.zeros(0)
        return Pairs(pt, pl, z, z)
    lengths = tr.count[pt]
    seg = np.cumsum(lengths) - lengths
    rep = np.repeat(np.arange(len(keys)), lengths)
    pos = np.arange(int(lengths.sum())) - seg[rep] + tr.offsets[pt][rep]
    u = np.minimum(pair_distances(tr, pred, pos, pl[rep]) / g[pl[rep]], np.float32(relaxed))
    evidence = 1.0 - np.minimum(u, 1.0) ** 2
    score = np.add.reduceat(evidence.astype(np.float64), seg)
    mean_d = np.add.reduceat(u.astype(np.float64), seg) / lengths * gates[pl]
    return Pairs(pt, pl, score, mean_d)


def label_gates(own: np.ndarray, lab: np.ndarray, gate: float, N: int, *, growth: float) -> np.ndarray:
    """Per-label gate: wider for labels the other markers predict less well
    (the jaw, the lips): four times the median distance of the label's points
    from their predictions, between ``gate`` and ``growth * gate``."""
    gates = np.full(N, gate)
    ok = (lab >= 0) & np.isfinite(own)
    if ok.any():
        which, r = lab[ok], own[ok]
        order = np.argsort(which, kind="stable")
        bounds = np.searchsorted(which[order], np.arange(N + 1))
        for l in np.flatnonzero(np.diff(bounds) >= 10):
            gates[l] = np.clip(4.0 * np.median(r[order[bounds[l] : bounds[l + 1]]]), gate, growth * gate)
    return gates


def robust_pose(X: np.ndarray, reference: np.ndarray, weights: np.ndarray, *, scale: float = 0.003,
                iterations: int = 2):
    """Head pose per frame by weighted Kabsch, re-weighted so that markers
    far from the rigid fit (a marker falling off, a label on the wrong
    marker) stop pulling it: Tukey's biweight on the residual with scale
    ``scale`` metres, refitted only on the frames that have such markers.

    Frames with fewer than three weighted markers seen use every labelled
    marker at a small weight rather than carrying a stale pose over; frames
    with fewer than three labelled markers take the nearest measured pose.

    Returns
    -------
    R : (F, 3, 3) float
    t : (F, 3) float
    valid : (F,) bool
        Frames whose pose was measured.
    """
    seen = seen_rows(X)
    w = np.where(seen, weights[None, :], 0.0)
    few = (w > 0).sum(1) < 3
    if few.any():
        w[few] = np.where(seen[few], np.maximum(weights[None, :], 0.1 * max(weights.max(), 1e-9)), 0.0)
    R, t, _ = similarity_fit_batch(reference, X, w, scale=False)
    c = 4.685 * scale
    todo = np.arange(len(X))
    for _ in range(iterations):
        fit = reference @ np.swapaxes(R[todo], 1, 2) + t[todo, None]
        r = row_norms(X[todo] - fit)
        psi = np.where(r < c, (1 - (r / c) ** 2) ** 2, 0.0)
        wt = np.where(seen[todo], w[todo] * np.nan_to_num(psi), 0.0)
        moved = ((w[todo] > 0) & (psi < 0.5)).any(1)  # a clear outlier: more than 2 scales off
        todo, wt = todo[moved], wt[moved]
        if not len(todo):
            break
        w[todo] = wt
        R[todo], t[todo], _ = similarity_fit_batch(reference, X[todo], wt, scale=False)
    valid = (w > 0).sum(1) >= 3
    if valid.any() and not valid.all():
        near = nearest_valid(valid)
        R[~valid], t[~valid] = R[near[~valid]], t[near[~valid]]
    return R, t, valid


def _splits(tr: Tracklets, own: np.ndarray, rows: np.ndarray, D: np.ndarray, lab: np.ndarray,
            gates: np.ndarray, *, leave: float, leave_frames: int, swaps: bool = True,
            home: np.ndarray | None = None) -> np.ndarray:
    """(P,) bool: where to cut labelled tracklets.

    * swap: another label fits the point clearly better than its own (a swap
      that linking did not catch);
    * leaving: the point is more than ``leave`` gates from its prediction for
      ``leave_frames`` frames in a row (a marker falling off the face); the
      cut goes where it first left its gate.  Points ``home`` ((P,) bool,
      :func:`at_home`) do not count as leaving.

    ``rows`` must hold every labelled point outside its gate, with its
    distances from every label in ``D``.
    """
    idx = np.maximum(lab, 0)
    own_gate = gates[idx]
    lab_r = lab[rows]
    outside = lab_r >= 0
    u = D[outside] / gates[None, :].astype(np.float32)
    u[np.arange(int(outside.sum())), lab_r[outside]] = np.inf
    other = u.min(1) if D.shape[1] > 1 else np.full(int(outside.sum()), np.inf)
    pts = rows[outside]
    stray = np.zeros(len(lab), bool)
    if swaps:
        stray[pts] = (other < 1.0) & (other * 2 < own[pts] / own_gate[pts])
    far = (lab >= 0) & (own > leave * own_gate)
    if home is not None:
        far &= ~home
    far &= _run_length(far, tr.tracklet) >= leave_frames
    # the whole excursion outside the gate goes, from where the marker left it
    out = (lab >= 0) & (own > own_gate)
    bad = stray | _runs_touching(out, far, tr.tracklet)
    edge = np.zeros(len(lab), bool)
    edge[1:] = (bad[1:] != bad[:-1]) & (tr.tracklet[1:] == tr.tracklet[:-1])
    return edge


def at_home(tr: Tracklets, lab: np.ndarray, own: np.ndarray, gates: np.ndarray, R: np.ndarray, t: np.ndarray,
            reference: np.ndarray, *, leave: float) -> np.ndarray:
    """(P,) bool: labelled points far from their prediction (more than
    ``leave`` gates) but within their label's gate of its mean head-fixed
    place: where the label's marker sits, not off the face.

    A marker that falls or slides off leaves its place on the face; a
    prediction can leave it too, where the shape model extrapolates to an
    expression its fitted frames never showed (a brow marker predicted 25 mm
    off while the jaw opens, with the marker 7 mm from its mean place).
    Such a point is no evidence that the marker left the face.
    """
    cand = (lab >= 0) & (own > leave * gates[np.maximum(lab, 0)])
    out = np.zeros(len(lab), bool)
    if cand.any():
        k = lab[cand]
        out[cand] = row_norms(tr.head_fixed(R, t, cand) - reference[k]) < gates[k]
    return out


def _labels_after_split(tr: Tracklets, lab: np.ndarray) -> np.ndarray:
    """(T,) label of each (possibly just split) tracklet from its points'
    labels ``lab (P,)`` before the split: -1 unless all its points had one."""
    if not tr.n:
        return np.zeros(0, dtype=np.int64)
    start = tr.offsets[:-1]                        # a tracklet's points are contiguous, never none
    high = np.maximum.reduceat(lab, start).astype(np.int64)
    low = np.minimum.reduceat(lab, start)
    return np.where(low == high, high, -1)


def _runs_touching(mask: np.ndarray, hit: np.ndarray, group: np.ndarray) -> np.ndarray:
    """The runs of ``mask`` (within one group) that contain a ``hit``."""
    start = mask & np.r_[True, ~mask[:-1] | (group[1:] != group[:-1])]
    rid = np.cumsum(start) - 1
    out = np.zeros(len(mask), bool)
    if (mask & hit).any():
        flagged = np.zeros(int(rid.max()) + 1, bool)
        flagged[rid[mask & hit]] = True
        out[mask] = flagged[rid[mask]]
    return out


def _run_length(mask: np.ndarray, group: np.ndarray) -> np.ndarray:
    """Length of the run of True (within one group) each True element is in."""
    start = mask & np.r_[True, ~mask[:-1] | (group[1:] != group[:-1])]
    rid = np.cumsum(start) - 1
    out = np.zeros(len(mask), dtype=np.int64)
    if mask.any():
        counts = np.bincount(rid[mask])
        out[mask] = counts[rid[mask]]
    return out


@dataclass(eq=False)
class Refined:
    """The outcome of :func:`refine` on one window.

    Attributes
    ----------
    tracklets : Tracklets
        With the tracklets split where a label left its marker.
    tlabel : (T,) int
        The label of each tracklet, -1 = none.
    own : (P,) float32
        Distance of each labelled point from its label's prediction in the
        last round (inf for unlabelled points; a point whose label changed in
        the last round keeps its old distance).
    reference : (N, 3) float
        The window's mean head-fixed shape.
    rotation : (F, 3, 3) float
    translation : (F, 3) float
        The last round's head pose (head to capture coordinates).
    iterations : int
    valid : (F,) bool
        Frames whose head pose was measured (not carried over).
    handed : (T,) bool
        Tracklets given a label by :func:`handover` (a replaced marker): their
        place on the face is not their label's old one, so the rest-shape
        checks leave them alone.
    rest : (N, 3) float
        The labels' mean head-fixed positions without those tracklets: the
        rest shape the verdict judges (``reference`` when not given).
    """

    tracklets: Tracklets
    tlabel: np.ndarray
    own: np.ndarray
    reference: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    iterations: int
    valid: np.ndarray = None
    handed: np.ndarray = None
    rest: np.ndarray = None

    def __post_init__(self):
        if self.handed is None:
            self.handed = np.zeros(self.tracklets.n, bool)
        if self.rest is None:
            self.rest = self.reference


def handover(tr: Tracklets, tlabel: np.ndarray, R: np.ndarray, t: np.ndarray, reference: np.ndarray, N: int,
             *, min_frames: int, reach: float, handed: np.ndarray | None = None) -> np.ndarray:
    """Give a label whose marker was replaced to the replacement.

    A marker that falls off and is stuck back a little way from where it was
    (or a label whose early history was lost) leaves its label unseen from
    some frame on, while a long-lived point no label fits moves with the face
    from then on.  Such a point takes the label when: it lasts at least
    ``min_frames``; it lies wholly after the label's last sighting (or before
    its first); its mean head-fixed position is within ``reach`` metres of
    the label's and clearly nearer to it than to any other such label; and no
    unlabelled point sat there while the label's marker was seen (that would
    be a marker of its own, not a replacement).

    Returns
    -------
    (T,) int
        ``tlabel`` with the handovers made; the tracklets handed a label are
        marked in ``handed`` (T,) bool when given.
    """
    F = len(tr.compact)
    lab = tlabel[tr.tracklet]
    free = np.flatnonzero((tlabel < 0) & (tr.length >= min_frames))
    if not len(free) or not (lab >= 0).any():
        return tlabel
    seen = np.zeros((N, F), bool)
    seen[lab[lab >= 0], tr.frame[lab >= 0]] = True
    any_seen = seen.any(1)
    first = np.where(any_seen, seen.argmax(1), F)
    last = np.where(any_seen, F - 1 - seen[:, ::-1].argmax(1), -1)
    unlabelled = lab < 0                             # the only points looked at
    U = np.flatnonzero(unlabelled)
    fU = tr.frame[U]
    H = tr.head_fixed(R, t, unlabelled)              # their head-fixed positions
    out = tlabel.copy()
    for u in free[np.argsort(-tr.length[free], kind="stable")]:
        a, b = tr.start[u], tr.stop[u]
        ok = any_seen & ((a > last) | (b <= first))
        if not ok.any():
            continue
        at = np.searchsorted(U, tr.offsets[u])       # a free tracklet's points: a run of U
        m = H[at : at + tr.offsets[u + 1] - tr.offsets[u]].mean(0)
        dist = np.where(ok, np.linalg.norm(reference - m, axis=1), np.inf)
        k = int(np.argmin(dist))
        rest = np.delete(dist, k)
        if not dist[k] < reach or (len(rest) and rest.min() < 1.5 * dist[k]):
            continue
        while_seen = seen[k, fU] & (row_norms(H - m) < 0.5 * dist[k] + 0.002)
        if np.unique(fU[while_seen]).size > 0.1 * seen[k].sum():
            continue
        out[u] = k
        if handed is not None:
            handed[u] = True
        seen[k, a:b] = True
        first[k], last[k] = min(first[k], a), max(last[k], b - 1)
    return out


def _rest_shape(tr: Tracklets, tlabel: np.ndarray, handed: np.ndarray, R, t, reference) -> np.ndarray:
    """(N, 3) mean head-fixed position of each label's points, leaving out
    tracklets handed a label (a replaced marker sits elsewhere); a label with
    no other point keeps ``reference``."""
    lab = tlabel[tr.tracklet]
    ok = (lab >= 0) & ~handed[tr.tracklet]
    N = len(reference)
    sums = group_sums(lab[ok], tr.head_fixed(R, t, ok), N)
    count = np.bincount(lab[ok], minlength=N)
    return np.where(count[:, None] > 0, sums / np.maximum(count, 1)[:, None], reference)


def refine(tr: Tracklets, tlabel: np.ndarray, reference: np.ndarray, tpl: Template, *, rate: float,
           options, step=lambda: None) -> Refined:
    """Rounds of head pose, shape model, scores and assignment on one window."""
    o = options
    F, N = len(tr.compact), tpl.n_labels
    weights = tpl.rigid_weights()
    own = np.full(len(tr.frame), np.inf, dtype=np.float32)
    R, t = np.tile(np.eye(3), (F, 1, 1)), np.zeros((F, 3))
    valid = np.zeros(F, bool)
    handed_points = np.zeros(len(tr.frame), bool)  # points of tracklets ever handed a label
    it = 0
    fresh = False
    for it in range(1, o.max_iterations + 1):
        X = labelled_positions(tr, tlabel, F, N)
        R, t, valid = robust_pose(X, reference, weights, iterations=2 if o.robust_pose else 0)
        H = to_head(X, R, t)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(H, axis=0)
        reference = np.where(np.isnan(mean), reference, mean)
        P = ShapeModel(H, prior=reference).predict(H)
        pred = from_head(anchored(H, P, tau=rate) if o.anchor else P, R, t)
        lab = tlabel[tr.tracklet]
        own = own_distances(tr, pred, lab)
        gates = label_gates(own, lab, o.gate, N, growth=o.gate_growth)
        rows = np.flatnonzero((lab < 0) | (own > gates[np.maximum(lab, 0)]))
        D = full_rows(tr, pred, rows)
        home = at_home(tr, lab, own, gates, R, t, reference, leave=o.leave) if o.home else None
        edge = _splits(tr, own, rows, D, lab, gates, leave=o.leave, leave_frames=o.leave_frames,
                       swaps=o.swap_split, home=home)
        if edge.any():
            tr = split_tracklets(tr, edge)
        pairs = scores(tr, pred, gates, _labels_after_split(tr, lab), rows, D, relaxed=o.relaxed)
        new = greedy_labels(tr, pairs, gates, F, N, relaxed=o.relaxed)
        if o.contest:
            cut = contested_cuts(tr, pairs, new, gates, F, N, min_length=max(10, int(rate / 4)))
            if cut.any():
                point_lab = new[tr.tracklet]
                tr = split_tracklets(tr, cut)
                pairs = scores(tr, pred, gates, _labels_after_split(tr, point_lab), rows, D, relaxed=o.relaxed)
                new = greedy_labels(tr, pairs, gates, F, N, relaxed=o.relaxed)
                edge = edge | cut
        handed = np.zeros(tr.n, bool)
        if o.handover > 0:
            new = handover(tr, new, R, t, reference, N, min_frames=int(rate), reach=o.handover, handed=handed)
            handed_points |= handed[tr.tracklet]
        step()
        if not edge.any():
            if np.array_equal(new, tlabel):
                fresh = True   # ``own`` is of these tracklets and labels
                break
            # only unlabelled tracklets gained labels, each well inside its gate:
            # another round would see the same face, so stop here
            added = (new != tlabel) & (tlabel < 0)
            md = pairs.lookup(np.flatnonzero(added), new[added], np.inf)
            if (new[tlabel >= 0] == tlabel[tlabel >= 0]).all() and \
                    (md < 0.5 * gates[new[added]]).all():
                tlabel = new
                break
        tlabel = new
    if it and not fresh:
        own = own_distances(tr, pred, tlabel[tr.tracklet])
    handed = np.zeros(tr.n, bool)
    if tr.n:
        handed = np.logical_or.reduceat(handed_points, tr.offsets[:-1])
    handed &= tlabel >= 0
    return Refined(tr, tlabel, own, reference, R, t, it, valid, handed,
                   _rest_shape(tr, tlabel, handed, R, t, reference))
