"""Labelling: unlabelled capture -> labelled capture.

* :func:`label_capture` - offline, with hindsight over the whole take
  (:mod:`facemesh.label.offline`);
* :class:`OnlineLabeller` - live, one frame at a time, for streams such as
  OptiTrack NatNet; :func:`label_forward` runs it over a recorded capture
  (:mod:`facemesh.label.online`).
"""

from facemesh.label.offline import (
    LabelResult,
    LabelStats,
    Tracklets,
    choose_template,
    label_capture,
    link_tracklets,
)
from facemesh.label.online import FrameLabels, OnlineLabeller, label_forward

__all__ = [
    "LabelResult",
    "LabelStats",
    "Tracklets",
    "choose_template",
    "label_capture",
    "link_tracklets",
    "OnlineLabeller",
    "FrameLabels",
    "label_forward",
]
