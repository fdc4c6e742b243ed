"""Real takes from ../shared: labelled end to end with no manual input.

Skipped when ../shared is absent; CI has it.
"""

import json

import numpy as np
import pytest

import stress
from conftest import load_truth, shared_takes
from facemesh import io
from facemesh.capture import Capture
from facemesh.cli import main
from facemesh.label import label_capture
from facemesh.template import load_template

pytestmark = pytest.mark.shared
LABELLED = shared_takes(with_labels=True)


def test_fifteen_takes_have_ground_truth(shared_data):
    assert len(LABELLED) == 15


@pytest.mark.parametrize("take", LABELLED or ["(no shared data)"])
def test_label_command_scores_perfect_f1(take, shared_data, scorer, tmp_path, capsys):
    raw = shared_data / f"{take}.csv"
    out = tmp_path / f"{take}.csv"
    assert main(["label", str(raw), "-o", str(out)]) == 0
    truth = json.loads((shared_data / "labels" / f"{take}.json").read_text())
    res = scorer.score(str(raw), truth, str(out))
    assert res["wrong"] == 0 and res["missed"] == 0, res
    assert res["f1"] == 1.0
    assert "seen %" in capsys.readouterr().out


@pytest.mark.parametrize("take", shared_takes() or ["(no shared data)"])
def test_every_take_labels_with_a_credible_fit(take, shared_data):
    cap = io.read_capture(shared_data / f"{take}.csv")
    res = label_capture(cap)
    assert res.template.name == ("face19" if cap.seen.sum(1).max() >= 19 else "face14")
    assert res.stats.seen.mean() > 0.95 and res.stats.seen.min() > 0.6
    assert res.registration.confidence > 0.5


@pytest.mark.parametrize("variant", sorted(stress.VARIANTS))
def test_stress_variants_on_real_takes(variant, shared_data):
    worst = 1.0
    for i, take in enumerate(LABELLED):
        cap = io.read_capture(shared_data / f"{take}.csv")
        layout = json.loads((shared_data / "labels" / f"{take}.json").read_text())["layout"]
        name = f"face{layout}"
        tpl = load_template(name)
        truth = load_truth(take, tpl.labels)
        pts, t = stress.VARIANTS[variant](cap.points, truth, np.random.default_rng(i))
        res = label_capture(Capture(pts, cap.rate / stress.RATE_DIVISOR.get(variant, 1)), name)
        f1 = stress.f1_score(res.assignment, t)["f1"]
        worst = min(worst, f1)
        assert f1 >= 0.999, (take, stress.f1_score(res.assignment, t))
    assert worst >= 0.999
