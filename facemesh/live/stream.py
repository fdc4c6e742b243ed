"""Labelled frames and head pose from a NatNet server, one frame at a time.

:func:`stream` connects to a server and yields a :class:`LiveFrame` per frame
of data, in frame-number order: the labeller's :class:`FrameLabels` and the
head pose.  Any labeller with ``push(points (K, 3), time) -> FrameLabels``
plugs in (default :class:`facemesh.label.OnlineLabeller`); its optional
``reset()`` is called when the server restarts or was silent for long, and
its ``rate`` attribute, if any, follows the stream's frame rate.

Without a template, the stream picks one as ``facemesh label`` does
(:func:`facemesh.label.choose_template`) from the first :data:`CHOOSE`
seconds of frames, which are then labelled late; no stock template that fits
raises :class:`~facemesh.errors.RegistrationError`.  A template that does
not fit the face raises :class:`~facemesh.errors.LabellingError` at the end
of the labeller's warm-up (:class:`facemesh.label.OnlineLabeller`).

The stream outlives the server: while no frame comes it asks to connect
again every second, and it says what happened through ``on_event`` and the
counters in :attr:`LiveStream.stats`.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from facemesh.core.numerics import similarity_fit_batch
from facemesh.core.shape import quaternions
from facemesh.errors import FacemeshError, LabellingError, RegistrationError
from facemesh.label.online import robust_kabsch
from facemesh.live import net
from facemesh.live import protocol as P
from facemesh.live.client import Connection, LiveStats, Sequencer

__all__ = ["HeadPose", "LiveFrame", "LiveStream", "stream", "HeadPoser"]

SILENCE = 0.5  # seconds without a frame before the stream is called silent
RETRY = 1.0  # seconds between connection requests while silent
RESET_AFTER = 2.0  # seconds of silence after which the labeller starts afresh
KEEPALIVE = 1.0
CHOOSE = 1.0  # seconds of frames the template is chosen from, when none is given
RATE_EVERY = 16  # frames between looks at the measured frame rate


@dataclass(frozen=True)
class HeadPose:
    """Rigid head pose: head coordinates (the template's axes: face toward
    -Z, subject's right +X, Y up; metres) to capture coordinates.

    Attributes
    ----------
    quaternion : (4,) float
        ``qx, qy, qz, qw`` with ``qw >= 0``; NaN when unknown.
    translation : (3,) float, metres; NaN when unknown
    rotation : (3, 3) float; NaN when unknown
    valid : bool
        Fitted to at least three near-rigid markers in this frame.
    """

    quaternion: np.ndarray
    translation: np.ndarray
    rotation: np.ndarray
    valid: bool


_NO_POSE = HeadPose(np.full(4, np.nan), np.full(3, np.nan), np.full((3, 3), np.nan), False)


class HeadPoser:
    """Head pose of labelled frames from the template's near-rigid markers.

    The head frame is the template's, scaled to the subject: on the first
    registered frame the face shape is taken from the labeller's
    registration (``registration.transform`` and ``.fitted``) when it has
    one, else from a similarity fit of the template to that frame; each
    frame's pose is then a weighted rigid fit of that shape to the labelled
    markers, refitted without a marker that strays from it
    (:func:`facemesh.label.online.robust_kabsch`).
    """

    def __init__(self, template, *, min_markers: int = 3):
        self.template = template
        self.weights = template.rigid_weights()
        self.min_markers = int(min_markers)
        self.reset()

    def reset(self) -> None:
        self.reference = None

    def _learn(self, positions: np.ndarray, registration) -> None:
        tr = getattr(registration, "transform", None)
        fitted = getattr(registration, "fitted", None)
        if tr is not None and fitted is not None and np.shape(fitted) == positions.shape:
            self.reference = (np.asarray(fitted, float) - tr.translation) @ tr.rotation
            return
        w = np.where(np.isfinite(positions).all(1), self.weights, 0.0)
        if (w > 0).sum() < self.min_markers:
            return
        _, _, s = similarity_fit_batch(self.template.neutral[None], positions[None], w[None], scale=True)
        self.reference = s[0] * self.template.neutral

    def pose(self, positions: np.ndarray, registration=None) -> HeadPose:
        """Pose of one labelled frame ``positions`` (N, 3), NaN = not seen."""
        if self.reference is None:
            self._learn(positions, registration)
            if self.reference is None:
                return _NO_POSE
        w = np.where(np.isfinite(positions[:, 0]), self.weights, 0.0)
        k = np.flatnonzero(w > 0)
        if len(k) < self.min_markers:
            return _NO_POSE
        R, t = robust_kabsch(self.reference[k], positions[k], w[k])
        return HeadPose(quaternions(R), t, R, True)


@dataclass(frozen=True)
class LiveFrame:
    """One published frame.

    Attributes
    ----------
    frame : int
        NatNet frame number.
    timestamp : float
        NatNet timestamp, seconds (server clock).
    labels : FrameLabels
        What the labeller said; ``labels.positions`` (N, 3) in template
        label order, NaN = not seen.
    pose : HeadPose
    points : (K, 3) float
        The points given to the labeller (ordered by marker id when the
        server sends ids).
    ids : (K,) int
        Their NatNet marker ids (-1 where none).
    received_ns : int
        When the packet arrived (``CLOCK_REALTIME`` ns, kernel time where
        available).
    segment : int
        0, then one more each time the server restarted.
    """

    frame: int
    timestamp: float
    labels: object
    pose: HeadPose
    points: np.ndarray
    ids: np.ndarray
    received_ns: int
    segment: int


class LiveStream:
    """Iterate over labelled frames from a NatNet server.

    Parameters
    ----------
    server : str
        Address of Motive (or ``facemesh replay``).
    template : Template or str, optional
        Stock name, path or template; default the labeller's, else the stock
        template that fits the first :data:`CHOOSE` seconds best.
    labeller : object, optional
        ``push(points, time) -> FrameLabels``; default
        ``OnlineLabeller(template, rate=<stream rate>)``.
    multicast, group, interface, command_port, data_port
        See :class:`facemesh.live.client.Connection`.
    rate : float, optional
        Frame rate to assume; default the server's answer to ``FrameRate``,
        else measured from the timestamps.
    idle : float, optional
        Stop iterating after this many seconds without a frame; default never.
    on_event : callable, optional
        ``on_event(kind, message)`` for ``"connected"``, ``"silent"``,
        ``"resumed"``, ``"reconnect"``, ``"restart"``, ``"rate"``,
        ``"version"``, ``"model"``, ``"template"``, ``"forced"`` (a template
        that does not fit, labelled with anyway).
    force : bool
        Label even with a template that does not fit the face (the default
        labeller's ``force``).

    Raises
    ------
    LabellingError
        While iterating: the template does not fit the face.
    RegistrationError
        While iterating, with no template given: no stock template fits.
    """

    def __init__(self, server: str = "127.0.0.1", *, template=None, labeller=None, multicast: bool = False,
                 group: str = net.DEFAULT_GROUP, interface: str | None = None, command_port: int = 1510,
                 data_port: int = 1511, rate: float | None = None, idle: float | None = None, on_event=None,
                 force: bool = False):
        from facemesh.template import load_template

        if template is None and getattr(labeller, "template", None) is not None:
            template = labeller.template
        self.template = None if template is None else load_template(template)
        self._labeller = labeller
        self._make_labeller = labeller is None
        self.poser = None if self.template is None else HeadPoser(self.template)
        self._choosing: list = []  # frames held while the template is chosen
        self.force = bool(force)
        self._told = None  # the last verdict reported
        self.connection = Connection(server, multicast=multicast, group=group, interface=interface,
                                     command_port=command_port, data_port=data_port)
        self.stats = LiveStats(rate=float(rate) if rate else None)
        self._rate_fixed = rate is not None
        self.idle = idle
        self.on_event = on_event or (lambda kind, message: None)
        self.sequencer = Sequencer()
        self.segment = 0
        self.ready = False
        self._pending: deque = deque()  # requests awaiting a NAT_RESPONSE
        self._held: deque = deque()  # frames that came before the rate was known
        self._dts: deque = deque(maxlen=64)
        self._n_dts = 0
        self._other_version = (None, 0)
        self._closed = False
        self._info_time = 0.0

    @property
    def labeller(self):
        return self._labeller

    @property
    def labels(self) -> list[str]:
        """The template's labels; empty while it is being chosen."""
        return [] if self.template is None else list(self.template.labels)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self.connection.command is not None:
                self.connection.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _event(self, kind: str, message: str) -> None:
        self.on_event(kind, message)

    # -- connection -----------------------------------------------------------
    def _connect(self) -> None:
        self.connection.send(P.NAT_CONNECT)

    def _on_server_info(self, data: bytes, reconnecting: bool) -> None:
        info = P.decode_server_info(data)
        self.stats.server = info
        self._info_time = time.monotonic()
        if self.stats.version is None or reconnecting:
            self.stats.version = info.natnet_version
        if reconnecting:
            self.sequencer.expect_restart = True
        if info.natnet_version >= (4, 0) and not self.connection.multicast:
            self._request("Bitstream")
        if not self._rate_fixed:
            self._request("FrameRate")
        self.connection.send(P.NAT_REQUEST_MODELDEF)

    def _request(self, text: str) -> None:
        self._pending.append(text.split(",")[0])
        self.connection.send(P.NAT_REQUEST, text)

    def _on_response(self, data: bytes) -> None:
        kind = self._pending.popleft() if self._pending else None
        body = bytes(data[4:])
        if kind == "FrameRate" and len(body) == 4:
            import struct

            rate = struct.unpack("<f", body)[0]
            if np.isfinite(rate) and rate > 0:
                self._set_rate(float(rate), "the server says")
            return
        text = P.decode_response(data)
        if isinstance(text, str) and text.startswith("Bitstream,"):
            try:
                v = P.parse_version(text.split(",", 1)[1])
            except FacemeshError:
                return
            if v != self.stats.version:
                self.stats.version = v
                self._event("version", "streaming NatNet %d.%d" % v)

    def _set_rate(self, rate: float, why: str) -> None:
        old = self.stats.rate
        if old is not None and abs(rate - old) <= 0.02 * old:
            return
        self.stats.rate = rate
        if old is not None:
            self.stats.rate_changes += 1
            self._event("rate", f"frame rate {old:g} -> {rate:g} Hz ({why})")
        if self._labeller is not None and hasattr(self._labeller, "rate"):
            self._labeller.rate = rate

    # -- frames ---------------------------------------------------------------
    def _decode(self, data: bytes):
        """Decode a frame, following a bitstream version that changed."""
        try:
            return P.decode_frame(data, self.stats.version)
        except P.MalformedPacket:
            for v in P.VERSIONS:
                if v == self.stats.version:
                    continue
                try:
                    frame = P.decode_frame(data, v)
                except P.MalformedPacket:
                    continue
                seen, n = self._other_version
                n = n + 1 if seen == v else 1
                self._other_version = (v, n)
                if n >= 3:  # three frames in a row read as another version: it changed
                    self.stats.version = v
                    self.stats.version_changes += 1
                    self._event("version", "the server now streams NatNet %d.%d" % v)
                    return frame
            raise

    def _measure_rate(self, previous: float | None, ts: float) -> None:
        """Follow the frame rate from the last :attr:`_dts` frame steps,
        looked at every :data:`RATE_EVERY` frames (a percentile on every
        frame cost a tenth of a millisecond of each frame's latency)."""
        if previous is not None:
            dt = ts - previous
            if 0 < dt < 1.0:
                self._dts.append(dt)
                self._n_dts += 1
        if not self._rate_fixed and len(self._dts) == self._dts.maxlen and self._n_dts % RATE_EVERY == 0:
            lo, mid, hi = np.percentile(self._dts, (20, 50, 80))
            rate = 1.0 / float(mid)
            steady = hi - lo < 0.05 * mid  # the window holds one rate, not the change between two
            if steady and (self.stats.rate is None or abs(rate - self.stats.rate) > 0.05 * self.stats.rate):
                self._dts.clear()
                self._set_rate(round(rate, 3), "measured from the timestamps")

    @staticmethod
    def _ordered(frame: P.MocapFrame):
        pts, ids = frame.points, frame.ids
        if len(ids) and (ids >= 0).all():
            order = np.argsort(ids, kind="stable")
            pts, ids = pts[order], ids[order]
        return pts, ids

    def _labelled(self, frame: P.MocapFrame, t_ns: int):
        """The labelled frames this frame lets out: itself, or none while the
        template is being chosen, or all the held ones once it is."""
        if self.template is not None:
            yield self._label(frame, t_ns)
            return
        self._choosing.append((frame, t_ns))
        rate = self.stats.rate or 120.0
        if len(self._choosing) < max(8, int(CHOOSE * rate)):
            return
        self._choose(rate)
        held, self._choosing = self._choosing, []
        for f, t in held:
            yield self._label(f, t)

    def _choose(self, rate: float) -> None:
        """Pick the stock template that fits the held frames best."""
        from facemesh.capture import Capture
        from facemesh.label import choose_template

        pts = [self._ordered(f)[0] for f, _ in self._choosing]
        X = np.full((len(pts), max(1, max(len(p) for p in pts)), 3), np.nan)
        for k, p in enumerate(pts):
            X[k, : len(p)] = p
        try:
            tpl, _ = choose_template(Capture(X, rate))
        except RegistrationError as exc:
            raise RegistrationError(exc.problem, path=self._source) from None
        self.template = tpl
        self.poser = HeadPoser(tpl)
        self._event("template", f"template {tpl.name} chosen from the first {len(pts)} frames")

    @property
    def _source(self) -> str:
        return f"NatNet {self.connection.server}"

    def _label(self, frame: P.MocapFrame, t_ns: int) -> LiveFrame:
        if self._labeller is None:
            from facemesh.label import OnlineLabeller

            self._labeller = OnlineLabeller(self.template, rate=self.stats.rate or 120.0, force=self.force)
        pts, ids = self._ordered(frame)
        try:
            labels = self._labeller.push(pts, frame.timestamp)
        except LabellingError as exc:
            raise LabellingError(exc.problem, path=self._source) from None
        verdict = getattr(self._labeller, "verdict", None)
        if verdict is not None and verdict is not self._told and getattr(self._labeller, "force", False):
            self._told = verdict
            for problem in verdict.problems:
                self._event("forced", f"labelling anyway (--force): {problem}")
        pose = self.poser.pose(labels.positions, getattr(self._labeller, "registration", None)) \
            if labels.registered else _NO_POSE
        self.stats.frames += 1
        return LiveFrame(frame.frame, frame.timestamp, labels, pose, pts, ids, t_ns, self.segment)

    def _restart(self, why: str) -> None:
        if self._labeller is not None and hasattr(self._labeller, "reset"):
            self._labeller.reset()
        if self.poser is not None:
            self.poser.reset()
        self._dts.clear()
        self._event("restart", why)

    def _frame(self, data: bytes, t_ns: int):
        """``(MocapFrame, restarted)`` for a frame packet, or ``(None, False)`` if skipped."""
        try:
            frame = self._decode(data)
        except P.MalformedPacket:
            self.stats.malformed += 1
            return None, False
        previous = self.sequencer.last_time
        verdict = self.sequencer.classify(frame.frame, frame.timestamp, self.stats.rate, self.stats,
                                          frame.transmit_stamp)
        if verdict in ("duplicate", "late"):
            return None, False
        if verdict == "restart":
            self.segment += 1
            self._restart(f"the server started again at frame {frame.frame} (segment {self.segment + 1})")
            self.sequencer.classify(frame.frame, frame.timestamp, self.stats.rate, self.stats,
                                    frame.transmit_stamp)
        else:
            self._measure_rate(previous, frame.timestamp)
        return frame, verdict == "restart"

    def __iter__(self):
        return self._run()

    def _is_ready(self, now: float) -> bool:
        if self.stats.rate is not None and (self.stats.server is not None or self._held):
            return True
        if self.stats.server is not None and now - self._info_time > 0.5:
            return True
        return len(self._held) >= 16

    def _run(self):
        conn = self.connection
        if conn.command is None:
            conn.open()
        self._connect()
        now = time.monotonic()
        last_frame = last_connect = last_keepalive = now
        silent = connected_once = False
        try:
            while not self._closed:
                now = time.monotonic()
                if not self.ready and self._is_ready(now):
                    self._become_ready()
                if self._held and self.ready:
                    frame, t_ns = self._held.popleft()
                    for out in self._labelled(frame, t_ns):
                        yield out
                        last_frame = time.monotonic()  # time spent labelling is not silence
                    continue
                if self.idle is not None and now - last_frame > self.idle:
                    return
                quiet = now - last_frame
                if quiet > SILENCE and not silent and connected_once:
                    silent = True
                    self.stats.silences += 1
                    self._event("silent", f"no frames for {quiet:.1f} s; asking {conn.server} again")
                if (silent or self.stats.server is None) and now - last_connect > RETRY:
                    last_connect = now
                    if connected_once:
                        self.stats.reconnects += 1
                    self._connect()
                if not conn.multicast and now - last_keepalive > KEEPALIVE:
                    last_keepalive = now
                    conn.send(P.NAT_KEEPALIVE)
                for data, t_ns in conn.poll(0.05):
                    self.stats.packets += 1
                    try:
                        mid = P.split_message(data)
                    except P.MalformedPacket:
                        self.stats.malformed += 1
                        continue
                    if mid != P.NAT_FRAMEOFDATA:
                        self._control(mid, data, reconnecting=connected_once)
                        continue
                    if self.stats.version is None:
                        self.stats.version = self._guess_version(data)
                    frame, restarted = self._frame(data, t_ns)
                    if frame is None:
                        continue
                    gap = time.monotonic() - last_frame
                    last_frame = time.monotonic()
                    if silent:
                        silent = False
                        self._event("resumed", f"frames again after {gap:.1f} s")
                        if gap > RESET_AFTER and not restarted:
                            self._restart(f"silent for more than {RESET_AFTER:g} s: labelling afresh")
                    connected_once = True
                    if not self.ready:
                        self._held.append((frame, t_ns))
                        continue
                    for out in self._labelled(frame, t_ns):
                        yield out
                        last_frame = time.monotonic()
        finally:
            self.close()

    def _guess_version(self, data: bytes):
        for v in reversed(P.VERSIONS):
            try:
                P.decode_frame(data, v)
                return v
            except P.MalformedPacket:
                continue
        return P.VERSIONS[-1]

    def _become_ready(self) -> None:
        if self.stats.rate is None and len(self._held) >= 2:
            ts = np.array([f.timestamp for f, _ in self._held])
            dt = np.diff(ts)
            dt = dt[dt > 0]
            if len(dt):
                self._set_rate(round(1.0 / float(np.median(dt)), 3), "measured from the timestamps")
        if self.stats.rate is None and self.stats.server is None:
            return
        self.ready = True
        info = self.stats.server
        who = f"{info.application} {'.'.join(map(str, info.application_version[:2]))}" if info else "a server"
        v = "%d.%d" % self.stats.version if self.stats.version else "?"
        rate = f"{self.stats.rate:g} Hz" if self.stats.rate else "rate unknown"
        self._event("connected", f"{who} at {self.connection.server}, NatNet {v}, {rate}")

    def _control(self, mid: int, data: bytes, *, reconnecting: bool) -> None:
        self.stats.other += 1
        try:
            if mid == P.NAT_SERVERINFO:
                self._on_server_info(data, reconnecting)
            elif mid == P.NAT_RESPONSE:
                self._on_response(data)
            elif mid == P.NAT_MODELDEF and self.stats.version is not None:
                self.stats.marker_sets = P.decode_model_def(data, self.stats.version)
                self._event("model", f"{len(self.stats.marker_sets)} marker set(s)")
            elif mid == P.NAT_UNRECOGNIZED_REQUEST and self._pending:
                self._pending.popleft()
        except P.MalformedPacket:
            self.stats.malformed += 1


def stream(server: str = "127.0.0.1", *, template=None, **options) -> LiveStream:
    """Labelled frames and head pose from a NatNet server.

    Parameters
    ----------
    server : str
        Address of Motive or ``facemesh replay``.
    template : Template or str, optional
        Stock name, path or template; default the stock template that fits
        the first second best.
    **options
        See :class:`LiveStream` (``labeller``, ``multicast``, ``rate``,
        ``idle``, ``on_event``, ports...).

    Returns
    -------
    LiveStream
        Iterable of :class:`LiveFrame`; a context manager; its ``stats``
        count what happened.

    Examples
    --------
    >>> from facemesh.live import stream                           # doctest: +SKIP
    >>> with stream("127.0.0.1", template="face19") as frames:    # doctest: +SKIP
    ...     for f in frames:
    ...         print(f.frame, f.labels.positions[0], f.pose.quaternion)
    """
    return LiveStream(server, template=template, **options)
