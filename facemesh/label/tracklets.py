"""Tracklets: points linked frame to frame where the link is unambiguous.

The labeller works on points with no trajectory identity (Motive's fragment
columns are not trusted, so shuffled points label the same).  Points are
linked by mutual nearest neighbours with a ratio test, vectorised over all
frames, after taking out the cloud's rigid motion between frames; a link is
made only when it is unambiguous, so two markers that merge and separate end
their tracklets instead of swapping.  Short gaps are then closed where the
continuation is unambiguous.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from facemesh.core.numerics import group_sums, pairwise_sq, similarity_fit_batch, to_head

__all__ = ["Tracklets", "link_tracklets", "split_tracklets"]


@dataclass(eq=False)
class Tracklets:
    """Points linked into tracklets.

    Attributes
    ----------
    frame : (P,) int
        Frame of each seen point, sorted by tracklet then frame.
    column : (P,) int
        Its capture column.
    position : (P, 3) float
    tracklet : (P,) int
        Tracklet id, 0..T-1; each tracklet's points are contiguous.
    start, stop : (T,) int
        First frame and one past the last frame of each tracklet.
    offsets : (T + 1,) int
        Tracklet ``i`` is points ``offsets[i]:offsets[i + 1]``.
    slot : (P,) int
        Each point's index among its frame's seen points (see ``compact``).
    compact : (F, K, 3) float
        The frames' seen points first, NaN padding: ``compact[frame, slot]``
        is ``position``.
    """

    frame: np.ndarray
    column: np.ndarray
    position: np.ndarray
    tracklet: np.ndarray
    start: np.ndarray
    stop: np.ndarray
    offsets: np.ndarray
    slot: np.ndarray = None
    compact: np.ndarray = None

    @property
    def n(self) -> int:
        return len(self.start)

    @property
    def length(self) -> np.ndarray:
        """(T,) frames each tracklet spans (bridged gaps included)."""
        return self.stop - self.start

    @property
    def count(self) -> np.ndarray:
        """(T,) points in each tracklet."""
        return np.diff(self.offsets)

    def head_fixed(self, R: np.ndarray, t: np.ndarray, pick: np.ndarray) -> np.ndarray:
        """(P', 3) head-fixed positions of the points ``pick`` ((P,) bool),
        given the head's pose per frame, ``R (F, 3, 3)`` and ``t (F, 3)``
        (see :func:`facemesh.core.numerics.to_head`): one small matrix
        product per frame, not per point."""
        return to_head(self.compact, R, t)[self.frame[pick], self.slot[pick]]

    def mean_head_fixed(self, R: np.ndarray, t: np.ndarray, pick: np.ndarray):
        """The tracklets with points in ``pick`` ((P,) bool), sorted, and the
        mean head-fixed position of those points in each, ``(G, 3)``."""
        tk = self.tracklet[pick]
        if not len(tk):
            return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        first = np.r_[True, tk[1:] != tk[:-1]]       # points are sorted by tracklet
        inv = np.cumsum(first) - 1
        n = int(inv[-1]) + 1
        return tk[first], group_sums(inv, self.head_fixed(R, t, pick), n) / np.bincount(inv, minlength=n)[:, None]


def _compact(points: np.ndarray):
    """Seen points first in every frame: (F, K, 3) and their columns (F, K), -1 = pad."""
    seen = ~np.isnan(points).any(2)
    K = int(seen.sum(1).max()) if points.size else 0
    order = np.argsort(~seen, axis=1, kind="stable")[:, :K]
    col = np.where(np.take_along_axis(seen, order, 1), order, -1)
    Q = np.take_along_axis(points, order[..., None], 1)
    Q[col < 0] = np.nan
    return Q, col


def link_tracklets(points: np.ndarray, *, gate: float = 0.012, ratio: float = 2.0, margin: float = 0.0015,
                   bridge: int = 10, compensate: bool = True, contact: float = 0.004, across: int = 20,
                   chunk: int | None = None) -> Tracklets:
    """Link points into tracklets by unambiguous mutual nearest neighbours.

    Parameters
    ----------
    points : (F, M, 3) float, NaN = not seen
        Column order carries no meaning.
    gate : float
        Largest frame-to-frame motion of a marker relative to the head,
        metres.
    ratio, margin : float
        A link ``a -> b`` needs every other candidate, forward and back, to be
        farther than ``ratio * d(a, b) + margin``.
    bridge : int
        Close gaps of up to this many frames between the end of one tracklet
        and the start of another, where that is unambiguous.
    compensate : bool
        Where fast motion broke links, take out the cloud's rigid motion
        between the frames and link again (ICP started from the neighbouring
        frames' motion), so a fast head shake (10 mm a frame and more) does
        not break every tracklet, while two markers that merge still end
        theirs.
    contact : float
        Where two points of a frame come within this distance, metres (about
        a marker's diameter: the eyelids in a blink; a reflection next to
        its marker is farther), cut both tracklets where the contact starts
        and where it ends: which marker left a contact is the labeller's
        question, not the linker's (0: never).
    across : int
        Link across runs of up to this many frames with no points at all
        (frames the system dropped), with the head's motion over the run
        taken out (rigid ICP of the frame before onto the frame after), where
        most points link unambiguously (0: never).  Every tracklet ends at
        such a run otherwise, and the labels after it would be found from a
        head pose carried stale over the whole rest of the take.
    chunk : int, optional
        Frames per vectorised block; default: about 16 million distances.

    Returns
    -------
    Tracklets

    Examples
    --------
    >>> t = np.linspace(0, 0.01, 20)[:, None]
    >>> a = np.hstack([t, np.zeros((20, 2))])             # two markers 5 cm apart
    >>> tr = link_tracklets(np.stack([a, a + [0.05, 0, 0]], axis=1))
    >>> tr.n, tr.length.tolist()
    (2, [20, 20])
    """
    F = points.shape[0]
    Q, col = _compact(points)
    K = Q.shape[1]
    if chunk is None:
        chunk = max(64, int(16e6 // max(K * K, 1)))
    nxt = np.full((F, K), -1, dtype=np.int64)
    if K and F > 1:
        for a in range(0, F - 1, chunk):
            b = min(a + chunk, F - 1)
            nxt[a:b] = _links(Q[a:b], Q[a + 1 : b + 1], gate=gate, ratio=ratio, margin=margin)
        if compensate and K >= 3:
            _relink_moving(Q, nxt, gate=gate, ratio=ratio, margin=margin, chunk=chunk)
    extra = _link_across(Q, nxt, max_gap=across, gate=gate, ratio=ratio, margin=margin) \
        if across > 0 and K >= 3 and F > 2 else None
    tr = _chain(nxt, Q, col, extra)
    if bridge > 0 and tr.n > 1:
        reach = min(gate, 0.3 * _spacing(Q))
        tr = _bridge(tr, max_gap=bridge, gate=gate, reach=reach, ratio=ratio, margin=margin)
    if contact > 0 and tr.n > 1:
        tr = _cut_contacts(tr, contact)
    return tr


def _cut_contacts(tr: Tracklets, distance: float, *, chunk: int = 4_000_000) -> Tracklets:
    """Cut tracklets where their points start and stop being within
    ``distance`` of another point of the same frame."""
    if not len(tr.frame):
        return tr
    Q = tr.compact
    F, K = Q.shape[:2]
    if K < 2:
        return tr
    close = np.zeros((F, K), bool)
    step = max(1, chunk // (K * K))
    for a in range(0, F, step):
        D = pairwise_sq(Q[a : a + step], Q[a : a + step], dtype=np.float32)
        D.reshape(len(D), K * K)[:, :: K + 1] = np.inf          # a point and itself
        close[a : a + step] = D.min(2) <= np.float32(distance * distance)   # NaN padding is never close
    near = close[tr.frame, tr.slot]
    cut = np.zeros(len(tr.frame), bool)
    cut[1:] = (near[1:] != near[:-1]) & (tr.tracklet[1:] == tr.tracklet[:-1])
    return split_tracklets(tr, cut) if cut.any() else tr


def _links(A: np.ndarray, B: np.ndarray, *, gate: float, ratio: float, margin: float) -> np.ndarray:
    """(f, K) index into ``B[f]`` of the unambiguous mutual nearest neighbour
    of each point of ``A[f]``, or -1."""
    f, K = A.shape[:2]
    D = pairwise_sq(A, B, dtype=np.float32)
    np.sqrt(D, out=D)
    j = D.argmin(2)                                            # forward nearest
    back = D.argmin(1)                                         # backward nearest
    rows = np.arange(f)[:, None]
    d1 = D[rows, np.arange(K)[None], j]
    mutual = np.take_along_axis(back, j, 1) == np.arange(K)[None]
    # second nearest, forward and back: the nearest with the nearest hidden
    D[rows, np.arange(K)[None], j] = np.inf
    d2r = D.min(2)
    D[rows, np.arange(K)[None], j] = d1
    D[rows, back, np.arange(K)[None]] = np.inf
    d2c = D.min(1)
    need = ratio * d1 + margin
    ok = mutual & (d1 < gate) & (d2r > need) & (np.take_along_axis(d2c, j, 1) > need)
    return np.where(ok, j, -1)


def _relink_moving(Q: np.ndarray, nxt: np.ndarray, *, gate: float, ratio: float, margin: float,
                   chunk: int) -> None:
    """Link again, with the cloud's rigid motion taken out, the frame pairs
    where fewer than 90 % of the points linked (fast head motion breaks
    links; slow frames keep theirs).  Changes ``nxt`` in place.

    The motion of each such pair is found by ICP started from the motion of
    the pairs before and after it (a head turns smoothly: at 350 degrees a
    second its motion per frame changes by a few millimetres), then from no
    motion; the start that links most points wins.  Pairs are done in time
    order, then in reverse, so the motion propagates through a fast shake.
    """
    n = (~np.isnan(Q[..., 0])).sum(1)
    linked = (nxt[:-1] >= 0).sum(1)
    broken = np.flatnonzero(linked < 0.9 * np.minimum(n[:-1], n[1:]))
    if not len(broken):
        return
    R, t, known = _pair_motion(Q, nxt)
    for order in (broken, broken[::-1]):
        for f in order:
            best = (nxt[f] >= 0).sum()
            for R0, t0 in _starts(Q, R, t, known, f):
                Rf, tf = _icp_pair(Q[f], Q[f + 1], R0, t0, gate=gate)
                moved = Q[f] @ Rf.T + tf
                links = _links(moved[None], Q[f + 1][None], gate=gate, ratio=ratio, margin=margin)[0]
                if (links >= 0).sum() > best:
                    best, nxt[f] = (links >= 0).sum(), links
                    R[f], t[f], known[f] = Rf, tf, True


def _starts(Q: np.ndarray, R: np.ndarray, t: np.ndarray, known: np.ndarray, f: int):
    """Starting motions for frame pair ``f``: the known motions of the pairs
    before and after it, the motion extrapolated from the two before (a face
    that speeds up as it slides out of view), the shift of the centroid, and
    no motion."""
    out = [(R[g], t[g]) for g in (f - 1, f + 1) if 0 <= g < len(known) and known[g]]
    if f >= 2 and known[f - 1] and known[f - 2]:
        dR = R[f - 1] @ R[f - 2].T
        out.append((dR @ R[f - 1], 2 * t[f - 1] - t[f - 2]))
    a, b = np.nanmean(Q[f], axis=0), np.nanmean(Q[f + 1], axis=0)
    if np.isfinite(a).all() and np.isfinite(b).all():
        out.append((np.eye(3), b - a))
    out.append((np.eye(3), np.zeros(3)))
    return out


def _link_across(Q: np.ndarray, nxt: np.ndarray, *, max_gap: int, gate: float, ratio: float,
                 margin: float, share: float = 0.8):
    """Links across runs of empty frames (dropped frames): ``(src, dst)``
    flat indices (``frame * K + slot``) from the last frame before each run
    of at most ``max_gap`` frames to the first frame after it, or ``None``.

    The head's motion over the run is found by rigid ICP of the frame before
    onto the frame after, started from no motion, from the shift of the
    centroid and from the motion of the frame pair before the run repeated
    over it; the start that links most points wins, and its links are kept
    only when at least ``share`` of the points of the smaller frame link
    unambiguously (mutual nearest neighbours passing the ratio test, as
    between neighbouring frames): a run across which the face changed too
    much stays a break.
    """
    F, K = nxt.shape
    n = (~np.isnan(Q[..., 0])).sum(1)
    empty = n == 0
    edges = np.flatnonzero(np.diff(empty.astype(np.int8)))
    starts, stops = edges[empty[edges + 1]] + 1, edges[~empty[edges + 1]] + 1
    after = np.searchsorted(stops, starts, side="right")
    runs = [(int(s) - 1, int(stops[i])) for s, i in zip(starts, after)
            if i < len(stops) and stops[i] - s <= max_gap and n[s - 1] >= 3 and n[stops[i]] >= 3]
    if not runs:
        return None
    R, t, known = _pair_motion(Q, nxt)
    src, dst = [], []
    for a, b in runs:
        tries = [(np.eye(3), np.zeros(3))]
        ca, cb = np.nanmean(Q[a], axis=0), np.nanmean(Q[b], axis=0)
        tries.append((np.eye(3), cb - ca))
        if a >= 1 and known[a - 1]:
            Rg, tg = np.eye(3), np.zeros(3)
            for _ in range(b - a):
                Rg, tg = R[a - 1] @ Rg, R[a - 1] @ tg + t[a - 1]
            tries.append((Rg, tg))
        best = None
        for R0, t0 in tries:
            Rf, tf = _icp_pair(Q[a], Q[b], R0, t0, gate=gate)
            links = _links((Q[a] @ Rf.T + tf)[None], Q[b][None], gate=gate, ratio=ratio, margin=margin)[0]
            if best is None or (links >= 0).sum() > (best >= 0).sum():
                best = links
        if (best >= 0).sum() < share * min(n[a], n[b]):
            continue
        k = np.flatnonzero(best >= 0)
        src.append(a * K + k)
        dst.append(b * K + best[k])
    if not src:
        return None
    return np.concatenate(src), np.concatenate(dst)


def _pair_motion(Q: np.ndarray, nxt: np.ndarray):
    """Rigid motion ``Q[f + 1] ~ R[f] Q[f] + t[f]`` of every frame pair from
    its links, and whether it is known (at least 3 links, 90 % of the points)."""
    F, K = nxt.shape
    f, k = np.nonzero(nxt[:-1] >= 0)
    src = np.full((F - 1, K, 3), np.nan)
    dst = np.full((F - 1, K, 3), np.nan)
    src[f, k] = Q[f, k]
    dst[f, k] = Q[f + 1, nxt[f, k]]
    w = (~np.isnan(src[..., 0])).astype(float)
    R, t, _ = similarity_fit_batch(src, dst, w, scale=False)
    n = (~np.isnan(Q[..., 0])).sum(1)
    known = (w.sum(1) >= 3) & (w.sum(1) >= 0.9 * np.minimum(n[:-1], n[1:]))
    return R, t, known


def _icp_pair(A: np.ndarray, B: np.ndarray, R: np.ndarray, t: np.ndarray, *, gate: float,
              iterations: int = 4):
    """Rigid ICP of one frame's points ``A (K, 3)`` onto the next ``B``,
    started at ``(R, t)``; mutual nearest neighbours within ``2 * gate``."""
    K = len(A)
    okA = ~np.isnan(A[:, 0])
    for _ in range(iterations):
        moved = A @ R.T + t
        D = pairwise_sq(moved, B)
        j = D.argmin(1)
        mutual = D.argmin(0)[j] == np.arange(K)
        d = np.sqrt(D[np.arange(K), j])
        w = mutual & okA & (d < 2 * gate)
        if w.sum() < 3:
            break
        Rn, tn, _ = similarity_fit_batch(A[w][None], B[j[w]][None], scale=False)
        R, t = Rn[0], tn[0]
    return R, t


def _chain(nxt: np.ndarray, Q: np.ndarray, col: np.ndarray, extra=None) -> Tracklets:
    """Tracklets from frame-to-frame links ``nxt (F, K)`` on compact points,
    and the links ``extra`` ((src, dst) flat indices ``frame * K + slot``)
    across dropped frames."""
    F, K = col.shape
    seen = col >= 0
    flat = np.arange(F * K).reshape(F, K)
    pred = np.full(F * K, -1, dtype=np.int64)
    has = nxt >= 0
    src = flat[has]
    dst = (flat + K)[has] - np.arange(K)[np.nonzero(has)[1]] + nxt[has]
    pred[dst] = src
    if extra is not None:
        pred[extra[1]] = extra[0]
    root = _roots(np.where(pred >= 0, pred, np.arange(F * K)))
    sflat = flat[seen]
    return _build(root[sflat], sflat // K, col.reshape(-1)[sflat], Q.reshape(-1, 3)[sflat],
                  sflat % max(K, 1), Q)


def _roots(parent: np.ndarray) -> np.ndarray:
    """Follow ``parent`` pointers to their roots (pointer jumping)."""
    root = parent
    while True:
        new = root[root]
        if np.array_equal(new, root):
            return root
        root = new


def _rival(group: np.ndarray, order_key: np.ndarray, d: np.ndarray) -> np.ndarray:
    """For each pair, the smallest ``d`` among the other pairs of its group
    whose ``order_key`` is not larger than its own (inf if none).

    Gap closing builds chains in time order, so for a tracklet end only the
    starts at or before a candidate's start compete with it, and for a start
    only the ends at or after a candidate's end.
    """
    out = np.full(len(d), np.inf)
    order = np.argsort(group, kind="stable")
    bounds = np.flatnonzero(np.r_[True, group[order][1:] != group[order][:-1], True])
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a < 2:
            continue
        idx = order[a:b]
        k, dd = order_key[idx], d[idx]
        same = (k[None, :] <= k[:, None]) & ~np.eye(len(idx), dtype=bool)
        out[idx] = np.where(same, dd[None, :], np.inf).min(1)
    return out


def _build(key, frames, column, position, slot, compact) -> Tracklets:
    """Tracklets from a per-point tracklet key (any integers)."""
    order = np.lexsort((frames, key))
    key, frames = key[order], frames[order]
    uniq, tid = np.unique(key, return_inverse=True)
    T = len(uniq)
    offsets = np.searchsorted(tid, np.arange(T + 1))
    return Tracklets(
        frame=frames,
        column=column[order],
        position=position[order],
        tracklet=tid,
        start=frames[offsets[:-1]] if T else np.zeros(0, np.int64),
        stop=frames[offsets[1:] - 1] + 1 if T else np.zeros(0, np.int64),
        offsets=offsets,
        slot=slot[order],
        compact=compact,
    )


def _spacing(Q: np.ndarray, *, sample: int = 64) -> float:
    """Median distance of a point from its nearest neighbour, over the frames
    with the most points: the marker spacing of the layout."""
    n = (~np.isnan(Q[..., 0])).sum(1)
    frames = np.argsort(-n, kind="stable")[:sample]
    frames = frames[n[frames] >= 2]
    if not len(frames):
        return np.inf
    D = pairwise_sq(Q[frames], Q[frames])
    K = Q.shape[1]
    D[:, np.arange(K), np.arange(K)] = np.inf
    nn = np.sqrt(D.min(2))
    return float(np.median(nn[np.isfinite(nn)]))


def _bridge(tr: Tracklets, *, max_gap: int, gate: float, reach: float, ratio: float, margin: float) -> Tracklets:
    """Close short gaps: join a tracklet's end to a later tracklet's start
    when the start lies, unambiguously, where the end was heading, and no
    farther from it than ``reach`` (a share of the marker spacing, so a
    neighbour that comes back while the marker is still hidden is not taken
    for it)."""
    last = tr.offsets[1:] - 1
    first = tr.offsets[:-1]
    pe = tr.position[last]
    prev = np.where(tr.length > 1, last - 1, last)
    vel = (pe - tr.position[prev]) / np.maximum(tr.frame[last] - tr.frame[prev], 1)[:, None]
    by_start = np.argsort(tr.start, kind="stable")
    starts_sorted = tr.start[by_start]
    pairs = []
    for t in range(tr.n):
        e = tr.stop[t] - 1
        lo, hi = np.searchsorted(starts_sorted, [e + 2, e + 2 + max_gap])
        if lo == hi:
            continue
        u = by_start[lo:hi]
        gap = tr.start[u] - e
        d = np.linalg.norm(tr.position[first[u]] - (pe[t] + vel[t] * gap[:, None]), axis=1)
        for uu, dd, gg in zip(u, d, gap):
            pairs.append((dd, t, uu, min(reach, 0.25 * gate * (1 + 0.3 * gg))))
    if not pairs:
        return tr
    arr = np.array(pairs)
    d, t, u, g = arr[:, 0], arr[:, 1].astype(int), arr[:, 2].astype(int), arr[:, 3]
    ok = d < g
    # unambiguous: no rival pair for the same end or start within ratio * d + margin
    need = ratio * d + margin
    s_u = tr.start[u].astype(float)
    e_t = (tr.stop[t] - 1).astype(float)
    rival = np.minimum(_rival(t, s_u, d), _rival(u, -e_t, d))
    keep = np.flatnonzero(ok & (rival > need))
    # one start per end and one end per start: an end that two overlapping
    # starts both passed (the nearer one later) joins neither
    keep = keep[(np.bincount(t[keep], minlength=tr.n)[t[keep]] == 1)
                & (np.bincount(u[keep], minlength=tr.n)[u[keep]] == 1)]
    if not len(keep):
        return tr
    parent = np.arange(tr.n)
    parent[u[keep]] = t[keep]
    root = _roots(parent)
    return _build(root[tr.tracklet], tr.frame, tr.column, tr.position, tr.slot, tr.compact)


def split_tracklets(tr: Tracklets, cut: np.ndarray) -> Tracklets:
    """New tracklets, starting a new one at every point where ``cut`` is True.

    Parameters
    ----------
    tr : Tracklets
    cut : (P,) bool
        Per tracklet point (in ``tr``'s order): start a new tracklet here.

    Returns
    -------
    Tracklets
        The same points; ids renumbered in order.
    """
    new_start = np.ones(len(tr.frame), bool)
    new_start[1:] = (tr.tracklet[1:] != tr.tracklet[:-1]) | cut[1:]
    tid = np.cumsum(new_start) - 1
    T = int(tid[-1]) + 1 if len(tid) else 0
    offsets = np.searchsorted(tid, np.arange(T + 1))
    return Tracklets(
        frame=tr.frame, column=tr.column, position=tr.position, tracklet=tid,
        start=tr.frame[offsets[:-1]], stop=tr.frame[offsets[1:] - 1] + 1, offsets=offsets,
        slot=tr.slot, compact=tr.compact,
    )
