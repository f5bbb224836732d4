"""``rodservo explore`` in the scene: an atlas file, resumed after an interruption, checked
against the scenario it was made for; a refusal before any motion."""

import numpy as np
import pytest

from drake_rodservo.config.build import load_scenario
from drake_rodservo.core.atlas import AtlasError
from drake_rodservo.run.atlas import explore_scenario, lattice, open_atlas

SMALL = "camera: {width: 320, height: 240, render_robot: false}\nperception: {opening_kernel: 1}\n"


def test_an_interrupted_exploration_resumes_and_gives_the_same_atlas(tmp_path, monkeypatch):
    s = load_scenario(text=SMALL)
    assert len(lattice(s, 0.12, (0.0,))[0]) >= 6

    def stop_after_three(k, n):
        if k == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        explore_scenario(
            s, tmp_path / "a.npz", spacing=0.12, yaw_offsets_deg=(0.0,), progress=stop_after_three
        )
    assert not (tmp_path / "a.npz").exists() and (tmp_path / ".a.partial.npz").exists()
    resumed = explore_scenario(s, tmp_path / "a.npz", spacing=0.12, yaw_offsets_deg=(0.0,))
    assert resumed.header["resumed_entries"] == 3
    assert not (tmp_path / ".a.partial.npz").exists()
    whole = explore_scenario(s, tmp_path / "b.npz", spacing=0.12, yaw_offsets_deg=(0.0,))
    assert np.allclose(np.nan_to_num(resumed.features), np.nan_to_num(whole.features), atol=0.05)
    assert resumed.valid.sum() >= 3
    atlas = open_atlas(s, tmp_path / "a.npz")  # made for this scenario
    assert atlas.header["entries"] + atlas.header["skipped"] == len(lattice(s, 0.12, (0.0,))[0])
    other = load_scenario(text=SMALL + "rod: {length: 0.45}\n")
    with pytest.raises(
        AtlasError,
        match=r"its rod differs: rod\.length: atlas 0\.5, this "
        r"scenario 0\.45 \(",
    ):  # the setting named, with both values
        open_atlas(other, tmp_path / "a.npz")
    moved = load_scenario(text=SMALL + "robot: {start: [0.52, 0.05, 90.0]}\n")
    open_atlas(moved, tmp_path / "a.npz")  # another start: the same scene
    from drake_rodservo.run import atlas as run_atlas

    monkeypatch.setattr(run_atlas, "MODEL_FILES", ("clamp.sdf",))  # other models drawn
    with pytest.raises(AtlasError, match="its models differ "):
        open_atlas(s, tmp_path / "a.npz")


@pytest.mark.slow
def test_a_run_with_an_atlas_keeps_the_frames_it_was_asked_to(tmp_path):
    """--atlas with --save-frames: the judged run writes its frames and its verdict."""
    import json

    from drake_rodservo.app.cli import main

    s = load_scenario(text=SMALL)
    explore_scenario(s, tmp_path / "a.npz", spacing=0.12, yaw_offsets_deg=(0.0,))
    scenario = tmp_path / "s.yaml"
    scenario.write_text(SMALL + "controller: {max_steps: 40, hold_steps: 0}\n")
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--atlas", str(tmp_path / "a.npz"), "--save-frames",
                 "--out", str(out)]) == 0  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["atlas_verdict"] in ("reachable", "unknown")
    frames = len(list((out / "frames").glob("*.png")))
    assert frames == len(np.load(out / "history.npz")["features"])


def test_the_cli_refuses_a_foreign_or_missing_atlas_by_name(tmp_path, capsys):
    from drake_rodservo.app.cli import main

    scenario = tmp_path / "s.yaml"
    scenario.write_text(SMALL)
    assert main(["explore", "--scenario", str(scenario), "--out", str(tmp_path / "a.txt")]) == 2
    assert "an atlas is an .npz file" in capsys.readouterr().err
    assert main(["run", str(scenario), "--atlas", str(tmp_path / "none.npz"),
                 "--out", str(tmp_path / "run")]) == 2  # fmt: skip
    assert "no such file" in capsys.readouterr().err
    keyed = tmp_path / "k.yaml"  # the scenario key, as --atlas
    keyed.write_text(SMALL + f"task: {{atlas: {tmp_path / 'gone.npz'}}}\n")
    assert main(["run", str(keyed), "--out", str(tmp_path / "run2")]) == 2
    assert "gone.npz: no such file" in capsys.readouterr().err
    assert not (tmp_path / "run").exists() and not (tmp_path / "run2").exists()
    assert main(["explore", "--scenario", str(scenario), "--out", str(tmp_path / "a.npz"),
                 "--yaw", "15", "15"]) == 2  # fmt: skip
    assert "--yaw: 15.0 given more than once" in capsys.readouterr().err


@pytest.mark.slow
def test_a_stalled_run_on_an_unknown_target_is_guided_along_the_atlas_and_servoed_again(
    tmp_path, monkeypatch
):
    """An unknown verdict servos as without an atlas; its stall hands over to the atlas
    (guidance from the stall, the servo again) in one history, frames numbered on."""
    from drake_rodservo.core.atlas import Verdict
    from drake_rodservo.run import atlas as run_atlas
    from drake_rodservo.run.target import record_target

    s = load_scenario(text=SMALL + "controller: {max_steps: 30, hold_steps: 0, stall_window: 4, "
                      "stall_improvement: 0.99}\nrecovery: {max_attempts: 0}\n")  # fmt: skip
    atlas = explore_scenario(s, tmp_path / "a.npz", spacing=0.12, yaw_offsets_deg=(0.0,))
    entry = int(np.flatnonzero(atlas.valid)[-1])
    monkeypatch.setattr(run_atlas, "judge", lambda s, a, f: Verdict("unknown", 9.0, entry, 1.0))
    target = record_target(s)
    saved = []
    result = run_atlas.guided_servo(s, target, atlas, on_frame=lambda k, rgb: saved.append(k))
    m, h = result.metrics, result.history
    assert m["atlas_verdict"] == "unknown" and m["after_stall"] and m["guidance_stops"] >= 1
    assert m["guidance_at_rest"] and m["guidance_rest_s"] >= 0.5  # the servo starts at rest
    assert result.end_reason == "stalled"  # the second servo stalls too (stall_improvement)
    assert m["steps"] == len(h) and np.all(np.diff(h.time) > 0)
    assert saved == list(range(len(h)))  # each frame once, the second run's numbered on
    # babbling and 5 steps to the stall (window 4), then the guided run: the atlas' J, no
    # babbling, 5 steps to its own stall
    assert h.babbling.sum() == s.babbling.steps and len(h) == s.babbling.steps + 5 + 5

    # a rod that never comes to rest at the guided start: servoed from where it is, said
    def never_at_rest(self, *args, **kwargs):
        raise RodNotAtRestError("the rod still moves")

    from drake_rodservo.sim.motion import RodNotAtRestError, SceneRun

    monkeypatch.setattr(SceneRun, "settle_to_rest", never_at_rest)
    restless = run_atlas.guided_servo(s, target, atlas).metrics
    assert restless["guidance_at_rest"] is False and restless["guidance_rest_s"] is None
    assert restless["steps"] == s.babbling.steps + 5 + 5
