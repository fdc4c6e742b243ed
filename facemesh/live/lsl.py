"""Publish labelled frames on Lab Streaming Layer (``pylsl``, whose wheel
ships liblsl).

One stream of type ``Mocap``, ``double64`` channels: the NatNet frame number,
then each label's X, Y, Z in metres (NaN where not seen), then the head pose
(``qx qy qz qw`` and ``tx ty tz`` in metres).  Channel labels, types and
units are in the stream's XML description (``<channels>``, as the XDF MoCap
meta-data convention has them), with the template's labels under
``<setup><markers>``.

Each sample's timestamp is the NatNet frame's timestamp mapped onto LSL's
clock (:class:`ClockMap`): ``timestamp + offset``, the offset being the
smallest ``arrival - timestamp`` over the last seconds, so samples keep
Motive's frame spacing (no network jitter) and stay comparable with other
LSL streams on the same clock.

LSL finds streams by multicast and broadcast.  :data:`LOOPBACK_CONFIG` is a
liblsl configuration that keeps discovery on this machine; point the
``LSLAPICFG`` environment variable at a file holding it (see
:func:`write_loopback_config`) before ``pylsl`` is first imported.
"""

from __future__ import annotations

import ctypes
import time
from collections import deque
from pathlib import Path

import numpy as np

from facemesh.core.atomic import write_atomic
from facemesh.errors import require

__all__ = ["LOOPBACK_CONFIG", "write_loopback_config", "channels", "ClockMap", "LslPublisher"]

#: liblsl configuration that keeps stream discovery on this machine.
LOOPBACK_CONFIG = """\
; facemesh: keep Lab Streaming Layer discovery on this machine
[ports]
IPv6 = disable
[multicast]
ResolveScope = machine
[lab]
KnownPeers = {127.0.0.1}
[log]
level = -2
"""

POSE_CHANNELS = (("Head_qx", "OrientationX", "normalized"), ("Head_qy", "OrientationY", "normalized"),
                 ("Head_qz", "OrientationZ", "normalized"), ("Head_qw", "OrientationW", "normalized"),
                 ("Head_tx", "PositionX", "meters"), ("Head_ty", "PositionY", "meters"),
                 ("Head_tz", "PositionZ", "meters"))


def write_loopback_config(path) -> Path:
    """Write :data:`LOOPBACK_CONFIG` to ``path`` (for ``LSLAPICFG``)."""
    return write_atomic(path, LOOPBACK_CONFIG)


def channels(labels) -> list[tuple[str, str, str]]:
    """``(label, type, unit)`` of every channel, in sample order."""
    out = [("Frame", "FrameNumber", "frames")]
    for lab in labels:
        out += [(f"{lab}_X", "PositionX", "meters"), (f"{lab}_Y", "PositionY", "meters"),
                (f"{lab}_Z", "PositionZ", "meters")]
    return out + list(POSE_CHANNELS)


class ClockMap:
    """NatNet timestamps onto LSL's clock: ``t + min(arrival - t)`` over a
    sliding window of ``window`` seconds of frames."""

    def __init__(self, *, window: float = 5.0):
        self.window = float(window)
        self.reset()

    def reset(self) -> None:
        self._mins: deque = deque()  # (timestamp, offset), offsets increasing

    def map(self, timestamp: float, arrival: float) -> float:
        if self._mins and timestamp < self._mins[-1][0]:
            self.reset()  # the server's clock went back
        off = arrival - timestamp
        while self._mins and self._mins[-1][1] >= off:
            self._mins.pop()
        self._mins.append((timestamp, off))
        while self._mins[0][0] < timestamp - self.window:
            self._mins.popleft()
        return timestamp + self._mins[0][1]


class LslPublisher:
    """A ``Mocap`` LSL outlet for labelled frames.

    Parameters
    ----------
    labels : list of str
        Template labels, in channel order.
    name : str
        Stream name.
    rate : float, optional
        Nominal rate, Hz (irregular when unknown).
    source_id : str, optional
        Lets recipients reconnect after a restart of ``facemesh live``.
    template : str
        Template name, written in the description.
    """

    def __init__(self, labels, *, name: str = "facemesh", rate: float | None = None,
                 source_id: str | None = None, template: str = "", server: str = ""):
        lsl = require("pylsl", "live", "publishing to Lab Streaming Layer")
        self.labels = list(labels)
        chans = channels(self.labels)
        self.n_channels = len(chans)
        info = lsl.StreamInfo(name, "Mocap", self.n_channels, float(rate) if rate else lsl.IRREGULAR_RATE,
                              "double64", source_id or f"facemesh-{name}-{template}")
        desc = info.desc()
        node = desc.append_child("channels")
        for label, kind, unit in chans:
            ch = node.append_child("channel")
            ch.append_child_value("label", label)
            ch.append_child_value("type", kind)
            ch.append_child_value("unit", unit)
            if kind.startswith("Position") and not label.startswith("Head_"):
                ch.append_child_value("marker", label[:-2])
        markers = desc.append_child("setup").append_child("markers")
        for lab in self.labels:
            markers.append_child("marker").append_child_value("label", lab)
        acq = desc.append_child("acquisition")
        acq.append_child_value("manufacturer", "facemesh")
        acq.append_child_value("model", f"facemesh live, template {template}".strip())
        acq.append_child_value("source", f"NatNet {server}".strip())
        acq.append_child_value("timestamps", "NatNet frame timestamp + min(arrival - timestamp) over 5 s")
        ref = desc.append_child("reference")
        ref.append_child_value("axes", "Motive: Y up; head frame: face toward -Z, subject's right +X")
        ref.append_child_value("missing", "NaN")
        self._lsl = lsl
        self.outlet = lsl.StreamOutlet(info, 0, 60)
        self.clock = ClockMap()
        # the sample lives in a ctypes array that liblsl reads in place: no list, no copy per frame
        self._buffer = (ctypes.c_double * self.n_channels)()
        self.sample = np.frombuffer(self._buffer, np.float64)
        self.sample[:] = np.nan
        self._push_raw = getattr(self.outlet, "do_push_sample", None)  # pylsl's binding of lsl_push_sample_dtp
        self._handle = getattr(getattr(lsl, "util", None), "handle_error", None)
        if self._push_raw is None or self._handle is None or not hasattr(self.outlet, "obj"):
            self._push_raw = None  # another pylsl: its push_sample

    def sample_of(self, frame) -> np.ndarray:
        """The channel values of a :class:`~facemesh.live.stream.LiveFrame`."""
        s = self.sample
        s[0] = frame.frame
        s[1:1 + 3 * len(self.labels)] = frame.labels.positions.reshape(-1)
        s[-7:-3] = frame.pose.quaternion
        s[-3:] = frame.pose.translation
        return s

    def push(self, frame) -> np.ndarray:
        """Publish one frame; returns the sample pushed."""
        s = self.sample_of(frame)
        arrival = self._lsl.local_clock() - (time.time_ns() - frame.received_ns) * 1e-9
        stamp = self.clock.map(frame.timestamp, arrival)
        if self._push_raw is None:
            self.outlet.push_sample(s.tolist(), stamp)
        else:  # what push_sample does, without building a list and a ctypes array each frame
            self._handle(self._push_raw(self.outlet.obj, self._buffer, ctypes.c_double(stamp), ctypes.c_int(1)))
        return s

    def close(self) -> None:
        """Close the outlet (recipients see the stream end)."""
        outlet, self.outlet = getattr(self, "outlet", None), None
        if outlet is not None:
            del outlet
