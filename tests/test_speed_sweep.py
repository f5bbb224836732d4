"""The speed sweep: the same tasks at several velocity bounds, against each task's floor."""

import json

import pytest
import yaml

from drake_rodservo.app.benchmark import kinematic_floor_s, speed_sweep
from drake_rodservo.config.build import load_scenario


def test_the_kinematic_floor_is_the_longest_coordinate_over_its_bound():
    task = {"class": "small", "start": [0.50, 0.06, 90.0], "target": [0.46, 0.09, 90.0]}
    assert kinematic_floor_s(task, 0.01, 0.1) == pytest.approx(0.04 / 0.01)
    turning = {"class": "yaw", "start": [0.50, 0.06, 90.0], "target": [0.49, 0.06, 120.0]}
    assert kinematic_floor_s(turning, 0.01, 0.1) == pytest.approx(0.5236 / 0.1, rel=1e-3)
    fixed = {"class": "unreachable", "start": [0.50, 0.06, 90.0], "target": [0.49, 0.06, 120.0]}
    assert kinematic_floor_s(fixed, 0.01, 0.1) == pytest.approx(1.0)  # its yaw is not servoed


def test_a_sweep_runs_the_same_task_at_each_speed_and_measures_it_against_its_floor(tmp_path):
    data = speed_sweep(load_scenario(), ["ukf"], [0.01, 0.03], ["small"], 1, 21, tmp_path,
                       workers=1)  # fmt: skip
    slow, fast = data["cells"]
    assert (slow["v_max"], fast["v_max"]) == (0.01, 0.03)
    tasks = [json.loads((tmp_path / f"v{v:g}" / "ukf" / "tasks.json").read_text())[0]
             for v in (0.01, 0.03)]  # fmt: skip
    assert tasks[0]["start"] == tasks[1]["start"] and tasks[0]["target"] == tasks[1]["target"]
    for cell in (slow, fast):
        assert cell["tasks"] == 1 and cell["median_floor_ratio"] > 0.5  # none beats its floor
    assert fast["median_time_to_tol_s"] < slow["median_time_to_tol_s"]  # a faster bound
    assert "| 0.03 | ukf | small |" in (tmp_path / "speeds.md").read_text()
    assert (tmp_path / "speeds.png").stat().st_size > 1000


def test_with_the_twin_each_estimator_is_swept_also_through_the_rigs_latency(tmp_path):
    data = speed_sweep(load_scenario(), ["ukf"], [0.02], ["small"], 1, 21, tmp_path,
                       workers=1, twin=True)  # fmt: skip
    assert data["estimators"] == ["ukf", "ukf twin"]
    assert [c["estimator"] for c in data["cells"]] == ["ukf", "ukf twin"]
    for label, lagged in (("ukf", False), ("ukf_twin", True)):
        scenario = yaml.safe_load((tmp_path / "v0.02" / label / "scenario.yaml").read_text())
        assert scenario["twin"]["enabled"] is lagged


def test_compensate_adds_the_twin_with_the_servos_latency_model_set_to_the_twins():
    from drake_rodservo.app.benchmark import sweep_scenarios

    made = dict(sweep_scenarios(load_scenario(), ["ukf", "lkf"], 0.05, twin=True,
                                compensate=True))  # fmt: skip
    assert list(made) == ["ukf", "ukf twin", "ukf twin+model", "lkf", "lkf twin",
                          "lkf twin+model"]  # fmt: skip
    model, plain = made["lkf twin+model"], made["lkf twin"]
    assert model.twin.enabled and model.estimator.kind == "lkf"
    assert model.controller.frame_age == 2.0  # the mean of twin.frame_delay [1, 3]
    assert model.controller.arm_lag_s == 0.1  # twin.command_lag_s
    assert plain.controller.frame_age == 0.0 and plain.controller.arm_lag_s == 0.0
    assert model.controller.v_max == 0.05 and model.controller.v_max_yaw == pytest.approx(0.5)
    assert not made["ukf"].twin.enabled


def test_compensate_without_the_twin_and_a_sweep_is_refused(tmp_path, capsys):
    from drake_rodservo.app.cli import main

    assert main(["benchmark", "--compensate", "--tasks", "1", "--out", str(tmp_path / "b")]) == 2
    assert "--compensate: with --twin and --speeds" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()  # refused before the folder is made


def test_the_top_speed_keeps_the_scaled_yaw_bound_inside_its_range():
    """--speeds accepts up to 0.2 m/s; the yaw bound scaled with it from the defaults
    (0.1 rad/s at 0.01 m/s) was 2.0000000000000004, refused by the scenario's range."""
    from drake_rodservo.app.benchmark import sweep_scenarios
    from drake_rodservo.config.build import validate

    ((_, s),) = sweep_scenarios(load_scenario(), ["ukf"], 0.2)
    assert s.controller.v_max_yaw == 2.0
    validate(s)  # accepted
