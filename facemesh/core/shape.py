"""Head pose and shape models shared by labelling and gap filling.

Functions on ``(F, N, 3)`` arrays (time first, NaN = not seen); bottom layer:
imports numpy and :mod:`facemesh.core.numerics` only.

* :func:`head_pose` - per-frame rigid head pose from near-rigid markers;
* :func:`rest_frame_index` - the one rule for a take's rest frame, used by
  every export, the views, the report and the driven dense mesh;
* :func:`quaternions` - rotation matrices as unit quaternions, signs
  continuous (glTF and USD node rotations, the live head pose);
* :class:`ShapeModel` - the take's own PCA shape model.
"""

from __future__ import annotations

import numpy as np

from facemesh.core.numerics import nearest_valid, runs, seen_rows, similarity_fit_batch

__all__ = ["head_pose", "rest_frame_index", "quaternions", "ShapeModel", "UNSPANNED", "UNSPANNED_RUN"]

#: A shape the model does not span: its seen markers lie, as an RMS, more than
#: this many times the measurement noise from the model's fit to them (a held
#: expression the fitted frames never showed leaves several markers 10 mm and
#: more off; the components the model drops leave a fraction of the noise).
UNSPANNED = 4.0
#: Consecutive frames a shape must be held, unspanned by the complete frames,
#: before the model refits on the near-complete ones too: an expression is held
#: for a fraction of a second, while a label on the wrong marker for a frame or
#: two, or a noise spike, is an outlier for the model to flag, not a shape to learn.
UNSPANNED_RUN = 10


def head_pose(points: np.ndarray, reference: np.ndarray, weights: np.ndarray, *, min_markers: int = 3):
    """Per-frame rigid head pose by weighted Kabsch, vectorised over frames.

    Parameters
    ----------
    points : (F, N, 3) float, NaN = not seen
        Labelled positions.
    reference : (N, 3) float
        The face in head coordinates.
    weights : (N,) float
        Near-rigid weight of each label.
    min_markers : int
        Frames with fewer weighted markers seen take the pose of the nearest
        frame that has enough.

    Returns
    -------
    R : (F, 3, 3) float
        Rotations, head to capture coordinates.
    t : (F, 3) float
    valid : (F,) bool
        Frames whose pose was measured rather than carried over.
    """
    F, N, _ = points.shape
    seen = ~np.isnan(points).any(2)
    w = np.where(seen, weights[None, :], 0.0)
    valid = ((w > 0).sum(1) >= min_markers)
    R = np.tile(np.eye(3), (F, 1, 1))
    t = np.zeros((F, 3))
    if valid.any():
        Rv, tv, _ = similarity_fit_batch(reference, points[valid], w[valid], scale=False)
        R[valid], t[valid] = Rv, tv
        if not valid.all():
            near = nearest_valid(valid)
            R[~valid], t[~valid] = R[near[~valid]], t[near[~valid]]
    return R, t, valid


def _inv3(A: np.ndarray) -> np.ndarray:
    """Inverses of ``(..., 3, 3)`` matrices by the adjugate (no LAPACK call per matrix)."""
    a, b, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
    d, e, f = A[..., 1, 0], A[..., 1, 1], A[..., 1, 2]
    g, h, i = A[..., 2, 0], A[..., 2, 1], A[..., 2, 2]
    co = np.stack([e * i - f * h, c * h - b * i, b * f - c * e,
                   f * g - d * i, a * i - c * g, c * d - a * f,
                   d * h - e * g, b * g - a * h, a * e - b * d], axis=-1).reshape(A.shape)
    det = a * co[..., 0, 0] + b * co[..., 1, 0] + c * co[..., 2, 0]
    return co / det[..., None, None]


def _patterns(seen: np.ndarray):
    """Unique rows of a boolean ``(F, N)`` mask, and each frame's row index."""
    F, N = seen.shape
    if N <= 62:
        code = seen.astype(np.int64) @ (np.int64(1) << np.arange(N, dtype=np.int64))
        _, first, inverse = np.unique(code, return_index=True, return_inverse=True)
        return seen[first], inverse.reshape(-1)
    keys, inverse = np.unique(seen, axis=0, return_inverse=True)
    return keys, inverse.reshape(-1)


def rest_frame_index(displacement: np.ndarray, measured: np.ndarray) -> int:
    """The rest frame of a take: the one rule of facemesh.

    Among the frames with every marker measured (when no frame has them all,
    among those with the most measured), the frame whose head-fixed shape is
    nearest the take's rest shape (each marker's median head-fixed
    position): the smallest RMS displacement over its measured markers.
    Exports take it as the base mesh (glTF, USD, the ``.obj`` beside a point
    cache, the reference of VTK strain), views and the report as their rest
    snapshot, :mod:`facemesh.drive` as the base of the driven mesh.

    Parameters
    ----------
    displacement : (F, N, 3) float
        Head-fixed displacement of every marker from the rest shape
        (:attr:`facemesh.strain.Strain.displacement`); NaN where unknown.
    measured : (F, N) bool
        Samples that are measurements (not filled, not missing).

    Returns
    -------
    int
        A frame index; the first candidate when no candidate has a measured
        displacement.

    Examples
    --------
    >>> d = np.zeros((4, 2, 3)); d[:, :, 0] = [[3, 3], [1, 1], [0, 0], [2, 2]]
    >>> m = np.ones((4, 2), bool); m[2, 1] = False   # frame 2 is nearest, but a marker is not measured
    >>> rest_frame_index(d, m)
    1
    """
    d = np.asarray(displacement, dtype=float)
    meas = np.asarray(measured, dtype=bool)
    if d.ndim != 3 or meas.shape != d.shape[:2]:
        raise ValueError(f"displacement (F, N, 3) and measured (F, N) must match; got {d.shape} and {meas.shape}")
    if not len(d):
        raise ValueError("a take with no frames has no rest frame")
    count = meas.sum(1)
    candidates = count == count.max()
    sq = np.where(meas, (np.nan_to_num(d, nan=np.inf) ** 2).sum(-1), 0.0)
    ok = np.where(meas, np.isfinite(sq), True).all(1)
    rms = np.sqrt(np.where(np.isfinite(sq), sq, 0.0).sum(1) / np.maximum(count, 1))
    rms = np.where(candidates & ok & (count > 0), rms, np.inf)
    return int(np.argmin(rms)) if np.isfinite(rms).any() else int(np.flatnonzero(candidates)[0])


def quaternions(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` of rotation matrices.

    The first has ``w >= 0`` (one sign for one rotation); each later one is
    on the side of the one before, so that interpolating between them
    (glTF's LINEAR slerp, USD's orient) takes the short way.

    Parameters
    ----------
    rotation : (3, 3) or (F, 3, 3) float

    Returns
    -------
    (4,) or (F, 4) float

    Notes
    -----
    Shepperd's method, vectorised: of the four ways to read a quaternion off
    the matrix, each row takes the one whose pivot (``1 + trace``, or ``1``
    plus one diagonal element less the others) is largest, so it never
    divides by a small number.  numpy only, like the rest of :mod:`facemesh.core`.

    References
    ----------
    .. [1] S. W. Shepperd, "Quaternion from rotation matrix", J. Guidance and
       Control 1 (3), 1978.

    Examples
    --------
    >>> quaternions(np.diag([-1.0, 1.0, -1.0])).round(6).tolist()   # half a turn about Y
    [0.0, 1.0, 0.0, 0.0]
    >>> q = quaternions(np.stack([np.eye(3), np.diag([-1.0, -1.0, 1.0])]))
    >>> q.round(6).tolist()
    [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 0.0]]
    """
    R = np.asarray(rotation, dtype=float)
    if R.shape == (3, 3):
        return _quaternion_of_one(R)
    R = R.reshape(-1, 3, 3)
    r = {(i, j): R[:, i, j] for i in range(3) for j in range(3)}
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    ways = np.stack([  # (4 ways, F, xyzw): each is the quaternion times 4 times its pivot component
        [r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1], 1 + tr],
        [1 + r[0, 0] - r[1, 1] - r[2, 2], r[0, 1] + r[1, 0], r[0, 2] + r[2, 0], r[2, 1] - r[1, 2]],
        [r[0, 1] + r[1, 0], 1 + r[1, 1] - r[0, 0] - r[2, 2], r[1, 2] + r[2, 1], r[0, 2] - r[2, 0]],
        [r[0, 2] + r[2, 0], r[1, 2] + r[2, 1], 1 + r[2, 2] - r[0, 0] - r[1, 1], r[1, 0] - r[0, 1]],
    ]).transpose(0, 2, 1)
    pick = np.argmax(np.stack([tr, r[0, 0], r[1, 1], r[2, 2]]), axis=0)
    q = ways[pick, np.arange(len(R))]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    if len(q):
        q[0] *= -1.0 if q[0, 3] < 0 else 1.0
        flip = np.logical_xor.accumulate(np.r_[False, np.einsum("fi,fi->f", q[1:], q[:-1]) < 0])
        q[flip] *= -1.0
    return q


def _quaternion_of_one(R: np.ndarray) -> np.ndarray:
    """:func:`quaternions` of one (3, 3) matrix, in Python floats: the same
    way picked and the same arithmetic, at a tenth of the batched form's cost
    (the live head pose, once a frame)."""
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    tr = a + e + i
    pivots = [tr, a, e, i]
    pick = pivots.index(max(pivots))  # the first largest, as np.argmax
    q = ([h - f, c - g, d - b, 1 + tr],
         [1 + a - e - i, b + d, c + g, h - f],
         [b + d, 1 + e - a - i, f + h, c - g],
         [c + g, f + h, 1 + i - a - e, d - b])[pick]
    n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) ** 0.5
    sign = -1.0 if q[3] < 0 else 1.0
    return np.array([sign * v / n for v in q])


class ShapeModel:
    """A PCA model of the face's shapes in one take (Gløersen & Federolf style).

    Fitted on head-fixed shapes; predicts missing markers from the seen ones
    by a Bayesian (ridge) fit of the components, and gives leave-one-label-out
    predictions of seen markers, so each marker can be checked against what
    the others say it should be.

    Parameters
    ----------
    shapes : (F, N, 3) float, NaN = not seen
        Head-fixed labelled positions.
    prior : (N, 3) float, optional
        Head-fixed position of labels never seen (e.g. the registered
        template); default the origin.
    max_components : int
    noise : float
        Measurement noise, metres (sets the ridge strength).

    Notes
    -----
    With enough complete frames (every label seen) the model is fitted on
    them alone.  They are not a fair sample when a shape is held only while
    some marker is hidden (the jaw open while a hand covers an eye): a model
    of them lacks that shape and predicts the markers that make it at rest,
    which for the jaw is one row of markers off.  So where near-complete
    frames (at most three labels hidden) hold a shape the model does not span
    (:meth:`unspanned`) for :data:`UNSPANNED_RUN` frames in a row, it is
    fitted again by EM over every near-complete frame.
    """

    def __init__(self, shapes: np.ndarray, *, prior: np.ndarray | None = None, max_components: int = 8,
                 noise: float = 5e-4, max_frames: int = 3000):
        F, N, _ = shapes.shape
        self.N = N
        seen = seen_rows(shapes)
        Y = shapes.reshape(F, 3 * N)
        count = seen.sum(0)
        mean = np.where(count[:, None] > 0, np.nansum(np.where(seen[..., None], shapes, 0.0), axis=0)
                        / np.maximum(count, 1)[:, None], np.nan)
        fallback = np.zeros((N, 3)) if prior is None else np.asarray(prior, float)
        mean = np.where(np.isnan(mean), fallback, mean).reshape(-1)
        complete = np.flatnonzero(seen.all(1))
        near = np.flatnonzero(seen.sum(1) >= max(3, N - 3))
        # enough complete shapes: fit on them alone; else EM over near-complete ones
        enough = len(complete) >= max(50, 5 * N)
        self._fit(Y, complete if enough else near, mean, max_components=max_components, noise=noise,
                  max_frames=max_frames)
        if enough and len(near) > len(complete):
            partial = np.setdiff1d(near, complete, assume_unique=True)
            off = np.zeros((F, 1), bool)
            off[partial, 0] = self.unspanned(shapes[partial], noise=noise)
            _, start, stop = runs(off)
            if len(start) and (stop - start).max() >= UNSPANNED_RUN:
                # a shape held only while some marker was hidden (the jaw open while a hand
                # covers an eye): the complete frames miss it, so every near-complete one counts
                self._fit(Y, near, mean, max_components=max_components, noise=noise, max_frames=max_frames)

    def _fit(self, Y: np.ndarray, rows: np.ndarray, mean: np.ndarray, *, max_components: int, noise: float,
             max_frames: int) -> None:
        """PCA of the shapes ``Y[rows]`` ``(F, 3N)``, by EM where some are not
        seen (starting from ``mean``); at most ``max_frames`` rows, evenly
        spread."""
        if len(rows) > max_frames:
            rows = rows[np.linspace(0, len(rows) - 1, max_frames).astype(int)]
        k = 0
        U = np.zeros((Y.shape[1], 0))
        var = np.zeros(0)
        if len(rows) >= 4:
            X = Y[rows].copy()
            miss = np.isnan(X)
            X[miss] = np.broadcast_to(mean, X.shape)[miss]
            for _ in range(4 if miss.any() else 1):
                mu = X.mean(0)
                _, S, Vt = np.linalg.svd(X - mu, full_matrices=False)
                ev = S**2 / len(X)
                frac = np.cumsum(ev) / max(ev.sum(), 1e-30)
                k = int(min(max_components, np.searchsorted(frac, 0.995) + 1, len(X) - 1))
                rec = mu + ((X - mu) @ Vt[:k].T) @ Vt[:k]
                if not miss.any():
                    break
                X[miss] = rec[miss]
            mean, U, var = mu, Vt[:k].T, ev[:k]
        self.mean = mean
        self.U = U
        self.prior = (noise**2) / np.maximum(var, 1e-30)

    def unspanned(self, shapes: np.ndarray, *, noise: float = 5e-4) -> np.ndarray:
        """Frames whose shape the model's components do not span.

        Parameters
        ----------
        shapes : (F, N, 3) float, NaN = not seen
            Head-fixed labelled positions.
        noise : float
            Measurement noise, metres.

        Returns
        -------
        (F,) bool
            The seen markers' RMS distance from the model's fit to them (all
            of them at once, not leaving one out) exceeds
            :data:`UNSPANNED` times ``noise``.

        Examples
        --------
        >>> rng = np.random.default_rng(0)
        >>> rest = rng.normal(size=(10, 3)) * 0.05
        >>> shapes = rest + rng.normal(size=(200, 10, 3)) * 1e-4
        >>> model = ShapeModel(shapes)
        >>> opened = shapes[:2].copy()
        >>> opened[1, 7:] -= [0.0, 0.015, 0.0]                 # three markers 15 mm down
        >>> model.unspanned(opened).tolist()
        [False, True]
        """
        seen = seen_rows(shapes)
        fit = self.predict(shapes, leave_one_out=False)
        r2 = np.where(seen, ((shapes - fit) ** 2).sum(2), 0.0).sum(1)
        rms = np.sqrt(r2 / np.maximum(seen.sum(1), 1))
        return seen.any(1) & (rms > UNSPANNED * noise)

    def predict(self, shapes: np.ndarray, *, leave_one_out: bool = True) -> np.ndarray:
        """Predicted head-fixed positions of every marker in every frame.

        Parameters
        ----------
        shapes : (F, N, 3) float, NaN = not seen
        leave_one_out : bool
            For seen markers, predict each from the other seen markers only.

        Returns
        -------
        (F, N, 3) float
            Predictions; frames with no seen marker get the mean shape.
        """
        F, N, _ = shapes.shape
        seen = seen_rows(shapes)
        mean = self.mean.reshape(N, 3)
        k = self.U.shape[1]
        if k == 0 or F == 0:
            return np.broadcast_to(mean, (F, N, 3)).copy()
        keys, inverse = _patterns(seen)
        Ub = self.U.reshape(N, 3, k)                                   # each label's rows of U
        G = np.swapaxes(Ub, 1, 2) @ Ub                                 # U_i^T U_i, (N, k, k)
        M = (keys.astype(float) @ G.reshape(N, k * k)).reshape(-1, k, k) + np.diag(self.prior)
        Minv = np.linalg.inv(M)                                        # (patterns, k, k)
        d = np.where(seen[..., None], shapes - mean, 0.0)              # (F, N, 3)
        b = d.reshape(F, 3 * N) @ self.U                               # (F, k)
        c = (Minv[inverse] @ b[:, :, None])[:, :, 0]                   # coefficients per frame
        pred = mean + (c @ self.U.T).reshape(F, N, 3)
        if not leave_one_out:
            return np.where(keys[inverse].any(1)[:, None, None], pred, mean)
        # leave-one-out: e_i / (I - H_ii), H_ii = U_i M^-1 U_i^T, without the full hat matrix:
        # every pattern's 3x3 diagonal blocks in one product, inverted in closed form
        W = np.einsum("nak,nbl->nabkl", Ub, Ub).reshape(N * 9, k * k)
        Hii = (Minv.reshape(-1, k * k) @ W.T).reshape(-1, N, 3, 3)
        inv = _inv3(np.eye(3) - Hii)
        e = d - (pred - mean)                                          # residuals of seen labels
        A = inv[inverse]                                               # (F, N, 3, 3)
        e_loo = A[..., 0] * e[..., None, 0] + A[..., 1] * e[..., None, 1] + A[..., 2] * e[..., None, 2]
        loo = np.where(seen[..., None], shapes - e_loo, pred)
        return np.where(keys.any(1)[inverse][:, None, None], loo, mean)
