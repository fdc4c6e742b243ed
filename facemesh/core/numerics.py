"""Small numerics shared by the stages: similarity fits, distances, masks.

Functions on arrays, time first (``(F, N, 3)``), NaN = not seen.

References
----------
.. [1] S. Umeyama, "Least-squares estimation of transformation parameters
   between two point patterns", IEEE PAMI 13(4), 1991.
.. [2] W. Kabsch, "A solution for the best rotation to relate two sets of
   vectors", Acta Cryst. A32, 1976.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "similarity_fit_batch",
    "pairwise_sq",
    "seen_rows",
    "row_norms",
    "group_sums",
    "robust_centre",
    "robust_centres",
    "runs",
    "nearest_valid",
    "to_head",
    "from_head",
    "rbf_kernel",
    "rbf_offsets",
    "in_polygon",
    "vertex_normals",
]


def similarity_fit_batch(source, target, weights=None, *, scale: bool = True):
    """Batched weighted Umeyama fit of ``target ~ s R source + t``.

    Parameters
    ----------
    source : (B, N, 3) or (N, 3) float
    target : (B, N, 3) float
    weights : (B, N) float, optional
        Zero weight leaves a pair out. NaN pairs must have zero weight.
    scale : bool
        Fit a uniform scale (else 1).

    Returns
    -------
    R : (B, 3, 3) float, det = +1
    t : (B, 3) float
    s : (B,) float

    Notes
    -----
    The rotation is the orthogonal polar factor of the weighted
    cross-covariance, by Newton's iteration (:func:`_polar_rotation`), which
    costs a fifth of LAPACK's batched SVD; the SVD of [1]_ takes few
    batches, and those near a reflection or a rank loss.
    """
    target = np.asarray(target, float)
    source = np.asarray(source, float)
    B, N, _ = target.shape
    if B == 1 and (source.ndim == 2 or source.shape[0] == 1):
        return _umeyama_one(source.reshape(N, 3), target[0], weights, scale)
    if B < 64:  # few batches: LAPACK's SVD costs less than the iteration's overhead
        return _umeyama_svd(source, target, weights, scale)
    if source.ndim == 3 and source.shape[0] == 1:
        source = source[0]
    shared = source.ndim == 2  # one source for every batch
    ok_t = _finite_rows(target)
    ok_s = _finite_rows(source)
    w = np.ones((B, N)) if weights is None else np.asarray(weights, float)
    w = np.where(ok_s & ok_t, w, 0.0)
    src = np.where(ok_s[..., None], source, 0.0)
    dst = np.where(ok_t[..., None], target, 0.0)
    W = np.maximum(w.sum(1), 1e-300)
    wd = w[:, :, None] * dst
    mu_d = (w[:, None, :] @ dst)[:, 0] / W[:, None]
    if shared:  # centred on the source's own mean, so the moments keep their precision
        c = src[ok_s].mean(0) if ok_s.any() else np.zeros(3)
        A = src - c
        mu_a = (w @ A) / W[:, None]
        cov = (np.swapaxes(wd, 1, 2) @ A) / W[:, None, None] - mu_d[:, :, None] * mu_a[:, None, :]
        var = (w @ (A * A).sum(1)) / W - (mu_a * mu_a).sum(1) if scale else None
        mu_s = mu_a + c
    else:
        mu_s = (w[:, :, None] * src).sum(1) / W[:, None]
        A = src - mu_s[:, None]
        cov = np.swapaxes((dst - mu_d[:, None]) * w[:, :, None], 1, 2) @ A / W[:, None, None]
        var = (w * (A * A).sum(-1)).sum(1) / W if scale else None
    R, rest = _polar_rotation(cov)
    s = np.einsum("bij,bij->b", R, cov) / np.maximum(var, 1e-300) if scale else np.ones(B)
    t = mu_d - s[:, None] * np.einsum("bij,bj->bi", R, mu_s)
    if len(rest):  # near a reflection or a rank loss: the SVD, on the same terms as ever
        src_r = source if shared else source[rest]
        w_r = None if weights is None else np.broadcast_to(np.asarray(weights, float), (B, N))[rest]
        R[rest], t[rest], s[rest] = _umeyama_svd(src_r, target[rest], w_r, scale)
    return R, t, s


def _umeyama_svd(source, target, weights, scale: bool):
    """:func:`similarity_fit_batch` by the SVD of [1]_, batch by batch."""
    target = np.asarray(target, float)
    source = np.broadcast_to(np.asarray(source, float), target.shape)
    B, N, _ = target.shape
    w = np.ones((B, N)) if weights is None else np.asarray(weights, float)
    w = np.where(_finite_rows(source) & _finite_rows(target), w, 0.0)
    src = _zero_nan(source)
    dst = _zero_nan(target)
    W = np.maximum(w.sum(1), 1e-300)
    wc = w[:, :, None]
    mu_s = (wc * src).sum(1) / W[:, None]
    mu_d = (wc * dst).sum(1) / W[:, None]
    A = src - mu_s[:, None]
    Bm = dst - mu_d[:, None]
    cov = np.swapaxes(Bm * wc, 1, 2) @ A / W[:, None, None]
    U, S, Vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0] = 1.0
    D = np.ones((B, 3))
    D[:, 2] = d
    R = (U * D[:, None, :]) @ Vt
    if scale:
        var = (w * (A * A).sum(-1)).sum(1) / W
        s = (S * D).sum(1) / np.maximum(var, 1e-300)
    else:
        s = np.ones(B)
    t = mu_d - s[:, None] * (R @ mu_s[:, :, None])[:, :, 0]
    return R, t, s


def _umeyama_one(source, target, weights, scale: bool):
    """:func:`_umeyama_svd` of one batch, the same sums with fewer calls."""
    ok = _finite_rows(source) & _finite_rows(target)
    w = np.ones(len(target)) if weights is None else np.asarray(weights, float).reshape(-1)
    if ok.all():   # the usual case (ICP's pairs): no masking
        src, dst = source, target
    else:
        w = np.where(ok, w, 0.0)
        src, dst = _zero_nan(source), _zero_nan(target)
    W = max(w.sum(), 1e-300)
    mu_s = (w @ src) / W
    mu_d = (w @ dst) / W
    A = src - mu_s
    cov = ((dst - mu_d).T * w) @ A / W
    U, S, Vt = np.linalg.svd(cov)
    Q = U @ Vt   # orthogonal: its determinant is +-1, its sign by the rule of Sarrus
    d = np.sign(Q[0, 0] * (Q[1, 1] * Q[2, 2] - Q[1, 2] * Q[2, 1]) - Q[0, 1] * (Q[1, 0] * Q[2, 2] - Q[1, 2] * Q[2, 0])
                + Q[0, 2] * (Q[1, 0] * Q[2, 1] - Q[1, 1] * Q[2, 0])) or 1.0
    D = np.array([1.0, 1.0, d])
    R = (U * D) @ Vt
    s = (S * D).sum() / max((w @ (A * A).sum(-1)) / W, 1e-300) if scale else 1.0
    t = mu_d - s * (R @ mu_s)
    return R[None], t[None], np.array([s])


def _zero_nan(a: np.ndarray) -> np.ndarray:
    """``np.nan_to_num(a)`` at a fraction of its cost (infinities, which
    :func:`facemesh.core.validation.as_points` never lets through, stay)."""
    return np.where(np.isnan(a), 0.0, a)


def _finite_rows(a: np.ndarray) -> np.ndarray:
    """``isfinite(a).all(-1)`` for ``(..., 3)`` arrays, without the slow reduction."""
    return np.isfinite(a[..., 0]) & np.isfinite(a[..., 1]) & np.isfinite(a[..., 2])


def _polar_rotation(M: np.ndarray, *, iterations: int = 12):
    """Proper rotations ``R`` maximising ``trace(R^T M)`` of ``M (B, 3, 3)`` (Kabsch).

    Where ``det M > 0`` that is the orthogonal polar factor of ``M``, found by
    the scaled Newton iteration ``X <- (g X + X^-T / g) / 2`` (Higham), on the
    nine entries as ``(B,)`` arrays; the batches with ``det M <= 0`` (a
    reflection is nearest) or not converged are left to the caller.

    Returns
    -------
    R : (B, 3, 3) float
        Undefined at the batches ``rest``.
    rest : (r,) int
    """
    B = len(M)
    R = np.empty((B, 3, 3))
    X = M.reshape(B, 9).T.copy()                 # (9, B)
    scale = np.sqrt((X * X).sum(0))
    ok = np.isfinite(scale) & (scale > 0)
    X[:, ok] /= scale[ok]
    a, b, c, d, e, f, g, h, i = X
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    ok &= det > 1e-12                              # well away from a reflection or a rank loss
    idx = np.flatnonzero(ok)
    X = X[:, idx]
    out = np.empty_like(X)
    live = np.arange(len(idx))                    # the batches still iterated, as columns of ``out``
    ready = np.zeros(len(idx), bool)              # came within 1e-10: one more step, then final
    for _ in range(iterations):
        a, b, c, d, e, f, g, h, i = X
        C = np.array([e * i - f * h, f * g - d * i, d * h - e * g,
                      c * h - b * i, a * i - c * g, b * g - a * h,
                      b * f - c * e, c * d - a * f, a * e - b * d])   # cofactors: X^-T = C / det
        det = a * C[0] + b * C[1] + c * C[2]
        C /= det
        gam = np.sqrt(np.sqrt((C * C).sum(0) / (X * X).sum(0)))
        Xn = 0.5 * (gam * X + C / gam)
        step = np.abs(Xn - X).max(0)
        X = Xn
        if ready.any():   # quadratic convergence: one step after 1e-10 is at rounding
            out[:, live[ready]] = X[:, ready]
            X, step, live = X[:, ~ready], step[~ready], live[~ready]
        ready = step < 1e-10
        if not len(live):
            break
    out[:, live] = X
    done = np.ones(len(idx), bool)
    done[live[~ready]] = False
    R[idx] = out.T.reshape(-1, 3, 3)
    R[~ok] = np.eye(3)
    rest = np.sort(np.r_[np.flatnonzero(~ok), idx[~done]])
    return R, rest


def seen_rows(a: np.ndarray) -> np.ndarray:
    """``~np.isnan(a).any(-1)`` of ``(..., 3)`` points: where a point is seen,
    without numpy's slow reduction over a short axis (three strided tests
    cost a third of it).

    Examples
    --------
    >>> seen_rows(np.array([[0.0, 1.0, 2.0], [np.nan, 0.0, 0.0]]))
    array([ True, False])
    """
    return ~(np.isnan(a[..., 0]) | np.isnan(a[..., 1]) | np.isnan(a[..., 2]))


def row_norms(v: np.ndarray, *, squared: bool = False) -> np.ndarray:
    """Norms of ``(..., 3)`` vectors, as ``np.linalg.norm(v, axis=-1)`` (or
    their squares, ``(v ** 2).sum(-1)``): the same sums, without the slow
    reduction over a short axis.

    Examples
    --------
    >>> row_norms(np.array([[3.0, 4.0, 0.0]])), row_norms(np.array([[3.0, 4.0, 0.0]]), squared=True)
    (array([5.]), array([25.]))
    """
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    sq = x * x + y * y + z * z
    return sq if squared else np.sqrt(sq)


def group_sums(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """``(n, 3)`` sums of the ``(P, 3)`` ``values`` by group ``index (P,)``:
    ``np.add.at(zeros, index, values)``, the same sums in the same order, by
    ``np.bincount`` at a fraction of its cost.

    Examples
    --------
    >>> group_sums(np.array([1, 0, 1]), np.ones((3, 3)), 2)
    array([[1., 1., 1.],
           [2., 2., 2.]])
    """
    return np.stack([np.bincount(index, weights=values[:, k], minlength=n) for k in range(3)], axis=1)


def pairwise_sq(A: np.ndarray, B: np.ndarray, *, dtype=np.float64) -> np.ndarray:
    """Squared distances ``(..., n, m)`` between ``A (..., n, 3)`` and
    ``B (..., m, 3)`` by batched matrix products; inf where either is NaN.

    Each batch is centred on one of its own points of ``A`` first, so the
    expansion ``|a|^2 + |b|^2 - 2 a.b`` keeps its precision far from the
    origin (in float32, about 0.03 mm at zero distance for a face-sized
    cloud).

    Parameters
    ----------
    A : (..., n, 3) float
    B : (..., m, 3) float
        Leading axes broadcast.
    dtype : numpy dtype
        Of the computation and the result (float32 halves the memory traffic).

    Returns
    -------
    (..., n, m) ``dtype``

    Examples
    --------
    >>> pairwise_sq(np.zeros((1, 3)), np.array([[3.0, 4.0, 0.0], [np.nan, 0, 0]]))
    array([[25., inf]])
    """
    okA = ~np.isnan(A[..., 0] + A[..., 1] + A[..., 2])
    okB = ~np.isnan(B[..., 0] + B[..., 1] + B[..., 2])
    if A.ndim >= 3:
        first = np.argmax(okA, axis=-1)[..., None, None]
        c = np.take_along_axis(A, np.broadcast_to(first, first.shape[:-1] + (3,)), axis=-2)
        c = np.where(np.isnan(c), 0.0, c)
    else:
        valid = np.flatnonzero(okA.reshape(-1))
        c = A.reshape(-1, 3)[valid[len(valid) // 2]] if len(valid) else np.zeros(3)
    A0 = (A - c).astype(dtype, copy=False)
    A0[~np.broadcast_to(okA, A0.shape[:-1])] = 0.0
    B0 = (B - c).astype(dtype, copy=False)
    B0[~np.broadcast_to(okB, B0.shape[:-1])] = 0.0
    d2 = A0 @ np.swapaxes(B0, -1, -2)
    d2 *= -2.0
    d2 += np.einsum("...k,...k->...", A0, A0)[..., :, None]
    d2 += np.einsum("...k,...k->...", B0, B0)[..., None, :]
    np.maximum(d2, 0.0, out=d2)
    d2[~np.broadcast_to(okA, d2.shape[:-1])] = np.inf
    np.swapaxes(d2, -1, -2)[~np.broadcast_to(okB, d2.shape[:-2] + okB.shape[-1:])] = np.inf
    return d2


def robust_centre(pts: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and RMS spread of a point cloud, far outliers left out.

    Parameters
    ----------
    pts : (K, 3) float
        Finite points.

    Returns
    -------
    centre : (3,) float
        Mean of the points within 3 times the median distance of the median.
    spread : float
        Their RMS distance from that centre.

    Examples
    --------
    >>> c, s = robust_centre(np.array([[0.0, 0, 0], [2, 0, 0], [1, 0, 0], [50, 0, 0]]))
    >>> c.tolist(), round(s, 3)
    ([1.0, 0.0, 0.0], 0.816)
    >>> robust_centre(np.array([[0.0, 0], [2, 0], [1, 0], [50, 0]]))[0].tolist()   # 2-D too (layouts)
    [1.0, 0.0]
    """
    c, s = robust_centres(np.asarray(pts, float)[None])
    return c[0], float(s[0])


def robust_centres(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`robust_centre` of every cloud of ``P (S, K, D)`` (points of
    any dimension ``D``), NaN rows padding (each cloud at least one point):
    centres ``(S, D)``, spreads ``(S,)``."""
    ok = ~np.isnan(P[..., 0])
    c = np.nanmedian(P, axis=1)
    r = np.sqrt(((P - c[:, None]) ** 2).sum(-1))   # any dimension (2-D layouts too), so not row_norms
    keep = ok & (r <= 3 * np.nanmedian(np.where(ok, r, np.nan), axis=1)[:, None] + 1e-12)
    n = keep.sum(1)
    c = np.where(keep[..., None], P, 0.0).sum(1) / n[:, None]
    d2 = np.where(keep, ((P - c[:, None]) ** 2).sum(-1), 0.0)
    return c, np.sqrt(d2.sum(1) / n)


def runs(mask: np.ndarray):
    """Runs of True down the columns of ``mask``.

    Parameters
    ----------
    mask : (F, N) bool

    Returns
    -------
    column, start, stop : (G,) int
        Sorted by column, then start; a run is ``start:stop``.

    Examples
    --------
    >>> runs(np.array([[1], [1], [0], [1]], bool))
    (array([0, 0]), array([0, 3]), array([2, 4]))
    """
    F, N = mask.shape
    pad = np.zeros((1, N), np.int8)
    d = np.diff(np.concatenate([pad, mask.astype(np.int8), pad]), axis=0).T  # (N, F + 1)
    col, start = np.nonzero(d == 1)
    _, stop = np.nonzero(d == -1)
    return col, start, stop


def nearest_valid(valid: np.ndarray) -> np.ndarray:
    """For every frame, the nearest frame where ``valid`` is True (ties go later).

    Parameters
    ----------
    valid : (F,) or (F, N) bool
        At least one True; or, for ``(F, N)``, column by column, a column
        with no True giving every frame itself.

    Returns
    -------
    (F,) or (F, N) int

    Examples
    --------
    >>> nearest_valid(np.array([False, True, False, False, True]))
    array([1, 1, 1, 4, 4])
    >>> nearest_valid(np.array([[0, 0], [1, 0], [0, 0]], bool)).T
    array([[1, 1, 1],
           [0, 1, 2]])
    """
    if valid.ndim == 2:
        F = len(valid)
        frames = np.arange(F)[:, None]
        prev = np.maximum.accumulate(np.where(valid, frames, -1), axis=0)
        nxt = np.minimum.accumulate(np.where(valid, frames, F)[::-1], axis=0)[::-1]
        later = (nxt < F) & ((prev < 0) | (nxt - frames <= frames - prev))
        near = np.where(later, nxt, prev)
        return np.where(near < 0, frames, near)
    idx = np.flatnonzero(valid)
    frames = np.arange(len(valid))
    pos = np.searchsorted(idx, frames).clip(0, len(idx) - 1)
    prev = idx[(pos - 1).clip(0)]
    return np.where(np.abs(idx[pos] - frames) <= np.abs(prev - frames), idx[pos], prev)


def to_head(points, R, t):
    """Capture coordinates ``(F, N, 3)`` to head coordinates."""
    return (points - t[:, None, :]) @ R


def from_head(points, R, t):
    """Head coordinates ``(F, N, 3)`` to capture coordinates."""
    return points @ np.swapaxes(R, 1, 2) + t[:, None, :]


def rbf_kernel(a: np.ndarray, b: np.ndarray | None = None, *, sigma: float) -> np.ndarray:
    """Gaussian kernel ``exp(-|a_i - b_j|^2 / (2 sigma^2))`` of ``a (N, 3)``
    and ``b (M, 3)`` (default ``a``), ``(N, M)``.

    Examples
    --------
    >>> rbf_kernel(np.zeros((1, 3)), np.array([[0.0, 0, 0], [1.0, 0, 0]]), sigma=1.0).round(3)
    array([[1.   , 0.607]])
    """
    b = a if b is None else b
    return np.exp(-row_norms(a[:, None] - b[None], squared=True) / (2 * sigma**2))


def rbf_offsets(src: np.ndarray, residual: np.ndarray, ok: np.ndarray, *, sigma: float, lam: float,
                leave_one_out: bool = False, kernel: np.ndarray | None = None) -> np.ndarray:
    """Regularised Gaussian-RBF interpolation of residuals known at some points.

    Parameters
    ----------
    src : (N, 3) float
        Where the residuals live (e.g. a template's neutral shape).
    residual : (N, 3) float
        Known at the rows ``ok``.
    ok : (N,) bool
    sigma : float
        Kernel width, same unit as ``src``.
    lam : float
        Ridge strength (0 interpolates exactly).
    leave_one_out : bool
        At the ``ok`` rows, give each row's value as predicted from the other
        rows only (kernel ridge regression's closed-form leave-one-out), so a
        point can be checked against what its neighbours say.
    kernel : (N, N) float, optional
        ``rbf_kernel(src, sigma=sigma)``, for callers that solve on one
        ``src`` many times.

    Returns
    -------
    (N, 3) float
        The smooth offsets at every row; zero when fewer than 3 are known.

    Examples
    --------
    >>> X = np.eye(3) * 0.05
    >>> off = rbf_offsets(X, np.ones((3, 3)) * 0.01, np.ones(3, bool), sigma=0.05, lam=0.0)
    >>> bool(np.allclose(off, 0.01))
    True
    """
    out = np.zeros_like(src, dtype=float)
    if ok.sum() < 3:
        return out
    K = rbf_kernel(src, src[ok], sigma=sigma) if kernel is None else kernel[:, ok]
    Koo = K[ok]
    inv = np.linalg.inv(Koo + lam * np.eye(int(ok.sum())))
    alpha = inv @ residual[ok]
    out = K @ alpha
    if leave_one_out:
        H = Koo @ inv
        r = (residual[ok] - out[ok]) / np.maximum(1.0 - np.diag(H), 1e-9)[:, None]
        out[ok] = residual[ok] - r
    return out


def in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Whether 2-D points are inside a polygon, by the even-odd rule.

    Parameters
    ----------
    points : (K, 2) float
    polygon : (P, 2) float
        Its corners in order (closed implicitly).

    Returns
    -------
    (K,) bool

    Examples
    --------
    >>> square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    >>> in_polygon(np.array([[0.5, 0.5], [1.5, 0.5]]), square)
    array([ True, False])
    """
    x, y = points[:, 0:1], points[:, 1:2]
    x1, y1 = polygon[:, 0], polygon[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    crosses = (y1 > y) != (y2 > y)
    dy = np.where(y2 == y1, 1.0, y2 - y1)
    xint = x1 + (y - y1) * (x2 - x1) / dy
    return ((crosses & (x < xint)).sum(axis=1) % 2) == 1


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals of a triangle mesh.

    Parameters
    ----------
    vertices : (..., V, 3) float
        One pose, or several (e.g. a block of frames).
    triangles : (T, 3) int
        Outward (counter-clockwise) winding.

    Returns
    -------
    (..., V, 3) float
        The sum of each vertex's triangles' area vectors, normalised; +Z for
        a vertex on no triangle (or only degenerate ones).

    Examples
    --------
    >>> v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> vertex_normals(v, np.array([[0, 1, 2]])).tolist()
    [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    """
    v = np.asarray(vertices, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    V = v.shape[-2]
    n = np.cross(v[..., t[:, 1], :] - v[..., t[:, 0], :], v[..., t[:, 2], :] - v[..., t[:, 0], :])  # (..., T, 3)
    flat = n.reshape(-1, len(t), 3)
    out = np.zeros((len(flat), V, 3))
    for c in range(3):
        out[..., c] = np.stack([sum(np.bincount(t[:, k], weights=f[:, c], minlength=V) for k in range(3))
                                for f in flat])
    length = np.linalg.norm(out, axis=-1, keepdims=True)
    unit = np.divide(out, length, out=np.zeros_like(out), where=length > 0)
    unit[length[..., 0] <= 0] = (0.0, 0.0, 1.0)
    return unit.reshape(v.shape)
