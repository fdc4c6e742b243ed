"""How sure a labelling is, and whether its template fits the take at all.

A labelling is judged on what the whole take says, not on one frame:

* **seeds**: the template was registered independently on several frames;
  the share of them the final labelling agrees with;
* **rest shape**: the take's mean head-fixed shape, labelled, against the
  template's neutral shape (a similarity fit).  For each label, its own
  position's distance from the fitted template (``d_own``) against the
  distance to the nearest other marker's (``d_alt``): a labelling shifted by
  one marker along a row puts ``d_alt`` below ``d_own``;
* **alternatives**: when seeds disagreed, how much better the chosen
  labelling fitted than the next;
* **coverage**: labels never seen, and long-lived points no label took;
* **splits**: two labels seldom seen together whose rest positions lie much
  closer than the template's (one marker split between them in time, its
  neighbour's marker missing from the take: :func:`split_pairs`).

:func:`judge` turns these into a confidence in [0, 1] (``>= 0.5`` should be
right; below it the labelling is refused) and the reasons to refuse the
template, each one line.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from facemesh.core.numerics import rbf_offsets, similarity_fit_batch
from facemesh.label._hindsight import Refined
from facemesh.label._seeding import Seed, template_spacing
from facemesh.template import Template

__all__ = ["Verdict", "judge", "free_alternatives", "template_symmetries", "symmetry_gap", "take_cost", "rest_fit", "template_prediction", "template_misfit", "rest_search",
           "rest_cost", "free_tracklets", "tracklet_swaps", "misplaced_share", "split_pairs",
           "turned_frames", "seed_agrees"]

#: Below this confidence a labelling is refused (``--force`` labels anyway).
MIN_CONFIDENCE = 0.5
#: How a problem line that the labelling is unsure starts.
UNSURE = "the labelling is unsure"
#: Chi-square by which another label must fit a tracklet better for the
#: tracklet to count as misplaced (a likelihood ratio of e^4).
MISPLACED_GAIN = 8.0
#: Share of the labelled points in tracklets another label fits clearly better
#: at which the confidence reaches 0 (see :func:`misplaced_share`).
MAX_MISPLACED = 0.01
#: Chi-square at which a label fits no better than no marker at all (about
#: six typical misfits from where the template and the face's symmetry put it).
NULL_COST = 36.0
#: A label whose labelling is this much more likely (log-likelihood ratio)
#: than its best alternative is sure (see :meth:`RestModel.margins`).
MARGIN_SURE = 4.0
#: Margin at which a label's confidence is 0 (the confidence is linear from
#: here to :data:`MARGIN_SURE`, so 0.5 at 2.5).  Over the stress sweeps
#: (real and synthetic, 560 labellings), 5 of the 7 with a smallest margin
#: of 2-2.5 were wrong (an absent Nose holding CLipUp's marker while an
#: extra marker took CLipUp), against 0 of the 33 above 2.5.
MARGIN_NONE = 1.0
#: Whole-window cost (:func:`take_cost`) by which the seeds' best labelling
#: must beat the next for the choice between them to be sure; at half of it
#: the confidence is 0.5.  Seeds that settled a real disagreement (a seed
#: frame in a strong expression) differ by 0.15 and more; a layout that looks
#: the same turned over (a ring of lip markers) by 0.001-0.002.
ALT_GAP_SURE = 0.05
#: Share of the labelled points on which two whole-take labellings must
#: differ for a near tie between them to make the labelling unsure (a layout
#: turned over differs on nearly all; a disputed label or two on a few %).
ALT_SHARE = 0.2
#: Rms misfit, in marker spacings, within which a turned template counts as
#: looking like itself (:func:`template_symmetries`).
SYMMETRY_TOLERANCE = 0.25
#: Chi-square by which the labelling must fit the take's rest shape better
#: than a turned relabelling for the confidence to reach 1 (at half of it,
#: 0.5): see :func:`symmetry_gap`.
SYMMETRY_GAP_SURE = 16.0
#: A frame has lost the face when this share of the labels (and at least 3)
#: is missing while as many more of its points as usual carry no label
#: (:func:`lost_frames`).
LOST_LABELS = 0.3
#: Share of the take's frames that may have lost the face before the
#: labelling is unsure (``LOST_CONFIDENCE``).
MAX_LOST = 0.02
LOST_CONFIDENCE = 0.3
#: Two labels whose rest positions are closer than this share of the
#: template's distance between them (fitted to the take), and whose
#: tracklets are seen together in less than :data:`SPLIT_TOGETHER` of the
#: frames the rarer one holds, may be one marker split between them in time
#: (:func:`split_pairs`).  On the stress takes made from the real captures
#: and the synthetic layouts (256 labellings), correct labellings' pairs
#: closer than 0.9 of the template's distance were seen together in 0.6 of
#: those frames or more (0.89 or more below 0.7 of it); a marker split
#: between RLipLow and CLipLow (and a ghost beside it), in 0.29.
SPLIT_CLOSE = 0.6
SPLIT_TOGETHER = 0.5
#: Highest confidence of a labelling that at most one in four seed frames
#: agrees with (on the stress takes made from the real captures, such
#: labellings were wrong in 9 of 10 cases; with two of five agreeing, most
#: were right).
MINORITY_CONFIDENCE = 0.4
#: Head pose turned further than this from the seed frames' (degrees): a
#: face the cameras see whole is not turned so far from where it faced
#: them, but one labelled the wrong way round (mirrored: left labels on the
#: right markers) is, half a turn (:func:`turned_frames`).
TURNED_ANGLE = 120.0
#: Share of the measured frames turned that far before the labelling is
#: unsure (``TURNED_CONFIDENCE``).  On the stress takes made from the real
#: captures and the synthetic layouts (640 labellings, and 405 more turning
#: away, leaving the view or with dropped frames), correct labellings had at
#: most 0.001 (the frames where the face slides in or out, posed from a few
#: markers); a stretch labelled mirrored after the face came back, 0.25-0.40.
MAX_TURNED = 0.02
TURNED_CONFIDENCE = 0.3


@dataclass(frozen=True)
class Verdict:
    """The judgement of a labelling.

    Attributes
    ----------
    confidence : float
        In [0, 1]; at least :data:`MIN_CONFIDENCE` when nothing argues against
        the labelling.
    label_confidence : (N,) float
        Per label, from its rest-shape margin.
    label_margin : (N,) float
        Per label, the log-likelihood ratio of its labelling over the best
        alternative (:meth:`RestModel.margins`).
    seeds_agreeing, seeds : int
        Seed registrations the labelling agrees with, of those made.
    rest_residual : (N,) float
        Distance of each label's rest position from the fitted template, m.
    spacing : float
        The template's median nearest-neighbour distance at the take's
        scale, m.
    never_seen : list of str
    extra_points : float
        Long-lived unlabelled points on the face, per frame, typically.
    misplaced : float
        Share of the labelled points in tracklets another label fits clearly
        better (:func:`misplaced_share`).
    problems : list of str
        Reasons to refuse the template (empty when it fits).
    warnings : list of str
    """

    confidence: float
    label_confidence: np.ndarray
    label_margin: np.ndarray
    seeds_agreeing: int
    seeds: int
    rest_residual: np.ndarray
    spacing: float
    never_seen: list = field(default_factory=list)
    extra_points: float = 0.0
    misplaced: float = 0.0
    problems: list = field(default_factory=list)
    warnings: list = field(default_factory=list)

    def refusal(self) -> str:
        """One line: why the template was refused, and what to do."""
        return ("; ".join(self.problems) + "; create a template for this layout with "
                "'facemesh template create LABELLED_TAKE -o T.json', or pass --force to label anyway")


def rest_fit(reference: np.ndarray, tpl: Template):
    """Similarity fit of the template's neutral shape to a rest shape.

    Returns
    -------
    fitted : (N, 3) float
        The template, fitted.
    residual : (N,) float
        Per label, NaN where the rest shape has no position.
    scale : float
    """
    ok = np.isfinite(reference).all(1)
    R, t, s = similarity_fit_batch(tpl.neutral[None], reference[None], ok[None].astype(float))
    fitted = s[0] * tpl.neutral @ R[0].T + t[0]
    res = np.where(ok, np.linalg.norm(fitted - np.nan_to_num(reference), axis=1), np.nan)
    return fitted, res, float(s[0])


def template_prediction(reference: np.ndarray, tpl: Template, ok: np.ndarray) -> np.ndarray:
    """Where the template, warped to the take, puts each label, judged from
    the other labels only.

    A similarity fit of the template's neutral shape to the rest shape (the
    rows ``ok``), then a smooth Gaussian-RBF warp of its residuals (as the
    registration's), left out one label at a time: so a stock template's
    systematic misfit (a wider face, eyes set deeper) is taken out, and each
    label is predicted by its neighbours rather than by itself.

    Returns
    -------
    (N, 3) float
        In the rest shape's coordinates; rows not ``ok`` are predicted too.
    """
    X = tpl.neutral - tpl.neutral.mean(0)
    R, t, s = similarity_fit_batch(X[None], np.where(ok[:, None], reference, np.nan)[None], ok[None].astype(float))
    R, t, s = R[0], t[0], float(s[0])
    local = (np.nan_to_num(reference) - t) @ R / s
    radius = float(np.sqrt((X**2).sum(1).mean()))
    off = rbf_offsets(X, np.where(ok[:, None], local - X, 0.0), ok, sigma=0.5 * radius, lam=0.3,
                      leave_one_out=True)
    return s * (X + off) @ R.T + t


def template_misfit(reference: np.ndarray, tpl: Template, ok: np.ndarray) -> float:
    """Mean squared distance of the seen labels' rest positions from where
    their neighbours put them (:func:`template_prediction`), metres squared;
    labels never seen count as 1.5 marker spacings."""
    P = template_prediction(reference, tpl, ok)
    cap = (1.5 * template_spacing(tpl)) ** 2
    d2 = np.where(ok, ((P - np.nan_to_num(reference)) ** 2).sum(1), cap)
    return float(np.minimum(d2, cap).mean())


def take_cost(res: Refined, tpl: Template) -> float:
    """Whole-window cost of a labelling, lower is better: the rest shape's
    misfit to the template (in marker spacings, clipped) plus the share of
    the points that could carry a label but carry none."""
    _, r, scale = rest_fit(res.rest, tpl)
    spacing = template_spacing(tpl) * scale
    rest = float(np.nanmean(np.minimum(r / spacing, 1.5) ** 2)) if np.isfinite(r).any() else 2.25
    tr = res.tracklets
    lab = res.tlabel[tr.tracklet]
    n = np.bincount(tr.frame, minlength=len(tr.compact))
    possible = np.minimum(n, tpl.n_labels).sum()
    return rest + (1.0 - (lab >= 0).sum() / max(possible, 1))


def _free_positions(res: Refined, min_length: int, min_total: int, radius: float) -> np.ndarray:
    """(G, 3) head-fixed mean positions of the long-lived unlabelled points.

    A marker lost and found again (occlusions, dropped frames, an id
    reused) is several unlabelled tracklets, each short, at one place on the
    face.  The tracklets of at least ``min_length`` frames are grouped,
    longest first, with the group whose mean is nearest (within ``radius``)
    and that has none of their frames.  A group counts as one point, at its
    frame-weighted mean position, when its one tracklet spans ``min_total``
    frames, or its several span twice that: half the take, for a quarter
    (ghosts in bursts near a marker, each while the marker is seen, add up to
    about a quarter of the frames; a marker lost and found, to most of them).
    """
    ids, pos = free_tracklets(res, min_length)
    tr = res.tracklets
    groups = []                                   # [weighted sum, frames, [(start, stop)]]
    for i in np.argsort(-tr.length[ids], kind="stable"):
        t, n = int(ids[i]), float(tr.length[ids[i]])
        fits = [(np.linalg.norm(g[0] / g[1] - pos[i]), g) for g in groups
                if all(tr.stop[t] <= a or tr.start[t] >= b for a, b in g[2])]
        near = [x for x in fits if x[0] < radius]
        if near:
            g = min(near, key=lambda x: x[0])[1]
            g[0], g[1] = g[0] + n * pos[i], g[1] + n
            g[2].append((int(tr.start[t]), int(tr.stop[t])))
        else:
            groups.append([n * pos[i], n, [(int(tr.start[t]), int(tr.stop[t]))]])
    keep = [g[0] / g[1] for g in groups if g[1] >= min_total * (1 if len(g[2]) == 1 else 2)]
    return np.array(keep).reshape(-1, 3)


def free_tracklets(res: Refined, min_length: int):
    """The unlabelled tracklets at least ``min_length`` frames long, and their
    head-fixed mean positions ``(G, 3)``."""
    tr = res.tracklets
    lab = res.tlabel[tr.tracklet]
    long_free = (res.tlabel < 0) & (tr.length >= min_length)
    pick = long_free[tr.tracklet] & (lab < 0)
    if not pick.any():
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    return tr.mean_head_fixed(res.rotation, res.translation, pick)


class RestModel:
    """Where each label's marker should be on the take's rest shape, from two
    kinds of evidence that do not come from the label itself:

    * the template, warped to the take, with the label left out
      (:func:`template_prediction`);
    * the face's mirror symmetry: the mirror image of the label's partner
      (``symmetry`` pairs), or the mirror plane itself for a label on the
      midline.  A subject's face is symmetric to a few millimetres, however
      far a stock template is from it.

    :meth:`cost` of a candidate position is the sum of its squared distances
    from both, each over the typical squared misfit of the labels (so it is
    a chi-square: half its difference between two candidates is their
    log-likelihood ratio).

    Parameters
    ----------
    reference : (N, 3) float
        The rest shape (head coordinates).
    tpl : Template
    ok : (N,) bool
        Labels whose rest position is measured.
    """

    def __init__(self, reference: np.ndarray, tpl: Template, ok: np.ndarray):
        self.reference = np.where(ok[:, None], reference, np.nan)
        self.ok = ok
        self.predicted = template_prediction(reference, tpl, ok)
        own = np.linalg.norm(self.predicted - self.reference, axis=1)
        self.sigma_t2 = float(np.nanmedian(np.where(ok, own, np.nan)) ** 2) + 1e-6 if ok.any() else 1e-6
        self.partner, self.midline = _mirror_roles(tpl)
        self.plane = _mirror_plane(self.reference, self.partner, self.midline)
        m = self._mirror_sq(np.arange(len(ok)), self.reference)
        self.sigma_m2 = float(np.nanmedian(m[np.isfinite(m)])) + 1e-6 if np.isfinite(m).any() else np.inf

    def _mirror_sq(self, labels: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Squared distance of positions ``X`` from where symmetry puts each
        of ``labels``; NaN where symmetry says nothing."""
        out = np.full(len(labels), np.nan)
        if self.plane is None:
            return out
        n, d = self.plane
        partner = self.partner[labels]
        paired = (partner >= 0) & self.ok[np.maximum(partner, 0)]
        mirrored = _reflect(self.reference[np.maximum(partner, 0)], n, d)
        out[paired] = ((X[paired] - mirrored[paired]) ** 2).sum(1)
        mid = self.midline[labels]
        out[mid] = (X[mid] @ n - d) ** 2
        return out

    def cost(self, labels: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Chi-square of positions ``X (K, 3)`` for ``labels (K,)`` (inf for
        an infinite position)."""
        with np.errstate(invalid="ignore"):
            c = ((X - self.predicted[labels]) ** 2).sum(1) / self.sigma_t2
            m = self._mirror_sq(labels, X)
            out = c + np.where(np.isfinite(m), m / self.sigma_m2, 0.0)
        return np.where(np.isnan(out), np.inf, out)

    def pair_moves(self, pos: np.ndarray, free: np.ndarray, *, k: int = 3):
        """Joint moves of mirror pairs to free positions: a pair that both
        took the wrong markers is held in place by symmetry alone, so one
        label at a time cannot leave.

        Parameters
        ----------
        pos : (P, 3) float
            Candidate positions.
        free : (P,) bool
            Those no label holds.

        Returns
        -------
        list of (gain, right, left, u, v)
            Chi-square saved by moving the pair ``(right, left)`` to
            positions ``(u, v)`` (``u`` or ``v`` may be the label's own
            current position, given as -1), best first.
        """
        out = []
        if self.plane is None or not free.any():
            return out
        n, d = self.plane
        cand = np.flatnonzero(free)
        for r in np.flatnonzero((self.partner > np.arange(len(self.partner))) & self.ok):
            l = self.partner[r]
            if not self.ok[l]:
                continue
            opts = []
            for lab in (r, l):
                dist = np.linalg.norm(pos[cand] - self.predicted[lab], axis=1)
                opts.append([(-1, self.reference[lab])] + [(int(j), pos[j]) for j in cand[np.argsort(dist)[:k]]])
            now = self._pair_cost(r, l, self.reference[r], self.reference[l], n, d)
            for (u, pu) in opts[0]:
                for (v, pv) in opts[1]:
                    if (u < 0 and v < 0) or (u >= 0 and u == v):
                        continue
                    gain = now - self._pair_cost(r, l, pu, pv, n, d)
                    out.append((float(gain), int(r), int(l), u, v))
        return sorted(out, reverse=True)

    def _pair_cost(self, r: int, l: int, pr: np.ndarray, pl: np.ndarray, n: np.ndarray, d: float) -> float:
        t = (((pr - self.predicted[r]) ** 2).sum() + ((pl - self.predicted[l]) ** 2).sum()) / self.sigma_t2
        m = (((pr - _reflect(pl[None], n, d)[0]) ** 2).sum() + ((pl - _reflect(pr[None], n, d)[0]) ** 2).sum())
        return float(t + m / self.sigma_m2)

    def _chain_margins(self, C: np.ndarray, own: np.ndarray) -> np.ndarray:
        """Per label, the chi-square by which its labelling beats a chain
        around a label missing from the take: label ``j`` not there at all,
        the label ``k`` that fits ``j``'s marker better than its own (by a
        log-likelihood ratio of 1) on it, and ``k``'s marker left free.  The
        price of a missing label (:data:`NULL_COST`) is not counted: it is
        there to stop a label from being left out where its marker fits it,
        while here the template and the face's symmetry put another label on
        that marker, and the labelling holds only if no label is missing.
        ``C[l, m]``: label ``l`` at label ``m``'s marker; inf where none."""
        N = len(own)
        at = C.copy()
        at[np.arange(N), np.arange(N)] = np.inf
        at[:, ~self.ok] = np.inf
        at[~self.ok] = np.inf
        with np.errstate(invalid="ignore"):
            chain = np.where(at < own[:, None] - 2.0, at - own[:, None] - own[None, :], np.inf)
        chain = np.nan_to_num(chain, nan=np.inf)
        return np.minimum(chain.min(0), chain.min(1))    # for the label left out, and the one that moves

    def _split_margins(self, own: np.ndarray, splits) -> np.ndarray:
        """Per label, the chi-square by which its labelling beats one marker
        for each pair of :func:`split_pairs`: the pair's positions merged
        (weighted by the frames each holds) under whichever of the two fits
        them better, the other label not there at all (its
        :data:`NULL_COST` not counted, as for a chain)."""
        out = np.full(len(own), np.inf)
        for a, b, na, nb in splits:
            merged = (na * self.reference[a] + nb * self.reference[b]) / (na + nb)
            alt = self.cost(np.array([a, b]), np.stack([merged, merged])).min() - own[a] - own[b]
            out[a] = min(out[a], alt)
            out[b] = min(out[b], alt)
        return out

    def margins(self, free: np.ndarray, splits=()) -> np.ndarray:
        """Per label, the log-likelihood ratio of its labelling over the best
        one-to-one alternative for it: swapping it with another label, or
        moving it to a long-lived unlabelled point (its marker left free).
        Leaving the label unlabelled is an alternative too, at a chi-square
        of :data:`NULL_COST`: a label whose own marker fits worse than that
        is no surer than no label.  So is a chain around a marker missing
        from the take (:meth:`_chain_margins`), and one marker for each pair
        in ``splits`` (:func:`split_pairs`, :meth:`_split_margins`).  Large
        is sure; zero or less means an alternative fits as well."""
        N = len(self.ok)
        idx = np.arange(N)
        R = np.nan_to_num(self.reference, nan=np.inf)
        own = np.where(self.ok, self.cost(idx, R), np.inf)
        L, M = np.meshgrid(idx, idx, indexing="ij")
        C = self.cost(L.ravel(), R[M.ravel()]).reshape(N, N)     # label l at marker m
        with np.errstate(invalid="ignore"):
            swap = C + C.T - own[:, None] - own[None, :]
        swap[idx, idx] = np.inf
        swap[:, ~self.ok] = np.inf
        best = np.nan_to_num(swap, nan=np.inf).min(1)
        if len(free):
            Lf, Uf = np.meshgrid(idx, np.arange(len(free)), indexing="ij")
            move = self.cost(Lf.ravel(), free[Uf.ravel()]).reshape(N, len(free)) - own[:, None]
            best = np.minimum(best, move.min(1))
        best = np.minimum(best, NULL_COST - own)  # or: the label's marker is not there at all
        best = np.minimum(best, self._chain_margins(C, own))
        best = np.minimum(best, self._split_margins(own, splits))
        if len(free):
            pos = np.concatenate([np.nan_to_num(self.reference), free])
            is_free = np.r_[np.zeros(N, bool), np.ones(len(free), bool)]
            for gain, r, l, _, _ in self.pair_moves(pos, is_free):
                best[r] = min(best[r], -gain)
                best[l] = min(best[l], -gain)
        return np.where(self.ok, best / 2.0, np.inf)


def free_alternatives(res: Refined, tpl: Template, ok: np.ndarray, *, min_length: int) -> list:
    """Labels a long-lived unlabelled point fits clearly better than their
    own marker (:class:`RestModel`: where the other labels and the face's
    symmetry put them), as when an extra marker or a ghost took the label
    from the first frames on.  The causal labeller's question; the offline
    one answers it with :func:`rest_search`.

    Returns
    -------
    list of (int, (3,) float)
        The label, and the head-fixed position it should be near, best
        improvement first; at most one per point.
    """
    free = free_tracklets(res, min_length)[1]
    if not len(free) or not ok.any():
        return []
    rest = res.rest if res.rest is not None else res.reference
    model = RestModel(rest, tpl, ok)
    N = tpl.n_labels
    idx = np.arange(N)
    own = np.where(ok, model.cost(idx, np.nan_to_num(rest)), 0.0)
    Lf, Uf = np.meshgrid(idx, np.arange(len(free)), indexing="ij")
    C = model.cost(Lf.ravel(), free[Uf.ravel()]).reshape(N, len(free))
    best = C.argmin(1)
    gain = own - C[idx, best]
    better = ok & (gain > MARGIN_SURE)         # a likelihood ratio of e^2 or more
    out, used = [], set()
    for l in np.flatnonzero(better)[np.argsort(-gain[better], kind="stable")]:
        if best[l] not in used:
            used.add(best[l])
            out.append((int(l), free[best[l]]))
    return out


def template_symmetries(tpl: Template, *, tolerance: float = SYMMETRY_TOLERANCE) -> list:
    """Relabellings that a proper rotation makes look like the template.

    A layout such as a ring of lip markers looks nearly the same turned half
    a turn about the face's normal: the upper lip's labels on the lower lip's
    markers, right on left.  Registration never fits a mirror image, but it
    cannot tell such a turn from the truth on shape alone.  Each half turn
    about one of the neutral shape's principal axes is refined by
    alternating optimal assignment and Kabsch (ICP); a permutation other than
    the identity whose fit is within ``tolerance`` marker spacings (rms) is
    such a relabelling.

    Returns
    -------
    list of (N,) int
        ``perm[l]``: the label whose place label ``l`` takes.
    """
    from scipy.optimize import linear_sum_assignment

    X = tpl.neutral - tpl.neutral.mean(0)
    N = len(X)
    spacing = template_spacing(tpl)
    out = []
    for axis in np.linalg.svd(X, full_matrices=False)[2]:
        R = 2.0 * np.outer(axis, axis) - np.eye(3)          # half a turn about the axis
        for _ in range(4):
            Y = X @ R.T
            perm = linear_sum_assignment(((Y[:, None] - X[None]) ** 2).sum(-1))[1]
            R = similarity_fit_batch(X[None], X[perm][None], np.ones((1, N)), scale=False)[0][0]
        rms = float(np.sqrt((((X @ R.T) - X[perm]) ** 2).sum(1).mean()))
        if (perm != np.arange(N)).any() and rms < tolerance * spacing:
            if not any(np.array_equal(perm, p) for p in out):
                out.append(perm)
    return out


@functools.lru_cache(maxsize=32)
def _symmetries(tpl: Template) -> tuple:
    """:func:`template_symmetries`, once per template object."""
    return tuple(template_symmetries(tpl))


def symmetry_gap(rest: np.ndarray, tpl: Template, ok: np.ndarray, perm: np.ndarray) -> float:
    """How much better (chi-square, :class:`RestModel`) the take's rest shape
    fits its labelling than the relabelling ``perm`` (label ``l`` on the
    marker labelled ``perm[l]``); both judged on the labelling's scale."""
    idx = np.arange(tpl.n_labels)
    model = RestModel(rest, tpl, ok)
    own = np.where(ok, np.minimum(model.cost(idx, np.nan_to_num(rest)), NULL_COST), NULL_COST).sum()
    alt_rest, alt_ok = rest[perm], ok[perm]
    alt = RestModel(alt_rest, tpl, alt_ok)
    alt.sigma_t2, alt.sigma_m2 = model.sigma_t2, model.sigma_m2
    other = np.where(alt_ok, np.minimum(alt.cost(idx, np.nan_to_num(alt_rest)), NULL_COST), NULL_COST).sum()
    return float(other - own)


def _mirror_roles(tpl: Template):
    """(partner (N,) int or -1, midline (N,) bool) from the template's
    symmetry pairs; unpaired labels within a quarter of the marker spacing
    of the template's own mirror plane are on the midline."""
    N = tpl.n_labels
    partner = np.full(N, -1)
    pairs = tpl.symmetry_indices()
    partner[pairs[:, 0]], partner[pairs[:, 1]] = pairs[:, 1], pairs[:, 0]
    midline = np.zeros(N, bool)
    plane = _mirror_plane(tpl.neutral, partner, midline)
    if plane is not None:
        n, d = plane
        near = np.abs(tpl.neutral @ n - d) < 0.25 * template_spacing(tpl)
        midline = (partner < 0) & near
    return partner, midline


def _mirror_plane(X: np.ndarray, partner: np.ndarray, midline: np.ndarray):
    """(normal, offset) of the mirror plane of positions ``X``: the normal
    along the mean right-minus-left difference of the pairs, through their
    midpoints and the midline markers; ``None`` without two measured pairs."""
    r = np.flatnonzero((partner >= 0) & (np.arange(len(partner)) < partner))
    r = r[np.isfinite(X[r]).all(1) & np.isfinite(X[partner[r]]).all(1)]
    if len(r) < 2:
        return None
    diff = X[r] - X[partner[r]]
    n = diff.sum(0)
    n /= np.linalg.norm(n)
    diff *= np.sign(diff @ n)[:, None]
    n = diff.sum(0) / np.linalg.norm(diff.sum(0))
    on = np.r_[0.5 * (X[r] + X[partner[r]]) @ n, X[midline & np.isfinite(X).all(1)] @ n]
    return n, float(np.median(on))


def _reflect(X: np.ndarray, n: np.ndarray, d: float) -> np.ndarray:
    return X - 2.0 * (X @ n - d)[:, None] * n


def rest_search(res: Refined, tpl: Template, ok: np.ndarray, *, min_length: int, max_moves: int | None = None):
    """Improve a labelling on the take's rest shape, one change at a time.

    The rest positions are every labelled marker's and every long unlabelled
    tracklet's mean head-fixed position.  A change gives one label another
    position (a free one, or another label's by swapping) or no position at
    all; the one that lowers the total :class:`RestModel` chi-square most is
    made, the model is refitted, and so on while a change gains a
    log-likelihood ratio of at least 1.  This undoes what the seeds could
    not see: an extra marker or a ghost that took a label from the first
    frames on, or a chain of labels each on its neighbour's marker around a
    marker missing from the whole take.

    Returns
    -------
    (T,) int or None
        The tracklets' labels after the changes (every tracklet of a
        position follows it), or ``None`` when nothing changed.
    """
    ids, free = free_tracklets(res, min_length)
    seen = np.flatnonzero(ok)
    pos = np.concatenate([res.rest[seen], free])
    N = tpl.n_labels
    assign = np.full(N, -1)
    assign[seen] = np.arange(len(seen))
    start = assign.copy()
    for _ in range(max_moves or 2 * N):
        move = _best_assignment(pos, assign, tpl)
        if move is None:
            move = _best_change(pos, assign, tpl)
        if move is None:
            break
        assign = move
    if np.array_equal(assign, start):
        return None
    new = np.full(len(res.tlabel), -1, dtype=np.int64)
    for label, j in enumerate(assign):
        if j < 0:
            continue
        if j < len(seen):
            new[res.tlabel == seen[j]] = label
        else:
            new[ids[j - len(seen)]] = label
    return new


def _claimed(C: np.ndarray, assign: np.ndarray, own: np.ndarray) -> np.ndarray:
    """(N,) bool: labels whose position another label fits better than its
    own.  Only such a label may be dropped: that frees its position for the
    other (a chain around a missing marker), while a label whose marker
    merely moved (a replaced marker, whose rest position averages two
    places) keeps it."""
    N = len(assign)
    ok = assign >= 0
    if not ok.any():
        return np.zeros(N, bool)
    at = C[:, np.maximum(assign, 0)].copy()                          # label m at l's position
    at[:, ~ok] = np.inf
    at[np.arange(N), np.arange(N)] = np.inf
    return (at < own[:, None] - 2.0).any(0) & ok


def _best_assignment(pos: np.ndarray, assign: np.ndarray, tpl: Template):
    """The optimal one-to-one assignment of labels to positions under the
    current model (a label may take no position, at :data:`NULL_COST`), when
    it gains a log-likelihood ratio of at least 1 over ``assign``: a chain of
    labels each moving to the next one's marker in one step."""
    from scipy.optimize import linear_sum_assignment

    N = len(assign)
    ok = assign >= 0
    ref = np.where(ok[:, None], pos[np.maximum(assign, 0)], np.nan)
    model = RestModel(ref, tpl, ok)
    idx = np.arange(N)
    L, J = np.meshgrid(idx, np.arange(len(pos)), indexing="ij")
    C = np.minimum(model.cost(L.ravel(), pos[J.ravel()]).reshape(N, len(pos)), 1e6)
    cost = np.c_[C, np.full((N, N), 1e6)]
    own = np.where(ok, C[idx, np.maximum(assign, 0)], NULL_COST)
    cost[idx, len(pos) + idx] = np.where(~ok | _claimed(C, assign, own), NULL_COST, 1e6)
    rows, cols = linear_sum_assignment(cost)
    new = np.full(N, -1)
    keep = cols < len(pos)
    new[rows[keep]] = cols[keep]
    now = np.where(ok, C[idx, np.maximum(assign, 0)], NULL_COST).sum()
    after = cost[rows, cols].sum()
    if np.array_equal(new, assign) or not after < now - 2.0:
        return None
    return new


def _best_change(pos: np.ndarray, assign: np.ndarray, tpl: Template):
    """The assignment after the best change (see :func:`rest_search`), or
    ``None`` when no change gains a log-likelihood ratio of 1."""
    N = len(assign)
    ok = assign >= 0
    ref = np.where(ok[:, None], pos[np.maximum(assign, 0)], np.nan)
    model = RestModel(ref, tpl, ok)
    idx = np.arange(N)
    own = np.where(ok, model.cost(idx, np.nan_to_num(ref)), NULL_COST)
    L, J = np.meshgrid(idx, np.arange(len(pos)), indexing="ij")
    C = model.cost(L.ravel(), pos[J.ravel()]).reshape(N, len(pos))     # label l at position j
    taken = np.zeros(len(pos), bool)
    taken[assign[ok]] = True
    move = np.where(taken[None, :], np.inf, C - own[:, None])           # to a free position
    holder = np.full(len(pos), -1)
    holder[assign[ok]] = idx[ok]
    h = holder[None, :].repeat(N, 0)
    swap = np.where(taken[None, :] & (h != idx[:, None]),
                    C + C[np.maximum(h, 0), np.maximum(assign, 0)[:, None].repeat(len(pos), 1)]
                    - own[:, None] - own[np.maximum(h, 0)], np.inf)
    swap[~ok] = np.inf
    drop = np.where(ok & _claimed(C, assign, own), NULL_COST - own, np.inf)
    best = np.nanmin(np.c_[move, swap, drop[:, None]])
    pairs = model.pair_moves(pos, ~taken)
    if pairs and -pairs[0][0] < best and pairs[0][0] > 2.0:
        _, r, l, u, v = pairs[0]
        out = assign.copy()
        if u >= 0:
            out[r] = u
        if v >= 0:
            out[l] = v
        return out
    if not best < -2.0:
        return None
    out = assign.copy()
    if (drop == best).any():
        out[int(np.argmax(drop == best))] = -1
        return out
    l, j = np.argwhere(move == best)[0] if (move == best).any() else np.argwhere(swap == best)[0]
    if taken[j]:
        m = holder[j]
        out[m] = assign[l]
    out[l] = j
    return out


def rest_cost(res: Refined, tpl: Template, ok: np.ndarray, *, scale: "RestModel | None" = None) -> float:
    """Total :class:`RestModel` chi-square of a labelling's rest shape, with
    :data:`NULL_COST` for every label it leaves unseen (lower is better).

    To compare two labellings, give both the same ``scale`` (a model whose
    typical misfits normalise the distances), or the one that fits worse
    would also be judged on a looser scale.
    """
    model = RestModel(res.rest, tpl, ok)
    if scale is not None:
        model.sigma_t2, model.sigma_m2 = scale.sigma_t2, scale.sigma_m2
    c = model.cost(np.arange(tpl.n_labels), np.nan_to_num(res.rest))
    return float(np.where(ok, np.minimum(c, NULL_COST), NULL_COST).sum())


def _tracklet_costs(res: Refined, model: RestModel, min_length: int):
    """Labelled tracklets of at least ``min_length`` frames, and the
    chi-square of each one's mean head-fixed position at every label's place
    on the rest shape (template term), ``(T', N)``."""
    tr = res.tracklets
    lab = res.tlabel[tr.tracklet]
    ok = (lab >= 0) & (tr.length[tr.tracklet] >= min_length)
    if res.handed is not None:
        ok &= ~res.handed[tr.tracklet]
    if not ok.any():
        return np.zeros(0, dtype=np.int64), np.zeros((0, len(model.ok)))
    ids, mean = tr.mean_head_fixed(res.rotation, res.translation, ok)
    return ids, ((mean[:, None] - model.predicted[None]) ** 2).sum(-1) / model.sigma_t2


def misplaced_share(res: Refined, model: RestModel, *, min_length: int = 10) -> float:
    """Share of the labelled points that sit in tracklets another label fits
    clearly better, by where the template puts each label on the rest shape
    (a chi-square at least :data:`MISPLACED_GAIN` lower): the signature of
    labels that slid onto their neighbours' markers for part of the take,
    which the take's mean shape averages away."""
    ids, C = _tracklet_costs(res, model, min_length)
    if not len(ids):
        return 0.0
    own = C[np.arange(len(ids)), res.tlabel[ids]]
    C[np.arange(len(ids)), res.tlabel[ids]] = np.inf
    bad = own - C.min(1) > MISPLACED_GAIN
    tr = res.tracklets
    return float(tr.count[ids][bad].sum() / max(int((res.tlabel[tr.tracklet] >= 0).sum()), 1))


def split_pairs(res: Refined, tpl: Template, ok: np.ndarray, *, min_frames: int, min_length: int = 10) -> list:
    """Pairs of labels that may be one marker split between them in time.

    Two markers of a face are seen together most of the time (occlusions
    of neighbours overlap only in part), and sit where the template puts
    them.  A marker missing from the whole take lets its label take a
    neighbour's marker for some of the take, while the neighbour's own label
    holds it (or a ghost near it) for the rest: the two labels' rest
    positions then lie much closer than the template's (:data:`SPLIT_CLOSE`),
    and their tracklets are seldom seen together (:data:`SPLIT_TOGETHER`).
    Only tracklets of at least ``min_length`` frames count (a ghost's
    flicker is not a marker), and only labels they hold in at least
    ``min_frames`` frames.

    Returns
    -------
    list of (int, int, int, int)
        ``(a, b, n_a, n_b)``: the labels, and the frames those tracklets
        hold.
    """
    tr = res.tracklets
    N, F = tpl.n_labels, len(tr.compact)
    if N < 2 or ok.sum() < 3:
        return []
    _, _, scale = rest_fit(np.where(ok[:, None], res.rest, np.nan), tpl)
    d_rest = np.linalg.norm(res.rest[:, None] - res.rest[None], axis=-1)
    d_tpl = scale * np.linalg.norm(tpl.neutral[:, None] - tpl.neutral[None], axis=-1)
    with np.errstate(invalid="ignore"):
        close = np.triu(d_rest < SPLIT_CLOSE * d_tpl, 1) & ok[:, None] & ok[None]
    if not close.any():
        return []
    held = np.zeros((N, F + 1), np.int64)
    long = np.flatnonzero((res.tlabel >= 0) & (tr.length >= min_length))
    np.add.at(held, (res.tlabel[long], tr.start[long]), 1)
    np.add.at(held, (res.tlabel[long], tr.stop[long]), -1)
    held = np.cumsum(held, axis=1)[:, :F] > 0
    n = held.sum(1)
    out = []
    for a, b in np.argwhere(close):
        if min(n[a], n[b]) < min_frames:
            continue
        if (held[a] & held[b]).sum() < SPLIT_TOGETHER * min(n[a], n[b]):
            out.append((int(a), int(b), int(n[a]), int(n[b])))
    return out


def tracklet_swaps(res: Refined, tpl: Template, ok: np.ndarray, *, min_length: int = 10):
    """Labels for the tracklets that another label fits clearly better (see
    :func:`misplaced_share`): each takes that label, and the tracklets holding
    it while they overlap take its old one, where that swap lowers the
    chi-square of both.  Two neighbours' labels that changed places for part
    of the take (a dense layout, a marker lost and found) are given back.

    Returns
    -------
    (T,) int or None
        The new labels, or ``None`` when nothing is to change.
    """
    model = RestModel(res.rest, tpl, ok)
    ids, C = _tracklet_costs(res, model, min_length)
    if not len(ids):
        return None
    tr = res.tracklets
    row = {int(t): i for i, t in enumerate(ids)}
    lab = res.tlabel[ids]
    own = C[np.arange(len(ids)), lab]
    alt = C.copy()
    alt[np.arange(len(ids)), lab] = np.inf
    better, gain = alt.argmin(1), own - alt.min(1)
    new = res.tlabel.copy()
    changed = False
    for i in np.flatnonzero(gain > MISPLACED_GAIN)[np.argsort(-gain[gain > MISPLACED_GAIN], kind="stable")]:
        t, l, k = int(ids[i]), int(lab[i]), int(better[i])
        if new[t] != l:
            continue
        over = np.flatnonzero((new == k) & (tr.start < tr.stop[t]) & (tr.stop > tr.start[t]))
        if any(int(u) not in row or not C[row[int(u)], l] < C[row[int(u)], k] for u in over):
            continue   # a tracklet that gives the label up must fit the one it takes better (``t`` does)
        new[t] = k
        new[over] = l
        changed = True
    return new if changed else None


def seed_agrees(res: Refined, seed: Seed) -> bool:
    """Whether a labelling keeps a seed's labels on at least 90 % of the
    points the seed assigned (``res`` refined on the seed's window)."""
    a = seed.registration.assignment
    ok = a >= 0
    if not ok.any():
        return False
    final = res.tlabel[res.tracklets.tracklet[seed.points[a[ok]]]]
    return bool((final == np.flatnonzero(ok)).mean() >= 0.9)


def _seed_agreement(first: Refined, seeds: list[Seed]) -> int:
    """Seeds whose labels the final labelling keeps (:func:`seed_agrees`)."""
    return sum(seed_agrees(first, s) for s in seeds)


def _extra_points(res: Refined, N: int, min_length: int) -> float:
    """Median over frames of the long unlabelled tracklets seen there."""
    tr = res.tracklets
    free = (res.tlabel[tr.tracklet] < 0) & (tr.length[tr.tracklet] >= min_length)
    counts = np.bincount(tr.frame[free], minlength=len(tr.compact))
    return float(np.median(counts)) if len(counts) else 0.0


def lost_frames(result) -> tuple:
    """Frames in which the labelling lost the face: many more of the
    frame's points carry no label than is usual for the take (its ghosts and
    extra markers), while labels are missing.

    Returns
    -------
    share : float
        Of the take's frames.
    first : int
        The first such frame (-1 when none).
    """
    A = np.asarray(result.assignment)
    N = A.shape[1]
    points = result.capture.seen.sum(1)
    labelled = (A >= 0).sum(1)
    free = points - labelled
    usual = float(np.median(free)) if len(free) else 0.0
    lost = (free - usual >= max(3.0, LOST_LABELS * N)) & (labelled <= N - max(3.0, LOST_LABELS * N))
    idx = np.flatnonzero(lost)
    return (float(lost.mean()) if len(lost) else 0.0), (int(idx[0]) if len(idx) else -1)


def turned_frames(rotation: np.ndarray, valid: np.ndarray, *, angle: float = TURNED_ANGLE) -> tuple:
    """Measured frames whose head pose is turned more than ``angle`` degrees
    from the seed frames' pose.

    Parameters
    ----------
    rotation : (F, 3, 3) float
        Head rotation of each frame from the seed frames' pose.
    valid : (F,) bool
        Frames whose pose was measured.

    Returns
    -------
    share : float
        Of the measured frames.
    first : int
        The first such frame (-1 when none).

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial.transform import Rotation
    >>> R = Rotation.from_euler("y", [[0], [30], [150], [170]], degrees=True).as_matrix()
    >>> turned_frames(R, np.ones(4, bool))
    (0.5, 2)
    """
    valid = np.asarray(valid, bool)
    cos = (np.trace(np.asarray(rotation), axis1=1, axis2=2) - 1.0) / 2.0
    turned = valid & (cos < np.cos(np.radians(angle)))
    idx = np.flatnonzero(turned)
    return (float(turned[valid].mean()) if valid.any() else 0.0), (int(idx[0]) if len(idx) else -1)


def _caps(result, first: Refined, seeds: list, agreeing: int, ok: np.ndarray, alternatives,
          alternative_share: float) -> list:
    """``(cap, reason)``: the whole-take reasons the confidence may not
    exceed ``cap``, each with the words that say so."""
    tpl = result.template
    caps = []
    if len(seeds) >= 4 and agreeing <= len(seeds) // 4:   # the window's evidence overruled most seeds
        caps.append((MINORITY_CONFIDENCE, f"only {agreeing} of the {len(seeds)} seed frames agree with it"))
    if len(alternatives) > 1 and alternative_share >= ALT_SHARE:
        caps.append((float(np.clip((alternatives[1] - alternatives[0]) / ALT_GAP_SURE, 0.0, 1.0)),
                     "the seed frames found two labellings of the whole take that fit nearly as well (a layout "
                     "that looks the same turned over?); a template with more markers off its symmetry would "
                     "tell them apart"))
    gaps = [symmetry_gap(first.rest, tpl, ok, perm) for perm in _symmetries(tpl)]
    if gaps:
        caps.append((float(np.clip(min(gaps) / SYMMETRY_GAP_SURE, 0.0, 1.0)),
                     f"template {tpl.name!r} looks nearly the same turned half a turn, and this take's face fits "
                     f"both ways (gap {min(gaps):.1f}); a template with markers off that symmetry (nose, chin, "
                     f"brows) would tell them apart"))
    lost, lost_from = lost_frames(result)
    if lost > MAX_LOST:
        caps.append((LOST_CONFIDENCE, f"in {lost:.0%} of the frames, from frame "
                                      f"{int(result.capture.frames[lost_from])} on, many of the points carry no "
                                      f"label: the labeller lost the face there"))
    if first.valid is not None and first.valid.any():
        turned, turned_from = turned_frames(first.rotation, first.valid)
        if turned > MAX_TURNED:
            caps.append((TURNED_CONFIDENCE, f"in {turned:.0%} of the frames, from frame "
                                            f"{int(result.capture.frames[turned_from])} on, the head is posed "
                                            f"more than {TURNED_ANGLE:.0f} degrees from the seed frames: the "
                                            f"face labelled mirrored there?"))
    return caps


def judge(result, first: Refined, seeds: list[Seed], *, alternatives=(), alternative_share: float = 1.0) -> Verdict:
    """Judge a labelling (see the module docstring).

    Parameters
    ----------
    result : LabelResult
    first : Refined
        The hindsight rounds' outcome on the first window.
    seeds : list of Seed
        The independent registrations of the first window.
    alternatives : sequence of float
        Whole-window costs of the labellings the seeds led to, best first,
        when they disagreed.
    alternative_share : float
        Share of the labelled points on which the best two of those
        labellings differ: a near tie matters only where they differ on
        much of the face (``ALT_SHARE``), not on a label or two.

    Returns
    -------
    Verdict
    """
    tpl = result.template
    N = tpl.n_labels
    rate = result.capture.rate
    ok = np.asarray(result.stats.seen) > 0
    fitted, resid, scale = rest_fit(np.where(ok[:, None], first.rest, np.nan), tpl)
    spacing = template_spacing(tpl) * scale
    free = _free_positions(first, int(rate), max(int(rate), len(first.tracklets.compact) // 4), spacing)
    model = RestModel(first.rest, tpl, ok)
    margin = model.margins(free, split_pairs(first, tpl, ok, min_frames=int(rate)))
    label_conf = np.clip((margin - MARGIN_NONE) / (MARGIN_SURE - MARGIN_NONE), 0.0, 1.0)
    misplaced = misplaced_share(first, model)
    agreeing = _seed_agreement(first, seeds)
    c_seeds = 0.75 + 0.25 * agreeing / len(seeds) if len(seeds) > 1 else 0.9
    confidence = (float(label_conf.min()) if N else 0.0) * c_seeds
    confidence *= float(np.clip(1.0 - misplaced / MAX_MISPLACED, 0.0, 1.0))
    caps = _caps(result, first, seeds, agreeing, ok, alternatives, alternative_share)
    confidence = min([confidence] + [c for c, _ in caps])
    never = [l for l, s in zip(tpl.labels, result.stats.seen) if not s > 0]
    extra = _extra_points(first, N, min_length=int(rate))
    problems, warns = _reasons(tpl, never, resid, spacing, extra, confidence, label_conf)
    binding = min(caps, key=lambda c: c[0], default=None)
    if binding is not None and binding[0] < MIN_CONFIDENCE and confidence == binding[0]:
        # the reason that set the confidence replaces the generic one
        problems = [p for p in problems if not p.startswith(UNSURE)]
        problems.append(f"{UNSURE} (confidence {confidence:.2f}): {binding[1]}")
    return Verdict(confidence=float(confidence), label_confidence=label_conf, label_margin=margin,
                   seeds_agreeing=agreeing,
                   seeds=len(seeds), rest_residual=resid, spacing=spacing, never_seen=never,
                   extra_points=extra, misplaced=misplaced, problems=problems, warnings=warns)


def _reasons(tpl: Template, never, resid, spacing, extra, confidence, label_conf):
    """(problems, warnings): one line each."""
    N = tpl.n_labels
    problems, warns = [], []
    name = f"template {tpl.name!r}"
    if len(never) >= 2 and len(never) * 5 >= N:
        problems.append(f"{name} does not fit this capture: {len(never)} of its {N} labels are never found "
                        f"({', '.join(never[:6])}{', ...' if len(never) > 6 else ''})")
    elif never:
        warns.append(f"never seen: {', '.join(never)}")
    rms = float(np.sqrt(np.nanmean(resid**2))) if np.isfinite(resid).any() else np.inf
    if rms > 0.5 * spacing:
        problems.append(f"{name} does not fit the labelled face: {rms * 1000:.1f} mm rms from its shape, "
                        f"against {spacing * 1000:.1f} mm between its markers")
    if extra > max(2.0, 0.5 * N):
        problems.append(f"the capture has about {extra:.0f} more markers than {name} has labels ({N})")
    if not problems and confidence < MIN_CONFIDENCE:
        weak = [tpl.labels[k] for k in np.argsort(label_conf)[:3]]
        problems.append(f"{UNSURE} (confidence {confidence:.2f}): another labelling fits "
                        f"nearly as well, around {', '.join(weak)}")
    return problems, warns
