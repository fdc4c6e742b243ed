"""A live session: a labelled stream published on LSL, what was published
kept as a labelled Motive CSV, the raw stream kept as an unlabelled one.

:class:`LiveSession` is what ``facemesh live`` runs.  Outputs are written at
the end (also on Ctrl-C), whole or not at all
(:func:`facemesh.io.write_motive_csv`).  When the server restarted during the
session, each later segment goes to its own file (``LIVE-2.csv``, ...), so
that every file's frame numbers are the server's and increase.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from facemesh.capture import Capture
from facemesh.errors import FacemeshError
from facemesh.live.stream import LiveStream

__all__ = ["Latency", "FrameCollector", "LabelledRecorder", "RawRecorder", "LiveSession", "LiveSummary", "status_line",
           "segment_path", "set_realtime"]


def set_realtime(priority: int = 10) -> None:
    """Run this thread (and the threads it starts later, such as LSL's) under
    the real-time ``SCHED_FIFO`` policy, so other work on a busy machine does
    not delay frames.  The loop blocks on its sockets, so it does not starve
    the machine.

    Raises
    ------
    FacemeshError
        When the platform has no ``SCHED_FIFO`` or the user may not use it
        (it needs root or ``CAP_SYS_NICE``).
    """
    import os

    if not hasattr(os, "sched_setscheduler"):
        raise FacemeshError("real-time scheduling is not available on this platform")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (OSError, ValueError) as exc:
        raise FacemeshError(f"cannot use real-time scheduling (needs root or CAP_SYS_NICE): "
                            f"{getattr(exc, 'strerror', None) or exc}") from None


def segment_path(path, segment: int) -> Path:
    """``LIVE.csv`` for segment 0, ``LIVE-2.csv`` for segment 1, ..."""
    path = Path(path)
    return path if segment == 0 else path.with_name(f"{path.stem}-{segment + 1}{path.suffix}")


class Latency:
    """Packet-in to sample-out latencies, milliseconds, kept in a numpy
    array that grows by doubling (8 bytes a frame, not a Python float)."""

    def __init__(self):
        self._values = np.empty(4096)
        self._n = 0

    @property
    def values(self) -> np.ndarray:
        """(n,) float, milliseconds, in the order the frames were published."""
        return self._values[: self._n]

    def add(self, received_ns: int) -> float:
        ms = (time.time_ns() - received_ns) * 1e-6
        if self._n == len(self._values):
            self._values = np.concatenate([self._values, np.empty(len(self._values))])
        self._values[self._n] = ms
        self._n += 1
        return ms

    def percentile(self, q: float, *, last: int | None = None) -> float:
        v = self.values[-last:] if last else self.values
        return float(np.percentile(v, q)) if len(v) else float("nan")


class _Segments:
    def __init__(self):
        self.segments: dict[int, dict] = {}

    def _seg(self, k: int) -> dict:
        return self.segments.setdefault(k, {"frames": [], "times": [], "rows": []})


class LabelledRecorder(_Segments):
    """The labelled frames as published: frame number, time, (N, 3) positions."""

    def add(self, frame) -> None:
        s = self._seg(frame.segment)
        s["frames"].append(frame.frame)
        s["times"].append(frame.timestamp)
        s["rows"].append(np.asarray(frame.labels.positions, np.float64).copy())

    def write(self, path, *, labels, template_name: str, rate: float, source: str = "") -> list[Path]:
        from facemesh import io

        out = []
        for k, s in sorted(self.segments.items()):
            p = segment_path(path, k)
            cap = Capture(np.stack(s["rows"]), rate, frames=np.array(s["frames"]), times=np.array(s["times"]),
                          names=list(labels), metadata={"Take Name": p.stem, "facemesh live source": source,
                                                        "facemesh live segment": str(k + 1)})
            out.append(io.write_motive_csv(p, cap, set_name=template_name))
        return out


class RawRecorder(_Segments):
    """The raw stream: every point with its NatNet marker id, one column per id
    (``Unlabeled:<id>``); frames without ids (the legacy unlabelled list) get
    one column per position in the packet."""

    def add(self, frame) -> None:
        s = self._seg(frame.segment)
        s["frames"].append(frame.frame)
        s["times"].append(frame.timestamp)
        ids = np.asarray(frame.ids, np.int64)
        if len(ids) and (ids < 0).any():
            ids = -1 - np.arange(len(ids))  # slots
        s["rows"].append((ids.copy(), np.asarray(frame.points, np.float32).copy()))

    @staticmethod
    def _name(i: int) -> str:
        if i < 0:
            return f"Unlabeled:slot{-1 - i}"
        return f"Unlabeled:{i}" if i >> 16 == 0 else f"Unlabeled:{i >> 16}.{i & 0xFFFF}"

    def write(self, path, *, rate: float, source: str = "") -> list[Path]:
        from facemesh import io

        out = []
        for k, s in sorted(self.segments.items()):
            cols = np.unique(np.concatenate([ids for ids, _ in s["rows"]] + [np.zeros(0, np.int64)]))
            cols = np.concatenate([cols[cols >= 0], cols[cols < 0][::-1]])
            where = {int(c): j for j, c in enumerate(cols)}
            P = np.full((len(s["rows"]), max(len(cols), 1), 3), np.nan)
            for f, (ids, pts) in enumerate(s["rows"]):
                if len(ids):
                    P[f, [where[int(i)] for i in ids]] = pts
            names = [self._name(int(c)) for c in cols] or ["Unlabeled:none"]
            p = segment_path(path, k)
            cap = Capture(P, rate, frames=np.array(s["frames"]), times=np.array(s["times"]), names=names,
                          ids=[("%d:%d" % (c >> 16, c & 0xFFFF)) if c >= 0 else "" for c in cols] or [""],
                          metadata={"Take Name": p.stem, "facemesh live source": source,
                                    "facemesh live segment": str(k + 1)})
            out.append(io.write_motive_csv(p, cap))
        return out


class FrameCollector:
    """Python's cyclic garbage collector run between frames, not inside one.

    While a session runs, the objects made before it (modules, the
    template, the labeller's set-up) are frozen out of the collector's
    reach (``gc.freeze``) and automatic collection is off; after each
    published frame :meth:`after_frame` collects the young generations when
    automatic collection would have (Python's own thresholds), so a
    collection delays no frame's way from packet to sample.  Leaving
    restores the collector as it was.  Automatic collection is off for the
    whole process meanwhile (``gc`` has no per-thread switch).

    Examples
    --------
    A loop of one's own over :func:`facemesh.live.stream`:

    >>> from facemesh.live import FrameCollector, stream              # doctest: +SKIP
    >>> with FrameCollector() as gc_, stream("127.0.0.1", template="face19") as frames:  # doctest: +SKIP
    ...     for f in frames:
    ...         send(f.labels.positions, f.pose.quaternion)
    ...         gc_.after_frame()
    """

    def __enter__(self) -> "FrameCollector":
        import gc

        self._gc = gc
        self._was_enabled = gc.isenabled()
        self._was_frozen = gc.get_freeze_count() > 0  # the caller froze objects: leave them frozen
        self._collections = 0
        gc.collect()
        gc.freeze()
        gc.disable()
        return self

    def after_frame(self) -> None:
        gc = self._gc
        t0, t1, t2 = gc.get_threshold()
        if t0 and gc.get_count()[0] > t0:
            self._collections += 1
            n = self._collections
            gc.collect(2 if t1 and t2 and n % (t1 * t2) == 0 else 1 if t1 and n % t1 == 0 else 0)

    def __exit__(self, *exc) -> bool:
        if not self._was_frozen:
            self._gc.unfreeze()
        if self._was_enabled:
            self._gc.enable()
        return False


@dataclass
class LiveSummary:
    """What a session did."""

    stats: object
    latency_ms: dict
    written: list = field(default_factory=list)
    seconds: float = 0.0
    published: int = 0


def status_line(stats, latency: Latency, *, fps: float, seen: int, n_labels: int) -> str:
    """``240.0 fps | labels 19/19 | latency 0.41/0.92 ms | dropped 0 ...``."""
    p50, p99 = latency.percentile(50, last=512), latency.percentile(99, last=512)
    extra = "".join(f" | {name} {getattr(stats, name)}" for name in
                    ("late", "duplicates", "malformed", "restarts", "silences") if getattr(stats, name))
    return (f"{fps:6.1f} fps | labels {seen}/{n_labels} | latency p50 {p50:.2f} p99 {p99:.2f} ms"
            f" | dropped {stats.dropped}{extra}")


class LiveSession:
    """Label a NatNet stream, publish it on LSL, keep what was published.

    Parameters
    ----------
    server : str
    template : Template or str, optional
        Default: the stock template that fits the first second best (see
        :class:`LiveStream`).
    lsl : str, optional
        LSL stream name; ``None`` publishes nothing.
    output, record : path, optional
        Labelled output and raw record (Motive-layout CSVs), written at the end.
    duration : float, optional
        Stop after this many seconds.
    on_event : callable, optional
        ``on_event(kind, message)``, see :class:`LiveStream`.
    on_status : callable, optional
        ``on_status(line)`` about four times a second.
    **options
        Passed to :class:`LiveStream`.
    """

    def __init__(self, server: str = "127.0.0.1", *, template=None, lsl: str | None = "facemesh", output=None,
                 record=None, duration: float | None = None, on_event=None, on_status=None, **options):
        for p in (output, record):
            if p is not None and not Path(p).parent.is_dir():
                raise FacemeshError("the output folder does not exist", path=p)
        self.lsl_name = lsl
        self.output = None if output is None else Path(output)
        self.record = None if record is None else Path(record)
        self.duration = duration
        self._user_event = on_event or (lambda kind, message: None)
        self.on_status = on_status
        self.stream = LiveStream(server, template=template, on_event=self._event, **options)
        self.publisher = None
        self.latency = Latency()
        self.labelled = LabelledRecorder() if output is not None else None
        self.raw = RawRecorder() if record is not None else None
        self.published = 0

    def _event(self, kind: str, message: str) -> None:
        if kind == "connected" and self.publisher is None:
            self._open_publisher()
        if kind == "restart" and self.publisher is not None:
            self.publisher.clock.reset()
        self._user_event(kind, message)

    def _open_publisher(self) -> None:
        if self.lsl_name is None or self.stream.template is None:  # opened once the template is chosen
            return
        from facemesh.live.lsl import LslPublisher

        self.publisher = LslPublisher(self.stream.labels, name=self.lsl_name, rate=self.stream.stats.rate,
                                      template=self.stream.template.name, server=self.stream.connection.server)

    def _handle(self, frame) -> None:
        if self.publisher is None and self.lsl_name is not None:
            self._open_publisher()
        if self.publisher is not None:
            self.publisher.push(frame)
        self.latency.add(frame.received_ns)
        if self.labelled is not None:
            self.labelled.add(frame)
        if self.raw is not None:
            self.raw.add(frame)
        self.published += 1

    def run(self) -> LiveSummary:
        """Run until ``duration``, the stream's ``idle`` limit or Ctrl-C; then
        close the LSL outlet and write the outputs.

        Raises
        ------
        LabellingError, RegistrationError
            The template does not fit the face (or no stock template does);
            the outlet is closed and nothing is written.
        """
        start = time.monotonic()
        last_status, count0 = start, 0
        try:
            with FrameCollector() as collector:
                for frame in self.stream:
                    self._handle(frame)
                    collector.after_frame()
                    now = time.monotonic()
                    if self.on_status is not None and now - last_status > 0.25:
                        last_status, count0 = self._status(frame, now, last_status, count0)
                    if self.duration is not None and now - start >= self.duration:
                        break
        except KeyboardInterrupt:
            pass
        finally:
            self.stream.close()
            if self.publisher is not None:
                self.publisher.close()
        written = self._write()
        lat = {q: self.latency.percentile(q) for q in (50, 99)}
        return LiveSummary(self.stream.stats, lat, written, time.monotonic() - start, self.published)

    def _status(self, frame, now: float, last_status: float, count0: int) -> tuple[float, int]:
        """Hand the status line to ``on_status``; the time and count it was made at."""
        seen = int(np.isfinite(frame.labels.positions).all(1).sum())
        fps = (self.published - count0) / (now - last_status)
        self.on_status(status_line(self.stream.stats, self.latency, fps=fps, seen=seen,
                                   n_labels=len(self.stream.labels)))
        return now, self.published

    def _write(self) -> list[Path]:
        rate = self.stream.stats.rate or 120.0
        src = f"NatNet {self.stream.connection.server}"
        out = []
        if self.labelled is not None and self.labelled.segments and self.stream.template is not None:
            out += self.labelled.write(self.output, labels=self.stream.labels,
                                       template_name=self.stream.template.name, rate=rate, source=src)
        if self.raw is not None and self.raw.segments:
            out += self.raw.write(self.record, rate=rate, source=src)
        return out
