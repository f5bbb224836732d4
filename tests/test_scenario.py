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
        ("estimator: {ukf: {W: 0}}", "estimator.ukf.W"),
        ("estimator: {rls: {forgetting: 1.5}}", "estimator.rls.forgetting"),
        ("estimator: {ukf_W: 0.1}", "estimator.ukf_W: this key has moved: write estimator.ukf.W"),
        ("estimator: {ukf: {w: 0.1}}", "estimator.ukf.w: unknown key (did you mean 'W'?)"),
        (
            "rod: {stiffness_profile: [[0, 1], [0.5, 1], [0.5, 50], [0.5, 2], [1, 1]]}",
            "rod.stiffness_profile: three knots at s / L = 0.5",
        ),
        (
            "rod: {rest_curvature_profile: [[0, 25], [0.5, 25], [0.5, -25], [1, -25]]}",
            "rod.rest_curvature_profile: must turn the rod by less than 180 degrees from the clamp",
        ),
        (
            "rod: {rest_curvature_profile: [[0, 5], [0.5, 5], [0.5, -40], [0.55, -40], "
            "[0.55, 5], [1, 5]]}",
            "rod.rest_curvature_profile: makes a rest shape that crosses itself",
        ),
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


def test_every_estimator_kinds_own_setting_is_documented_ranged_and_a_scenario_key():
    """A kind is added in core.estimators alone: its class's own fields become the
    scenario's ``estimator.KIND`` section, each with its docstring and allowed range."""
    from drake_rodservo.config.build import RANGES
    from drake_rodservo.config.reference import field_docs
    from drake_rodservo.config.scenario import KIND_SECTIONS
    from drake_rodservo.core.estimators import ESTIMATORS, kind_settings

    for kind, cls in ESTIMATORS.items():
        own = [f.name for f in kind_settings(cls)]
        assert sorted(cls.SETTING_RANGES) == sorted(own), kind
        assert all(field_docs(cls).get(name) for name in own), kind
        assert all(f"estimator.{kind}.{name}" in RANGES for name in own), kind
        if own:
            section = KIND_SECTIONS[kind]()
            assert [getattr(section, n) for n in own] == [
                getattr(cls(p=1, q=1), n) for n in own]  # fmt: skip


def test_a_kinds_section_reaches_its_estimator():
    from drake_rodservo.config.build import estimator_of

    s = load_scenario(text="estimator: {kind: rls, rls: {forgetting: 0.9}, ukf: {W: 3.0}}")
    est = estimator_of(s)
    assert type(est).__name__ == "RLS" and est.forgetting == 0.9 and est.max_covariance == 10.0
    s = load_scenario(text="estimator: {kind: ukf, ukf: {W: 3.0}}")
    assert estimator_of(s).W == 3.0 and estimator_of(s).a == 1.0
