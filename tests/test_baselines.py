"""Non-learning baselines: CACC constant OVM levels against the reference values, CLI wiring."""

import json

import pytest

from netmarl.baselines import evaluate_controller
from netmarl.cli import main


def test_constant_levels_reproduce_the_reference_catchup_values(tmp_path):
    # docs/environments.md, "CACC: reference values", seed 12: action 3 -> -29.646 per step;
    # actions 0 and 2 -> -171.172
    for level, want in [(3, -29.646), (0, -171.172), (2, -171.172)]:
        s = evaluate_controller("cacc_catchup", f"ovm_{level}", tmp_path, seeds=[12])
        assert s["mean_reward"] == pytest.approx(want, abs=1e-3)
    s = evaluate_controller("cacc_catchup", "ovm_1", tmp_path, seeds=[12])
    assert s["collisions"] == 1 and s["mean_reward"] == pytest.approx(-1221.81, abs=1e-2)
    assert (tmp_path / "cacc_catchup" / "ovm_1" / "seed0" / "eval" / "traffic.csv").is_file()


def test_cli_controller_evaluation(tmp_path, capsys):
    assert main(["evaluate", "--controller", "ovm_3", "--scenario", "cacc_slowdown",
                 "--root", str(tmp_path), "--episodes", "3"]) == 0
    summary = json.loads((tmp_path / "cacc_slowdown" / "ovm_3" / "seed0" / "eval" /
                          "summary.json").read_text())
    assert summary["episodes"] == 3 and summary["trained_steps"] == 0
    assert main(["evaluate", "--controller", "greedy", "--scenario", "cacc_catchup",
                 "--root", str(tmp_path)]) == 2
    assert "for ATSC scenarios" in capsys.readouterr().err
    assert main(["evaluate", "--controller", "nope", "--scenario", "cacc_catchup"]) == 2
