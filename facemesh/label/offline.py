"""Offline labelling: label every frame of an unlabelled capture, with hindsight.

The labeller works on points with no trajectory identity: Motive's fragment
columns are not trusted (they only feed the statistics), so it works the same
on points shuffled in every frame.

1. **Tracklets** (:mod:`facemesh.label.tracklets`): points linked frame to
   frame where the link is unambiguous, after taking out the head's motion.
2. **Seeds**: the template is registered (:func:`facemesh.register.register`)
   independently on several frames spread over the take, chosen for showing
   the face whole and alone (the usual number of points, none of them
   crowding another).  Each gives the tracklets through its frame their
   labels.  Seeds that agree are merged; when some disagree, each
   labelling they lead to is refined over the whole take and the one the
   whole take supports best wins (:func:`facemesh.label._verdict.take_cost`),
   so no single frame decides a take.
3. **Hindsight rounds** (:mod:`facemesh.label._hindsight`): head pose, a shape
   model of the take's own head-fixed shapes, predictions, scores and
   assignment; tracklets are cut where a label leaves its marker (a swap, a
   marker falling off).  Tracklets that fit no free label are ghosts; they
   are kept as unassigned points.
4. **Verdict** (:mod:`facemesh.label._verdict`): how sure the labelling is;
   a template that does not fit the take is refused.

An occluded label stays empty: a stale position is never reported as seen.
"""

from __future__ import annotations

import numpy as np

from facemesh import checks
from facemesh.capture import Capture
from facemesh.core.numerics import nearest_valid
from facemesh.errors import LabellingError, RegistrationError
from facemesh.label._hindsight import Refined, refine
from facemesh.label._seeding import (
    Seed,
    agreement,
    merge_labels,
    register_seeds,
    reseed,
    reseed_frame,
    reseed_stretch,
)
from facemesh.label._verdict import (
    RestModel,
    judge,
    misplaced_share,
    rest_cost,
    rest_search,
    seed_agrees,
    take_cost,
    tracklet_swaps,
)
from facemesh.label.options import LabelOptions
from facemesh.label.result import LabelResult, label_stats
from facemesh.label.tracklets import Tracklets, link_tracklets
from facemesh.template import Template, load_template, stock_templates

__all__ = ["label_capture", "choose_template"]

#: Hindsight rounds given to each labelling the seeds lead to when they
#: disagree, before the whole window judges between them (the winner then
#: gets the full rounds).
SETTLE_ROUNDS = 2
#: Distances held per labelling window (frames x points x labels), bounding memory.
WINDOW_BUDGET = 24_000_000


def label_capture(capture: Capture, template=None, *, options: LabelOptions | None = None, force: bool = False,
                  progress=None, **option_values) -> LabelResult:
    """Label every frame of an unlabelled capture.

    Parameters
    ----------
    capture : Capture
        Points ``(F, M, 3)``, NaN = not seen, in any column order.
    template : Template or str, optional
        Stock name, path or template; default: the stock template that fits
        best (:func:`choose_template`), refused when none does.
    options : LabelOptions, optional
        The labeller's options; keyword arguments (``gate=0.01``...) change
        single ones.
    force : bool
        Return a labelling even where the verdict refuses it (a template that
        does not fit); its reasons are then in ``result.notes``.
    progress : callable, optional
        Called as ``progress(done, total)``.

    Returns
    -------
    LabelResult
        With ``confidence`` in [0, 1] and ``verdict``.

    Raises
    ------
    LabellingError
        When the capture has no points, or the template does not fit the
        take (unless ``force``): one line saying why, suggesting
        ``facemesh template create``.
    RegistrationError
        When the template fits no frame credibly.

    Examples
    --------
    >>> from facemesh.synthetic import synthesize
    >>> syn = synthesize("face19", frames=300, seed=1)
    >>> res = label_capture(syn.capture, "face19")
    >>> bool((res.assignment == syn.truth).all()), res.confidence > 0.5
    (True, True)
    """
    opts = (options or LabelOptions()).updated(**option_values)
    _check_capture(capture, template)
    run = _Run(capture, opts, progress)
    tpl = None if template is None else load_template(template)
    for a, b, w0 in run.windows(tpl):
        tr = link_tracklets(capture.points[w0:b], gate=opts.link_gate, bridge=opts.bridge,
                            compensate=opts.compensate, contact=opts.contact, across=opts.across)
        if run.template is None or run.assign is None:
            tlabel = run.start(tr, tpl, b - w0)
        else:
            tlabel = run.carry(tr, a, w0, b)
        run.step()
        res = _refine_and_reseed(run, tr, tlabel)
        run.commit(res, a, w0)
    return run.result(force=force)


def _check_capture(capture: Capture, template) -> None:
    if not isinstance(capture, Capture):
        raise LabellingError(f"expected a Capture; got {type(capture).__name__}")
    if capture.n_frames == 0 or not capture.seen.any():
        raise LabellingError("the capture has no seen points", path=capture.source)
    checks.check_capture(capture, template)  # too few points, wrong units


def _refine_and_reseed(run: "_Run", tr: Tracklets, tlabel: np.ndarray) -> Refined:
    """Hindsight rounds; then, where most points of a frame went unlabelled
    (the face left the view and came back), register there and refine again."""
    res = refine(tr, tlabel, run.reference, run.template, rate=run.capture.rate, options=run.opts,
                 step=run.step)
    tried = []
    while len(tried) < run.opts.reseed:
        f = reseed_frame(res.tracklets, res.tlabel, run.template.n_labels, tried)
        if f is None:
            break
        tried.append(f)
        near = run.orientation(res, f)
        new = reseed(res.tracklets, res.tlabel, run.template, f, near=near)
        if new is None and near is not None:
            # the face may come back turned further than the pose last seen allows
            new = reseed(res.tracklets, res.tlabel, run.template, f)
        if new is not None:
            res = refine(res.tracklets, new, res.reference, run.template, rate=run.capture.rate,
                         options=run.opts)
    if run.opts.correct:
        res = _correct(run, res)
    run.step(run.opts.max_iterations - res.iterations)
    run.iterations = max(run.iterations, res.iterations)
    return res


def _correct(run: "_Run", res: Refined) -> Refined:
    """Check the labelling against the take's rest shape and refine again
    where that finds a better one; keep the result when it fits better.

    0. :func:`_check_breaks`: the template registered again after each
       break in the tracklets.
    1. :func:`~facemesh.label._verdict.rest_search`: labels moved between
       the markers' rest positions (an extra marker or a ghost that took a
       label from the seeds on; a chain of labels around a missing marker),
       judged by the rest-shape chi-square
       (:func:`~facemesh.label._verdict.rest_cost`) on one scale.
    2. :func:`~facemesh.label._verdict.tracklet_swaps`: tracklets another
       label fits clearly better (neighbours' labels that changed places for
       part of the take), judged by the share of misplaced points.
    """
    tpl = run.template
    if run.opts.breaks:
        res = _check_breaks(run, res)
    seen = _seen_labels(res, tpl.n_labels)
    proposal = rest_search(res, tpl, seen, min_length=int(run.capture.rate))
    if proposal is not None:
        new = refine(res.tracklets, proposal, res.reference, tpl, rate=run.capture.rate, options=run.opts)
        scale = RestModel(res.rest, tpl, seen)
        if rest_cost(new, tpl, _seen_labels(new, tpl.n_labels), scale=scale) < rest_cost(res, tpl, seen, scale=scale):
            res = new
    for _ in range(2):
        seen = _seen_labels(res, tpl.n_labels)
        proposal = tracklet_swaps(res, tpl, seen)
        if proposal is None:
            break
        new = refine(res.tracklets, proposal, res.reference, tpl, rate=run.capture.rate, options=run.opts)
        before = misplaced_share(res, RestModel(res.rest, tpl, seen))
        after = misplaced_share(new, RestModel(new.rest, tpl, _seen_labels(new, tpl.n_labels)))
        if not after < before:
            break
        res = new
    return res


def breaks(res: Refined, *, min_length: int) -> list[tuple[int, int]]:
    """Segments ``(start, stop)`` of frames that no labelled tracklet joins
    to the frames before them (every tracklet ended: frames dropped for
    longer than the linker crosses, the face gone from the view), each at
    least ``min_length`` frames long.  Their labels came from the labeller's
    predictions alone, with the head pose carried over the break."""
    tr = res.tracklets
    F = len(tr.compact)
    held = np.flatnonzero(res.tlabel >= 0)
    has = np.zeros(F, bool)
    lab = res.tlabel[tr.tracklet]
    has[tr.frame[lab >= 0]] = True
    # cover[f]: labelled tracklets with points before frame f and at or after it
    diff = np.zeros(F + 1, np.int64)
    np.add.at(diff, tr.start[held] + 1, 1)
    np.add.at(diff, tr.stop[held], -1)
    cover = np.cumsum(diff)[:F]
    starts = np.flatnonzero(has & (cover == 0) & (np.cumsum(has) > 1))
    starts = starts[np.r_[True, np.diff(starts) > 1]] if len(starts) else starts
    stops = np.r_[starts[1:], F]
    return [(int(a), int(b)) for a, b in zip(starts, stops) if b - a >= min_length]


def _check_breaks(run: "_Run", res: Refined, *, most: int = 4) -> Refined:
    """Register the template again after each break (:func:`breaks`) and
    refine from its labels where they differ from the labelling's; keep
    the refinement when the whole take supports it better
    (:func:`~facemesh.label._verdict.take_cost`: the rest shape's misfit to
    the template, and the points left without a label).  Across a break the
    labeller's predictions come from a head pose carried over from before
    it, and can put every label after it one marker along."""
    tpl, rate = run.template, run.capture.rate
    for a, b in _unseeded_stretches(run, res, most=most):
        tr = res.tracklets
        inside = (tr.start >= a) & (tr.stop <= b)
        cleared = res.tlabel.copy()
        cleared[inside] = -1
        near = run.orientation(res, _beside(res, a, b, within=int(rate) // 2))
        proposal = reseed_stretch(tr, cleared, tpl, a, b, near=near)
        if proposal is None:
            continue
        given = inside & (proposal >= 0)
        if np.array_equal(proposal[given], res.tlabel[given]):
            continue
        new = refine(tr, proposal, res.reference, tpl, rate=rate, options=run.opts)
        if take_cost(new, tpl) < take_cost(res, tpl):
            res = new
    return res


def _beside(res: Refined, a: int, b: int, *, within: int) -> int:
    """A measured frame on the other side of the break that starts
    (``a > 0``) or ends (``a == 0``) frames ``a`` to ``b``: the ``within``-th
    from it, where the face is whole (the head pose of the frames where it
    slides out or in, from a few markers, can be half a turn off)."""
    if res.valid is None:
        return a
    frames = np.flatnonzero(res.valid[:a])[::-1] if a else b + np.flatnonzero(res.valid[b:])
    return a if not len(frames) else int(frames[min(within, len(frames) - 1)])


def _unseeded_stretches(run: "_Run", res: Refined, *, most: int) -> list[tuple[int, int]]:
    """The stretches between :func:`breaks` that hold no seed frame the
    labelling agrees with, longest first: those after a break and, in the
    first window, the one before the first break (its labels may have come
    across the break backwards, from seeds after it; seeds before it that
    the labelling overruled do not vouch for it)."""
    rate = int(run.capture.rate)
    segments = breaks(res, min_length=rate)
    if run.first is None:                    # the seeds were registered on this window
        if segments and segments[0][0] >= rate:
            segments.insert(0, (0, segments[0][0]))
        frames = [s.frame for s in run.seeds if seed_agrees(res, s)]
        segments = [(a, b) for a, b in segments if not any(a <= f < b for f in frames)]
    return sorted(segments, key=lambda ab: ab[0] - ab[1])[:most]


def _disagreement(a: Refined, b: Refined) -> float:
    """Share of the points labelled in either of two refinements of the same
    tracklets (splits keep the points' order) whose labels differ."""
    la, lb = a.tlabel[a.tracklets.tracklet], b.tlabel[b.tracklets.tracklet]
    either = (la >= 0) | (lb >= 0)
    return float((la != lb)[either].mean()) if either.any() else 0.0


def _seen_labels(res: Refined, N: int) -> np.ndarray:
    seen = np.zeros(N, bool)
    seen[res.tlabel[res.tlabel >= 0]] = True
    return seen


class _Run:
    """The state of one labelling: windows, the template, the assignment so far."""

    def __init__(self, capture: Capture, opts: LabelOptions, progress):
        self.capture, self.opts, self.progress = capture, opts, progress
        self.template: Template | None = None
        self.assign = None
        self.resid = None
        self.reference = None
        self.seeds: list[Seed] = []
        self.seed_offset = 0
        self.first: Refined | None = None
        self.template_rotation = None
        self.alternatives: list = []
        self.alternative_share = 0.0
        self.ghosts = self.n_tracklets = self.iterations = 0
        self.done, self.total = 0, 1

    # -- windows ------------------------------------------------------------
    def windows(self, tpl: Template | None):
        """(start, stop, window start) of each window; windows overlap."""
        F = self.capture.n_frames
        overlap = max(int(self.opts.overlap), 30)  # windows must share frames to share labels
        K = int(self.capture.seen.sum(1).max())
        N = tpl.n_labels if tpl is not None else K
        size = min(int(self.opts.chunk_frames), max(1000, WINDOW_BUDGET // max(K * N, 1)))
        size = max(size, 2 * overlap + 1)
        bounds = list(range(0, F, size)) + [F]
        self.total = (len(bounds) - 1) * (self.opts.max_iterations + 1) + 1
        for a, b in zip(bounds[:-1], bounds[1:]):
            yield a, b, (max(0, a - overlap) if a else 0)

    def step(self, jump: int = 1) -> None:
        self.done += jump
        if self.progress:
            self.progress(min(self.done, self.total), self.total)

    # -- the first window ---------------------------------------------------
    def start(self, tr: Tracklets, tpl: Template | None, F: int) -> np.ndarray:
        """Choose or register the template on several seeds; settle them."""
        where = self.capture.source
        try:
            if tpl is None:
                tpl, seeds = choose_template(self.capture, tracklets=tr, options=self.opts)
            else:
                seeds = register_seeds(tpl, tr, F, count=self.opts.seeds)
        except RegistrationError as exc:
            raise RegistrationError(exc.problem, path=where) from None
        best = seeds[0].registration
        checks.check_scale(best.transform.scale, template=tpl, path=where,
                           units=self.capture.metadata.get("Length Units") or None, what="the fitted face")
        self.template, self.seeds = tpl, seeds
        N = tpl.n_labels
        self.assign = np.full((self.capture.n_frames, N), -1, dtype=np.int64)
        self.resid = np.full((self.capture.n_frames, N), np.nan, dtype=np.float32)
        groups = _group_seeds(tr, seeds, N)
        self.reference = groups[0][1].registration.fitted.copy()
        self.template_rotation = groups[0][1].registration.transform.rotation
        if len(groups) == 1:
            return groups[0][0]
        return self._settle(tr, groups)

    def _settle(self, tr: Tracklets, groups) -> np.ndarray:
        """Seeds disagree: refine each group's labelling over the window and
        keep the one the whole window supports best."""
        trials = []
        quick = self.opts.updated(max_iterations=min(self.opts.max_iterations, SETTLE_ROUNDS))
        for tlabel, seed in groups[:3]:
            res = refine(tr, tlabel, seed.registration.fitted.copy(), self.template, rate=self.capture.rate,
                         options=quick)
            trials.append((take_cost(res, self.template), res, seed))
        trials.sort(key=lambda x: x[0])
        self.alternatives = [c for c, _, _ in trials]
        self.alternative_share = _disagreement(trials[0][1], trials[1][1])
        _, res, seed = trials[0]
        self.reference = res.reference
        self.template_rotation = seed.registration.transform.rotation
        return res.tlabel if res.tracklets is tr else _relabel(tr, res)

    def orientation(self, res: Refined, f: int):
        """The template's rotation into capture coordinates at the measured
        frame nearest to ``f`` (``None`` before any is measured)."""
        if res.valid is None or not res.valid.any() or self.template_rotation is None:
            return None
        g = int(nearest_valid(res.valid)[f])
        return res.rotation[g] @ self.template_rotation

    # -- later windows ------------------------------------------------------
    def carry(self, tr: Tracklets, a: int, w0: int, b: int) -> np.ndarray:
        """Labels carried over from the overlap with the previous window; a
        window whose overlap carries too few (the face hidden there)
        registers the template anew."""
        col_label = np.full((a - w0, self.capture.n_points), -1, dtype=np.int64)
        f, n = np.nonzero(self.assign[w0:a] >= 0)
        col_label[f, self.assign[w0:a][f, n]] = n
        inside = tr.frame < a - w0
        tlabel = np.full(tr.n, -1, dtype=np.int64)
        np.maximum.at(tlabel, tr.tracklet[inside], col_label[tr.frame[inside], tr.column[inside]])
        carried = np.unique(tlabel[tlabel >= 0])
        if (self.template.rigid_weights()[carried] > 0).sum() < 3:
            try:
                seeds = register_seeds(self.template, tr, b - w0, count=1)
            except RegistrationError:
                return tlabel
            tlabel = seeds[0].tlabel
            self.reference = seeds[0].registration.fitted.copy()
        return tlabel

    # -- results ------------------------------------------------------------
    def commit(self, res: Refined, a: int, w0: int) -> None:
        tr = res.tracklets
        lab = res.tlabel[tr.tracklet]
        core = tr.frame >= a - w0
        ok = (lab >= 0) & core
        self.assign[tr.frame[ok] + w0, lab[ok]] = tr.column[ok]
        self.resid[tr.frame[ok] + w0, lab[ok]] = res.own[ok]
        self.ghosts += int(((lab < 0) & core).sum())
        self.n_tracklets += int(tr.n)
        self.reference = res.reference
        if self.first is None:
            self.first = res

    def result(self, *, force: bool) -> LabelResult:
        self.step(self.total - self.done)
        seed = self.seeds[0]
        result = LabelResult(
            capture=self.capture, template=self.template, assignment=self.assign,
            registration=seed.registration, seed_frame=int(seed.frame), stats=label_stats(self.assign, self.resid),
            ghost_samples=self.ghosts, n_tracklets=self.n_tracklets, iterations=self.iterations,
        )
        verdict = judge(result, self.first, self.seeds, alternatives=self.alternatives,
                        alternative_share=self.alternative_share)
        result.confidence = verdict.confidence
        result.verdict = verdict
        result.notes.extend(verdict.warnings)
        if verdict.problems:
            if not force:
                raise LabellingError(verdict.refusal(), path=self.capture.source)
            result.notes.extend(f"labelled anyway (--force): {p}" for p in verdict.problems)
        return result


def _relabel(tr: Tracklets, res: Refined) -> np.ndarray:
    """Labels of ``res`` (refined on split tracklets) for the tracklets ``tr``:
    each tracklet takes the label most of its points have there."""
    lab = res.tlabel[res.tracklets.tracklet]
    # both share the same points in the same order (splits keep the order)
    out = np.full(tr.n, -1, dtype=np.int64)
    ok = lab >= 0
    np.maximum.at(out, tr.tracklet[ok], lab[ok])
    return out


def _group_seeds(tr: Tracklets, seeds: list[Seed], N: int) -> list[tuple[np.ndarray, Seed]]:
    """Seeds grouped by agreement, the best-supported group first.

    Seeds are taken best registration first (most labels assigned, then the
    smallest expression: non-rigid offsets); a seed joins the first group
    whose labels it shares tracklets with and never contradicts, and its
    labels are merged in.  Groups are ordered by size, then by their best
    seed.
    """
    def key(s: Seed):
        reg = s.registration
        return (-reg.n_assigned, float(np.sqrt((reg.offsets**2).sum(1).mean())), -reg.confidence)

    groups: list[list] = []
    for s in sorted(seeds, key=key):
        for g in groups:
            same, both = agreement(g[0], s.tlabel)
            if both and same == both:
                g[0] = merge_labels(tr, g[0], s.tlabel, N)
                g[2] += 1
                break
        else:
            groups.append([s.tlabel.copy(), s, 1])
    groups.sort(key=lambda g: -g[2])
    return [(g[0], g[1]) for g in groups]


def choose_template(capture: Capture, *, candidates=None, tracklets: Tracklets | None = None,
                    options: LabelOptions | None = None):
    """Pick the stock template that fits a capture best.

    The template that explains the most points, less the labels it has that
    the frame lacks, wins; ties go to the lower residual.

    Returns
    -------
    template : Template
    seeds : list of Seed
        Its registrations, best first.

    Raises
    ------
    RegistrationError
        When no candidate fits any frame.
    """
    opts = options or LabelOptions()
    tr = tracklets if tracklets is not None else link_tracklets(
        capture.points, gate=opts.link_gate, bridge=opts.bridge, compensate=opts.compensate,
        across=opts.across)
    names = list(candidates) if candidates is not None else stock_templates()
    best, errors = None, []
    frames = int(tr.stop.max()) if tr.n else capture.n_frames
    for name in names:
        tpl = load_template(name)
        try:
            seeds = register_seeds(tpl, tr, frames, count=opts.seeds)
        except RegistrationError as exc:
            errors.append(exc.problem)
            continue
        reg = seeds[0].registration
        # labels explained, less labels the template has but the frame lacks
        key = (2 * reg.n_assigned - tpl.n_labels, -reg.rms)
        if best is None or key > best[0]:
            best = (key, tpl, seeds)
    if best is None:
        raise RegistrationError(
            "no stock template fits this capture (" + "; ".join(errors) + ")", path=capture.source
        )
    return best[1], best[2]
