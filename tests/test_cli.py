import json
import subprocess
import sys

import numpy as np
import pytest

from facemesh import io
from facemesh.cli import main
from facemesh.synthetic import synthesize


@pytest.fixture(scope="module")
def raw_csv(tmp_path_factory):
    syn = synthesize("face14", frames=400, seed=5, occlusion=0.05, far_ghosts=1)
    path = tmp_path_factory.mktemp("raw") / "take.csv"
    io.write_motive_csv(path, syn.capture)
    return path, syn


def test_label_writes_motive_csv_that_reads_back(raw_csv, tmp_path, capsys):
    path, syn = raw_csv
    out = tmp_path / "out.csv"
    assert main(["label", str(path), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "template face14" in printed and "RBrowOut" in printed
    cap = io.read_capture(out)
    labels = syn.template.labels
    assert cap.names[: len(labels)] == [f"face14:{l}" for l in labels]
    got = cap.marker_positions(labels)
    truth = np.full_like(got, np.nan)
    f, n = np.nonzero(syn.truth >= 0)
    truth[f, n] = syn.capture.points[f, syn.truth[f, n]]
    np.testing.assert_allclose(got, truth, atol=1e-6)  # NaN where not seen, both sides
    # nothing lost: every raw point is in the output, labelled or not
    assert int(cap.seen.sum()) == int(syn.capture.seen.sum())


def test_label_wide_format(raw_csv, tmp_path):
    path, syn = raw_csv
    out = tmp_path / "wide.csv"
    assert main(["label", str(path), "-t", "face14", "--format", "wide", "-o", str(out), "-q"]) == 0
    header = out.read_text().splitlines()[0].split(",")
    assert header[:5] == ["Frame", "Time", "RBrowOutX", "RBrowOutY", "RBrowOutZ"]


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "take.csv: no such file"),
        ("hello,world\n1,2\n", "take.csv: "),
        ("", "take.csv: "),
    ],
)
def test_bad_input_exits_2_with_one_line_and_no_output(tmp_path, capsys, content, message):
    src = tmp_path / "take.csv"
    if content is not None:
        src.write_text(content)
    out = tmp_path / "out.csv"
    assert main(["label", str(src), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("facemesh: error: ")
    assert message.split(":")[0] in err and message in err.replace(str(tmp_path) + "/", "")
    assert not out.exists()


def test_unknown_template_is_one_line(raw_csv, tmp_path, capsys):
    path, _ = raw_csv
    assert main(["label", str(path), "-t", "face99", "-o", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "no stock template named 'face99'" in err and err.count("\n") == 1


def test_garbage_capture_is_rejected_without_traceback(tmp_path):
    src = tmp_path / "noise.csv"
    src.write_bytes(bytes(range(256)) * 20)
    out = tmp_path / "o.csv"
    p = subprocess.run([sys.executable, "-m", "facemesh.cli", "label", str(src), "-o", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and p.stderr.count("\n") == 1 and "noise.csv" in p.stderr
    assert not out.exists()


def test_demo_runs_on_its_own_synthetic_capture(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path), "--frames", "600"]) == 0
    out = capsys.readouterr().out
    assert "0 wrong" in out
    assert (tmp_path / "demo_labelled.csv").exists()
    dense = tmp_path / "demo_dense.glb"  # the package's dense head, driven by the demo's take
    assert dense.exists() and f"wrote {dense} (gltf: 600 frames, " in out
    vertices = int(out.split(f"wrote {dense} (gltf: 600 frames, ")[1].split()[0])
    assert vertices >= 5000
    assert "dense mesh, rest" in (tmp_path / "report.html").read_text()
    quality = json.loads((tmp_path / "demo_filled.quality.json").read_text())  # as label --fill writes it
    assert quality["format"] == "facemesh-quality" and quality["labels"]


def test_import_and_label_do_not_load_heavy_modules(raw_csv, tmp_path):
    path, _ = raw_csv
    code = (
        "import sys, facemesh\n"
        "from facemesh.cli import main\n"
        f"main(['label', {str(path)!r}, '-o', {str(tmp_path / 'x.csv')!r}, '-q'])\n"
        "heavy = [m for m in ('pyvista', 'vtk', 'open3d', 'pxr', 'pygltflib', 'ezc3d', 'matplotlib') if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert p.stdout.strip() == ""


def test_the_label_summary_fits_long_label_names():
    """Other labs' names (``Leyebrow_Outside``) are longer than the label
    column's 12 characters: the column widens, the others stay aligned."""
    from types import SimpleNamespace

    from facemesh.cli._common import format_summary

    row = dict(seen_pct=99.5, gaps=1, longest_gap=3, reidentified=0, swaps_repaired=0, residual_mm=0.4)
    labels = {"Chin": row, "Leyebrow_Outside": {**row, "seen_pct": 87.25}}
    summary = dict(template="t", frames=10, seed_frame=0, registration_rms_mm=1.0, registration_confidence=0.9,
                   confidence=1.0, ghost_samples=0, reidentified=0, swaps_repaired=0, labels=labels)
    lines = format_summary(SimpleNamespace(summary=lambda: summary)).splitlines()
    head = next(i for i, l in enumerate(lines) if l.startswith("label"))
    e = lines[head].index("seen %") + len("seen %")
    assert [l[:e].split()[-1] for l in lines[head + 1 :]] == ["99.50", "87.25"]
