"""How good each label is: a per-label quality report.

:func:`label_quality` gathers, for every label of a labelling and/or a gap
fill, the fraction of frames it was seen, its gaps and the longest one, the
samples filled and how, re-identifications, swaps repaired, the labelling
residual, the fill model's error and a confidence, as a JSON-ready dict.
:func:`write_quality` stores it beside an output (``take.csv`` ->
``take.quality.json``) atomically; :func:`format_quality` makes the table the
command line prints.

The report::

    {
      "format": "facemesh-quality", "version": 1,
      "template": "face19", "frames": 3184, "rate": 90.0,
      "registration": {"rms_mm": 1.42, "confidence": 0.91},   # or null
      "max_gap_s": 1.0,                                        # or null
      "codes": {"0": "missing", "1": "measured", ...},
      "capture": "take.csv",                                   # the file it describes (written by write_quality)
      "labels": {
        "Nose": {
          "seen_pct": 98.2,           # frames measured, %
          "gaps": 3,                  # runs of frames not measured
          "longest_gap": 40,          # frames
          "longest_gap_s": 0.444,
          "interpolated": 12,         # samples filled by PCHIP
          "predicted": 45,            # samples filled by the shape model
          "unfilled": 0,              # samples left missing
          "reidentified": 3,          # null without a labelling
          "swaps_repaired": 0,        # null without a labelling
          "residual_mm": 0.31,        # labelling residual; null if unknown
          "model_rms_mm": 0.42,       # fill model's cross-validated error
          "confidence": 0.89          # share of frames with a trustworthy position
        }, ...
      }
    }

``confidence`` (0 to 1) is the share of the take's frames in which the label
has a position to trust, from the samples' status alone, so it means the same
after ``facemesh label --fill`` as after ``facemesh fill`` of the written file:
measured and interpolated samples count 1, samples predicted by the shape
model ``exp(-(model_rms / 1.5 mm)^2)``, missing samples 0.  What the labelling
knows besides (the seed registration, the residuals, re-identifications and
swaps) has its own fields.  ``model_rms_mm`` is the shape model's
cross-validated error: the RMS distance of a measured sample from the model's
prediction of it from the other markers of its frame.  :data:`LEGEND` says
it in the words the command line prints under the table.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from facemesh.core.numerics import runs
from facemesh.core.status import (
    INTERPOLATED,
    MEASURED,
    MISSING,
    PREDICTED,
    STATUS_CODES,
)
from facemesh.core.atomic import write_atomic
from facemesh.errors import FacemeshError

__all__ = ["label_quality", "write_quality", "quality_path", "remove_stale_quality", "format_quality", "FORMAT",
           "VERSION", "LEGEND"]

FORMAT = "facemesh-quality"
#: 2: ``confidence`` is the status-based share alone (1 also multiplied in the
#: registration confidence and the residual, when a labelling was given).
VERSION = 2

#: Scale of the confidence of a predicted sample, metres.
PREDICTED_SCALE = 1.5e-3

#: What the columns of :func:`format_quality`'s table mean, printed under it.
LEGEND = (
    "seen %: frames measured; gaps, longest: runs of frames not measured (longest in frames); "
    "interp: samples interpolated (PCHIP); pred: samples predicted by the shape model; unfilled: samples "
    "left missing; re-id, swaps: re-identifications and swaps repaired while labelling (- without a "
    "labelling); resid mm: labelling residual; model mm: the shape model's cross-validated error "
    "(predicting a measured sample from the rest of its frame); conf: share of frames with a position "
    f"to trust (measured and interpolated 1, predicted exp(-(model mm / {PREDICTED_SCALE * 1000:g})^2), "
    "missing 0)"
)


def _mm(value) -> float | None:
    v = float(value)
    return round(v * 1000, 3) if np.isfinite(v) else None


def _gap_stats(measured: np.ndarray):
    """Per column of ``measured`` (F, N) bool: number of gaps and longest gap (frames)."""
    N = measured.shape[1]
    col, start, stop = runs(~measured)
    gaps = np.bincount(col, minlength=N)
    longest = np.zeros(N, np.int64)
    np.maximum.at(longest, col, stop - start)
    return gaps, longest


def label_quality(*, labelling=None, filled=None) -> dict:
    """The per-label quality report (see the module docstring).

    Parameters
    ----------
    labelling : LabelResult, optional
        Gives re-identifications, swaps repaired, residuals and the
        registration.
    filled : FilledCapture or FillResult, optional
        Gives the status of every sample (what was filled, and how) and the
        fill model's error.  Without it, the labelling's seen samples count as
        measured and nothing as filled.

    Returns
    -------
    dict
        JSON-ready.

    Raises
    ------
    FacemeshError
        When neither is given, or they disagree on labels or frames.
    """
    fill = getattr(filled, "fill", filled)
    if labelling is None and fill is None:
        raise FacemeshError("label_quality needs a labelling, a fill or both")
    if fill is not None:
        labels, status, rate = list(fill.labels), np.asarray(fill.status), float(fill.rate)
        template = fill.template
    else:
        labels = list(labelling.labels)
        status = np.where(labelling.assignment >= 0, MEASURED, MISSING).astype(np.uint8)
        rate, template = float(labelling.capture.rate), labelling.template.name
    F, N = status.shape
    if labelling is not None and (list(labelling.labels) != labels or labelling.assignment.shape != (F, N)):
        raise FacemeshError(
            f"the labelling ({labelling.template.name}, {labelling.assignment.shape[0]} frames) and the fill "
            f"({template}, {F} frames) are not of the same take and template")
    measured = status == MEASURED
    gaps, longest = _gap_stats(measured)
    counts = {name: (status == code).sum(0) for name, code in
              (("measured", MEASURED), ("interpolated", INTERPOLATED), ("predicted", PREDICTED),
               ("unfilled", MISSING))}
    model_rms = np.full(N, np.nan) if fill is None else np.asarray(fill.model_rms, float)
    registration = None
    if labelling is not None:
        registration = {"rms_mm": _mm(labelling.registration.rms),
                        "confidence": round(float(labelling.registration.confidence), 3)}
    trust_pred = np.where(np.isfinite(model_rms), np.exp(-(np.nan_to_num(model_rms) / PREDICTED_SCALE) ** 2), 0.0)
    out = {}
    for k, label in enumerate(labels):
        resid = float(labelling.stats.residual[k]) if labelling is not None else np.nan
        usable = (counts["measured"][k] + counts["interpolated"][k] + counts["predicted"][k] * trust_pred[k]) / max(F, 1)
        out[label] = {
            "seen_pct": round(100.0 * counts["measured"][k] / max(F, 1), 2),
            "gaps": int(gaps[k]),
            "longest_gap": int(longest[k]),
            "longest_gap_s": round(float(longest[k]) / rate, 3),
            "interpolated": int(counts["interpolated"][k]),
            "predicted": int(counts["predicted"][k]),
            "unfilled": int(counts["unfilled"][k]),
            "reidentified": None if labelling is None else int(labelling.stats.reidentified[k]),
            "swaps_repaired": None if labelling is None else int(labelling.stats.swaps_repaired[k]),
            "residual_mm": _mm(resid),
            "model_rms_mm": _mm(model_rms[k]),
            "confidence": round(float(usable), 3),
        }
    return {
        "format": FORMAT,
        "version": VERSION,
        "template": template,
        "frames": int(F),
        "rate": rate,
        "registration": registration,
        "max_gap_s": None if fill is None else fill.max_gap,
        "codes": {str(c): n for c, n in STATUS_CODES.items()},
        "labels": out,
    }


def quality_path(path) -> Path:
    """The quality report beside an output: ``take.csv`` -> ``take.quality.json``."""
    p = Path(path)
    return p.with_name(p.stem + ".quality.json")


def write_quality(report: dict, output) -> Path:
    """Write ``report`` as JSON beside ``output`` (:func:`quality_path`), atomically,
    with ``"capture"``: the name of ``output`` (``take.csv`` and ``take.c3d``
    would share ``take.quality.json``; the command line refuses to replace the
    report of another file).

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    FacemeshError
        ``cannot write: <reason>`` when the file cannot be written.
    """
    report = {**report, "capture": Path(output).name}  # the file it describes (x.csv and x.c3d share it)
    return write_atomic(quality_path(output), json.dumps(report, indent=1) + "\n")


def remove_stale_quality(output) -> bool:
    """Remove the quality report an earlier run left beside ``output`` (it
    describes a file that is being replaced without one), as the writers do
    with a stale status sidecar.

    Returns
    -------
    bool
        Whether there was one.

    Raises
    ------
    FacemeshError
        When it cannot be removed.
    """
    q = quality_path(output)
    try:
        q.unlink()
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise FacemeshError(f"cannot remove the old quality report: {exc.strerror or exc}", path=q) from None
    return True


def format_quality(report: dict, *, legend: bool = True) -> str:
    """The report as a text table, one row per label, and (``legend``) what
    its columns mean (:data:`LEGEND`, wrapped to 100 columns)."""
    w = max([12] + [len(n) for n in report["labels"]])  # the label column fits the longest name
    head = (f"{'label':<{w}} {'seen %':>7} {'gaps':>5} {'longest':>8} {'interp':>7} {'pred':>6} "
            f"{'unfilled':>8} {'re-id':>6} {'swaps':>6} {'resid mm':>9} {'model mm':>9} {'conf':>5}")

    def cell(v, fmt):
        width = int(fmt.lstrip(">").split(".")[0])
        return "-".rjust(width) if v is None else format(v, fmt)

    rows = [head]
    for name, d in report["labels"].items():
        rows.append(
            f"{name:<{w}} {d['seen_pct']:>7.2f} {d['gaps']:>5} {d['longest_gap']:>8} {d['interpolated']:>7} "
            f"{d['predicted']:>6} {d['unfilled']:>8} {cell(d['reidentified'], '>6')} "
            f"{cell(d['swaps_repaired'], '>6')} {cell(d['residual_mm'], '>9.2f')} "
            f"{cell(d['model_rms_mm'], '>9.2f')} {d['confidence']:>5.2f}")
    if legend:
        import textwrap

        rows += [""] + textwrap.wrap(LEGEND, 100)
    return "\n".join(rows)
