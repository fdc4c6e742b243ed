"""Registration of a template to one frame of unlabelled points.

Layered pure functions on ``(n, 3)`` arrays, each usable on its own:

1. :func:`similarity_fit` - weighted Umeyama/Procrustes: rotation (det = +1,
   so sides are never mirrored), translation and uniform scale;
2. :func:`assign` - optimal assignment (``scipy.optimize.linear_sum_assignment``,
   rectangular) with a gate, so extra points and missing markers stay
   unassigned;
3. :func:`icp` - alternates 1 and 2;
4. :func:`register` - many starting rotations (any head orientation), a
   vectorised coarse ICP over all of them, then assignment-ICP and a
   regularised non-rigid refinement of the best few, so a first frame in a
   strong expression still labels right.  It returns a :class:`Registration`
   or raises :class:`~facemesh.errors.RegistrationError`; it never guesses;
5. :func:`register_frames` - :func:`register` on several frames, their coarse
   searches in one vectorised pass (the labeller's seed frames).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.transform import Rotation

from facemesh.core.numerics import rbf_kernel, rbf_offsets, robust_centres, row_norms, similarity_fit_batch
from facemesh.core.validation import as_points
from facemesh.errors import FacemeshError, RegistrationError
from facemesh.template import load_template

__all__ = [
    "Similarity",
    "similarity_fit",
    "assign",
    "icp",
    "IcpResult",
    "Registration",
    "register",
    "register_frames",
    "start_rotations",
]


@dataclass(frozen=True)
class Similarity:
    """``x -> scale * rotation @ x + translation``.

    Attributes
    ----------
    rotation : (3, 3) float
        Proper rotation, det = +1.
    translation : (3,) float
    scale : float
    """

    rotation: np.ndarray
    translation: np.ndarray
    scale: float = 1.0

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform ``(..., 3)`` points."""
        return self.scale * points @ self.rotation.T + self.translation

    def inverse_apply(self, points: np.ndarray) -> np.ndarray:
        """Map ``(..., 3)`` points back through the inverse transform."""
        return (points - self.translation) @ self.rotation / self.scale

    @classmethod
    def identity(cls) -> "Similarity":
        return cls(np.eye(3), np.zeros(3), 1.0)


def similarity_fit(source, target, weights=None, *, scale: bool = True) -> Similarity:
    """Weighted least-squares similarity ``target ~ s R source + t`` (Umeyama).

    Parameters
    ----------
    source, target : (N, 3) float
        Corresponding points; NaN rows are ignored.
    weights : (N,) float, optional
    scale : bool
        Fit a uniform scale.

    Returns
    -------
    Similarity
        With a proper rotation (det = +1): a mirror image is never fitted.
    """
    source = as_points(source, "source", ndim=2)
    target = as_points(target, "target", ndim=2)
    if source.shape != target.shape:
        raise FacemeshError(f"source and target must have the same shape; got {source.shape} and {target.shape}")
    w = None if weights is None else np.asarray(weights, float)[None]
    R, t, s = similarity_fit_batch(source[None], target[None], w, scale=scale)
    return Similarity(R[0], t[0], float(s[0]))


def _fit(source: np.ndarray, target: np.ndarray, weights=None) -> Similarity:
    """:func:`similarity_fit` of arrays already checked (the inner loops of ICP)."""
    w = None if weights is None else weights[None]
    R, t, s = similarity_fit_batch(source[None], target[None], w)
    return Similarity(R[0], t[0], float(s[0]))


def assign(predicted, points, *, gate: float) -> np.ndarray:
    """Optimal one-to-one assignment of predicted markers to points, gated.

    Parameters
    ----------
    predicted : (N, 3) float
        Where each marker is expected; NaN rows are never assigned.
    points : (K, 3) float, NaN = not seen
    gate : float
        Largest distance of an assignment, metres. A marker farther than this
        from every free point stays unassigned; so do extra points.

    Returns
    -------
    (N,) int
        Index into ``points`` for each marker, or -1.
    """
    N, K = len(predicted), len(points)
    out = np.full(N, -1, dtype=np.int64)
    if N == 0 or K == 0:
        return out
    d2 = row_norms(predicted[:, None, :] - points[None, :, :], squared=True)
    g2 = gate * gate
    d2 = np.where(np.isfinite(d2) & (d2 < g2), d2, 4 * g2)
    # one dummy column per marker at the gate cost: taking it means "unassigned"
    cost = np.concatenate([d2, np.full((N, N), g2)], axis=1)
    rows, cols = linear_sum_assignment(cost)
    ok = (cols < K) & (d2[rows, np.minimum(cols, K - 1)] < g2)
    out[rows[ok]] = cols[ok]
    return out


@dataclass(frozen=True)
class IcpResult:
    """Result of :func:`icp`.

    Attributes
    ----------
    transform : Similarity
    assignment : (N,) int, index into points or -1
    rms : float
        RMS distance of assigned pairs, metres.
    cost : float
        Sum over markers of min(d, gate)^2: lower is better.
    iterations : int
    """

    transform: Similarity
    assignment: np.ndarray
    rms: float
    cost: float
    iterations: int


def _pair_stats(fitted, points, assignment, gate):
    ok = assignment >= 0
    d = np.full(len(fitted), gate)
    if ok.any():
        d[ok] = row_norms(fitted[ok] - points[assignment[ok]])
    d = np.minimum(d, gate)
    rms = float(np.sqrt((d[ok] ** 2).mean())) if ok.any() else np.inf
    return d, rms, float((d**2).sum())


def icp(source, points, *, init: Similarity, gate: float, iterations: int = 20, weights=None) -> IcpResult:
    """Iterative closest point with optimal assignment and a similarity transform.

    Parameters
    ----------
    source : (N, 3) float
        Template positions.
    points : (K, 3) float, NaN = not seen
    init : Similarity
        Starting transform.
    gate : float
        Assignment gate, metres (see :func:`assign`).
    iterations : int
        Largest number of iterations; stops early when the assignment repeats.
    weights : (N,) float, optional
        Weights of markers in the transform fit.
    """
    source, points = np.asarray(source, float), np.asarray(points, float)
    T = init
    prev = None
    a = np.full(len(source), -1)
    for it in range(1, iterations + 1):
        a = assign(T.apply(source), points, gate=gate)
        if prev is not None and np.array_equal(a, prev):
            break
        prev = a
        ok = a >= 0
        if ok.sum() < 3:
            break
        w = np.ones(ok.sum()) if weights is None else np.asarray(weights, float)[ok]
        T = _fit(source[ok], points[a[ok]], w)
    _, rms, cost = _pair_stats(T.apply(source), points, a, gate)
    return IcpResult(T, a, rms, cost, it)


#: Default assignment gate, as a fraction of the template's RMS radius (about 17 mm).
GATE_FRACTION = 0.35
#: Largest credible RMS residual, as a fraction of the RMS radius (about 6 mm).
MAX_RMS_FRACTION = 0.12
#: Vectorised nearest-neighbour ICP iterations over all starting rotations.
COARSE_ITERATIONS = 12
#: Coarse solutions closer than this (degrees) count as one.
DISTINCT_DEGREES = 25
#: Non-rigid refinement rounds (half with the wide gate).
NONRIGID_ROUNDS = 8


def start_rotations() -> np.ndarray:
    """(120, 3, 3) starting rotations covering SO(3): the icosahedral group
    and a copy of it turned by a fixed rotation (largest gap about 22 deg)."""
    g = Rotation.create_group("I")
    turn = Rotation.from_rotvec([0.31, 0.47, 0.19])
    return np.concatenate([g.as_matrix(), (turn * g).as_matrix()])


@dataclass(frozen=True)
class Registration:
    """A template registered to one frame of points.

    Attributes
    ----------
    labels : list of str
        The template's labels.
    assignment : (N,) int
        For each label, the index of its point in the frame, or -1.
    transform : Similarity
        Template coordinates to capture coordinates.
    offsets : (N, 3) float
        Non-rigid offsets in template coordinates (zero when rigid).
    fitted : (N, 3) float
        ``transform.apply(template.neutral + offsets)``: the fitted face.
    residuals : (N,) float
        Distance of each assigned point from its fitted position, metres; NaN
        where unassigned.
    rms : float
        RMS of the residuals, metres.
    confidence : float
        In [0, 1]: the fraction of labels assigned, times how clearly the best
        fit beats the best fit with another assignment.
    ambiguity : float
        Cost of the best alternative assignment over the best cost's; near 1
        means two labellings fit about as well.
    """

    labels: list
    assignment: np.ndarray
    transform: Similarity
    offsets: np.ndarray
    fitted: np.ndarray
    residuals: np.ndarray
    rms: float
    confidence: float
    ambiguity: float

    @property
    def n_assigned(self) -> int:
        return int((self.assignment >= 0).sum())

    def point_labels(self, n_points: int) -> list:
        """Label of each of the frame's points, or ``None`` for unassigned ones."""
        out = [None] * n_points
        for k, j in enumerate(self.assignment):
            if j >= 0:
                out[j] = self.labels[k]
        return out


def register(
    template,
    points,
    *,
    gate: float | None = None,
    nonrigid: bool = True,
    min_fraction: float = 0.6,
    max_rms: float | None = None,
    n_refine: int = 4,
    max_refine: int = 12,
    near: np.ndarray | None = None,
    max_angle: float = 90.0,
) -> Registration:
    """Register a template to one frame of unlabelled points.

    Parameters
    ----------
    template : Template or str
        Template (or stock name / path).
    points : (K, 3) float, NaN = not seen
        One frame of points, in any order, with extra points (ghosts) and
        missing markers allowed, in any head orientation.
    gate : float, optional
        Assignment gate in metres; default 35 % of the template's RMS radius
        (about 17 mm for a face).
    nonrigid : bool
        Refine with regularised per-marker offsets, so a frame in a strong
        expression (mouth wide open) still registers.
    min_fraction : float
        Fewest labels that must be assigned, as a fraction of
        ``min(N, number of points)``.
    max_rms : float, optional
        Largest credible RMS residual, metres; default 12 % of the template's
        RMS radius (about 6 mm for a face).
    n_refine, max_refine : int
        The best ``n_refine`` distinct coarse solutions get the full
        refinement; up to ``max_refine`` when none of those assigns every
        label it could with a clear margin.
    near : (3, 3) float, optional
        A rotation (template to capture coordinates) the fit must stay within
        ``max_angle`` degrees of, e.g. the head's orientation just before it
        left the view: a head does not come back upside down, and a layout
        that looks alike turned half round (a ring of lip markers) then
        cannot be fitted that way.
    max_angle : float
        See ``near``.

    Returns
    -------
    Registration

    Raises
    ------
    RegistrationError
        When too few points are given or no fit is credible.
    """
    return next(register_frames(template, [points], gate=gate, nonrigid=nonrigid, min_fraction=min_fraction,
                                max_rms=max_rms, n_refine=n_refine, max_refine=max_refine, near=near,
                                max_angle=max_angle, raise_errors=True))


def register_frames(template, frames, *, gate: float | None = None, nonrigid: bool = True,
                    min_fraction: float = 0.6, max_rms: float | None = None, n_refine: int = 4,
                    max_refine: int = 12, near: np.ndarray | None = None, max_angle: float = 90.0,
                    raise_errors: bool = False):
    """Register a template on several frames: :func:`register` on each, with
    the coarse search of every frame vectorised together (one pass of array
    operations instead of one per frame).

    Parameters
    ----------
    template : Template or str
    frames : sequence of (K, 3) float
        The frames' points, as for :func:`register`.
    raise_errors : bool
        Raise a frame's :class:`~facemesh.errors.RegistrationError` rather
        than yield it.
    gate, nonrigid, min_fraction, max_rms, n_refine, max_refine, near, max_angle
        As for :func:`register`.

    Yields
    ------
    Registration or RegistrationError
        One per frame, in order; each frame's refinement runs only when its
        item is asked for, so a caller that stops early pays for the coarse
        search alone.

    Examples
    --------
    >>> from facemesh.template import load_template
    >>> tpl = load_template("face19")
    >>> regs = list(register_frames(tpl, [tpl.neutral, tpl.neutral[::-1] + 0.1]))
    >>> [int(r.n_assigned) for r in regs]
    [19, 19]
    """
    tpl = load_template(template)
    src = tpl.neutral - tpl.neutral.mean(0)
    N = len(src)
    radius = float(np.sqrt((src**2).sum(1).mean()))
    gate = GATE_FRACTION * radius if gate is None else float(gate)
    max_rms = MAX_RMS_FRACTION * radius if max_rms is None else float(max_rms)
    clouds, problems = [], []
    for points in frames:
        pts = as_points(points, "points", ndim=2)
        valid = np.flatnonzero(np.isfinite(pts).all(1))
        clouds.append((pts[valid], valid))
        K = len(valid)
        problems.append(None if K >= 4 else
                        f"need at least 4 points to register template {tpl.name!r}; got {K}")
    usable = [k for k, p in enumerate(problems) if p is None]
    starts = dict(zip(usable, _coarse(src, [clouds[k][0] for k in usable], radius=radius, gate=gate,
                                      max_starts=max_refine, near=near, max_angle=max_angle)))
    for k, (pts, valid) in enumerate(clouds):
        problem = problems[k]
        if problem is None:
            fits = _refine_starts(src, pts, starts[k], radius=radius, gate=gate, nonrigid=nonrigid,
                                  n_refine=n_refine)
            problem, result = _verdict(tpl, fits, pts, valid, gate=gate, max_rms=max_rms,
                                       min_fraction=min_fraction, near=near, max_angle=max_angle)
        if problem is None:
            yield result
        elif raise_errors:
            raise RegistrationError(problem)
        else:
            yield RegistrationError(problem)


def _verdict(tpl, fits: list, pts, valid, *, gate: float, max_rms: float, min_fraction: float, near,
             max_angle: float):
    """(problem, None) when no fit of a frame is credible, else (None, Registration)."""
    N, K = tpl.n_labels, len(pts)
    need = max(4, int(np.ceil(min_fraction * min(N, K))))
    if near is not None:
        fits = [f for f in fits if _angle(f.transform.rotation, near) <= max_angle]
    if not fits:
        return f"no credible fit of template {tpl.name!r} to {K} points", None
    best = fits[0]
    n_ok = int((best.assignment >= 0).sum())
    if n_ok < need or not best.rms <= max_rms:
        return (f"no credible fit of template {tpl.name!r}: best fit assigns {n_ok} of {N} labels "
                f"to {K} points with {best.rms * 1000:.1f} mm RMS (needs {need} within {max_rms * 1000:.1f} mm)"), None
    return None, _registration(tpl, best, fits, pts, valid, gate)


@dataclass(frozen=True)
class _Fit:
    """One refined start of :func:`register` (template centred at its centroid).

    Attributes
    ----------
    cost : float
        Sum over labels of min(d, gate)^2.
    rms : float
    transform : Similarity
    assignment : (N,) int
    offsets : (N, 3) float
    fitted : (N, 3) float
    """

    cost: float
    rms: float
    transform: Similarity
    assignment: np.ndarray
    offsets: np.ndarray
    fitted: np.ndarray


def _angle(R1: np.ndarray, R2: np.ndarray) -> float:
    """Angle between two rotations, degrees."""
    return float(np.degrees(np.arccos(np.clip((np.trace(R1 @ R2.T) - 1) / 2, -1.0, 1.0))))


def _coarse(src: np.ndarray, clouds: list, *, radius: float, gate: float, max_starts: int,
            near: np.ndarray | None = None, max_angle: float = 180.0) -> list:
    """All starting rotations at once (nearest-neighbour ICP with a wide gate,
    vectorised over the starts of every cloud of ``clouds``), then each
    cloud's best distinct solutions (rotations more than 25 degrees apart),
    best first, as lists of :class:`Similarity`; only starts within
    ``max_angle`` of ``near`` when it is given."""
    R0 = start_rotations()
    if near is not None:
        cos = (np.einsum("sij,ij->s", R0, near) - 1) / 2
        R0 = R0[cos >= np.cos(np.radians(max_angle))]
    S, C = len(R0), len(clouds)
    if not C:
        return []
    P = np.full((C, max(len(p) for p in clouds), 3), np.nan)   # the clouds, NaN-padded
    for k, p in enumerate(clouds):
        P[k, : len(p)] = p
    centre, spread = robust_centres(P)
    s0 = spread / radius
    cloud = np.repeat(np.arange(C), S)                        # every start's cloud
    R0 = np.tile(R0, (C, 1, 1))
    c0, s0 = centre[cloud], s0[cloud]
    R, t, s = R0.copy(), c0.copy(), s0.copy()
    coarse_gate = 2.0 * gate
    near_sq = _NearestSq(P, centre)
    # a start whose pairs and weights repeat has reached its fixed point (the
    # same fit again): only the others are iterated
    live = np.arange(S * C)
    last_j = last_w = None
    for _ in range(COARSE_ITERATIONS):
        fitted = _moved(src, R[live], t[live], s[live])
        d2 = near_sq(fitted, cloud[live])  # (S, N, K)
        j = d2.argmin(2)
        dmin = np.sqrt(np.take_along_axis(d2, j[..., None], 2)[..., 0])
        w = (dmin < coarse_gate).astype(float)
        if last_j is not None:
            moving = ~((j == last_j).all(1) & (w == last_w).all(1))
            live, j, w = live[moving], j[moving], w[moving]
            if not len(live):
                break
        R[live], t[live], s[live] = similarity_fit_batch(src, P[cloud[live, None], j], w)
        bad = live[w.sum(1) < 3]
        R[bad], t[bad], s[bad] = R0[bad], c0[bad], s0[bad]
        last_j, last_w = j, w
    d2 = near_sq(_moved(src, R, t, s), cloud)
    cost = np.minimum(d2.min(2), coarse_gate**2).sum(1)
    cost[~((s > 0.3 * s0) & (s < 3 * s0))] = np.inf  # an implausible size
    min_trace = 1 + 2 * np.cos(np.radians(DISTINCT_DEGREES))  # trace(Ri Rk^T) = 1 + 2 cos(angle)
    out = []
    for k in range(C):
        rows = np.arange(k * S, (k + 1) * S)
        order = rows[np.argsort(cost[rows])]
        order = order[np.isfinite(cost[order])]
        apart = np.einsum("aij,bij->ab", R[order], R[order]) < min_trace   # (a, b) more than 25 deg apart
        chosen = []
        for a in range(len(order)):
            if len(chosen) >= max_starts:
                break
            if apart[a, chosen].all():
                chosen.append(a)
        out.append([Similarity(R[i], t[i], float(s[i])) for i in order[chosen]])
    return out


def _moved(src: np.ndarray, R: np.ndarray, t: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``s R src + t`` for every batch: ``(B, N, 3)`` from ``src (N, 3)``,
    ``R (B, 3, 3)``, ``t (B, 3)`` and ``s (B,)``, by one matrix product."""
    B, N = len(R), len(src)
    rot = (R.reshape(B * 3, 3) @ src.T).reshape(B, 3, N)   # rot[b, :, n] = R[b] @ src[n]
    return s[:, None, None] * np.swapaxes(rot, 1, 2) + t[:, None]


class _NearestSq:
    """Squared distances from moved templates to the points of their own
    cloud, by one matrix product per cloud: ``|a|^2 + |b|^2 - 2 a.b`` in
    coordinates centred on each cloud (so it keeps its precision), NaN
    padding placed far away (never anyone's nearest)."""

    FAR = 1e3

    def __init__(self, P: np.ndarray, centre: np.ndarray):
        self.centre = centre
        Pc = P - centre[:, None]
        self.P = np.where(np.isnan(Pc), self.FAR, Pc)
        self.norm = row_norms(self.P, squared=True)

    def __call__(self, fitted: np.ndarray, cloud: np.ndarray) -> np.ndarray:
        """(B, N, K) for ``fitted (B, N, 3)``, batch ``b`` against cloud ``cloud[b]`` (sorted)."""
        B, N = fitted.shape[:2]
        out = np.empty((B, N, self.P.shape[1]))
        bounds = np.searchsorted(cloud, np.arange(len(self.P) + 1))
        for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
            if a == b:
                continue
            X = (fitted[a:b] - self.centre[k]).reshape(-1, 3)
            d2 = row_norms(X, squared=True)[:, None] + self.norm[k][None] - 2.0 * (X @ self.P[k].T)
            out[a:b] = np.maximum(d2, 0.0).reshape(b - a, N, -1)   # rounding leaves coincident points a hair below 0
        return out


def _refine_starts(src, pts, starts, *, radius: float, gate: float, nonrigid: bool, n_refine: int) -> list:
    """Assignment-ICP and non-rigid refinement of the starts, best first; stops
    after ``n_refine`` when the best assigns every label it could with a clear
    margin over the others."""
    fits = []
    full = min(len(src), len(pts))
    kernel = rbf_kernel(src, sigma=0.5 * radius) if nonrigid else None   # the same for every start
    for n_done, T in enumerate(starts):
        if n_done >= n_refine and fits:
            best = min(fits, key=lambda f: f.cost)
            rivals = [f.cost for f in fits if not np.array_equal(f.assignment, best.assignment)]
            if (best.assignment >= 0).sum() >= full and (not rivals or best.cost < 0.5 * min(rivals)):
                break
        fits.append(_refine_one(src, pts, T, radius=radius, gate=gate, nonrigid=nonrigid, kernel=kernel))
    return sorted(fits, key=lambda f: f.cost)


def _refine_one(src, pts, T: Similarity, *, radius: float, gate: float, nonrigid: bool,
                kernel: np.ndarray | None = None) -> _Fit:
    """A wide gate first, so a strongly deformed frame (mouth wide open) keeps
    its true pairs; the smooth offsets then absorb the expression and the
    gate closes to its final width (``kernel``: ``rbf_kernel(src)`` at half
    the radius, when already computed)."""
    wide = 2.0 * gate
    res = icp(src, pts, init=T, gate=wide, iterations=20)
    T, a = res.transform, res.assignment
    off = np.zeros_like(src)
    rounds = NONRIGID_ROUNDS if nonrigid else 0
    for r in range(rounds):
        ok = a >= 0
        if ok.sum() < 4:
            break
        T = _fit(src[ok] + off[ok], pts[a[ok]])
        local = T.inverse_apply(pts[np.maximum(a, 0)])
        off = rbf_offsets(src, np.where(ok[:, None], local - src, 0.0), ok, sigma=0.5 * radius, lam=0.3,
                          kernel=kernel)
        a_new = assign(T.apply(src + off), pts, gate=wide if r < rounds // 2 else gate)
        if r >= rounds // 2 and np.array_equal(a_new, a):
            break
        a = a_new
    if not nonrigid:
        a = assign(T.apply(src), pts, gate=gate)
    fitted = T.apply(src + off)
    _, rms, cost = _pair_stats(fitted, pts, a, gate)
    return _Fit(cost, rms, T, a, off, fitted)


def _registration(tpl, best: _Fit, fits: list, pts, valid, gate: float) -> "Registration":
    """The :class:`Registration` of the best fit, in the caller's indexing and
    the template's own (not centred) coordinates."""
    N = tpl.n_labels
    a = best.assignment
    others = [f.cost for f in fits[1:] if not np.array_equal(f.assignment, a)]
    ambiguity = float(best.cost / others[0]) if others and others[0] > 0 else 0.0
    resid = np.full(N, np.nan)
    ok = a >= 0
    resid[ok] = np.linalg.norm(best.fitted[ok] - pts[a[ok]], axis=1)
    T = best.transform
    shift = tpl.neutral.mean(0)
    T_full = Similarity(T.rotation, T.translation - T.scale * T.rotation @ shift, T.scale)
    n_ok = int(ok.sum())
    confidence = float(n_ok / N * np.clip(1 - ambiguity, 0, 1) ** 0.5 * np.clip(1 - best.rms / gate, 0, 1))
    return Registration(
        labels=list(tpl.labels),
        assignment=np.where(ok, valid[np.maximum(a, 0)], -1),
        transform=T_full,
        offsets=best.offsets,
        fitted=best.fitted,
        residuals=resid,
        rms=float(best.rms),
        confidence=confidence,
        ambiguity=ambiguity,
    )
