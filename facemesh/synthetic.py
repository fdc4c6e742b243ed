"""Synthetic facial captures, for the demo, the tests and the benchmarks.

:func:`synthesize` animates a template: a subject-specific face (the template
scaled and perturbed by a few millimetres), expressions driven by smooth
activation curves, head motion, measurement noise, and optional occlusions and
ghost points.  The result is laid out like a Motive export: every contiguous
run of a marker is a trajectory fragment of its own column ``Unlabeled:N``, so
a returning marker comes back under a new column, as in real data.  The ground
truth comes with it in the layout of the shared ``labels/<take>.json`` files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from facemesh.capture import Capture
from facemesh.template import Template, load_template

__all__ = ["Synthetic", "synthesize", "expression_field", "EXPRESSIONS", "fragment", "occlusion_mask"]

#: Expressions :func:`synthesize` knows.
EXPRESSIONS = ("smile", "open", "brows", "pout", "frown", "puff_right", "puff_left")


@dataclass(eq=False)
class Synthetic:
    """A synthetic capture and its ground truth.

    Attributes
    ----------
    capture : Capture
        The unlabelled capture (columns are trajectory fragments and ghosts).
    truth : (F, N) int
        For every frame and template label, the capture column holding that
        marker, or -1 where it is not seen.
    positions : (F, N, 3) float
        Clean marker positions in every frame, occluded or not (metres).
    template : Template
        The template the capture was made from.
    neutral : (N, 3) float
        The synthetic subject's neutral face in template coordinates.
    """

    capture: Capture
    truth: np.ndarray
    positions: np.ndarray
    template: Template
    neutral: np.ndarray

    def truth_json(self) -> dict:
        """Ground truth in the layout of the shared ``labels/<take>.json``."""
        labels = list(self.template.labels)
        return {
            "take": self.capture.metadata.get("Take Name", "synthetic"),
            "labels": labels,
            "frames": int(self.capture.n_frames),
            "columns": {l: self.truth[:, k].tolist() for k, l in enumerate(labels)},
            "ignore": {l: [] for l in labels},
        }


def _role(label: str) -> tuple[str, float]:
    """(region, side) of a label: side +1 for the subject's right, -1 left, 0 centre."""
    side = 1.0 if label.startswith("R") else -1.0 if label.startswith("L") else 0.0
    base = label[1:] if label[:1] in "RLC" and label[1:2].isupper() else label
    return base, side


def expression_field(template: Template, expression: str) -> np.ndarray:
    """Displacement of every label at full activation of one expression.

    Parameters
    ----------
    template : Template
        Supplies the labels; displacements follow their anatomical roles
        (``LipUp``, ``CheekLow``, ``Brow``...).
    expression : str
        One of :data:`EXPRESSIONS`.

    Returns
    -------
    (N, 3) float
        Displacements in metres, template axes (+X = subject's right, +Y up,
        -Z forward). Mouth opening moves the lower lip about 20 mm.
    """
    if expression not in EXPRESSIONS:
        raise ValueError(f"expression must be one of {EXPRESSIONS}; got {expression!r}")
    mm = 1e-3
    out = np.zeros((template.n_labels, 3))
    for k, label in enumerate(template.labels):
        base, side = _role(label)
        d = np.zeros(3)
        if expression == "smile":
            if base in ("LipUp", "LipLow"):
                d = [7 * side, 4, 2] if side else [0, 1.5 if base == "LipUp" else 0.5, 1]
            elif base == "CheekUp":
                d = [2 * side, 5, -2]
            elif base == "CheekLow":
                d = [3 * side, 6, -1]
            elif base == "Eye":
                d = [0, 1.5, 0]
        elif expression == "open":
            if base == "LipLow":
                d = [-3 * side, -17, 0] if side else [0, -20, 0]
            elif base == "Chin":
                d = [0, -21, 3]
            elif base == "LipUp":
                d = [-3 * side, 1, 0] if side else [0, 2, 0]
            elif base == "CheekLow":
                d = [-1.5 * side, -7, 0]
        elif expression == "brows":
            if base in ("BrowIn", "BrowOut"):
                d = [0, 9, 0]
            elif base == "Brow":
                d = [0, 4, 0]
        elif expression == "frown":
            if base == "BrowIn":
                d = [-4 * side, -4, -1]
            elif base == "BrowOut":
                d = [-1 * side, -2, 0]
            elif base == "Brow":
                d = [0, -2, -1]
        elif expression == "pout":
            if base in ("LipUp", "LipLow"):
                d = [-4 * side, 0, -9] if side else [0, 0, -10]
            elif base == "Chin":
                d = [0, 2, -2]
        elif expression in ("puff_right", "puff_left"):
            s = 1.0 if expression == "puff_right" else -1.0
            if base in ("CheekLow", "CheekUp") and side == s:
                d = [7 * side, -1, -4] if base == "CheekLow" else [4 * side, 0, -2]
            elif base in ("LipUp", "LipLow") and side == s:
                d = [2 * side, 0, -1]
        out[k] = d
    return out * mm


def _activations(F: int, rate: float, names, rng) -> np.ndarray:
    """(F, E) smooth activation curves in [0, 1]: raised-cosine bumps."""
    t = np.arange(F) / rate
    A = np.zeros((F, len(names)))
    if F == 0:
        return A
    dur = F / rate
    n_events = max(1, int(dur / 2.5))
    for e in range(n_events):
        j = rng.integers(len(names))
        centre = rng.uniform(0.05, 0.95) * dur
        width = rng.uniform(0.6, 1.8)
        amp = rng.uniform(0.6, 1.0)
        x = np.clip((t - centre) / width, -1, 1)
        A[:, j] = np.maximum(A[:, j], amp * 0.5 * (1 + np.cos(np.pi * x)))
    return np.clip(A, 0, 1)


def occlusion_mask(F: int, N: int, *, fraction: float, burst=(5, 300), max_at_once: int = 4, rng) -> np.ndarray:
    """(F, N) bool, True = occluded: bursts covering about ``fraction`` of samples.

    Bursts last ``burst`` frames (inclusive range) and at most ``max_at_once``
    markers are hidden in any frame.
    """
    hidden = np.zeros((F, N), bool)
    target = fraction * F * N
    lo, hi = int(burst[0]), int(min(burst[1], max(F - 1, burst[0])))
    tries = 0
    while hidden.sum() < target and tries < 100000:
        tries += 1
        L = int(rng.integers(lo, hi + 1))
        s = int(rng.integers(0, max(F - L, 1)))
        k = int(rng.integers(N))
        block = hidden[s : s + L]
        if block[:, k].any():
            continue
        if (block.sum(1) >= max_at_once).any():
            continue
        hidden[s : s + L, k] = True
    return hidden


def fragment(tracks: np.ndarray, *, first_id: int = 100, rng=None) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Split tracks into Motive-like trajectory fragments.

    Parameters
    ----------
    tracks : (F, T, 3) float, NaN = not seen
        One column per physical point (markers, then ghosts).

    Returns
    -------
    points : (F, M, 3) float
        One column per contiguous run.
    owner : (M,) int
        The track each column came from.
    names : list of str
        ``Unlabeled:<id>`` names, ids increasing with start frame.
    """
    F, T, _ = tracks.shape
    seen = ~np.isnan(tracks).any(2)
    runs = []  # (start, end, track)
    for k in range(T):
        s = seen[:, k].astype(np.int8)
        edges = np.diff(np.concatenate([[0], s, [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        runs += [(a, b, k) for a, b in zip(starts, ends)]
    runs.sort()
    M = len(runs)
    points = np.full((F, M, 3), np.nan)
    owner = np.empty(M, dtype=int)
    for m, (a, b, k) in enumerate(runs):
        points[a:b, m] = tracks[a:b, k]
        owner[m] = k
    names = [f"Unlabeled:{first_id + m}" for m in range(M)]
    return points, owner, names


def synthesize(
    template="face19",
    *,
    frames: int = 900,
    rate: float = 90.0,
    seed: int = 0,
    expressions=("smile", "open", "brows", "pout", "frown"),
    start_expression: str | None = None,
    head_motion: float = 1.0,
    noise: float = 0.0002,
    subject_variation: float = 0.0015,
    occlusion: float = 0.0,
    far_ghosts: int = 0,
    origin=(-0.18, 0.26, 0.19),
) -> Synthetic:
    """Animate a template into a synthetic unlabelled capture.

    Parameters
    ----------
    template : str or Template
        Stock name, path or template.
    frames : int
        Number of frames F.
    rate : float
        Frame rate in Hz.
    seed : int
        Random seed; the same seed gives the same capture.
    expressions : sequence of str
        Expressions the face goes through (see :data:`EXPRESSIONS`).
    start_expression : str, optional
        Hold this expression at full strength over the first second, so the
        take starts mid-expression.
    head_motion : float
        Scale of head motion (1 = up to about 10 degrees and 20 mm).
    noise : float
        Standard deviation of measurement noise, metres.
    subject_variation : float
        Standard deviation of the subject's per-marker deviation from the
        template, metres, on top of a random overall scale of +-5 %.
    occlusion : float
        Fraction of marker samples hidden, in bursts of 5-300 frames with up
        to 4 markers at once.
    far_ghosts : int
        Number of reflections far from the face (static, flickering).
    origin : (3,) float
        Where the head sits in the capture volume, metres.

    Returns
    -------
    Synthetic
    """
    tpl = load_template(template)
    rng = np.random.default_rng(seed)
    F, N = int(frames), tpl.n_labels
    centre = tpl.neutral.mean(0)
    neutral = (tpl.neutral - centre) * rng.uniform(0.95, 1.05) + rng.normal(0, subject_variation, (N, 3))
    names = list(expressions)
    fields = np.stack([expression_field(tpl, e) for e in names]) if names else np.zeros((0, N, 3))
    A = _activations(F, rate, names, rng) if names else np.zeros((F, 0))
    if start_expression is not None:
        if start_expression not in names:
            names.append(start_expression)
            fields = np.concatenate([fields, expression_field(tpl, start_expression)[None]])
            A = np.concatenate([A, np.zeros((F, 1))], axis=1)
        j = names.index(start_expression)
        hold = min(F, int(rate))
        ramp = np.clip((np.arange(F) - hold) / max(rate * 0.8, 1), 0, 1)
        A[:, j] = np.maximum(A[:, j], 1 - 0.5 * (1 - np.cos(np.pi * ramp)))
    local = neutral[None] + np.einsum("fe,enk->fnk", A, fields)
    t = np.arange(F) / rate
    phase = rng.uniform(0, 2 * np.pi, 6)
    ang = head_motion * np.stack(
        [np.radians(a) * np.sin(2 * np.pi * w * t + p) for a, w, p in zip((8, 10, 5), (0.11, 0.07, 0.13), phase[:3])],
        axis=1,
    )
    shift = head_motion * np.stack(
        [0.015 * np.sin(2 * np.pi * w * t + p) for w, p in zip((0.05, 0.09, 0.06), phase[3:])], axis=1
    )
    R = Rotation.from_rotvec(ang).as_matrix() if F else np.zeros((0, 3, 3))
    world = np.einsum("fij,fnj->fni", R, local) + (np.asarray(origin) + shift)[:, None, :]
    positions = world.copy()
    observed = world + rng.normal(0, noise, world.shape)
    if occlusion > 0:
        observed[occlusion_mask(F, N, fraction=occlusion, rng=rng)] = np.nan
    tracks = [observed]
    if far_ghosts:
        g = np.full((F, far_ghosts, 3), np.nan)
        for k in range(far_ghosts):
            spot = np.asarray(origin) + rng.uniform(-0.4, 0.4, 3) + np.array([0, 0, 0.3])
            on = rng.random(F) < 0.3
            g[on, k] = spot
        tracks.append(g)
    allt = np.concatenate(tracks, axis=1)
    points, owner, cnames = fragment(allt, first_id=int(rng.integers(100, 900)))
    truth = np.full((F, N), -1, dtype=np.int64)
    seen = ~np.isnan(points).any(2)
    for m in np.flatnonzero(owner < N):
        truth[seen[:, m], owner[m]] = m
    meta = {
        "Format Version": "1.21",
        "Take Name": f"synthetic-{tpl.name}-{seed}",
        "Capture Frame Rate": f"{rate:.6f}",
        "Export Frame Rate": f"{rate:.6f}",
        "Total Frames in Take": str(F),
        "Total Exported Frames": str(F),
        "Rotation Type": "Quaternion",
        "Length Units": "Meters",
        "Coordinate Space": "Global",
    }
    cap = Capture(points, rate, names=cnames, metadata=meta, source=None)
    return Synthetic(capture=cap, truth=truth, positions=positions, template=tpl, neutral=neutral + centre)
