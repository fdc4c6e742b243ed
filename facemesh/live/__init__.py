"""Live: from a NatNet stream (OptiTrack Motive) to labelled markers and head
pose, published on Lab Streaming Layer.

* :func:`stream` - labelled frames and head pose from a NatNet server, one
  :class:`LiveFrame` at a time, for users who build their own interface
  (:mod:`facemesh.live.stream`);
* :class:`LiveSession` - what ``facemesh live`` runs: the stream published on
  LSL (:class:`LslPublisher`), kept as a labelled Motive CSV and as the raw
  unlabelled stream (:mod:`facemesh.live.session`);
* :class:`ReplayServer` - a NatNet server streaming a recorded capture, with
  injected :class:`Faults`, for tests and demos without Motive
  (:mod:`facemesh.live.replay`).

The NatNet client is the ``natnet`` package (``pip install 'facemesh[live]'``)
for decoding, with its own sockets (:mod:`facemesh.live.client`); LSL is
``pylsl``.  Both are imported only when used.
"""

from facemesh.live.client import LiveStats
from facemesh.live.replay import Faults, ReplayServer, ReplayStats
from facemesh.live.session import FrameCollector, LiveSession, LiveSummary
from facemesh.live.stream import HeadPose, LiveFrame, LiveStream, stream

__all__ = [
    "stream",
    "LiveStream",
    "LiveFrame",
    "HeadPose",
    "LiveStats",
    "LiveSession",
    "LiveSummary",
    "FrameCollector",
    "ReplayServer",
    "ReplayStats",
    "Faults",
    "LslPublisher",
]


def __getattr__(name):
    if name == "LslPublisher":  # imports nothing heavy, but keep pylsl out until asked
        from facemesh.live.lsl import LslPublisher

        return LslPublisher
    raise AttributeError(name)
