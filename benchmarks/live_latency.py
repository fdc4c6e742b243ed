"""Live latency: NatNet packet in to LSL sample out, over loopback.

For each rate (default 120 and 240 Hz) a replay server in its own process
streams a synthetic face19 take for ``--seconds`` (default 60) to
``facemesh.live.LiveSession`` in this process, which labels every frame
(``OnlineLabeller``), fits the head pose and publishes the sample on LSL; an
LSL inlet in a third process counts what it receives.  Latency is from the
kernel's receive time of the NatNet packet (``SO_TIMESTAMPNS``) to the return
of ``push_sample``.  Baseline, in the same run: the same path with a labeller
that does nothing (decode + LSL only), so the labelling's share shows.

``--realtime`` repeats the runs with the client under ``SCHED_FIFO`` (what
``facemesh live --realtime`` does); the LSL consumer always runs under the
ordinary policy, as a recorder would.  ``--stages`` also prints where each
frame's time goes: receive, waiting behind earlier packets, decode and
sequencing, labelling, head pose, LSL push.

Everything stays on 127.0.0.1 (unicast NatNet; LSL with a machine-only
configuration through ``LSLAPICFG``).  The machine is shared: the load average
is printed with the figures.

Usage: python benchmarks/live_latency.py [--seconds 60] [--rates 120 240] [--baseline-seconds 20] [--realtime] [--stages]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse
import multiprocessing as mp
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

CONSUMER = r"""
import os, sys
if hasattr(os, "sched_setscheduler"):  # an ordinary recorder: not under the client's real-time policy
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
import pylsl
infos = pylsl.resolve_byprop("name", sys.argv[1], 1, 60)
inlet = pylsl.StreamInlet(infos[0], max_buflen=600)
inlet.open_stream(timeout=60)
n_ch = inlet.info().channel_count()
print("ready", flush=True)
n, bad, quiet = 0, 0, 0.0
while quiet < 4.0:
    chunk, ts = inlet.pull_chunk(timeout=0.5, max_samples=4096)
    if chunk:
        n += len(chunk)
        bad += sum(len(s) != n_ch for s in chunk)
        quiet = 0.0
    else:
        quiet += 0.5
print(n, bad, n_ch, flush=True)
"""


def _serve(frames, rate, ports_q, go, stats_q):
    from facemesh.live import ReplayServer
    from facemesh.synthetic import synthesize

    cap = synthesize("face19", frames=frames, rate=rate, seed=1).capture
    srv = ReplayServer(cap, port=0, command_port=0, wait=True).start()
    ports_q.put(srv.ports)
    go.wait()
    srv.play()
    srv.done.wait(frames / rate * 3 + 60)
    time.sleep(0.5)
    stats_q.put((srv.stats.frames, srv.stats.packets))
    srv.stop()


class Timed:
    """Wraps a labeller and times its push."""

    def __init__(self, inner):
        self.inner = inner
        self.template = inner.template
        self.ms = []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __setattr__(self, name, value):
        if name == "rate":
            self.inner.rate = value
        else:
            super().__setattr__(name, value)

    def push(self, points, time=None):
        t = _now()
        r = self.inner.push(points, time)
        self.ms.append((_now() - t) * 1e3)
        return r


class Relay:
    """A labeller that labels nothing: the baseline path (decode, LSL)."""

    def __init__(self, template):
        self.template = template
        self.rate = 120.0
        self._n = template.n_labels

    def push(self, points, time=None):
        from facemesh.label import FrameLabels

        return FrameLabels(0, time or 0.0, np.full(self._n, -1), np.full((self._n, 3), np.nan),
                           np.arange(len(points)), False)


def _now():
    return time.perf_counter()


class Stages:
    """Where a frame's time goes (``--stages``): wall-clock stamps
    (``time.time_ns``, the clock of the kernel's receive stamp) around each
    step of ``live``'s path, keyed by the packet's receive time."""

    STEPS = (("recv", "kernel -> recvmsg returns"), ("seq0", "waiting in this process (earlier packets)"),
             ("seq1", "decode + sequencing"), ("lab1", "labelling"), ("pose1", "head pose"),
             ("push0", "frame to the session"), ("push1", "LSL push (sample, clock, push_sample)"))

    def __init__(self):
        import importlib

        from facemesh.live import lsl, net

        stream = importlib.import_module("facemesh.live.stream")
        self.stamps: dict[int, dict] = {}
        st, stamp = self.stamps, time.time_ns

        def wrap(owner, name, key_of, before, after):
            inner = getattr(owner, name)

            def timed(*a, **k):
                key = key_of(a)
                if before:
                    st.setdefault(key, {})[before] = stamp()
                out = inner(*a, **k)
                key = key if key is not None else (out[2] if out else None)
                if key is not None:
                    st.setdefault(key, {})[after] = stamp()
                return out
            setattr(owner, name, timed)

        wrap(net, "receive", lambda a: None, None, "recv")
        wrap(stream.LiveStream, "_frame", lambda a: a[2], "seq0", "seq1")
        wrap(lsl.LslPublisher, "push", lambda a: a[1].received_ns, "push0", "push1")
        label, pose = stream.LiveStream._label, stream.HeadPoser.pose
        current = {}

        def _label(self_, frame, t_ns):
            current["t"] = t_ns
            return label(self_, frame, t_ns)

        def _pose(self_, *a, **k):
            st.setdefault(current["t"], {})["lab1"] = stamp()
            out = pose(self_, *a, **k)
            st[current["t"]]["pose1"] = stamp()
            return out
        stream.LiveStream._label, stream.HeadPoser.pose = _label, _pose

    def summary(self) -> list[tuple[str, float, float]]:
        """(step, p50 ms, p99 ms) of each step a published frame went through
        (from the step before it in that frame; the relay has no pose)."""
        took = {k: [] for k, _ in self.STEPS}
        for t, d in self.stamps.items():
            if "push1" not in d:
                continue
            prev = t
            for k, _ in self.STEPS:
                if k in d:
                    took[k].append((d[k] - prev) * 1e-6)
                    prev = d[k]
        self.stamps.clear()
        return [(what, *np.percentile(took[k], (50, 99))) for k, what in self.STEPS if took[k]]


def run(rate: float, seconds: float, *, relay: bool, realtime: bool = False, stages: Stages | None = None) -> dict:
    from facemesh.label import OnlineLabeller
    from facemesh.live import LiveSession
    from facemesh.template import load_template

    frames = int(round(rate * seconds))
    ctx = mp.get_context("spawn")
    ports_q, stats_q, go = ctx.Queue(), ctx.Queue(), ctx.Event()
    server = ctx.Process(target=_serve, args=(frames, rate, ports_q, go, stats_q), daemon=True)
    server.start()
    consumer = None
    try:
        cport, dport = ports_q.get(timeout=120)
        tpl = load_template("face19")
        lab = Relay(tpl) if relay else Timed(OnlineLabeller(tpl, rate=rate))
        name = f"fm-bench-{os.getpid()}-{int(rate)}-{int(relay)}"
        state = {}

        def on_event(kind, message):
            nonlocal consumer
            if kind == "connected" and consumer is None:
                consumer = subprocess.Popen([sys.executable, "-c", CONSUMER, name], stdout=subprocess.PIPE, text=True)
                state["ready"] = consumer.stdout.readline().strip() == "ready"
                go.set()

        if realtime:
            from facemesh.live.session import set_realtime

            set_realtime()
        load0 = os.getloadavg()
        cpu0 = time.process_time()
        session = LiveSession("127.0.0.1", template=tpl, labeller=lab, lsl=name, command_port=cport,
                              data_port=dport, idle=3.0, on_event=on_event)
        summary = session.run()
        cpu = time.process_time() - cpu0
        load1 = os.getloadavg()
        sent, _ = stats_q.get(timeout=120)
        out = consumer.communicate(timeout=120)[0].split() if consumer else ["0", "0", "0"]
        lat = np.array(session.latency.values)
        res = dict(mode=("relay (baseline)" if relay else "label + pose") + (" RT" if realtime else ""), rate=rate, sent=sent,
                   published=summary.published, dropped=summary.stats.dropped, lsl=int(out[-3]),
                   lsl_bad=int(out[-2]), channels=int(out[-1]), p50=np.percentile(lat, 50),
                   p99=np.percentile(lat, 99), p999=np.percentile(lat, 99.9), max=lat.max(),
                   over2=int((lat > 2.0).sum()), load=(load0[0], load1[0]), cpu=cpu / max(summary.seconds, 1e-9),
                   ready=state.get("ready", False))
        if not relay:
            res["label_p50"], res["label_p99"] = np.percentile(lab.ms, 50), np.percentile(lab.ms, 99)
        if stages is not None:
            res["stages"] = stages.summary()
        return res
    finally:
        if realtime:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        go.set()
        server.join(timeout=60)
        if server.is_alive():
            server.terminate()
        if consumer is not None and consumer.poll() is None:
            consumer.kill()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--baseline-seconds", type=float, default=20.0)
    ap.add_argument("--rates", type=float, nargs="+", default=[120.0, 240.0])
    ap.add_argument("--realtime", action="store_true", help="also run with the client under SCHED_FIFO (needs root)")
    ap.add_argument("--stages", action="store_true", help="also print where each frame's time goes, step by step")
    args = ap.parse_args(argv)
    from facemesh.live.lsl import write_loopback_config

    cfg = Path(tempfile.mkdtemp(prefix="facemesh-lsl-")) / "lsl_api.cfg"
    write_loopback_config(cfg)
    os.environ["LSLAPICFG"] = str(cfg)  # before pylsl loads, here and in the children
    print(f"{os.cpu_count()} cores; load average at start {os.getloadavg()[0]:.2f} (shared machine)")
    stages = Stages() if args.stages else None
    rows = [run(r, args.seconds, relay=False, stages=stages) for r in args.rates]
    rows.append(run(max(args.rates), args.baseline_seconds, relay=True, stages=stages))
    if args.realtime:  # the same, with the client under SCHED_FIFO (facemesh live --realtime)
        rows += [run(r, args.seconds, relay=False, realtime=True, stages=stages) for r in args.rates]
        rows.append(run(max(args.rates), args.baseline_seconds, relay=True, realtime=True, stages=stages))
    head = (f"{'path':<17} {'Hz':>5} {'sent':>6} {'published':>9} {'dropped':>7} {'LSL got':>7} {'ch':>3} "
            f"{'p50 ms':>7} {'p99 ms':>7} {'p99.9':>7} {'max':>7} {'>2ms':>5} {'label p50/p99':>14} "
            f"{'CPU':>5} {'load':>11}")
    print(head)
    for r in rows:
        lab = f"{r['label_p50']:.2f}/{r['label_p99']:.2f}" if "label_p50" in r else "-"
        print(f"{r['mode']:<17} {r['rate']:>5.0f} {r['sent']:>6} {r['published']:>9} {r['dropped']:>7} {r['lsl']:>7} "
              f"{r['channels']:>3} {r['p50']:>7.3f} {r['p99']:>7.3f} {r['p999']:>7.3f} {r['max']:>7.2f} {r['over2']:>5} "
              f"{lab:>14} {r['cpu']:>5.0%} {r['load'][0]:>5.2f}>{r['load'][1]:<5.2f}")
    for r in rows:
        if "stages" in r:
            print(f"{r['mode']}, {r['rate']:.0f} Hz, step by step (p50 / p99 ms): "
                  + "; ".join(f"{what} {a:.3f} / {b:.3f}" for what, a, b in r["stages"]))
    for r in rows:
        if r["mode"].startswith("label") and r["rate"] == 240.0:
            ok = r["p99"] <= 2.0 and r["dropped"] == 0 and r["published"] == r["sent"] == r["lsl"]
            print(f"{r['mode']}, 240 Hz target (p99 <= 2 ms, no frame dropped, every sample on LSL): "
                  f"{'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
