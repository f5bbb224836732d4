import pytest

from drake_rodservo.config.build import load_scenario
from drake_rodservo.config.scenario import (
    DEFAULT_SCENARIO,
    Scenario,
    ScenarioError,
    dump_scenario,
)


def test_default_scenario_file_equals_the_dataclass_defaults():
    assert load_scenario(DEFAULT_SCENARIO) == Scenario()


def test_round_trip_through_yaml():
    s = load_scenario(text="rod: {length: 0.6}\ncamera: {width: 320, height: 240}")
    assert load_scenario(text=dump_scenario(s)) == s


@pytest.mark.parametrize(
    "text, key",
    [
        ("rod: {lenght: 0.5}", "rod.lenght"),
        ("rod: {length: -0.5}", "rod.length"),
        ("rod: {num_links: 0}", "rod.num_links"),
        ("rod: {num_links: 2.5}", "rod.num_links"),
        ("rod: {length: .nan}", "rod.length"),
        ("robot: {start: [0.55, 0.3, 90.0]}", "robot.start"),
        ("robot: {start: [0.55, -0.28, 90.0]}", "robot.start"),
        ("robot: {num_commands: 4}", "robot.num_commands"),
        ("task: {target: [0.55, 0.3, 90.0]}", "task.target"),
        ("task: {target: [0.55, -0.25]}", "task.target"),
        ("estimator: {kind: ekf}", "estimator.kind"),
        ("estimator: {ukf_W: 0}", "estimator.ukf_W"),
        ("estimator: {rls_forgetting: 1.5}", "estimator.rls_forgetting"),
        ("babbling: {steps: -1}", "babbling.steps"),
        ("gain: {criterion: itae}", "gain.criterion"),
        ("gain: {w1: 0.7, w2: 0.7}", "gain.w1"),
        ("controller: {v_max: 0}", "controller.v_max"),
        ("controller: {stall_improvement: 1.0}", "controller.stall_improvement"),
        ("features: {order: 60}", "features.order"),
        ("perception: {sampling: random}", "perception.sampling"),
        ("camera: {renderer: opengl}", "camera.renderer"),
        ("camera: {position: [0, 0]}", "camera.position"),
        ("plant: {time_step: 0.1}", "plant.time_step"),
        ("cameraa: {}", "cameraa"),
        ("rod: 3", "rod"),
    ],
)
def test_bad_values_name_the_key(text, key):
    with pytest.raises(ScenarioError) as info:
        load_scenario(text=text)
    assert str(info.value).startswith(key)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "nope.yaml")


def test_every_scenario_key_is_documented_where_it_is_defined():
    """Each field of the scenario's dataclasses has a docstring (or a comment) beside it."""
    import ast
    from pathlib import Path

    import drake_rodservo.config.scenario as module

    source = Path(module.__file__).read_text()
    lines, missing = source.splitlines(), []
    for node in ast.parse(source).body:
        if not isinstance(node, ast.ClassDef):
            continue
        for i, item in enumerate(node.body):
            if not isinstance(item, ast.AnnAssign):
                continue
            after = node.body[i + 1] if i + 1 < len(node.body) else None
            documented = isinstance(after, ast.Expr) and isinstance(
                getattr(after, "value", None), ast.Constant
            )
            if not documented and "#" not in lines[item.lineno - 1]:
                missing.append(f"{node.name}.{item.target.id}")
    assert missing == []
