"""Offscreen rendering speed: a 300-frame movie at 640x480.

Prints, for a take (the real ``sonreir2`` labelled on the spot when
``../shared`` is present, else a synthetic smile), the frames per second of

* rendering alone (:func:`facemesh.view.render_frames`, images to memory),
  without and with multi-sample anti-aliasing;
* a whole 300-frame movie, rendered and encoded: H.264 MP4 (imageio-ffmpeg)
  and GIF (Pillow), as ``facemesh view --movie`` writes them;

and which OpenGL window VTK used (EGL on a headless machine) and its renderer.

Usage: python benchmarks/render_speed.py [--frames 300] [--size 640x480] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "optitrack-face-2020"


def load(frames: int):
    """The take to render, and its description."""
    from facemesh.label import label_capture
    from facemesh.view import load_take

    take_csv = DATA / "sonreir2.csv"
    if take_csv.exists():
        from facemesh.io import read_capture

        return load_take(label_capture(read_capture(take_csv), "face19")), f"sonreir2 ({take_csv})"
    from facemesh.synthetic import synthesize

    syn = synthesize("face19", frames=max(frames, 900), seed=0, expressions=("smile", "open"))
    return load_take(label_capture(syn.capture, "face19")), "synthetic smile (../shared is absent)"


def renderer_info() -> tuple[str, str]:
    from facemesh.view import configure_offscreen

    configure_offscreen()
    import pyvista as pv

    p = pv.Plotter(off_screen=True, window_size=(64, 48))
    p.add_mesh(pv.Sphere())
    p.screenshot(return_img=True)
    caps = p.render_window.ReportCapabilities()
    gl = next((l.split(":", 1)[1].strip() for l in caps.splitlines() if "renderer string" in l), "?")
    cls = p.render_window.GetClassName()
    p.close()
    return cls, gl


def time_it(fn, repeat: int) -> float:
    """Best-of-``repeat`` wall time of ``fn()``, seconds (also prints the median)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    size = tuple(int(v) for v in args.size.split("x"))

    from facemesh.view import render_frames, write_movie

    take, what = load(args.frames)
    n = min(args.frames, take.n_frames)
    frames = list(range(n))
    cls, gl = renderer_info()
    print(f"take: {what}, {take.n_frames} frames at {take.rate:g} Hz; rendering frames 0..{n - 1}")
    print(f"VTK window: {cls}; OpenGL renderer: {gl}")
    print(f"{n} frames at {size[0]}x{size[1]}, best of {args.repeat} (median in brackets):")

    def consume(**kw):
        return lambda: sum(1 for _ in render_frames(take, frames, size=size, **kw))

    rows = [("render only", consume()), ("render only, anti-aliased (msaa)", consume(antialias=True))]
    with tempfile.TemporaryDirectory() as tmp:
        for ext in ("mp4", "gif"):
            out = Path(tmp) / f"movie.{ext}"
            rows.append((f"movie .{ext} (render + encode)",
                         lambda out=out: write_movie(take, out, fps=30, size=size, start=0, stop=n, step=1)))
        for name, fn in rows:
            best, med = time_it(fn, args.repeat)
            print(f"  {name:<36} {n / best:7.1f} frames/s  ({n / med:.1f})")
        sizes = {p.suffix: p.stat().st_size for p in Path(tmp).iterdir()}
    print("  file sizes: " + ", ".join(f"{k} {v / 1024:.0f} KB" for k, v in sorted(sizes.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
