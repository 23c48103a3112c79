"""A fast subset of the shipped models' reproduction check (benchmarks/shipped_models_check.py):
the bathtub student on the first 20 real KeypointNet test bathtubs gives the stored value, and
the data is the data it was trained on (skipped without the shared data)."""

import pytest
from repo_scripts import load_repo_script

#: benchmarks/shipped_models_check.check_model("bathtub", KEYPOINTNET, limit=20)["measured_miou"], stored
BATHTUB_FIRST_20_MIOU = 22 / 82


def test_the_bathtub_reproduces_on_its_first_20_test_shapes(keypointnet_root):
    check = load_repo_script("benchmarks/shipped_models_check.py")
    row = check.check_model("bathtub", keypointnet_root, limit=20)
    assert row["shapes"] == 20 and row["training_data"], row
    assert row["measured_miou"] == pytest.approx(BATHTUB_FIRST_20_MIOU, abs=1e-9), row


def test_the_check_tells_a_changed_number_from_changed_data():
    check = load_repo_script("benchmarks/shipped_models_check.py")
    rows = [
        {"model": "knife", "shapes": 200, "recorded_miou": 0.807, "measured_miou": 0.783, "recorded_das": 0.998, "measured_das": 1.0,
         "difference_points": -2.4, "training_data": False, "data_fingerprint": "215541e1f9f11658", "training_fingerprint": "c08fddc44622ea87"},
        {"model": "guitar", "shapes": 200, "recorded_miou": 0.93, "measured_miou": 0.931, "recorded_das": 0.999, "measured_das": 0.999,
         "difference_points": 0.1, "training_data": True, "data_fingerprint": "x", "training_fingerprint": "x"},
    ]
    text = check.reproduction_table({"command": "c", "code_version": "v", "packages": {"manifold3d": "3.5.5"}, "rows": rows})
    assert "| `knife` | 200 | 80.7 / 99.8 | 78.3 / 100.0 | -2.4 | no | no (215541e1f9f11658 against c08fddc44622ea87) |" in text
    assert "| `guitar` | 200 | 93.0 / 99.9 | 93.1 / 99.9 | +0.1 | yes | yes |" in text
