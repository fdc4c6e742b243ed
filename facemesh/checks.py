"""Sanity checks of a capture against a template, before and after labelling.

Bad input is best refused early, with one line that says what is wrong, than
labelled into something plausible-looking or failing deep inside the
registration with a message about gates and RMS.  Three checks:

* :func:`check_points` - a template cannot be fitted to fewer than
  :data:`MIN_POINTS` points: a capture that never shows that many in one frame
  cannot be labelled (:class:`~facemesh.errors.LabellingError`).
* :func:`check_units` - the size of the face says what unit the positions are
  in.  The robust spread of the points of a sample of frames is compared with
  the template's: a face about 1000 times the template's is in millimetres (a
  millimetre file whose header says ``Length Units,Meters``), about 100 times
  in centimetres, about 1/1000 in metres read as millimetres.  Anything outside
  :data:`SCALE_RANGE` is refused (:class:`~facemesh.errors.CaptureFormatError`).
  It runs before the registration, which cannot fit a face 1000 times too big
  (its gates are in metres) and would fail slowly with a message that does not
  say why.  :func:`check_scale` applies the same rule to a fitted scale, e.g.
  ``Registration.transform.scale``.
* :func:`check_layout` - after labelling: a template whose labels the capture
  does not hold (``face19`` on a 14-marker take) is refused
  (:class:`~facemesh.errors.TemplateError`) when at least
  :data:`MAX_NEVER_SEEN` labels, and at least a fifth of the template's, are
  never found in any frame.  One label never seen (a marker that fell off) is
  allowed: the output has that label empty.  A template with fewer labels than
  the capture's markers (``face14`` on a 19-marker take) is not an error: the
  labels are right, and the extra markers are kept as unlabelled points.

:func:`check_capture` runs the checks that need no labelling.  All checks are
cheap (a sample of at most ``sample`` frames) and have no side effects.
"""

from __future__ import annotations

import numpy as np

from facemesh.capture import Capture
from facemesh.core.numerics import robust_centres
from facemesh.errors import CaptureFormatError, LabellingError, TemplateError
from facemesh.template import Template, load_template, stock_templates

__all__ = [
    "check_capture",
    "check_points",
    "check_units",
    "check_scale",
    "check_layout",
    "face_scale",
    "MIN_POINTS",
    "SCALE_RANGE",
    "MAX_NEVER_SEEN",
]

#: Fewest points in one frame that a template can be fitted to.
MIN_POINTS = 4
#: Plausible size of a face relative to its template (a child to a large adult,
#: with a generous margin); outside it the positions are in the wrong unit.
SCALE_RANGE = (0.25, 4.0)
#: Labels never seen in a take from which a template is refused as the wrong one
#: for the layout (together with a fifth of its labels).
MAX_NEVER_SEEN = 2

_UNIT_HINTS = (
    (1000.0, "millimetres"),
    (100.0, "centimetres"),
    (0.01, "metres read as centimetres"),
    (0.001, "metres read as millimetres"),
)


def _template(template) -> Template:
    """The template to compare with; the first stock one when none is given."""
    return load_template(template if template is not None else stock_templates()[0])


def _radius(template: Template) -> float:
    """RMS distance of the template's markers from their centroid, metres."""
    c = template.neutral - template.neutral.mean(0)
    return float(np.sqrt((c**2).sum(1).mean()))


def _path(capture: Capture, path):
    return path if path is not None else capture.source


def check_points(capture: Capture, template=None, *, path=None) -> int:
    """Refuse a capture that never shows enough points to fit a template to.

    Parameters
    ----------
    capture : Capture
        ``points : (F, M, 3) float``, NaN = not seen.
    template : Template or str, optional
        Named in the message; default the first stock template.
    path : str, optional
        The file named in the message; default ``capture.source``.

    Returns
    -------
    int
        The largest number of points seen in one frame.

    Raises
    ------
    LabellingError
        When no frame has :data:`MIN_POINTS` points (including a capture with
        no seen points at all).
    """
    most = int(capture.seen.sum(1).max(initial=0))
    if most < MIN_POINTS:
        what = "no seen points" if most == 0 else f"at most {most} point{'s' if most != 1 else ''} in a frame"
        fit = "a template" if template is None else f"template {_template(template).name!r}"
        raise LabellingError(
            f"the capture has {what}; fitting {fit} needs at least "
            f"{MIN_POINTS} points in one frame", path=_path(capture, path))
    return most


def face_scale(capture: Capture, template=None, *, sample: int = 64) -> float:
    """The size of the face in a capture relative to a template.

    Parameters
    ----------
    capture : Capture
        ``points : (F, M, 3) float``, NaN = not seen.
    template : Template or str, optional
        Default: the first stock template (the stock faces are about the same
        size).
    sample : int
        Frames looked at, spread evenly over those with the most points.

    Returns
    -------
    float
        Median over the sampled frames of the robust RMS spread of the points
        (points farther than 3 times the median distance from the centre, such
        as far reflections, left out) over the template's RMS radius; about 1
        for a face in metres, NaN when no frame has :data:`MIN_POINTS` points.
    """
    tpl = _template(template)
    seen = capture.seen
    counts = seen.sum(1)
    top = counts.max(initial=0)
    if top < MIN_POINTS:
        return float("nan")
    # frames with nearly as many points as the fullest ones: whole faces
    frames = np.flatnonzero(counts >= max(MIN_POINTS, int(np.ceil(0.75 * top))))
    frames = frames[np.linspace(0, len(frames) - 1, min(sample, len(frames))).astype(int)]
    P = capture.points[frames]
    P = np.where(seen[frames][..., None], P, np.nan)
    return float(np.median(robust_centres(P)[1])) / _radius(tpl)


def check_scale(scale: float, *, template=None, path=None, units: str | None = None,
                what: str = "the face") -> float:
    """Refuse a face size (relative to its template) that means the wrong unit.

    Parameters
    ----------
    scale : float
        Size of the face over the template's, e.g. :func:`face_scale` or
        ``Registration.transform.scale``.
    template : Template or str, optional
        Named in the message; None: the comparison is with the first stock
        template, called "a human face".
    path : str, optional
        The file named in the message.
    units : str, optional
        The unit the file says it is in (its ``Length Units``), quoted in the
        message.
    what : str
        What was measured, for the message.

    Returns
    -------
    float
        ``scale``, when it is within :data:`SCALE_RANGE` (or not finite: nothing
        to judge).

    Raises
    ------
    CaptureFormatError
        ``the face is 1012 times the size of a human face: the positions look
        like millimetres, but Length Units says Meters; ...`` (``of template
        'face14'`` when a template is given).
    """
    lo, hi = SCALE_RANGE
    if not np.isfinite(scale) or lo <= scale <= hi:
        return scale
    face = "a human face" if template is None else f"template {_template(template).name!r}"
    factor, hint = min(_UNIT_HINTS, key=lambda u: abs(np.log10(scale / u[0])))
    said = f"Length Units says {units}" if units else "the file gives no Length Units (read as metres)"
    times = f"{scale:.0f} times" if scale >= 10 else (f"{scale:.2f} times" if scale >= 0.1 else f"1/{1 / scale:.0f} of")
    if abs(np.log10(scale / factor)) < 0.5:
        why = f"the positions look like {hint}, but {said}"
        fix = ("re-export the take in metres or correct its Length Units"
               if factor > 1 else "correct its Length Units")
    else:
        why = f"the positions are not in metres ({said})"
        fix = "re-export the take in metres"
    raise CaptureFormatError(f"{what} is {times} the size of {face}: {why}; {fix}", path=path)


def check_units(capture: Capture, template=None, *, path=None) -> float:
    """Refuse a capture whose face size says its positions are not in metres.

    Parameters
    ----------
    capture : Capture
        ``points : (F, M, 3) float``; its ``metadata["Length Units"]`` is quoted.
    template : Template or str, optional
        Default: the first stock template.
    path : str, optional
        The file named in the message; default ``capture.source``.

    Returns
    -------
    float
        :func:`face_scale` (NaN when no frame has enough points).

    Raises
    ------
    CaptureFormatError
        When the face is outside :data:`SCALE_RANGE` times the template's size.
    """
    scale = face_scale(capture, template)
    return check_scale(scale, template=template, path=_path(capture, path),
                       units=capture.metadata.get("Length Units") or None)


def check_capture(capture: Capture, template=None, *, path=None) -> float:
    """The checks before labelling: :func:`check_points`, then :func:`check_units`.

    Returns
    -------
    float
        The face scale (see :func:`face_scale`).
    """
    check_points(capture, template, path=path)
    return check_units(capture, template, path=path)


def check_layout(result, *, path=None) -> None:
    """Refuse a labelling whose template does not fit the capture's layout.

    Parameters
    ----------
    result : LabelResult
        ``stats.seen : (N,) float``, the fraction of frames each label was seen.
    path : str, optional
        The file named in the message; default ``result.capture.source``.

    Raises
    ------
    TemplateError
        When at least :data:`MAX_NEVER_SEEN` labels, and at least a fifth of
        the template's, are never seen: ``template 'face19' does not fit this
        capture: 5 of its 19 labels are never found (REye, LEye, CBrow, Nose,
        Chin); the capture has about 14 points per frame; ...``.
    """
    tpl = result.template
    seen = np.asarray(result.stats.seen)
    never = [l for l, s in zip(tpl.labels, seen) if not s > 0]
    N = tpl.n_labels
    if len(never) < MAX_NEVER_SEEN or len(never) * 5 < N:
        return
    counts = result.capture.seen.sum(1)
    typical = int(np.median(counts[counts > 0])) if counts.any() else 0
    raise TemplateError(
        f"template {tpl.name!r} does not fit this capture: {len(never)} of its {N} labels "
        f"are never found ({', '.join(never)}); the capture has about {typical} points per "
        "frame; choose the template of its marker layout, or leave the template out to "
        "pick the one that fits best",
        path=path if path is not None else result.capture.source)
