"""NatNet messages: what a server sends (encoders) and what a client reads.

The client side decodes with the maintained ``natnet`` package (PyPI,
``natnet.DataFrame``, ``natnet.ServerInfo``, ``natnet.DataDescriptions``),
read through :class:`LittleEndianBuffer`, which fixes two of its limits:

* it reads with the platform's native sizes, so its ``uint64`` is 4 bytes on
  Windows; NatNet is little-endian with fixed sizes;
* it does not read the NatNet 4 frame suffix's precision timestamp (8 bytes
  before the frame parameters), so the suffix is read here from the end of
  the packet instead.

The server side (:func:`encode_frame` and friends) writes NatNet 3.0, 3.1,
4.0 and 4.1 bitstreams for :mod:`facemesh.live.replay`.  The layout follows
OptiTrack's NatNet SDK Python sample (``NatNetClient.py``): a 4-byte header
(``uint16`` message id, ``uint16`` payload size), then for a frame of data:
frame number; marker sets; legacy "other" (unlabelled) markers; rigid bodies;
skeletons; assets (4.1+); labelled markers (id, position, size, ``int16``
parameters, residual); force plates; devices; suffix (timecode, sub-timecode,
``double`` timestamp, three ``uint64`` high-resolution stamps, a precision
timestamp from 4.0 on as the SDK sample reads it, ``int16`` parameters).  From
4.1 every list's count is followed by its size in bytes.

References
----------
.. [1] OptiTrack NatNet SDK 4.1, ``Samples/PythonClient/NatNetClient.py``.
.. [2] T. Schneider, ``natnet`` 0.3.0 (python-natnet-client), MIT licence.
"""

from __future__ import annotations

import functools
import struct
from dataclasses import dataclass

import numpy as np

from facemesh.errors import FacemeshError, require

__all__ = [
    "NAT_CONNECT", "NAT_SERVERINFO", "NAT_REQUEST", "NAT_RESPONSE", "NAT_REQUEST_MODELDEF",
    "NAT_MODELDEF", "NAT_REQUEST_FRAMEOFDATA", "NAT_FRAMEOFDATA", "NAT_MESSAGESTRING",
    "NAT_DISCONNECT", "NAT_KEEPALIVE", "NAT_UNRECOGNIZED_REQUEST", "VERSIONS",
    "MalformedPacket", "ServerInfo", "MocapFrame", "MarkerSet",
    "message", "split_message", "request", "encode_server_info", "encode_model_def",
    "encode_frame", "encode_response", "decode_server_info", "decode_model_def",
    "decode_frame", "decode_response", "parse_version",
]

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100

#: Bitstream versions the encoders write.
VERSIONS = ((3, 0), (3, 1), (4, 0), (4, 1))

#: Labelled-marker parameter bits (``sMarker.params`` in the SDK).
OCCLUDED, PC_SOLVED, MODEL_SOLVED, HAS_MODEL, UNLABELED, ACTIVE = 0x01, 0x02, 0x04, 0x08, 0x10, 0x20

_HEADER = struct.Struct("<HH")
_I32 = struct.Struct("<i")
_U32 = struct.Struct("<I")
_LABELLED = struct.Struct("<I3ffhf")  # id, x y z, size, params, residual
_SUFFIX3 = struct.Struct("<IIdQQQh")
_SUFFIX4 = struct.Struct("<IIdQQQIIh")
_MAX_PAYLOAD = 0xFFFF


class MalformedPacket(FacemeshError):
    """A packet that does not decode as the NatNet message it claims to be."""


def parse_version(text) -> tuple[int, int]:
    """``"4.1"`` or ``(4, 1)`` -> ``(4, 1)``, one of :data:`VERSIONS`."""
    try:
        v = tuple(int(x) for x in (text.split(".") if isinstance(text, str) else text))[:2]
        v = (v + (0,))[:2]
    except (TypeError, ValueError):
        v = None
    if v not in VERSIONS:
        raise FacemeshError(f"NatNet version must be one of {', '.join('%d.%d' % x for x in VERSIONS)}; got {text!r}")
    return v


@dataclass(frozen=True)
class MarkerSet:
    """A named marker set of a model definition (``sMarkerSetDescription``)."""

    name: str
    markers: tuple


@dataclass(frozen=True)
class ServerInfo:
    """The reply to ``NAT_CONNECT`` (``sServerDescription``)."""

    application: str
    application_version: tuple
    natnet_version: tuple
    clock_frequency: int | None = None
    data_port: int | None = None
    multicast: bool | None = None
    multicast_group: str | None = None


@dataclass(frozen=True)
class MocapFrame:
    """The markers of one frame of data.

    Attributes
    ----------
    frame : int
        NatNet frame number.
    timestamp : float
        Server time, seconds.
    points : (K, 3) float
        Marker positions seen in this frame (occluded markers left out).
    ids : (K,) int
        ``model_id << 16 | marker_id`` of each point, or -1 where the server
        gave none (legacy unlabelled list).
    model_ids : (K,) int
        0 for unlabelled points.
    recording, models_changed : bool
        Suffix flags.
    transmit_stamp : int
        The suffix's high-resolution transmit stamp (server clock ticks).
    """

    frame: int
    timestamp: float
    points: np.ndarray
    ids: np.ndarray
    model_ids: np.ndarray
    recording: bool
    models_changed: bool
    transmit_stamp: int


# ----------------------------------------------------------------- encoding
def message(message_id: int, payload: bytes = b"") -> bytes:
    """A NatNet message: ``uint16`` id, ``uint16`` payload size, payload."""
    if len(payload) > _MAX_PAYLOAD:
        raise FacemeshError(f"a NatNet message holds at most {_MAX_PAYLOAD} bytes; got {len(payload)}")
    return _HEADER.pack(message_id, len(payload)) + payload


def request(message_id: int, text: str = "", *, version=(4, 1)) -> bytes:
    """A client request as the SDK sample sends it (``NAT_CONNECT`` carries
    ``"Ping"`` and the client's NatNet version at bytes 265-268)."""
    if message_id == NAT_CONNECT:
        body = bytearray(270)
        body[0:4] = b"Ping"
        body[265:269] = bytes((*version, 0, 0)[:4])
        return message(NAT_CONNECT, bytes(body) + b"\0")
    if message_id in (NAT_REQUEST_MODELDEF, NAT_REQUEST_FRAMEOFDATA, NAT_KEEPALIVE, NAT_DISCONNECT):
        return message(message_id)
    return message(message_id, text.encode("utf-8") + b"\0")


def encode_server_info(info: ServerInfo) -> bytes:
    name = info.application.encode("utf-8")[:255].ljust(256, b"\0")
    body = name + bytes((*info.application_version, 0, 0, 0, 0)[:4]) + bytes((*info.natnet_version, 0, 0, 0, 0)[:4])
    if info.natnet_version[0] >= 3:
        group = bytes(int(x) for x in (info.multicast_group or "0.0.0.0").split("."))
        body += struct.pack("<QH?", info.clock_frequency or 0, info.data_port or 0, bool(info.multicast)) + group
    return message(NAT_SERVERINFO, body)


def _cstr(text: str) -> bytes:
    return text.encode("utf-8").replace(b"\0", b"") + b"\0"


def _section(count: int, body: bytes, version) -> bytes:
    """A list: its count, its size in bytes from 4.1 on, its body."""
    head = _I32.pack(count)
    if version >= (4, 1):
        head += _I32.pack(len(body))
    return head + body


def encode_model_def(marker_sets, version) -> bytes:
    """``NAT_MODELDEF`` with marker-set descriptions only."""
    body = b""
    for ms in marker_sets:
        content = _cstr(ms.name) + _I32.pack(len(ms.markers)) + b"".join(_cstr(m) for m in ms.markers)
        body += _I32.pack(0) + (_I32.pack(len(content)) if version >= (4, 1) else b"") + content
    return message(NAT_MODELDEF, _I32.pack(len(marker_sets)) + body)


def encode_frame(frame: int, timestamp: float, points: np.ndarray, ids: np.ndarray, *, version,
                 marker_sets=(), transmit_stamp: int = 0, legacy: bool | None = None) -> bytes:
    """One ``NAT_FRAMEOFDATA`` message.

    Parameters
    ----------
    frame : int
    timestamp : float, seconds
    points : (K, 3) float
        The frame's seen markers.
    ids : (K,) int
        ``model_id << 16 | marker_id``; model 0 marks an unlabelled point.
    version : (int, int)
    marker_sets : sequence of (str, (S, 3) float)
        Labelled marker sets and their positions (NaN = not seen).
    legacy : bool, optional
        Also list the unlabelled points in the legacy "other markers" list;
        default for 3.x only (Motive 3 leaves it empty).
    """
    version = tuple(version)
    pts = np.asarray(points, np.float32).reshape(-1, 3)
    ids = np.asarray(ids, np.int64).reshape(-1)
    out = [_I32.pack(frame)]
    sets = b"".join(_cstr(name) + _I32.pack(len(p)) + np.asarray(p, "<f4").tobytes() for name, p in marker_sets)
    out.append(_section(len(marker_sets), sets, version))
    unl = pts[(ids >> 16) == 0]
    legacy = version < (4, 0) if legacy is None else legacy
    out.append(_section(len(unl), unl.astype("<f4").tobytes(), version) if legacy else _section(0, b"", version))
    out.append(_section(0, b"", version))  # rigid bodies
    out.append(_section(0, b"", version))  # skeletons
    if version >= (4, 1):
        out.append(_section(0, b"", version))  # assets
    labelled = np.zeros(len(pts), dtype=[("id", "<u4"), ("p", "<f4", 3), ("size", "<f4"), ("param", "<i2"),
                                         ("res", "<f4")])
    labelled["id"], labelled["p"], labelled["size"] = ids, pts, 0.014
    labelled["param"] = np.where((ids >> 16) == 0, PC_SOLVED | UNLABELED, PC_SOLVED | HAS_MODEL)
    out.append(_section(len(pts), labelled.tobytes(), version))
    out.append(_section(0, b"", version))  # force plates
    out.append(_section(0, b"", version))  # devices
    stamp = int(transmit_stamp) & 0xFFFFFFFFFFFFFFFF
    if version >= (4, 0):
        sec = int(timestamp)
        out.append(_SUFFIX4.pack(0, 0, timestamp, stamp, stamp, stamp, sec & 0xFFFFFFFF,
                                 int((timestamp - sec) * 2**32) & 0xFFFFFFFF, 0))
    else:
        out.append(_SUFFIX3.pack(0, 0, timestamp, stamp, stamp, stamp, 0))
    return message(NAT_FRAMEOFDATA, b"".join(out))


def encode_response(value) -> bytes:
    """``NAT_RESPONSE``: an int (4 bytes), a float (4 bytes) or a string."""
    if isinstance(value, bool) or isinstance(value, int):
        return message(NAT_RESPONSE, _I32.pack(int(value)))
    if isinstance(value, float):
        return message(NAT_RESPONSE, struct.pack("<f", value))
    return message(NAT_RESPONSE, _cstr(str(value)))


# ----------------------------------------------------------------- decoding
def _natnet():
    return require("natnet", "live", "reading NatNet streams")


_BUFFER_CLASS = None


def _buffer(data: bytes, offset: int = 4):
    """A ``natnet.PacketBuffer`` that reads little-endian with standard sizes."""
    global _BUFFER_CLASS
    if _BUFFER_CLASS is None:
        nn = _natnet()
        cache: dict[str, struct.Struct] = {}

        class LittleEndianBuffer(nn.PacketBuffer):
            def read(self, data_type):
                if isinstance(data_type, str):
                    s = cache.get(data_type)
                    if s is None:
                        if len(data_type) > len(self.data) - self.pointer:  # a count read from a bad
                            raise struct.error("a list runs past the end of the packet")  # packet
                        s = struct.Struct("<" + data_type.replace("L", "Q"))
                        if len(data_type) <= 16:  # the fixed formats, not arrays of any length
                            cache[data_type] = s
                    data_type = s
                return super().read(data_type)

            def read_float32_array(self, count):
                if 4 * count > len(self.data) - self.pointer:  # before making a format of count letters
                    raise struct.error("a list runs past the end of the packet")
                return super().read_float32_array(count)

        _BUFFER_CLASS = LittleEndianBuffer
    buf = _BUFFER_CLASS(data)
    buf.pointer = offset
    return buf


def split_message(data: bytes) -> int:
    """The message id of a packet whose header size matches its length."""
    if len(data) < 4:
        raise MalformedPacket(f"a NatNet packet has a 4-byte header; got {len(data)} bytes")
    mid, size = _HEADER.unpack_from(data)
    if size != len(data) - 4:
        raise MalformedPacket(f"NatNet message {mid} says {size} payload bytes; got {len(data) - 4}")
    return mid


def _guard(what: str, fn, *args):
    nn = _natnet()
    try:
        return fn(*args)
    except (struct.error, UnicodeDecodeError, ValueError, IndexError, TypeError, OverflowError,
            nn.NatNetError) as exc:
        raise MalformedPacket(f"{what} does not decode: {exc}") from None


def _version(v):
    return _natnet().Version(*v)


def decode_server_info(data: bytes) -> ServerInfo:
    """Read a ``NAT_SERVERINFO`` packet."""
    nn = _natnet()
    buf = _buffer(data)
    si = _guard("server info", nn.ServerInfo.read_from_buffer, buf, None)
    nv = tuple(si.nat_net_protocol_version.components[:2])
    extra = {}
    if nv[0] >= 3 and len(data) >= buf.pointer + 15:
        clock, port, mc = struct.unpack_from("<QH?", data, buf.pointer)
        group = ".".join(str(b) for b in data[buf.pointer + 11:buf.pointer + 15])
        extra = dict(clock_frequency=clock, data_port=port, multicast=mc, multicast_group=group)
    return ServerInfo(si.application_name, tuple(si.server_version.components), nv, **extra)


def decode_model_def(data: bytes, version) -> list[MarkerSet]:
    """The marker sets of a ``NAT_MODELDEF`` packet."""
    dd = _guard("model definition", _natnet().DataDescriptions.read_from_buffer, _buffer(data), _version(version))
    return [MarkerSet(m.name, tuple(m.marker_names)) for m in dd.marker_sets]


def decode_response(data: bytes):
    """A ``NAT_RESPONSE`` payload: an int for 4 bytes, else a string."""
    body = bytes(data[4:])
    if len(body) == 4:
        return _I32.unpack(body)[0]
    return body.split(b"\0", 1)[0].decode("utf-8", "replace")


@functools.lru_cache(maxsize=1)
def _suffix_shortfall() -> int:
    """Bytes of a 4.x frame suffix that ``natnet`` leaves unread: 8 (the
    precision timestamp) for versions whose suffix has no such field."""
    import dataclasses

    names = [f.name for f in dataclasses.fields(_natnet().FrameSuffix)]
    return 0 if any("precision" in n for n in names) else 8


def decode_frame(data: bytes, version, *, reader: str = "auto") -> MocapFrame:
    """Read a ``NAT_FRAMEOFDATA`` packet.

    Points come from the labelled-marker list (all markers, labelled or not,
    since NatNet 2.3), occluded ones left out; a frame whose list is empty
    falls back to the legacy unlabelled list, which carries no ids.

    Parameters
    ----------
    data : bytes
    version : (int, int)
    reader : {"auto", "struct", "natnet"}
        ``"struct"`` reads the packet in one pass with ``struct`` and numpy,
        about fifteen times faster (20 us for 19 markers) than the
        ``natnet`` package's field-by-field reader (``"natnet"``), which is
        the reference; ``"auto"`` (default) reads with ``"struct"`` and lets
        ``"natnet"`` read again a packet it refuses.  The tests check that
        both read every bitstream version, and corrupted packets, alike.

    Raises
    ------
    MalformedPacket
        When the packet does not decode, or decodes to fewer or more bytes
        than it holds.
    """
    version = tuple(version)
    if reader not in ("auto", "struct", "natnet"):
        raise FacemeshError(f"reader must be 'auto', 'struct' or 'natnet'; got {reader!r}")
    if reader != "natnet":
        try:
            return _decode_frame_fast(data, version)
        except MalformedPacket:
            if reader == "struct":
                raise  # else the reference reader decides
    return _decode_frame_natnet(data, version)


def _frame_of(frame_number, ts, tx, param, lm_pts, lm_ids, lm_occluded, unl) -> MocapFrame:
    """The :class:`MocapFrame` of decoded fields (both readers)."""
    keep = ~lm_occluded
    if keep.any():
        pts, ids = lm_pts[keep], lm_ids[keep]
    else:
        pts = unl
        ids = np.full(len(pts), -1, np.int64)
    ok = np.isfinite(pts).all(1)
    if not ok.all():
        pts, ids = pts[ok], ids[ok]
    if not np.isfinite(ts) or np.abs(pts).max(initial=0.0) > 1e4:
        raise MalformedPacket("frame of data: a timestamp or coordinate is not a finite number of metres")
    return MocapFrame(int(frame_number), float(ts), pts, ids, np.where(ids < 0, 0, ids >> 16),
                      bool(param & 1), bool(param & 2), int(tx))


def _decode_frame_natnet(data: bytes, version) -> MocapFrame:
    """:func:`decode_frame` with the ``natnet`` package's reader."""
    buf = _buffer(data)
    df = _guard("frame of data", _natnet().DataFrame.read_from_buffer, buf, _version(version))
    tail = len(data) - buf.pointer
    if tail != (_suffix_shortfall() if version >= (4, 0) else 0):
        raise MalformedPacket(f"frame of data: decoded {buf.pointer - 4} of {len(data) - 4} payload bytes")
    if version >= (4, 0):
        _, _, ts, _, _, tx, _, _, param = _SUFFIX4.unpack_from(data, len(data) - _SUFFIX4.size)
    else:
        ts, tx, param = df.suffix.timestamp, df.suffix.stamp_transmit or 0, df.suffix.param
    lm = df.labeled_markers or ()
    lm_pts = np.array([m.pos for m in lm], float).reshape(-1, 3)
    lm_ids = np.array([m.id_num for m in lm], np.int64)
    occluded = np.array([bool((m.param or 0) & OCCLUDED) for m in lm], bool)
    unl = np.array(df.unlabeled_marker_pos or (), float).reshape(-1, 3)
    return _frame_of(df.prefix.frame_number, ts, tx, param, lm_pts, lm_ids, occluded, unl)


#: A labelled marker as ``natnet`` reads it (NatNet 3.0+): id, x y z, size, params, residual.
_LABELLED_DTYPE = np.dtype([("id", "<u4"), ("p", "<f4", (3,)), ("size", "<f4"), ("param", "<u2"), ("res", "<f4")])
_RIGID_BODY_SIZE = 38  # id, position, quaternion, mean error, params (NatNet 3.0+)
_ASSET_MARKER_SIZE = 26
_SUFFIX_READ = 42  # what natnet reads of a suffix: timecodes, timestamp, three stamps, params


def _decode_frame_fast(data: bytes, version) -> MocapFrame:
    """:func:`decode_frame` in one pass with ``struct`` and numpy, reading
    exactly what ``natnet`` reads (the same fields, sizes and checks) for
    the bitstream versions of :data:`VERSIONS` (all 3.0 or later)."""
    try:
        return _scan_frame(data, version)
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        raise MalformedPacket(f"frame of data does not decode: {exc}") from None


def _scan_frame(data: bytes, version) -> MocapFrame:
    n, u32 = len(data), _U32.unpack_from
    head = 8 if version >= (4, 1) else 4  # a list's count, and its size in bytes from 4.1 on

    def skip(o, size):
        if o + size > n:
            raise ValueError(f"a list runs past the end of the packet ({o + size} > {n} bytes)")
        return o + size

    frame_number = u32(data, 4)[0]
    o = 8
    count = u32(data, o)[0]
    o += head
    for _ in range(count):  # marker sets: name, count, positions
        end = data.index(b"\0", o)
        bytes(data[o:end]).decode("utf-8")
        o = skip(end + 5, 12 * u32(data, end + 1)[0])
    count = u32(data, o)[0]
    o = skip(o + head, 12 * count)
    unl = np.frombuffer(data, "<f4", 3 * count, o - 12 * count).reshape(-1, 3).astype(float)
    count = u32(data, o)[0]
    o = skip(o + head, _RIGID_BODY_SIZE * count)
    count = u32(data, o)[0]
    o += head
    for _ in range(count):  # skeletons: id, rigid bodies
        o = skip(o + 8, _RIGID_BODY_SIZE * u32(data, o + 4)[0])
    if version >= (4, 1):
        count = u32(data, o)[0]
        o += head
        for _ in range(count):  # assets: id, rigid bodies, markers
            o = skip(o + 8, _RIGID_BODY_SIZE * u32(data, o + 4)[0])
            o = skip(o + 4, _ASSET_MARKER_SIZE * u32(data, o)[0])
    count = u32(data, o)[0]
    o = skip(o + head, _LABELLED_DTYPE.itemsize * count)
    lm = np.frombuffer(data, _LABELLED_DTYPE, count, o - _LABELLED_DTYPE.itemsize * count)
    for _ in range(2):  # force plates, devices: id, channels of frames
        count = u32(data, o)[0]
        o += head
        for _ in range(count):
            channels = u32(data, o + 4)[0]
            o += 8
            for _ in range(channels):
                o = skip(o + 4, 4 * u32(data, o)[0])
    o = skip(o, _SUFFIX_READ)
    if n - o != (8 if version >= (4, 0) else 0):
        raise MalformedPacket(f"frame of data: decoded {o - 4} of {n - 4} payload bytes")
    if version >= (4, 0):
        _, _, ts, _, _, tx, _, _, param = _SUFFIX4.unpack_from(data, n - _SUFFIX4.size)
    else:
        _, _, ts, _, _, tx, param = _SUFFIX3.unpack_from(data, o - _SUFFIX_READ)
    return _frame_of(frame_number, ts, tx, param, lm["p"].astype(float), lm["id"].astype(np.int64),
                     (lm["param"] & OCCLUDED).astype(bool), unl)
