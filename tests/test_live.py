"""Live: NatNet replay server, client, LSL publishing, outputs and faults.

Network rule: everything here is unicast on 127.0.0.1.  Multicast is checked
through the socket options it would set, on a stand-in socket, never sent.
LSL runs with a configuration that keeps discovery on this machine
(``LSLAPICFG``, set before ``pylsl`` is imported).  No test asserts a time:
they compare counts, with generous timeouts.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from facemesh import io
from facemesh.capture import Capture
from facemesh.errors import FacemeshError, LabellingError
from facemesh.label import label_forward
from facemesh.synthetic import synthesize

from conftest import DATA, SCORER

natnet = pytest.importorskip("natnet")
from facemesh.live import Faults, LiveSession, ReplayServer, stream  # noqa: E402
from facemesh.live import client as C  # noqa: E402
from facemesh.live import net  # noqa: E402
from facemesh.live import protocol as P  # noqa: E402
from facemesh.live.lsl import LOOPBACK_CONFIG, channels, write_loopback_config  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
TIMEOUT = 60.0  # generous: the machine is shared


@pytest.fixture(scope="module")
def lsl_config(tmp_path_factory):
    """A liblsl configuration that keeps discovery on this machine, in
    ``LSLAPICFG`` before pylsl loads."""
    path = write_loopback_config(tmp_path_factory.mktemp("lsl") / "lsl_api.cfg")
    assert "ResolveScope = machine" in LOOPBACK_CONFIG and "KnownPeers = {127.0.0.1}" in LOOPBACK_CONFIG
    os.environ["LSLAPICFG"] = str(path)
    return path


@pytest.fixture(scope="module")
def pylsl(lsl_config):
    if "pylsl" in sys.modules:
        pytest.skip("pylsl was imported before the loopback configuration could be set")
    return pytest.importorskip("pylsl")


@pytest.fixture(scope="module")
def syn():
    return synthesize("face19", frames=900, seed=1)


@pytest.fixture
def serve():
    """Start ReplayServers on free ports; always stopped at the end."""
    servers = []

    def start(capture, **kw):
        kw.setdefault("port", 0)
        kw.setdefault("command_port", 0)
        srv = ReplayServer(capture, **kw).start()
        servers.append(srv)
        return srv

    yield start
    for s in servers:
        s.stop()


@pytest.fixture
def procs():
    """Subprocesses, always ended at the end."""
    started = []
    yield started
    for p in started:
        if p.poll() is None:
            p.kill()
        p.communicate(timeout=30)


def _env(**extra):
    return dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""), **extra)


def _collect(frames, srv, *, last_frame=None, limit=TIMEOUT):
    """Frames until the server is done and its last frame came (or ``limit``)."""
    out, t0 = [], time.monotonic()
    last = int(srv.capture.frames[-1]) if last_frame is None else last_frame
    for f in frames:
        out.append(f)
        if (srv.done.is_set() and f.frame >= last) or time.monotonic() - t0 > limit:
            break
    return out


def _columns(positions: np.ndarray, capture: Capture, frames: np.ndarray) -> np.ndarray:
    """(F, N) capture column equal (to float32 precision) to each position, -1 where none."""
    P_ = capture.points[frames]  # (F, M, 3)
    d = np.linalg.norm(positions[:, :, None, :] - P_[:, None, :, :], axis=3)
    d = np.where(np.isnan(d), np.inf, d)
    j = d.argmin(2)
    return np.where(np.take_along_axis(d, j[..., None], 2)[..., 0] < 1e-5, j, -1)


# ------------------------------------------------------------------ protocol
@pytest.mark.parametrize("version", P.VERSIONS)
def test_frame_roundtrip_every_bitstream_version(version):
    rng = np.random.default_rng(3)
    pts = rng.normal(scale=0.1, size=(23, 3))
    ids = np.r_[np.arange(400, 420), (1 << 16) | np.arange(1, 4)]
    msg = P.encode_frame(7001, 12.25, pts, ids, version=version, transmit_stamp=123456789)
    f = P.decode_frame(msg, version)
    assert (f.frame, f.timestamp, f.transmit_stamp) == (7001, 12.25, 123456789)
    np.testing.assert_array_equal(f.ids, ids)
    np.testing.assert_array_equal(f.points, pts.astype(np.float32))
    np.testing.assert_array_equal(f.model_ids, ids >> 16)
    buf = natnet.PacketBuffer(msg)  # the natnet package on its own
    buf.pointer = 4
    df = natnet.DataFrame.read_from_buffer(buf, natnet.Version(*version))
    # NatNet 3 also fills the legacy unlabelled list; Motive 3 (NatNet 4) leaves it empty
    assert len(df.unlabeled_marker_pos) == (20 if version < (4, 0) else 0)
    assert all(m.unlabeled == (m.model_id == 0) for m in df.labeled_markers)


def test_decoding_a_frame_as_another_version_is_refused():
    msg = P.encode_frame(1, 0.0, np.zeros((5, 3)), np.arange(5), version=(4, 1))
    with pytest.raises(P.MalformedPacket, match="frame of data"):
        P.decode_frame(msg, (3, 0))


def _refused(blob) -> bool:
    try:
        P.split_message(blob)
        P.decode_frame(blob, (4, 1))
    except P.MalformedPacket:
        return True
    return False


def test_garbage_packets_raise_only_malformed_packet():
    rng = np.random.default_rng(0)
    good = P.encode_frame(5, 1.0, rng.normal(size=(19, 3)), np.arange(19), version=(4, 1))
    assert not _refused(good)
    random = [rng.bytes(int(n)) for n in rng.integers(0, 900, 150)]
    truncated = [good[:n] for n in range(0, len(good), 7)]
    assert all(_refused(b) for b in random + truncated)
    flipped = []
    for _ in range(300):  # flipped bytes may still decode (a changed coordinate); nothing else may raise
        b = bytearray(good)
        for i in rng.integers(4, len(b), 3):
            b[i] = int(rng.integers(0, 256))
        flipped.append(_refused(bytes(b)))
    assert any(flipped)


def _full_frame(version, rng) -> bytes:
    """A frame with every list NatNet has (marker sets, legacy points, rigid
    bodies, skeletons, assets, labelled markers with an occluded one, force
    plates, devices), built byte by byte as the SDK sample reads it."""
    import struct

    def section(items):
        body = b"".join(items)
        return struct.pack("<i", len(items)) + (struct.pack("<i", len(body)) if version >= (4, 1) else b"") + body

    def rigid(i):
        return struct.pack("<I3f4ffh", i, *rng.normal(size=7), 0.001, 1)

    def channels(lengths):
        return struct.pack("<Ii", 3, len(lengths)) + b"".join(
            struct.pack("<i", k) + rng.normal(size=k).astype("<f4").tobytes() for k in lengths)

    labelled = [struct.pack("<I3ffhf", 100 + i, *rng.normal(scale=0.1, size=3), 0.01,
                            P.OCCLUDED if i == 2 else P.PC_SOLVED, 0.0002) for i in range(5)]
    out = [struct.pack("<i", 42),
           section([b"face\0" + struct.pack("<i", 2) + rng.normal(size=6).astype("<f4").tobytes()]),
           section([rng.normal(size=3).astype("<f4").tobytes() for _ in range(3)]),
           section([rigid(1), rigid(2)]),
           section([struct.pack("<Ii", 7, 2) + rigid(3) + rigid(4)])]
    if version >= (4, 1):
        out.append(section([struct.pack("<Ii", 9, 1) + rigid(5) + struct.pack("<i", 2)
                            + struct.pack("<I3ffhf", 1, 0.1, 0.2, 0.3, 0.01, 0, 0.0) * 2]))
    out += [section(labelled), section([channels([1, 3])]), section([channels([2])])]
    if version >= (4, 0):
        out.append(struct.pack("<IIdQQQIIh", 0, 0, 3.5, 11, 12, 13, 3, 0, 1))
    else:
        out.append(struct.pack("<IIdQQQh", 0, 0, 3.5, 11, 12, 13, 1))
    return P.message(P.NAT_FRAMEOFDATA, b"".join(out))


def _read(blob, version, reader):
    try:
        f = P.decode_frame(blob, version, reader=reader)
    except P.MalformedPacket:
        return None
    return f.frame, f.timestamp, f.transmit_stamp, f.recording, f.points.tobytes(), f.ids.tobytes()


@pytest.mark.parametrize("version", P.VERSIONS)
def test_fast_frame_reader_reads_what_natnet_reads(version):
    rng = np.random.default_rng(5)
    full = _full_frame(version, rng)
    f = P.decode_frame(full, version, reader="struct")
    assert (f.frame, f.timestamp, f.transmit_stamp, f.recording) == (42, 3.5, 13, True)
    np.testing.assert_array_equal(f.ids, [100, 101, 103, 104])  # the occluded marker left out
    replay = P.encode_frame(8, 0.5, rng.normal(size=(19, 3)), np.arange(19), version=version,
                            marker_sets=[("face", rng.normal(size=(4, 3)))])
    blobs = [full, replay] + [full[:n] for n in range(0, len(full), 5)]
    for _ in range(400):  # corrupted: each reader refuses it or both read the same frame
        b = bytearray(full if rng.random() < 0.5 else replay)
        for i in rng.integers(4, len(b), int(rng.integers(1, 4))):
            b[i] = int(rng.integers(0, 256))
        blobs.append(bytes(b))
    got = [(_read(b, version, "struct"), _read(b, version, "natnet")) for b in blobs]
    assert all(a == b for a, b in got)
    assert sum(a is None for a, _ in got) > 20 and sum(a is not None for a, _ in got) > 20


def test_server_info_and_model_definition_roundtrip():
    info = P.ServerInfo("Motive", (3, 1, 0, 0), (4, 1), 10_000_000, 1511, True, "239.255.42.99")
    assert P.decode_server_info(P.encode_server_info(info)) == info
    sets = [P.MarkerSet("face19", ("Nose", "Chin")), P.MarkerSet("all", ())]
    for v in P.VERSIONS:
        assert P.decode_model_def(P.encode_model_def(sets, v), v) == sets
    with pytest.raises(Exception, match="NatNet version must be one of"):
        P.parse_version("5.0")


# ------------------------------------------------------------------- sockets
class _FakeSocket:
    """Records what a socket is asked to do; sends nothing."""

    made: list = []

    def __init__(self, *args):
        self.calls = []
        _FakeSocket.made.append(self)

    def setsockopt(self, *a):
        self.calls.append(("setsockopt",) + a)

    def bind(self, addr):
        self.calls.append(("bind", addr))

    def setblocking(self, flag):
        self.calls.append(("setblocking", flag))

    def sendto(self, *a):
        self.calls.append(("sendto",) + a)
        return 0

    def close(self):
        self.calls.append(("close",))


def test_multicast_socket_options_join_the_group_without_sending():
    opts = net.data_socket_options(multicast=True, group="239.255.42.99", interface="10.1.2.3")
    mreq = socket.inet_aton("239.255.42.99") + socket.inet_aton("10.1.2.3")
    assert (socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq) in opts
    assert (socket.SOL_SOCKET, socket.SO_REUSEADDR, 1) in opts
    assert not any(o[1] == socket.IP_ADD_MEMBERSHIP for o in net.data_socket_options(multicast=False))
    _FakeSocket.made.clear()
    conn = C.Connection("127.0.0.1", multicast=True, group="239.255.42.99", interface="10.1.2.3",
                        data_port=1511, socket_factory=_FakeSocket).open()
    command, data = _FakeSocket.made
    assert ("bind", ("", 1511)) in data.calls
    join = [c for c in data.calls if c[:3] == ("setsockopt", socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP)]
    assert join == [("setsockopt", socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)]
    assert data.calls.index(join[0]) > data.calls.index(("bind", ("", 1511)))
    assert ("bind", ("10.1.2.3", 0)) in command.calls
    assert not any(c[0] == "sendto" for s in _FakeSocket.made for c in s.calls)
    conn.close()  # multicast: no disconnect request is sent either
    assert not any(c[0] == "sendto" for s in _FakeSocket.made for c in s.calls)


def test_multicast_group_must_be_a_multicast_address():
    with pytest.raises(Exception, match="224.0.0.0/4"):
        net.membership("10.0.0.1")
    with pytest.raises(Exception, match="224.0.0.0/4"):
        C.Connection("127.0.0.1", multicast=True, group="127.0.0.1")


# ----------------------------------------------------------------- sequencer
def test_sequencer_counts_duplicates_late_losses_and_restarts():
    s, st = C.Sequencer(), C.LiveStats()
    frames = (1000, 1001, 1001, 1003, 1002, 1004, 1007, 1006, 1008)
    verdicts = [s.classify(f, f / 100, 100.0, st) for f in frames]
    assert verdicts == ["new", "new", "duplicate", "new", "late", "new", "new", "late", "new"]
    assert (st.duplicates, st.late, st.dropped) == (1, 2, 3)  # 1002, 1005, 1006 never published
    assert s.classify(3, 0.03, 100.0, st) == "restart" and st.restarts == 1
    assert s.classify(4, 0.04, 100.0, st) == "new"
    assert s.classify(100_000, 1000.0, 100.0, st) == "new" and st.jumps == 1 and st.dropped == 3


def test_sequencer_finds_a_restart_soon_after_the_start():
    s, st = C.Sequencer(), C.LiveStats()
    for f in range(100):
        s.classify(f, f / 100, 100.0, st)
    # frame numbers and times from 0 again, less than the restart distance back, a new clock:
    # eight in a row say restart
    assert [s.classify(f, f / 100, 100.0, st, stamp=1) for f in range(8)] == ["late"] * 7 + ["restart"]
    assert s.classify(8, 0.08, 100.0, st, stamp=1) == "new"
    assert s.classify(8, 0.08, 100.0, st, stamp=1) == "duplicate"
    s2, st2 = C.Sequencer(), C.LiveStats()
    for f in range(100):
        s2.classify(f, f / 100, 100.0, st2)
    s2.expect_restart = True  # the server answered a new connection request
    assert s2.classify(0, 0.0, 100.0, st2, stamp=1) == "restart" and st2.late == 0


# ------------------------------------------------------- the session's path
def test_frame_collector_collects_between_frames_and_restores_the_collector():
    import gc

    from facemesh.live.session import FrameCollector

    assert gc.isenabled()
    with FrameCollector() as collector:
        assert not gc.isenabled() and gc.get_freeze_count() > 0  # what existed before is out of reach
        for _ in range(3 * gc.get_threshold()[0]):  # cyclic garbage, more than a generation's threshold
            a = []
            a.append(a)
        assert gc.get_count()[0] > gc.get_threshold()[0]  # nothing collected it inside the "frame"
        collector.after_frame()
        assert gc.get_count()[0] < gc.get_threshold()[0]  # collected after it
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_latencies_are_kept_in_order_past_the_first_block():
    from facemesh.live.session import Latency

    lat = Latency()
    t = time.time_ns()
    for k in range(5000):
        lat.add(t - k * 1_000_000)  # k ms ago, give or take the time to get here
    v = lat.values
    assert len(v) == 5000 and (np.diff(v) > 0).all() and abs(v[-1] - v[0] - 4999) < 50


# ----------------------------------------------- the independent natnet client
@pytest.mark.parametrize("version", ["3.0", "4.1"])
def test_replay_packets_decode_with_the_natnet_client(serve, version):
    cap = synthesize("face19", frames=240, seed=4).capture
    names = [f"face19:M{m}" if m < 5 else n for m, n in enumerate(cap.names)]  # a few labelled columns
    cap = Capture(cap.points, 240.0, names=names)
    srv = serve(cap, version=version)
    cport, dport = srv.ports
    got, descs = [], []
    client = natnet.NatNetClient(server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
                                 command_port=cport, data_port=dport, use_multicast=False)
    client.on_data_frame_received_event.handlers.append(got.append)
    client.on_data_description_received_event.handlers.append(descs.append)
    with client:
        client.request_modeldef()
        t0 = time.monotonic()
        while (not srv.done.is_set() or len(got) < cap.n_frames) and time.monotonic() - t0 < TIMEOUT:
            client.update_sync()
            time.sleep(0.01)
        assert client.server_info.nat_net_protocol_version == natnet.Version(*P.parse_version(version))
    assert [f.prefix.frame_number for f in got] == list(cap.frames)
    assert descs and descs[0].marker_sets[0].name == "face19"
    assert descs[0].marker_sets[0].marker_names == tuple(f"M{m}" for m in range(5))
    for f, pts, seen in zip(got, cap.points, cap.seen):
        mine = np.array([m.pos for m in sorted(f.labeled_markers, key=lambda m: (m.model_id, m.marker_id))])
        labelled = [m for m in f.labeled_markers if m.model_id == 1]
        assert len(labelled) == seen[:5].sum() and all(m.has_model and not m.unlabeled for m in labelled)
        order = np.r_[np.flatnonzero(seen[5:]) + 5, np.flatnonzero(seen[:5])]
        np.testing.assert_allclose(mine, pts[order], atol=1e-6)


# ------------------------------------------------------------- end to end
def _ctrl_c_delivered():
    """In the child, before exec: SIGINT back to its default, so that Python
    turns it into KeyboardInterrupt even when the test run itself was started
    with SIGINT ignored (a background job of a non-interactive shell: the
    child would inherit the ignoring and never stop)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _run_live_cli(procs, srv, pylsl, tmp_path, name, n_labels):
    """Start ``facemesh live`` against ``srv`` (waiting), open an LSL inlet,
    play, and return (samples, stamps, info, stdout)."""
    cport, dport = srv.ports
    out, raw = tmp_path / "live.csv", tmp_path / "raw.csv"
    p = subprocess.Popen([sys.executable, "-m", "facemesh.cli", "live", "-t", "face19", "--command-port", str(cport),
                          "--data-port", str(dport), "--lsl", name, "--output", str(out), "--record", str(raw)],
                         env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=_ctrl_c_delivered)
    procs.append(p)
    infos = pylsl.resolve_byprop("name", name, 1, TIMEOUT)
    assert infos, "the live stream never appeared on LSL"
    inlet = pylsl.StreamInlet(infos[0], max_buflen=600)
    inlet.open_stream(timeout=TIMEOUT)
    info = inlet.info()
    srv.play()
    samples, stamps, t0 = [], [], time.monotonic()
    F = srv.capture.n_frames
    while len(samples) < F and time.monotonic() - t0 < TIMEOUT + F / srv.rate:
        chunk, ts = inlet.pull_chunk(timeout=1.0)
        samples += chunk
        stamps += ts
    p.send_signal(signal.SIGINT)  # Ctrl-C: closes the outlet, writes the outputs
    stdout, stderr = p.communicate(timeout=TIMEOUT)
    assert p.returncode == 0, stderr
    return np.array(samples), np.array(stamps), info, stdout, out, raw


def _check_lsl(samples, stamps, info, template_labels, F, rate):
    n_labels = len(template_labels)
    assert info.type() == "Mocap" and info.channel_count() == 1 + 3 * n_labels + 7
    assert samples.shape[1] == info.channel_count()
    assert len(samples) >= 0.999 * F
    assert len(np.unique(samples[:, 0])) == len(samples) and (np.diff(samples[:, 0]) > 0).all()
    ch, labels, units = info.desc().child("channels").child("channel"), [], []
    while not ch.empty():
        labels.append(ch.child_value("label"))
        units.append(ch.child_value("unit"))
        ch = ch.next_sibling()
    assert labels == [c[0] for c in channels(template_labels)]
    assert set(units[1:1 + 3 * n_labels]) == {"meters"} and labels[-7:-3] == ["Head_qx", "Head_qy", "Head_qz", "Head_qw"]
    # each sample carries its NatNet timestamp: the spacing is the frames', not the network's
    # (the clock map's offset steps when a packet arrives faster than any before
    # it, or when the fastest one leaves its 5 s window: under load, a few
    # intervals are changed by that step, a few ms, never by a frame's spread)
    err = np.abs(np.diff(stamps) - np.diff(samples[:, 0]) / rate)
    assert (err <= 5e-4).mean() >= 0.99 and err.max() <= 0.02, (np.sort(err)[-5:], err.argmax())
    q = samples[:, -7:-3]
    ok = np.isfinite(q).all(1)
    assert ok.mean() > 0.99 and np.allclose(np.linalg.norm(q[ok], axis=1), 1.0)


def test_live_cli_end_to_end_synthetic(serve, procs, pylsl, tmp_path, syn):
    cap = syn.capture
    srv = serve(cap, rate=240.0, wait=True)
    samples, stamps, info, stdout, out, raw = _run_live_cli(procs, srv, pylsl, tmp_path, "fm-e2e-syn", 19)
    _check_lsl(samples, stamps, info, syn.template.labels, cap.n_frames, 240.0)
    assert "dropped 0" in stdout and f"wrote {out}" in stdout and f"wrote {raw}" in stdout
    # --output is exactly what was published
    live = io.read_capture(out)
    assert live.names == [f"face19:{lab}" for lab in syn.template.labels]
    np.testing.assert_array_equal(live.frames, samples[:, 0].astype(int))
    np.testing.assert_allclose(live.points.reshape(len(live.frames), -1), samples[:, 1:58], atol=1e-6)
    # ... and the same labels label_forward gives (at the rate the stream ran at)
    ref = label_forward(Capture(cap.points, 240.0, names=cap.names), "face19")
    got = _columns(live.points, cap, live.frames)
    np.testing.assert_array_equal(got, ref.assignment[live.frames])
    assert (got == syn.truth[live.frames]).mean() > 0.99
    # --record keeps the raw stream: relabelled causally it gives --output again
    rec = io.read_capture(raw)
    assert rec.n_frames == live.n_frames and all(n.startswith("Unlabeled:") for n in rec.names)
    again = label_forward(rec, "face19")
    pos = np.where(again.assignment[..., None] >= 0,
                   rec.points[np.arange(rec.n_frames)[:, None], np.maximum(again.assignment, 0)], np.nan)
    np.testing.assert_allclose(pos, live.points, atol=2e-6)


@pytest.mark.shared
def test_live_cli_end_to_end_real_take(serve, procs, pylsl, tmp_path, shared_data, scorer):
    """A real take streamed at its own rate: labels equal label_forward's, by the official scorer."""
    take = shared_data / "sonreir2.csv"
    if not take.exists():
        pytest.skip("sonreir2.csv is absent")
    cap = io.read_capture(take)
    srv = serve(cap, wait=True)
    samples, stamps, info, stdout, out, raw = _run_live_cli(procs, srv, pylsl, tmp_path, "fm-e2e-real", 19)
    ref = label_forward(cap, "face19")
    _check_lsl(samples, stamps, info, ref.template.labels, cap.n_frames, cap.rate)
    ref_csv = io.write_motive_csv(tmp_path / "forward.csv", ref.to_capture(keep_unassigned=False, set_name="face19"))
    truth = json.loads((shared_data / "labels" / "sonreir2.json").read_text())
    s_live = scorer.score(str(take), truth, str(out))
    s_ref = scorer.score(str(take), truth, str(ref_csv))
    assert "error" not in s_live, s_live
    assert s_live == s_ref
    live = io.read_capture(out)
    np.testing.assert_array_equal(_columns(live.points, cap, live.frames), ref.assignment[live.frames])


# ------------------------------------------------------- the template
@pytest.fixture(scope="module")
def syn14():
    return synthesize("face14", frames=1500, rate=240.0, seed=2)


def test_stream_refuses_a_template_that_does_not_fit(serve, syn14):
    srv = serve(syn14.capture)
    cport, dport = srv.ports
    with stream("127.0.0.1", template="face19", command_port=cport, data_port=dport, idle=TIMEOUT) as s:
        with pytest.raises(LabellingError, match=r"^NatNet 127\.0\.0\.1: template 'face19' does not fit this "
                                                 r"capture: 5 of its 19 labels are never found"):
            for _ in s:
                pass
        assert 0 < s.stats.frames < syn14.capture.n_frames  # refused during the take, after its warm-up


def test_stream_with_force_labels_on_and_says_why(serve, syn14):
    srv = serve(syn14.capture)
    cport, dport = srv.ports
    events = []
    with stream("127.0.0.1", template="face19", command_port=cport, data_port=dport, idle=TIMEOUT, force=True,
                on_event=lambda kind, message: events.append((kind, message))) as s:
        frames = _collect(s, srv)
    assert len(frames) == syn14.capture.n_frames
    forced = [m for k, m in events if k == "forced"]
    assert forced and forced[0].startswith("labelling anyway (--force): template 'face19' does not fit")


def test_stream_picks_the_template_when_none_is_given(serve, syn):
    cap = Capture(syn.capture.points, 240.0, names=syn.capture.names)
    srv = serve(cap)
    cport, dport = srv.ports
    events = []
    with stream("127.0.0.1", command_port=cport, data_port=dport, idle=TIMEOUT,
                on_event=lambda kind, message: events.append(kind)) as s:
        frames = _collect(s, srv)
        assert s.template.name == "face19" and s.labels == list(syn.template.labels)
    assert "template" in events and len(frames) == cap.n_frames == s.stats.frames
    # the frames held while choosing are labelled late, but as label_forward labels them
    ref = label_forward(cap, "face19")
    got = _columns(np.array([f.labels.positions for f in frames]), cap, np.array([f.frame for f in frames]))
    np.testing.assert_array_equal(got, ref.assignment)


def test_stream_without_a_template_refuses_a_layout_no_stock_template_fits(serve):
    cap = synthesize("lower17", frames=1500, rate=240.0, seed=3).capture
    srv = serve(cap)
    cport, dport = srv.ports
    events = []
    with stream("127.0.0.1", command_port=cport, data_port=dport, idle=TIMEOUT,
                on_event=lambda kind, message: events.append(kind)) as s, \
            pytest.raises(FacemeshError, match=r"^NatNet 127\.0\.0\.1: (no stock template fits|template '"
                                               r"face1[49]' does not fit)"):
        for _ in s:
            pass
    assert "template" in events or s.template is None


def test_live_cli_refuses_a_template_that_does_not_fit_in_one_line(serve, procs, tmp_path, syn14):
    srv = serve(syn14.capture, wait=True)
    cport, dport = srv.ports
    out, raw = tmp_path / "live.csv", tmp_path / "raw.csv"
    p = subprocess.Popen([sys.executable, "-m", "facemesh.cli", "live", "-t", "face19", "--no-lsl", "-q",
                          "--command-port", str(cport), "--data-port", str(dport), "--output", str(out),
                          "--record", str(raw)], env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    procs.append(p)
    t0 = time.monotonic()
    while not srv.clients and time.monotonic() - t0 < TIMEOUT:
        time.sleep(0.05)
    srv.play()
    stdout, stderr = p.communicate(timeout=TIMEOUT + syn14.capture.n_frames / 240.0)
    assert p.returncode == 2, stderr
    assert stderr.startswith("facemesh: error: NatNet 127.0.0.1: template 'face19' does not fit this capture")
    assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr and not stdout
    assert not out.exists() and not raw.exists()


# ----------------------------------------------------------------- faults
def test_lost_duplicated_reordered_and_garbage_packets_are_counted(serve, syn):
    cap = Capture(syn.capture.points[:720], 240.0, names=syn.capture.names)
    faults = Faults(loss=0.05, duplicate=0.03, reorder=0.03, garbage=0.03, first=30, last=700, seed=5)
    srv = serve(cap, faults=faults)
    cport, dport = srv.ports
    with stream("127.0.0.1", template="face19", command_port=cport, data_port=dport, idle=TIMEOUT) as s:
        frames = _collect(s, srv)
        st = s.stats
    sv = srv.stats
    assert sv.lost > 10 and sv.duplicated > 5 and sv.reordered > 5 and sv.garbage > 5
    assert (st.malformed, st.duplicates, st.late) == (sv.garbage, sv.duplicated, sv.reordered)
    assert st.dropped == sv.lost + sv.reordered and st.frames == len(frames) == cap.n_frames - st.dropped
    assert st.restarts == 0 and [f.frame for f in frames] == sorted({f.frame for f in frames})
    cols = _columns(np.array([f.labels.positions for f in frames]), cap, np.array([f.frame for f in frames]))
    truth = syn.truth[[f.frame for f in frames]]
    assert ((cols == truth) | (cols < 0)).all(1).mean() > 0.99  # no mislabel in 99 % of frames


def test_silence_and_rate_change_keep_the_stream_going(serve, syn):
    cap = Capture(syn.capture.points[:600], 240.0, names=syn.capture.names)
    srv = serve(cap, faults=Faults(pauses=((200, 1.0),), rates=((400, 120.0),)))
    cport, dport = srv.ports
    events = []
    with stream("127.0.0.1", template="face19", command_port=cport, data_port=dport, idle=TIMEOUT,
                on_event=lambda kind, message: events.append(kind)) as s:
        frames = _collect(s, srv)
        st = s.stats
    assert st.frames == len(frames) == cap.n_frames and st.dropped == 0
    assert (st.silences, st.restarts, st.rate_changes, st.rate) == (1, 0, 1, 120.0)
    assert s.labeller.rate == 120.0
    assert events.count("silent") == 1 and events.count("resumed") == 1 and "rate" in events
    assert all(f.labels.registered for f in frames[5:])


def test_server_restart_starts_a_new_segment(serve, syn, tmp_path):
    import threading

    cap = Capture(syn.capture.points[:360], 240.0, names=syn.capture.names)
    first = serve(cap)
    cport, dport = first.ports
    events = []
    session = LiveSession("127.0.0.1", template="face19", lsl=None, output=tmp_path / "live.csv",
                          record=tmp_path / "raw.csv", command_port=cport, data_port=dport, idle=3.0,
                          on_event=lambda kind, message: events.append(kind))
    result = {}
    runner = threading.Thread(target=lambda: result.setdefault("summary", session.run()), daemon=True)
    runner.start()

    def wait_for(n):
        t0 = time.monotonic()
        while session.published < n and runner.is_alive() and time.monotonic() - t0 < TIMEOUT:
            time.sleep(0.05)

    wait_for(cap.n_frames)
    first.stop()
    second = serve(cap, port=dport, command_port=cport)  # Motive back: frame numbers from 0 again
    wait_for(2 * cap.n_frames)
    runner.join(TIMEOUT)
    assert not runner.is_alive()
    summary = result["summary"]
    st = summary.stats
    assert second.stats.clients == 1
    # silent between the two servers, and after the second take ended (until idle)
    assert (st.restarts, st.silences) == (1, 2) and st.reconnects >= 1 and "restart" in events
    assert summary.published == st.frames == 2 * cap.n_frames and st.dropped == 0
    assert [p.name for p in summary.written] == ["live.csv", "live-2.csv", "raw.csv", "raw-2.csv"]
    for p in summary.written:
        got = io.read_capture(p)
        np.testing.assert_array_equal(got.frames, cap.frames)


# ----------------------------------------------------------------- CLI
def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_replay_cli_streams_a_capture_file(procs, syn, tmp_path):
    cap = Capture(syn.capture.points[:480], 240.0, names=syn.capture.names)
    path = io.write_motive_csv(tmp_path / "take.csv", cap)
    cport, dport = _free_port(), _free_port()
    p = subprocess.Popen([sys.executable, "-m", "facemesh.cli", "replay", str(path), "--port", str(dport),
                          "--command-port", str(cport), "--natnet", "3.1"],
                         env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    procs.append(p)
    with stream("127.0.0.1", template="face19", command_port=cport, data_port=dport, idle=10.0) as s:
        frames = [f for _, f in zip(range(cap.n_frames), s)]
        assert s.stats.version == (3, 1) and s.stats.rate == 240.0
    stdout, stderr = p.communicate(timeout=TIMEOUT)
    assert p.returncode == 0, stderr
    assert [f.frame for f in frames] == list(cap.frames)
    assert "streamed 480 frames" in stdout


@pytest.mark.parametrize("argv, message", [
    (["live", "-t", "face19", "--output", "same.csv", "--record", "same.csv"], "must be different files"),
    (["live", "-t", "face19", "--output", "no/such/folder/x.csv"], "folder does not exist"),
    (["live", "-t", "face19", "--multicast", "--group", "10.0.0.1"], "224.0.0.0/4"),
    (["replay", "no-such-take.csv"], "no-such-take.csv"),
    (["replay", "TAKE", "--natnet", "5.0"], "NatNet version must be one of"),
])
def test_cli_refuses_bad_input_in_one_line(argv, message, tmp_path, syn):
    take = io.write_motive_csv(tmp_path / "t.csv", Capture(syn.capture.points[:10], 90.0))
    argv = [str(take) if a == "TAKE" else a for a in argv]
    r = subprocess.run([sys.executable, "-m", "facemesh.cli", *argv], env=_env(), cwd=tmp_path,
                       capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 2, r.stderr
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "same.csv").exists()
