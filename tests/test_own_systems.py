"""A servo of one's own: the loop is pure wiring around any station, the default systems
can be replaced, and a user's estimator (examples/own_estimator.py, outside the package)
goes through the benchmark's API beside the UKF and gets the same rows, table and figure."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_rodservo.app.benchmark import compare
from drake_rodservo.app.own_systems import OwnSystemsError, resolve_systems, systems_ref
from drake_rodservo.config.build import load_scenario
from drake_rodservo.servo.loop import ServoSystems
from drake_rodservo.servo.station import Station

ROOT = Path(__file__).parents[1]
EXAMPLES = ROOT / "examples"


@pytest.fixture
def own_estimator(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))  # the workers inherit the path
    import own_estimator

    return own_estimator


def test_the_servo_package_imports_no_station():
    """servo/ runs on every station: it imports neither sim/ nor hw/ (nor run/, app/)."""
    for path in (ROOT / "drake_rodservo" / "servo").glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = [node.module or ""] if isinstance(node, ast.ImportFrom) else [
                a.name for a in node.names] if isinstance(node, ast.Import) else []  # fmt: skip
            for name in names:
                for layer in ("sim", "hw", "run", "app"):
                    assert not name.startswith(f"drake_rodservo.{layer}"), (path.name, name)


def test_the_rig_runner_and_the_replay_load_no_simulated_station():
    """run.hardware and run.replay, and all they import, load nothing of sim/ (no scene,
    no renderer): the rig runs the servo and the frame runner alone."""
    code = ("import sys, drake_rodservo.run.hardware, drake_rodservo.run.replay; "
            "print([m for m in sys.modules if m.startswith('drake_rodservo.sim')])")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout  # fmt: skip
    assert out.strip() == "[]"


def test_replacements_take_the_place_of_the_defaults_and_a_wrong_name_is_refused(
    own_estimator,
):
    s = load_scenario()
    systems = own_estimator.make_systems(s)
    assert type(systems.estimator.estimator).__name__ == "ScaledSecant"
    assert systems.estimator.get_name() == "jacobian_estimator"
    assert type(ServoSystems.from_scenario(s).estimator.estimator).__name__ == "UKF"
    with pytest.raises(TypeError, match="no system estimater to replace"):
        ServoSystems.from_scenario(s, estimater=systems.estimator)


def test_the_scaled_secant_update_meets_the_secant_condition(own_estimator):
    est = own_estimator.ScaledSecant(p=3, q=2)
    rng = np.random.default_rng(4)
    state = est.initial_state(rng.normal(size=(3, 2)))
    dr, ds = np.array([0.5, -0.2]), rng.normal(size=3)
    state, updated = est.update(state, ds, dr)
    assert updated
    np.testing.assert_allclose(est.jacobian(state) @ dr, ds, atol=1e-12)  # rate 1


def test_a_station_without_the_servos_ports_is_refused_by_name():
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource([0.0]))
    builder.ExportOutput(source.get_output_port(), "command_clipped")
    with pytest.raises(ValueError, match="no input command, output color_image"):
        Station(builder.Build())


def test_a_reference_names_a_module_function_and_a_lambda_is_refused(own_estimator):
    ref = systems_ref(own_estimator.make_systems)
    assert ref == "own_estimator:make_systems"
    assert resolve_systems(ref) is own_estimator.make_systems
    with pytest.raises(OwnSystemsError, match="not a lambda"):
        systems_ref(lambda s: None)
    with pytest.raises(OwnSystemsError, match="no_such_module"):
        systems_ref("no_such_module:f")


def test_a_users_estimator_runs_through_the_benchmark_beside_the_ukf(own_estimator, tmp_path):
    data = compare(load_scenario(), ["ukf"], ["small"], 1, 13, tmp_path, workers=1,
                   own={"scaled_secant": own_estimator.make_systems})  # fmt: skip
    rows = {k: json.loads((tmp_path / k / "tasks.json").read_text()) for k in ("ukf",
            "scaled_secant")}  # fmt: skip
    ukf, own = rows["ukf"][0], rows["scaled_secant"][0]
    assert own["estimator"] == "scaled_secant" and ukf["estimator"] == "ukf"
    assert set(own) == set(ukf)  # the same metrics
    assert (own["start"], own["target"]) == (ukf["start"], ukf["target"])  # the same task
    assert own["end_reason"] not in ("task_failed", "simulation_failed"), own["message"]
    assert np.isfinite(own["jacobian_error_median"])  # measured against the true J too
    summary = json.loads((tmp_path / "scaled_secant" / "summary.json").read_text())
    assert summary["systems"] == "own_estimator:make_systems"
    assert set(data["summaries"]) == {"ukf", "scaled_secant"}
    assert "| small | scaled_secant |" in (tmp_path / "comparison.md").read_text()
    assert (tmp_path / "comparison.png").stat().st_size > 1000
    assert "own_estimator" in sys.modules
