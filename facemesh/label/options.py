"""The labeller's options, with what each number means and why it has its value."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

from facemesh.errors import LabellingError

__all__ = ["LabelOptions"]

#: Options that must be strictly positive (the rest may be 0 to switch a mechanism off).
_POSITIVE = {"gate", "link_gate", "leave_frames", "max_iterations", "seeds", "chunk_frames", "overlap"}


@dataclass(frozen=True)
class LabelOptions:
    """Options of :func:`facemesh.label.label_capture`.

    Distances are in metres and scale with nothing: they are about markers
    on a human face (8-15 mm apart), not about the size of the capture volume.

    Attributes
    ----------
    gate : float
        Largest distance of a labelled point from where the other markers
        predict it (the prediction error of a well-predicted marker is 1-2 mm;
        markers are 8 mm or more apart).
    link_gate : float
        Largest frame-to-frame motion of one marker relative to the head
        (lips move up to about 5 mm a frame at 60 Hz).
    gate_growth : float
        Labels the others predict less well (lips, jaw) get gates up to this
        many times ``gate``, from their own residuals.
    relaxed : float
        A free tracklet that is a label's best candidate and at least twice
        as near to it (in gates) as to any other label may lie beyond the
        label's gate: distances count at most this many gates, so it reaches
        half of it (1.25 gates by default; the prediction of a label not yet
        seen in that part of the take can be off by more than the gate).
    leave : float
        A labelled point farther than this many times its label's gate from
        its prediction, for ``leave_frames`` frames in a row, has left the
        face (a marker falling off): its tracklet is cut there.
    leave_frames : int
        See ``leave``.
    home : bool
        A point within its gate of its label's mean head-fixed place is not
        leaving the face, however far its prediction (a shape model
        extrapolating an expression its fitted frames never showed).
    handover : float
        A marker that fell off and was stuck back within this distance of its
        old place gets its label back (see
        :func:`facemesh.label._hindsight.handover`).
    max_iterations : int
        Rounds of head pose, shape model and assignment.
    seeds : int
        Frames the template is registered on, independently, before the
        labelling starts; they must agree (see :mod:`facemesh.label.offline`).
    chunk_frames, overlap : int
        Long takes are labelled in windows of ``chunk_frames`` frames (fewer
        for layouts with many markers, so memory stays bounded), each starting
        ``overlap`` frames (at least 30) into the one before and taking its
        labels from there.
    bridge : int
        Close gaps of up to this many frames in a tracklet where the
        continuation is unambiguous (0: never).
    across : int
        Link tracklets across runs of up to this many dropped frames (frames
        with no points at all), with the head's motion over the run taken out,
        where most points link unambiguously (0: never; see
        :func:`facemesh.label.tracklets.link_tracklets`).
    compensate : bool
        Link again, with the head's motion taken out, where fast motion broke
        the links (a head shake, a face sliding out of view).
    contact : float
        Cut tracklets where two points come within this distance (metres,
        about a marker's diameter) and where they part again (a blink), so
        that the labeller, not the linker, says which marker left the
        contact (0: never).
    robust_pose : bool
        Re-weight the head pose against markers far from the rigid fit.
    anchor : bool
        Anchor the prediction of a label not seen to its own nearest seen frame.
    swap_split : bool
        Cut a labelled tracklet where another label fits it clearly better.
    contest : bool
        Cut out the few frames in which other tracklets hold the label a long
        unlabelled tracklet fits (a trajectory carried across to a
        neighbouring marker in a blink or a lip merge).
    correct : bool
        Give a label to a long-lived unlabelled point that fits it clearly
        better than the label's marker, by where the other labels and the
        face's symmetry put it (an extra marker took the label).
    breaks : bool
        Register again after each break (a frame that no labelled tracklet
        reaches from before it: frames dropped for longer than ``across``,
        the face gone from the view) and keep the labels that follow when the
        whole take supports them better.
    reseed : int
        Register again, at most this many times per window, where most points
        went unlabelled (the face left the view and came back).

    Each mechanism can be switched off (``relaxed=1``, ``leave=inf``,
    ``handover=0``, ``seeds=1``, ``gate_growth=1`` and the switches above),
    which is how ``benchmarks/ablation.py`` measures what each one is for.
    """

    gate: float = 0.008
    link_gate: float = 0.012
    gate_growth: float = 2.5
    relaxed: float = 2.5
    leave: float = 2.5
    leave_frames: int = 3
    home: bool = True
    handover: float = 0.03
    max_iterations: int = 6
    seeds: int = 5
    chunk_frames: int = 8192
    overlap: int = 300
    bridge: int = 10
    across: int = 20
    compensate: bool = True
    contact: float = 0.004
    robust_pose: bool = True
    anchor: bool = True
    swap_split: bool = True
    contest: bool = True
    correct: bool = True
    breaks: bool = True
    reseed: int = 4

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool):
                continue
            least = 1 if f.name in ("relaxed", "gate_growth", "leave") else 0
            if not v >= least or (f.name in _POSITIVE and not v > 0):
                raise LabellingError(f"option {f.name} must be {'positive' if least == 0 else 'at least 1'}; "
                                     f"got {v!r}")

    def updated(self, **changes) -> "LabelOptions":
        """A copy with some options changed (``None`` values are ignored).

        Raises
        ------
        LabellingError
            On an unknown option, with the closest known name.
        """
        known = {f.name for f in fields(self)}
        for k in changes:
            if k not in known:
                import difflib

                near = difflib.get_close_matches(k, sorted(known), n=1)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                raise LabellingError(f"unknown labelling option {k!r}{hint}")
        return replace(self, **{k: v for k, v in changes.items() if v is not None})
