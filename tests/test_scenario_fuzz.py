"""Property: any value for any scenario key is refused naming the key (exit 2, one line) or
runs to a documented end reason; never a traceback. Runs are short (few steps, a small
camera); valid values of the keys that set a run's length are drawn from a small range."""

import contextlib
import dataclasses
import io
import json
import os
import tempfile
import typing
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drake_rodservo.app.cli import main
from drake_rodservo.config.build import RANGES
from drake_rodservo.config.scenario import Scenario
from drake_rodservo.core.end_rules import END_REASONS

pytestmark = pytest.mark.slow

BASE = {
    "camera": {"width": 320, "height": 240},
    "perception": {"opening_kernel": 1},
    "babbling": {"steps": 2},
    "controller": {"max_steps": 3, "hold_steps": 0, "settle_steps": 1},
    "task": {"target": [0.48, 0.04, 90.0]},
}
# Valid values of these keys are drawn from a range that keeps a run short.
FAST = {
    "camera.width": (64, 400),
    "camera.height": (64, 300),
    "camera.rate_hz": (10.0, 60.0),
    "plant.time_step": (1e-3, 0.01),
    "rod.num_links": (4, 30),
    "perception.num_points": (10, 100),
    "controller.max_steps": (1, 5),
    "controller.hold_steps": (0, 3),
    "controller.settle_steps": (1, 3),
    "controller.stall_window": (1, 5),
    "controller.lost_rod_frames": (1, 5),
    "babbling.steps": (0, 4),
    "robot.max_tool_speed": (0.05, 2.0),
}


def _leaf_keys(cls=Scenario, prefix=""):
    """(key, type) of every leaf: section.key, or section.kind.key in a nested section."""
    keys = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp, key = hints[f.name], f"{prefix}{f.name}"
        if dataclasses.is_dataclass(tp):
            keys += _leaf_keys(tp, f"{key}.")
        elif cls is not Scenario:
            keys.append((key, tp))
        # else a list of sections (occluders): tests/test_occlusion.py
    return keys


KEYS = _leaf_keys()
WILD = st.sampled_from([float("nan"), float("inf"), -float("inf"), -1.0, 0.0, 1e30, -1e30,
                        "text", [], None, True, {"a": 1}])  # fmt: skip


def _valid(key, tp):
    low, high = FAST.get(key, RANGES.get(key, (None, None)))
    if tp is int:
        return st.integers(low if low is not None else -5, high if high is not None else 50)
    if tp is float:
        if low is None:
            return st.floats(-10, 10, allow_nan=False)
        return st.floats(low, high, allow_nan=False)
    if tp is bool:
        return st.booleans()
    if tp is str:
        return st.sampled_from(["ukf", "lkf", "rls", "fix", "ise", "qp", "clip", "bspline",
                                "nurbs", "vtk", "uniform", "fps", "x", ""])  # fmt: skip
    (item,) = typing.get_args(tp)
    number = st.integers(-300, 300) if item is int else st.floats(-2, 2, allow_nan=False)
    return st.lists(number, min_size=0, max_size=7)


@st.composite
def scenario_edits(draw):
    key, tp = draw(st.sampled_from(KEYS))
    value = draw(st.one_of(_valid(key, tp), WILD))
    return key, value


@settings(
    max_examples=int(os.environ.get("RODSERVO_FUZZ_EXAMPLES", "30")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(scenario_edits())
def test_any_value_of_any_key_is_refused_by_name_or_runs_to_an_end_reason(edit):
    key, value = edit
    *path, name = key.split(".")
    data = node = json.loads(json.dumps(BASE))
    for part in path:
        node = node.setdefault(part, {})
    node[name] = value
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "s.yaml"
        path.write_text(yaml.safe_dump(data))
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(["run", str(path), "--out", str(Path(folder) / "out")])
        lines = [line for line in err.getvalue().splitlines() if not line.startswith("frame ")]
        lines = [line for line in lines if line != "recording the target ..."]
        if code == 2:
            assert len(lines) == 1 and lines[0].startswith("rodservo run: "), lines
            if "bad scenario" in lines[0]:
                # it names the key, or the key whose meaning the value changed (rod.length
                # moves robot.start out of reach), or the section of a mapping gone wrong
                message = lines[0].removeprefix("rodservo run: bad scenario: ")
                named = tuple(k for k, _ in KEYS) + tuple(
                    s.name for s in dataclasses.fields(Scenario)
                )
                assert message.startswith(named), (key, value, message)
        else:
            assert code == 0, (key, value, lines)
            metrics = json.loads((Path(folder) / "out" / "metrics.json").read_text())
            assert metrics["end_reason"] in END_REASONS
