"""The capture: marker positions over time.

Convention, used throughout facemesh: time is the first axis, positions are in
metres, and NaN means "not seen".  ``points[f, m]`` is the position of point
``m`` (a capture column: a Motive trajectory fragment, a labelled marker, or an
unlabelled point) in frame ``f``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from facemesh.core.numerics import seen_rows
from facemesh.core.validation import as_points, did_you_mean
from facemesh.errors import FacemeshError, TemplateError

__all__ = ["Capture", "UNLABELED", "UnknownLabelError"]

#: Name prefix Motive gives to unlabelled points (``Unlabeled:123``).
UNLABELED = "Unlabeled"


class UnknownLabelError(TemplateError, KeyError):
    """A marker label the capture has no column for (a :class:`KeyError` too,
    as for a missing column of a pandas DataFrame)."""

    __str__ = BaseException.__str__  # KeyError's would quote the message


@dataclass(eq=False, repr=False)
class Capture:
    """A capture: points over time.

    ``len(capture)`` is its number of frames; ``capture[10:20]`` (a slice,
    or an array of frame indices or a boolean mask over frames) is a capture
    of those frames; ``capture["Chin"]`` is one marker's ``(F, 3)``
    positions and ``capture[["Chin", "Nose"]]`` several markers' ``(F, N,
    3)``; :meth:`to_dataframe` gives a pandas DataFrame.

    Parameters
    ----------
    points : (F, M, 3) float, metres, NaN = not seen
        Positions of every point in every frame.
    rate : float
        Frame rate in Hz.
    frames : (F,) int, optional
        Frame numbers; default ``0..F-1``. They need not start at 0.
    times : (F,) float, optional
        Time of each frame in seconds; default ``frames / rate``.
    names : list of str, optional
        One name per point column, e.g. ``"Unlabeled:457"`` or
        ``"face19:RBrowOut"``; default ``Unlabeled:0..M-1``.
    ids : list of str, optional
        One id per point column (Motive's hex ids); default empty strings.
    metadata : dict of str to str, optional
        Header key/value pairs of the source file (``Format Version``,
        ``Take Name``, ...).
    source : str, optional
        The file the capture was read from.
    status : (F, M) uint8, optional
        Per-sample status flags written by facemesh (see
        :mod:`facemesh.core.status`); ``None`` for raw captures.

    Examples
    --------
    >>> cap = Capture(np.zeros((900, 3, 3)), 90.0, names=["face14:Nose", "face14:Chin", "Unlabeled:7"])
    >>> cap
    Capture(900 frames at 90 Hz (10.00 s), 3 points: 2 labelled (face14: Nose, Chin), 1 unlabelled)
    >>> len(cap), cap["Chin"].shape, cap[100:200].n_frames
    (900, (900, 3), 100)
    """

    points: np.ndarray
    rate: float
    frames: np.ndarray | None = None
    times: np.ndarray | None = None
    names: list[str] | None = None
    ids: list[str] | None = None
    metadata: dict = field(default_factory=dict)
    source: str | None = None
    status: np.ndarray | None = None

    def __post_init__(self):
        self.points = as_points(self.points, "points", ndim=3)
        F, M, _ = self.points.shape
        if not np.isfinite(self.rate) or self.rate <= 0:
            raise FacemeshError(f"rate must be a positive number of Hz; got {self.rate!r}")
        self.rate = float(self.rate)
        if self.frames is None:
            self.frames = np.arange(F, dtype=np.int64)
        self.frames = np.asarray(self.frames, dtype=np.int64)
        if self.times is None:
            self.times = self.frames / self.rate
        self.times = np.asarray(self.times, dtype=float)
        if self.names is None:
            self.names = [f"{UNLABELED}:{m}" for m in range(M)]
        self.names = [str(n) for n in self.names]
        if self.ids is None:
            self.ids = [""] * M
        self.ids = [str(i) for i in self.ids]
        for what, n in (("frames", len(self.frames)), ("times", len(self.times))):
            if n != F:
                raise FacemeshError(f"{what} must have one entry per frame ({F}); got {n}")
        for what, n in (("names", len(self.names)), ("ids", len(self.ids))):
            if n != M:
                raise FacemeshError(f"{what} must have one entry per point ({M}); got {n}")
        if self.status is not None:
            self.status = np.asarray(self.status, dtype=np.uint8)
            if self.status.shape != (F, M):
                raise FacemeshError(
                    f"status must have shape ({F}, {M}); got {self.status.shape}"
                )

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return self.points.shape[0]

    @property
    def n_points(self) -> int:
        """Number of point columns M."""
        return self.points.shape[1]

    @property
    def seen(self) -> np.ndarray:
        """(F, M) bool: where a point was seen."""
        return seen_rows(self.points)

    @property
    def labels(self) -> list[str | None]:
        """The marker label of each column (``"face19:Nose"`` -> ``"Nose"``), or
        ``None`` for unlabelled points."""
        out = []
        for n in self.names:
            base = n.split(":")[-1] if ":" in n else n
            out.append(None if n.startswith(UNLABELED) or not base else base)
        return out

    def __len__(self) -> int:
        """The number of frames, as for a pandas DataFrame."""
        return self.n_frames

    def __repr__(self) -> str:
        F, M = self.points.shape[:2]
        labels = [l for l in self.labels if l is not None]
        sets = {n.rsplit(":", 1)[0] for n, l in zip(self.names, self.labels) if l is not None and ":" in n}
        shown = ", ".join(labels[:6]) + (f", ... {labels[-1]}" if len(labels) > 7 else
                                         f", {labels[6]}" if len(labels) == 7 else "")
        text = f"Capture({F} frames at {self.rate:g} Hz ({F / self.rate:.2f} s), {M} points"
        if labels:
            where = f"{next(iter(sets))}: " if len(sets) == 1 else ""
            text += f": {len(labels)} labelled ({where}{shown}), {M - len(labels)} unlabelled"
        if self.status is not None:
            text += ", with status flags"
        if self.source:
            from pathlib import Path

            text += f", source={Path(self.source).name!r}"
        return text + ")"

    def __getitem__(self, key):
        """``capture["Chin"]``: (F, 3) positions; ``capture[["Chin", "Nose"]]``:
        (F, N, 3); ``capture[10:20]`` (or an array of frame indices, or a
        boolean mask over frames): a capture of those frames.

        Raises
        ------
        UnknownLabelError
            For a label no column has (with the closest labels it has).
        FacemeshError
            For any other key.
        """
        if isinstance(key, str) or (isinstance(key, (list, tuple)) and key and
                                    all(isinstance(k, str) for k in key)):
            return self.marker_positions(key)
        if isinstance(key, slice):
            return self._frames(np.arange(self.n_frames)[key])
        arr = np.asarray(key)
        if arr.ndim == 1 and arr.dtype == bool:
            if len(arr) != self.n_frames:
                raise FacemeshError(f"a frame mask must have one entry per frame ({self.n_frames}); got {len(arr)}")
            return self._frames(np.flatnonzero(arr))
        if arr.ndim == 1 and np.issubdtype(arr.dtype, np.integer):
            F = self.n_frames
            if arr.size and (arr.min() < -F or arr.max() >= F):
                raise FacemeshError(f"frame indices must be within -{F}..{F - 1}; got {arr.min()}..{arr.max()}")
            return self._frames(arr % F if F else arr)
        if np.ndim(key) == 0 and np.issubdtype(arr.dtype, np.integer):
            raise FacemeshError(f"capture[{key}]: frames are sliced, capture[{key}:{int(key) + 1}] for one "
                                f"frame; its positions are capture.points[{key}]")
        got = repr(key) if np.ndim(key) == 0 else f"a {arr.dtype} array of shape {arr.shape}"
        raise FacemeshError("index a Capture by a label (capture['Chin']), a list of labels, or frames "
                            f"(capture[10:20], an array of frame indices or a boolean mask); got {got}")

    def _frames(self, rows: np.ndarray) -> "Capture":
        """A capture of the frames ``rows`` (indices), every column kept."""
        return Capture(
            self.points[rows], self.rate, frames=self.frames[rows], times=self.times[rows],
            names=list(self.names), ids=list(self.ids), metadata=dict(self.metadata), source=self.source,
            status=None if self.status is None else self.status[rows],
        )

    def to_dataframe(self):
        """The capture as a pandas DataFrame.

        Returns
        -------
        pandas.DataFrame
            One row per frame, indexed by ``(frame, time)`` (the capture's
            frame numbers and seconds); columns ``(marker, axis)``: each
            labelled column under its label (``"Chin"``), other columns under
            their name (``"Unlabeled:12"``), axes ``X``, ``Y``, ``Z``; metres,
            NaN = not seen.  ``df["Chin"]`` is one marker's X, Y, Z;
            ``df.reset_index()`` gives Motive's Frame and Time columns.

        Examples
        --------
        >>> cap = Capture(np.zeros((3, 2, 3)), 90.0, names=["face14:Nose", "Unlabeled:7"])
        >>> df = cap.to_dataframe()
        >>> df.shape, list(df["Nose"].columns), list(df.index.names)
        ((3, 6), ['X', 'Y', 'Z'], ['frame', 'time'])
        """
        import pandas as pd

        F, M, _ = self.points.shape
        names = [l if l is not None else n for n, l in zip(self.names, self.labels)]
        columns = pd.MultiIndex.from_tuples([(n, a) for n in names for a in "XYZ"], names=["marker", "axis"])
        index = pd.MultiIndex.from_arrays([self.frames, self.times], names=["frame", "time"])
        return pd.DataFrame(self.points.reshape(F, 3 * M), index=index, columns=columns)

    def label_columns(self, labels) -> np.ndarray:
        """The column holding each label: the one label-to-column map of facemesh.

        Parameters
        ----------
        labels : str or sequence of str
            Marker labels; a column matches when its label (the part of its
            name after the last ``:``) equals one.

        Returns
        -------
        (N,) int, or int for one label given as a str
            In the order of ``labels``; -1 for a label no column has.

        Raises
        ------
        TemplateError
            When one of ``labels`` is in two columns.

        Examples
        --------
        >>> cap = Capture(np.zeros((1, 3, 3)), 90.0, names=["face14:Nose", "Unlabeled:4", "Chin"])
        >>> cap.label_columns(["Chin", "Nose", "LEye"])
        array([ 2,  0, -1])
        >>> int(cap.label_columns("Chin"))
        2
        """
        if isinstance(labels, str):
            return self.label_columns([labels])[0]
        labels = list(labels)
        want = set(labels)
        index: dict[str, int] = {}
        for m, l in enumerate(self.labels):
            if l not in want:
                continue
            if l in index:
                raise TemplateError(
                    f"label {l!r} is in two columns ({self.names[index[l]]!r} and {self.names[m]!r})",
                    path=self.source)
            index[l] = m
        return np.array([index.get(l, -1) for l in labels], dtype=np.int64).reshape(-1)

    def marker_positions(self, labels, *, missing: str = "raise") -> np.ndarray:
        """Positions of the named markers, e.g. a template's labels.

        Parameters
        ----------
        labels : str or sequence of str
            Marker labels (see :meth:`label_columns`).  One label as a str
            gives that marker's ``(F, 3)``.
        missing : {"raise", "nan"}
            A label no column has: raise :class:`UnknownLabelError` (with the
            closest labels the capture has), or give all-NaN positions (a
            template's labels on a capture that lacks some).

        Returns
        -------
        (F, N, 3) float, NaN = not seen
            In the order of ``labels``; ``(F, 3)`` for one label as a str.

        Raises
        ------
        UnknownLabelError
            For a label no column has, unless ``missing="nan"``.
        TemplateError
            When one of ``labels`` is in two columns.

        Examples
        --------
        >>> cap = Capture(np.zeros((5, 2, 3)), 90.0, names=["face14:Nose", "face14:Chin"])
        >>> cap.marker_positions("Chin").shape, cap.marker_positions(["Nose", "Chin"]).shape
        ((5, 3), (5, 2, 3))
        >>> cap.marker_positions("Chni")  # doctest: +IGNORE_EXCEPTION_DETAIL
        Traceback (most recent call last):
        UnknownLabelError: the capture has no marker 'Chni'; did you mean 'Chin'?
        """
        if missing not in ("raise", "nan"):
            raise FacemeshError(f"missing must be 'raise' or 'nan'; got {missing!r}")
        if isinstance(labels, str):
            return self.marker_positions([labels], missing=missing)[:, 0]
        labels = list(labels)
        cols = self.label_columns(labels)
        if missing == "raise" and (cols < 0).any():
            raise self.unknown_label(labels[int(np.argmax(cols < 0))])
        out = np.full((self.n_frames, len(cols), 3), np.nan)
        out[:, cols >= 0] = self.points[:, cols[cols >= 0]]
        return out

    def unknown_label(self, label: str) -> UnknownLabelError:
        """The error for a label no column has, naming the closest labels there are."""
        have = [l for l in self.labels if l is not None]
        hint = did_you_mean(label, have)
        if not hint:
            hint = (f"; its labels are {', '.join(have[:8])}{', ...' if len(have) > 8 else ''}" if have
                    else "; it has no labelled markers (label it first with `facemesh label`)")
        return UnknownLabelError(f"the capture has no marker {label!r}{hint}", path=self.source)

    def select(self, columns) -> "Capture":
        """A capture of the given point columns only (same frames)."""
        columns = list(columns)
        return Capture(
            self.points[:, columns],
            self.rate,
            frames=self.frames,
            times=self.times,
            names=[self.names[c] for c in columns],
            ids=[self.ids[c] for c in columns],
            metadata=dict(self.metadata),
            source=self.source,
            status=None if self.status is None else self.status[:, columns],
        )
