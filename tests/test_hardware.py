"""The rig without a robot: ur_rtde faked (tests/fake_rtde, its names and signatures,
every call recorded), a video as the camera; the same Diagram as the simulation's."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drake_rodservo.core.rig import CommandLimits, RigFrames, check_command

FAKE = Path(__file__).parent / "fake_rtde"


def test_rig_frames_round_trip_and_keep_the_tool_planar():
    frames = RigFrames((0.1, -0.2, math.radians(30)), 0.25, (math.pi, 0.0, 0.0), math.pi / 2)
    for r in ([0.5, 0.06], [0.45, -0.1, math.pi / 2 + 0.2]):
        pose = frames.to_base(np.array(r))
        assert pose[2] == 0.25
        back = frames.to_world(pose)
        np.testing.assert_allclose(back[: len(r)], r, atol=1e-12)
    # the base at the origin, unturned: the same x, y
    plain = RigFrames((0.0, 0.0, 0.0), 0.2, (math.pi, 0.0, 0.0), 0.0)
    np.testing.assert_allclose(plain.to_base(np.array([0.5, 0.06]))[:3], [0.5, 0.06, 0.2])


def test_a_command_outside_the_box_or_too_far_is_refused_by_name():
    limits = CommandLimits((0.3, 0.7, -0.3, 0.3), 0.002)
    assert check_command(limits, None, [0.5, 0.0]) is None
    assert "outside the workspace box" in check_command(limits, None, [0.8, 0.0])
    assert "exceeds 2.00 mm" in check_command(limits, [0.5, 0.0], [0.5, 0.003])
    assert check_command(limits, [0.5, 0.0], [0.5, 0.0019]) is None
    assert "not finite" in check_command(limits, None, [np.nan, 0.0])
    turning = CommandLimits((0.3, 0.7, -0.3, 0.3), 0.002, math.radians(1.0))
    assert check_command(turning, [0.5, 0.0, 1.0], [0.5, 0.0, 1.0 + math.radians(0.9)]) is None
    why = check_command(turning, [0.5, 0.0, 1.0], [0.5, 0.0, 1.0 - math.radians(1.5)])
    assert "turn 1.500 deg exceeds 1.000 deg" in why and "hardware.max_step_deg" in why


@pytest.fixture
def fake_rtde(monkeypatch):
    monkeypatch.syspath_prepend(str(FAKE))
    monkeypatch.setenv("FAKE_RTDE_START", f"0.5,0.06,0.2,{math.pi},0,0")
    for name in ("rtde_control", "rtde_receive"):
        sys.modules.pop(name, None)
    import rtde_control
    import rtde_receive

    yield rtde_control, rtde_receive
    for name in ("rtde_control", "rtde_receive"):
        sys.modules.pop(name, None)


def test_the_driver_alone_streams_the_checked_command_and_stops_the_arm(fake_rtde, scenario):
    from drake_rodservo.hw.station import driver_params
    from drake_rodservo.hw.ur_driver import FAULTS, URDriver

    rtde_control, rtde_receive = fake_rtde
    control = rtde_control.RTDEControlInterface("ur", 125.0)
    driver = URDriver(control, rtde_receive.RTDEReceiveInterface("ur"), driver_params(scenario))
    context = driver.CreateDefaultContext()
    try:
        np.testing.assert_allclose(driver.GetOutputPort("gripper_pose").Eval(context)[:2],
                                   [0.5, 0.06], atol=1e-9)  # fmt: skip
        driver.command_port.FixValue(context, [0.5005, 0.06])
        driver.ForcedPublish(context)  # the periodic publish: hand the command over
        deadline = time.time() + 2
        while driver.commands_sent < 10 and time.time() < deadline:
            time.sleep(0.01)
        assert driver.commands_sent >= 10
        sent = [c for c in rtde_control.CALLS if c[1] == "servoL"]
        np.testing.assert_allclose(sent[-1][2][0][:3], [0.5005, 0.06, 0.2], atol=1e-12)
        driver.command_port.FixValue(context, [0.9, 0.06])  # outside the box: never sent
        driver.ForcedPublish(context)
        assert driver.fault == "command_refused" and "outside the workspace" in driver.fault_message
        assert driver.GetOutputPort("command_clipped").Eval(context)[0] == 1.0
        status = driver.GetOutputPort("status").Eval(context)[0]
        assert FAULTS[int(status)] == "command_refused"
    finally:
        driver.stop()
    names = [c[1] for c in rtde_control.CALLS]
    assert names[-2:] == ["servoStop", "stopScript"]
    assert all(c[2][0][0] <= 0.7 for c in rtde_control.CALLS if c[1] == "servoL")


def _driver(fake_rtde, scenario, **changes):
    import dataclasses

    from drake_rodservo.hw.station import driver_params
    from drake_rodservo.hw.ur_driver import URDriver

    rtde_control, rtde_receive = fake_rtde
    control = rtde_control.RTDEControlInterface("ur", 125.0)
    params = dataclasses.replace(driver_params(scenario), **changes)
    driver = URDriver(control, rtde_receive.RTDEReceiveInterface("ur"), params)
    return driver, driver.CreateDefaultContext(), control


def _wait(condition, seconds: float = 2.0) -> float:
    """Seconds until condition() held (inf: it never did within `seconds`)."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        if condition():
            return time.perf_counter() - t0
        time.sleep(0.002)
    return math.inf


def _hand(driver, context, r) -> None:
    driver.command_port.FixValue(context, r)
    driver.ForcedPublish(context)


def _stopped_after(calls, last_sent: str = "servoL", stop: str = "servoStop") -> bool:
    names = [c[1] for c in calls]
    sent = [i for i, n in enumerate(names) if n == last_sent]
    return names[-2:] == [stop, "stopScript"] and (not sent or names.index(stop) > sent[-1])


@pytest.mark.parametrize(
    ("fault", "message", "make"),
    [
        ("emergency_stop", "emergency stop",
         lambda arm, control: setattr(arm, "emergency_stop", True)),
        ("connection_lost", "the control link (RTDE, port 30004) is down",
         lambda arm, control: setattr(control, "_connected", False)),
        ("connection_lost", "RuntimeError: RTDE timeout", lambda arm, control: setattr(
            control, "servoL", lambda *a: (_ for _ in ()).throw(RuntimeError("RTDE timeout")))),
    ],
    ids=["emergency_stop", "disconnected", "servoL_raises"],
)  # fmt: skip
def test_an_emergency_stop_or_a_lost_connection_is_a_named_fault_within_a_period(
    fake_rtde, scenario, fault, message, make
):
    from drake_rodservo.hw.ur_driver import FAULTS

    rtde_control, rtde_receive = fake_rtde
    driver, context, control = _driver(fake_rtde, scenario)
    try:
        _hand(driver, context, [0.5005, 0.06])
        assert _wait(lambda: driver.commands_sent >= 3) < 2.0
        make(rtde_receive.ARM, control)
        # the streaming thread's round is 8 ms; one camera period is 33 ms
        assert _wait(lambda: driver.fault != "none") < driver.params.period
        assert driver.fault == fault and message in driver.fault_message
        assert FAULTS[int(driver.GetOutputPort("status").Eval(context)[0])] == fault
        sent = driver.commands_sent
        time.sleep(0.05)
        assert driver.commands_sent == sent  # the streaming stopped with the fault
    finally:
        driver.stop()
    assert _stopped_after(rtde_control.CALLS)


def test_the_watchdog_faults_a_stale_command_and_nothing_is_streamed_after_it(fake_rtde, scenario):
    rtde_control, _ = fake_rtde
    driver, context, _ = _driver(fake_rtde, scenario, stale_command_s=0.05)
    try:
        _hand(driver, context, [0.5005, 0.06])  # then no new command: the loop "stalled"
        assert _wait(lambda: driver.fault != "none") < 1.0
        assert driver.fault == "stale_command" and "0.05 s" in driver.fault_message
        sent = driver.commands_sent
        assert 1 <= sent <= 0.05 * 125 + 2  # streamed until the watchdog, then not
        _hand(driver, context, [0.5006, 0.06])  # a later command is not handed over
        time.sleep(0.03)
        assert driver.commands_sent == sent
    finally:
        driver.stop()
    assert _stopped_after(rtde_control.CALLS)


def test_speedl_mode_drives_the_arm_to_the_command_and_stops_with_speedstop(fake_rtde, scenario):
    from drake_rodservo.hw.ur_driver import speed_toward

    rtde_control, _ = fake_rtde
    driver, context, _ = _driver(fake_rtde, scenario, mode="speedL", speed_gain=20.0)
    try:
        _hand(driver, context, [0.502, 0.061])
        for _ in range(25):  # keep handing it over, as the servo does each period
            time.sleep(driver.params.period / 2)
            _hand(driver, context, [0.502, 0.061])
        pose = driver.GetOutputPort("gripper_pose").Eval(context)
        np.testing.assert_allclose(pose[:2], [0.502, 0.061], atol=2e-4)
    finally:
        driver.stop()
    calls = rtde_control.CALLS
    assert not any(c[1] == "servoL" for c in calls)
    speeds = np.array([c[2][0] for c in calls if c[1] == "speedL"])
    assert len(speeds) >= 10 and np.all(np.linalg.norm(speeds[:, :3], axis=1) <= 0.05 + 1e-12)
    assert np.all(speeds[:, 2] == 0.0)  # planar: no speed in z at the tool's height
    assert _stopped_after(calls, "speedL", "speedStop")
    # the law alone: a far target is capped at max_speed, a near one is gain * error
    p = driver.params
    far = speed_toward(p, [0.5, 0.0, 0.2, math.pi, 0, 0], [0.6, 0.0, 0.2, math.pi, 0, 0])
    np.testing.assert_allclose(far[:3], [0.05, 0.0, 0.0], atol=1e-12)
    near = speed_toward(p, [0.5, 0.0, 0.2, math.pi, 0, 0], [0.5, 0.001, 0.2, math.pi, 0, 0])
    np.testing.assert_allclose(near[:3], [0.0, 0.02, 0.0], atol=1e-12)


# --- the command line, end to end -------------------------------------------------------


@pytest.fixture(scope="module")
def rig_files(tmp_path_factory):
    """A video of the rod at robot.start (the camera) and a photograph of the target."""
    from drake_rodservo.app.video import VideoSink
    from drake_rodservo.config.build import load_scenario
    from drake_rodservo.core.perception import rgb_frame
    from drake_rodservo.io.outputs import write_image
    from drake_rodservo.run.target import record_target
    from drake_rodservo.sim.motion import SceneRun
    from drake_rodservo.sim.scene import build_scene

    folder = tmp_path_factory.mktemp("rig")
    s = load_scenario(text="task: {target: [0.49, 0.07, 90.0]}")
    run = SceneRun.start(build_scene(s))
    frame = np.asarray(rgb_frame(run.output("color_image")))[:, :, :3]
    video = VideoSink(folder / "camera.mkv", 30.0)
    for k in range(150):  # 5 s
        video(k, frame)
    video.close()
    write_image(folder / "target.png", record_target(s).image)
    return folder


def _rig_scenario(folder: Path, max_steps: int, timeout: float = 10.0,
                  box: str = "[0.3, 0.7, -0.3, 0.35]",
                  host: str = "127.0.0.1") -> Path:  # fmt: skip
    path = folder / f"rig_{max_steps}_{timeout}_{len(box)}_{host}.yaml"
    path.write_text(
        f"hardware: {{robot_host: {host}, camera: {folder / 'camera.mkv'}, "
        f"workspace: {box}, max_step_m: 0.005, camera_timeout_s: {timeout}}}\n"
        f"task: {{target_image: {folder / 'target.png'}}}\n"
        "babbling: {steps: 6}\n"
        f"controller: {{max_steps: {max_steps}, hold_steps: 0, settle_steps: 1, "
        "stall_window: 200}\n"
    )
    return path


START_POSE = [0.5, 0.06, 0.2, math.pi, 0.0, 0.0]  # robot.start's TCP in the base frame
NAMES = {24: "servoL", 10: "speedL", 16: "servoStop", 15: "speedStop", 255: "stopScript"}


class _Rig:
    """A UR controller emulator (tests/ur_emulator.py) on its own loopback address, for the
    real ur_rtde client of a `rodservo run --hardware` in another process."""

    count = 0

    def __init__(self, **settings):
        from ur_emulator import EmulatorProcess

        _Rig.count += 1
        self.host = f"127.0.44.{_Rig.count}"
        self.emulator = EmulatorProcess(self.host, **{"start_pose": START_POSE, **settings})

    def calls(self) -> list:
        """The commands the robot's script processed, as (time, name, [args]) like the
        fake's log: servoL's pose its first argument."""
        state = self.emulator.state()
        return [(state["t0"] + t, NAMES.get(c, str(c)), [v[:6], v[6:]]) for t, c, v in
                state["commands"]]  # fmt: skip


@pytest.fixture
def rig():
    pytest.importorskip("rtde_control", reason="ur-rtde's wheels: Linux x86_64 only")
    made = []

    def make(**settings) -> _Rig:
        made.append(_Rig(**settings))
        return made[-1]

    yield make
    for r in made:
        r.emulator.close()


def _start(folder: Path, scenario: Path, log: Path, **env) -> subprocess.Popen:
    environment = {**os.environ, **env}
    return subprocess.Popen(
        [sys.executable, "-m", "drake_rodservo.app.cli", "run", str(scenario), "--hardware",
         "--yes", "--out", str(folder / f"out_{log.stem}"), "--force"],
        env=environment, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip


def _calls(log: Path) -> list:
    return [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []


@pytest.mark.slow
def test_run_hardware_streams_inside_the_workspace_ends_named_and_stops_the_arm(rig_files, rig):
    r = rig()
    log = rig_files / "plain.jsonl"
    proc = _start(rig_files, _rig_scenario(rig_files, 30, host=r.host), log)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    calls = r.calls()
    servo = [c for c in calls if c[1] == "servoL"]
    assert len(servo) >= 10
    poses = np.array([c[2][0] for c in servo])
    assert np.all((0.3 <= poses[:, 0]) & (poses[:, 0] <= 0.7) & (-0.3 <= poses[:, 1])
                  & (poses[:, 1] <= 0.35))  # fmt: skip
    np.testing.assert_allclose(poses[:, 2], 0.2, atol=1e-12)  # one height
    names = [c[1] for c in calls]
    assert names.index("servoStop") > max(i for i, n in enumerate(names) if n == "servoL")
    assert names[-2:] == ["servoStop", "stopScript"]
    metrics = json.loads((rig_files / "out_plain" / "metrics.json").read_text())
    assert metrics["end_reason"] in ("max_steps", "stalled", "converged", "workspace")
    assert metrics["hardware"]["commands_sent"] == len(servo)
    assert (
        metrics["true_shape_error_m"] is None and (rig_files / "out_plain" / "camera.mkv").exists()
    )


@pytest.mark.slow
def test_sigint_on_the_rig_exits_130_and_stops_the_arm_after_the_signal(rig_files, rig):
    r = rig()
    log = rig_files / "sigint.jsonl"
    proc = _start(rig_files, _rig_scenario(rig_files, 5000, host=r.host), log)
    deadline = time.time() + 90
    while sum(c[1] == "servoL" for c in r.calls()) < 20 and time.time() < deadline:
        time.sleep(0.2)
    t_signal = time.monotonic()  # the emulator's clock
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-3000:]
    stops = [c for c in r.calls() if c[1] == "servoStop"]
    assert stops and stops[-1][0] >= t_signal


@pytest.mark.slow
def test_a_protective_stop_ends_the_run_by_its_name(rig_files, rig):
    r = rig(protective_stop_after=40)
    log = rig_files / "pstop.jsonl"
    proc = _start(rig_files, _rig_scenario(rig_files, 5000, host=r.host), log)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    metrics = json.loads((rig_files / "out_pstop" / "metrics.json").read_text())
    assert metrics["end_reason"] == "protective_stop", metrics["message"]
    names = [c[1] for c in r.calls()]
    # ur_rtde refuses to send a stop during a protective stop (it returns False): the
    # driver's stop calls are made and fail quietly; no servoL after the stop took effect
    assert sum(n == "servoL" for n in names) <= 42


@pytest.mark.slow
def test_replay_reproduces_a_runs_commands_and_shows_where_a_change_parts(tmp_path):
    from drake_rodservo.app.cli import main
    from drake_rodservo.run.replay import ReplayError, replay

    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "camera: {render_robot: false}\nbabbling: {steps: 6}\n"
        "task: {target: [0.49, 0.07, 90.0]}\n"
        "controller: {max_steps: 40, hold_steps: 5, settle_steps: 3}\n"
    )
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--save-video", "--out", str(out)]) == 0
    same = replay(out)
    assert same["frames_replayed"] == same["frames_recorded"] > 10
    assert same["max_command_difference_m"] <= 1e-9 and same["first_different_frame"] is None
    assert same["end_reason"] == same["recorded_end_reason"]
    changed = replay(out, {"gain": {"criterion": "ise"}})
    assert changed["first_different_frame"] >= 6  # the babbling is the same
    assert changed["max_command_difference_m"] > 1e-6
    (out / "camera.mkv").unlink()
    with pytest.raises(ReplayError, match="no camera.mkv nor frames"):
        replay(out)


@pytest.mark.slow
def test_a_rig_run_replays_to_its_own_commands(rig_files, rig):
    from drake_rodservo.run.replay import replay

    r = rig()
    log = rig_files / "replayed.jsonl"
    proc = _start(rig_files, _rig_scenario(rig_files, 30, host=r.host), log)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    r = replay(rig_files / "out_replayed")
    assert r["frames_replayed"] >= 10
    assert r["max_command_difference_m"] <= 1e-9, r


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "timeout", "box", "reason"),
    [
        # the recorded camera's 5 s end: no frame for 0.5 s, the camera is lost
        ("lost", 0.5, "[0.3, 0.7, -0.3, 0.35]", "camera_lost"),
        # babbling leaves a box 0.3 mm past the start: that command is refused, never sent
        ("refused", 10.0, "[0.3, 0.5003, -0.3, 0.35]", "command_refused"),
    ],
)
def test_a_lost_camera_or_a_refused_command_ends_the_run_and_stops_the_arm(
    rig_files, rig, name, timeout, box, reason
):
    r = rig()
    log = rig_files / f"{name}.jsonl"
    proc = _start(rig_files, _rig_scenario(rig_files, 5000, timeout, box, host=r.host), log)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    metrics = json.loads((rig_files / f"out_{name}" / "metrics.json").read_text())
    assert metrics["end_reason"] == reason, metrics["message"]
    calls = r.calls()
    names = [c[1] for c in calls]
    assert names[-2:] == ["servoStop", "stopScript"]
    x0, x1 = (float(v) for v in box.strip("[]").split(",")[:2])
    assert all(x0 <= c[2][0][0] <= x1 for c in calls if c[1] == "servoL")  # none outside


@pytest.mark.slow
def test_an_exception_inside_the_run_stops_the_arm_and_reaches_the_caller(rig_files, fake_rtde):
    from drake_rodservo.config.build import load_scenario
    from drake_rodservo.hw.station import build_hardware_station
    from drake_rodservo.run.hardware import run_hardware
    from drake_rodservo.run.target import target_from_image

    rtde_control, rtde_receive = fake_rtde
    s = load_scenario(_rig_scenario(rig_files, 5000))
    target = target_from_image(s, Path(s.task.target_image))
    station = build_hardware_station(
        s, rtde_control.RTDEControlInterface("fake-ur", 125.0),
        rtde_receive.RTDEReceiveInterface("fake-ur"),
    )  # fmt: skip

    def fail_at_frame_12(k, values):
        if k == 12:
            raise RuntimeError("a bug in the caller's logging")

    with pytest.raises(RuntimeError, match="caller's logging"):
        run_hardware(s, target, station, on_step=fail_at_frame_12)
    assert sum(c[1] == "servoL" for c in rtde_control.CALLS) >= 10
    assert _stopped_after(rtde_control.CALLS)
    assert not station.driver._streamer.thread.is_alive()


def test_in_speedl_mode_a_fault_stops_the_velocity_from_the_thread_at_once(fake_rtde, scenario):
    """A speedL velocity persists (servoL's target only holds): on a fault the streaming
    thread sends speedStop itself, before the runner's stop()."""
    rtde_control, rtde_receive = fake_rtde
    driver, context, _ = _driver(fake_rtde, scenario, mode="speedL")
    try:
        _hand(driver, context, [0.502, 0.061])
        assert _wait(lambda: driver.commands_sent >= 3) < 2.0
        rtde_receive.ARM.emergency_stop = True
        assert _wait(lambda: driver.fault == "emergency_stop") < driver.params.period
        assert _wait(lambda: not driver._streamer.thread.is_alive()) < 1.0
        names = [c[1] for c in rtde_control.CALLS]
        assert "speedStop" in names and "stopScript" not in names  # the thread's, alone
        last_speed = max(i for i, n in enumerate(names) if n == "speedL")
        assert names.index("speedStop") > last_speed
    finally:
        driver.stop()
    assert _stopped_after(rtde_control.CALLS, "speedL", "speedStop")


@pytest.mark.slow
def test_no_robot_at_the_address_exits_2_with_one_sentence_and_no_traceback(rig_files, rig):
    """Nothing listens at the address: the camera opens, the robot's ports are refused, the
    run ends at once with exit 2 and the sentence, and nothing is left running."""
    log = rig_files / "norobot.jsonl"
    t0 = time.monotonic()
    proc = _start(rig_files, _rig_scenario(rig_files, 30, host="127.0.46.99"), log)
    _, err = proc.communicate(timeout=60)
    took = time.monotonic() - t0
    assert proc.returncode == 2, err[-2000:]
    lines = [line for line in err.splitlines() if line.startswith("rodservo run:")]
    assert len(lines) == 1 and "refused the connection: is the robot on" in lines[0]
    assert "Traceback" not in err
    assert took < 30  # the interpreter's start and the camera's first frame, no waiting


@pytest.mark.slow
@pytest.mark.skipif(
    subprocess.run(["sh", "-c", "unshare -rn true"], capture_output=True).returncode != 0,
    reason="no user network namespaces here",
)
def test_a_silently_dropped_syn_exits_2_within_the_connect_timeout(rig_files):
    """In a network namespace of the test's own, where the robot's address routes into
    loopback and its SYN is dropped unanswered: exit 2 and one sentence within the stated
    connect timeout (hw.link.CONNECT_TIMEOUT_S) past the start, not ur_rtde's 135 s."""
    from drake_rodservo.hw.link import CONNECT_TIMEOUT_S

    scenario = _rig_scenario(rig_files, 30, host="10.9.0.1")
    setup = 'ip link set lo up && ip route add 10.9.0.0/24 dev lo && exec "$@"'
    t0 = time.monotonic()
    done = subprocess.run(
        ["unshare", "-rn", "sh", "-c", setup, "sh", sys.executable, "-m",
         "drake_rodservo.app.cli", "run", str(scenario), "--hardware", "--yes",
         "--out", str(rig_files / "out_dropped_syn"), "--force"],
        capture_output=True, text=True, timeout=120)  # fmt: skip
    took = time.monotonic() - t0
    assert done.returncode == 2, done.stderr[-2000:]
    lines = [line for line in done.stderr.splitlines() if line.startswith("rodservo run:")]
    assert len(lines) == 1 and f"no answer from port 29999 within {CONNECT_TIMEOUT_S:g} s" in (
        lines[0])  # fmt: skip
    assert "Traceback" not in done.stderr
    assert took < 30  # the interpreter's start, the camera's first frame, the timeout


@pytest.mark.parametrize(
    ("hardware", "rest", "words"),
    [("", "estimator: {kind: oracle}", "oracle needs the simulated rod"),
     (", workspace: [0.3, 0.45, -0.3, 0.3]", "", "lies outside hardware.workspace"),
     (", max_step_m: 0.0002", "", "below one servo step")],
)  # fmt: skip
def test_what_the_scenario_alone_decides_is_refused_before_any_device(tmp_path, hardware, rest,
                                                                      words, capsys):  # fmt: skip
    """Neither the camera (its file does not exist) nor the robot (nothing listens at the
    address) is touched: the scenario's own contradiction is named first, exit 2."""
    from drake_rodservo.app.cli import main

    scenario = tmp_path / "rig.yaml"
    scenario.write_text(
        f"hardware: {{robot_host: 127.0.47.1, camera: {tmp_path / 'no_camera.mkv'}{hardware}}}\n"
        f"task: {{target_image: {tmp_path / 'no_goal.png'}}}\n{rest}\n")  # fmt: skip
    assert main(["run", str(scenario), "--hardware", "--yes", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert words in err and "no_camera" not in err and "refused the connection" not in err


class _FlakyCapture:
    """A VideoCapture stand-in for a device: frames of a size, every third read failing."""

    def __init__(self, w=640, h=480):
        self.frame, self.reads = np.full((h, w, 3), 90, np.uint8), 0
        self.settings = {}

    def isOpened(self):  # noqa: N802 (OpenCV's name)
        return True

    def set(self, prop, value):
        self.settings[prop] = value
        return True

    def get(self, prop):
        return 0.0

    def read(self):
        self.reads += 1
        time.sleep(0.005)
        return (False, None) if self.reads % 3 == 0 else (True, self.frame.copy())

    def release(self):
        pass


def test_a_devices_failed_reads_are_counted_not_fatal_and_a_frame_is_not_served_twice():
    import cv2

    from drake_rodservo.hw.camera import VideoCamera

    capture = _FlakyCapture()
    camera = VideoCamera("0", 640, 480, timeout_s=1.0, fps=30.0, settle_s=0.05,
                         capture=capture, device=True)  # fmt: skip
    try:
        time.sleep(0.3)
        assert camera.fault == "none" and camera.read_failures >= 10  # it read on
        assert camera.exposure_locked and capture.settings[cv2.CAP_PROP_AUTO_EXPOSURE] == 1
        context = camera.CreateDefaultContext()
        port = camera.GetOutputPort("color_image")
        for k in range(5):  # each period's image a new frame: 200 frames/s here
            context.SetTime(k / 30.0)
            port.Eval(context)
        assert camera.repeated_frames == 0
        assert 0 <= camera.GetOutputPort("frame_age").Eval(context)[0] < 0.1
        report = camera.report()
        assert report["read_failures"] >= 10 and report["measured_fps_first_second"] > 50
        age = report["served_frame_age"]  # frames every 5 ms, each served when new: young
        assert 0 <= age["median_s"] <= age["p90_s"] < 0.05
        assert age["median_periods"] == pytest.approx(age["median_s"] * 30.0)
    finally:
        camera.stop()


@pytest.mark.slow
def test_an_arm_150_mm_high_is_refused_or_approached_slowly_never_plunged(rig_files, rig):
    """150 mm above the start and turned: without --approach the run is refused before any
    motion; with it (and --yes) one straight moveL at approach_speed_m_s brings the TCP
    there, then the servo runs."""
    high = [0.5, 0.06, 0.35, math.pi, 0.0, 0.3]
    r = rig(start_pose=high)
    refused = _start(rig_files, _rig_scenario(rig_files, 30, host=r.host), rig_files / "a.j")
    _, err = refused.communicate(timeout=60)
    assert refused.returncode == 2 and "150.0 mm from robot.start" in err, err[-2000:]
    assert not [c for c in r.calls() if c[1] in ("servoL", "speedL")]  # nothing moved
    approached = subprocess.Popen(
        [sys.executable, "-m", "drake_rodservo.app.cli", "run",
         str(_rig_scenario(rig_files, 30, host=r.host)), "--hardware", "--yes", "--approach",
         "--out", str(rig_files / "out_approach"), "--force"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    _, err = approached.communicate(timeout=120)
    assert approached.returncode == 0, err[-3000:]
    assert "--approach: the TCP stands 150 mm" in err and "--approach: moved 150 mm" in err
    names = [c[1] for c in r.calls()]
    first_servo = names.index("servoL")
    assert "3" in names[:first_servo]  # the moveL (command 3) came before any servoL
    move = r.calls()[names.index("3")]
    assert move[2][0][:3] == pytest.approx([0.5, 0.06, 0.2])  # to the start, straight
    assert move[2][1][0] == pytest.approx(0.02)  # at hardware.approach_speed_m_s


def test_a_stop_call_that_raises_is_named_and_the_next_is_still_made(fake_rtde, scenario):
    """The link gone on the way out: servoStop raises as ur_rtde's does ('write: Broken
    pipe'); stop() does not raise, names it in stop_errors, and still calls stopScript."""
    rtde_control, _ = fake_rtde
    driver, context, control = _driver(fake_rtde, scenario)
    _hand(driver, context, [0.5005, 0.06])
    assert _wait(lambda: driver.commands_sent >= 3) < 2.0

    def broken(a):
        raise RuntimeError("write: Broken pipe")

    control.servoStop = broken
    driver.stop()  # must not raise
    assert driver.stop_errors == ["servoStop: RuntimeError: write: Broken pipe"]
    assert [c[1] for c in rtde_control.CALLS][-1] == "stopScript"
