"""Stress variants of captures, for the labelling tests.

Each function takes a capture's points ``(F, M, 3)`` and its ground truth
``(F, N)`` (the capture column of each label, or -1) and returns both
transformed, so the same scoring serves every variant.  They are built from
the package's synthetic generator's building blocks.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from facemesh.synthetic import occlusion_mask


def shuffle(points, truth, rng):
    """Points shuffled in every frame: column order carries no identity."""
    F, M, _ = points.shape
    perm = rng.permuted(np.tile(np.arange(M), (F, 1)), axis=1)  # new column j holds old perm[f, j]
    inv = np.argsort(perm, axis=1)
    out = np.take_along_axis(points, perm[..., None], 1)
    t = np.where(truth >= 0, np.take_along_axis(inv, np.maximum(truth, 0), 1), -1)
    return out, t


def rotate(points, truth, rng):
    """The whole take turned by an arbitrary rotation and moved."""
    R = Rotation.random(random_state=rng).as_matrix()
    c = np.nanmean(points.reshape(-1, 3), axis=0)
    out = (points - c) @ R.T + c + rng.uniform(-0.5, 0.5, 3)
    return out, truth.copy()


def start_mid_expression(points, truth, rng, *, neutral_frames=200):
    """Crop the take so it starts at its frame farthest from the median shape."""
    seen = (truth >= 0).all(1)
    F = len(points)
    X = np.full((F, truth.shape[1], 3), np.nan)
    f, n = np.nonzero(truth >= 0)
    X[f, n] = points[f, truth[f, n]]
    med = np.nanmedian(X, axis=0)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # frames with no marker seen
        dev = np.nanmax(np.linalg.norm(X - med, axis=2), axis=1)
    dev[~seen] = -1
    dev[-neutral_frames:] = -1
    f0 = int(np.argmax(dev))
    return points[f0:], truth[f0:]


def occlude(points, truth, rng, *, fraction=0.10, burst=(5, 300), max_at_once=4):
    """Occlusions covering ``fraction`` of the marker samples, in bursts."""
    F, N = truth.shape
    hide = occlusion_mask(F, N, fraction=fraction, burst=burst, max_at_once=max_at_once, rng=rng) & (truth >= 0)
    out = points.copy()
    f, n = np.nonzero(hide)
    out[f, truth[f, n]] = np.nan
    t = truth.copy()
    t[hide] = -1
    return out, t


def ghosts(points, truth, rng, *, near=3, far=2):
    """Near ghosts 6-15 mm from a marker, moving with it, in bursts while the
    marker is seen, and far static reflections that flicker."""
    F, N = truth.shape
    extra = []
    for _ in range(near):
        k = int(rng.integers(N))
        off = rng.normal(size=3)
        off *= rng.uniform(0.006, 0.015) / np.linalg.norm(off)
        g = np.full((F, 3), np.nan)
        for _ in range(max(1, F // 400)):
            L = int(rng.integers(20, 200))
            s = int(rng.integers(0, max(F - L, 1)))
            fr = np.arange(s, min(s + L, F))
            fr = fr[truth[fr, k] >= 0]
            g[fr] = points[fr, truth[fr, k]] + off
        extra.append(g)
    c = np.nanmean(points.reshape(-1, 3), axis=0)
    for _ in range(far):
        g = np.full((F, 3), np.nan)
        on = rng.random(F) < 0.4
        g[on] = c + rng.uniform(-0.5, 0.5, 3) + np.array([0, 0, 0.35])
        extra.append(g)
    out = np.concatenate([points, np.stack(extra, axis=1)], axis=1)
    return out, truth.copy()


def decimate_jitter(points, truth, rng, *, step=3, jitter=0.0003):
    """Every ``step``-th frame (90 Hz -> 30 Hz) with Gaussian jitter."""
    out = points[::step] + rng.normal(0, jitter, points[::step].shape)
    return out, truth[::step].copy()


VARIANTS = {
    "shuffled": shuffle,
    "rotated": rotate,
    "mid_expression": start_mid_expression,
    "occluded": occlude,
    "ghosts": ghosts,
    "decimated_30hz": decimate_jitter,
}
#: Frame rate divisor each variant applies.
RATE_DIVISOR = {"decimated_30hz": 3}


def f1_score(assignment, truth):
    """Precision, recall and F1 of an assignment ``(F, N)`` against the truth,
    as ``../shared/bench/score.py`` counts them."""
    obs = truth >= 0
    correct = int(((assignment == truth) & obs).sum())
    wrong = int(((assignment >= 0) & (assignment != truth)).sum())
    p = correct / max(correct + wrong, 1)
    r = correct / max(int(obs.sum()), 1)
    return {"precision": p, "recall": r, "f1": 2 * p * r / max(p + r, 1e-12), "wrong": wrong,
            "missed": int((obs & (assignment < 0)).sum())}
