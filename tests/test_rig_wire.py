"""The rig's driver with the real ur_rtde client on the wire, against a UR controller
emulator (tests/ur_emulator.py) in a process of its own on a loopback address of its own:
each fault a named end within 0.1 s with nothing sent after, the stop sequence made, the
start refused away from robot.start, ur_rtde's watchdog, and no robot said clearly."""

import math
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from drake_rodservo.core.rig import RigError

pytest.importorskip("rtde_control", reason="ur-rtde's wheels: Linux x86_64 only")

import rtde_control  # noqa: E402
import rtde_receive  # noqa: E402
from ur_emulator import EmulatorProcess  # noqa: E402

START_POSE = [0.5, 0.06, 0.2, math.pi, 0.0, 0.0]  # robot.start's TCP, base frame
_count = [0]


def _host() -> str:
    _count[0] += 1
    return f"127.0.45.{_count[0]}"


@pytest.fixture
def wire(scenario):
    """(emulator, driver, context, scenario) on a fresh address; the driver stopped and the
    emulator closed after the test."""
    from drake_rodservo.hw.station import driver_params
    from drake_rodservo.hw.ur_driver import URDriver

    made = []

    def make(mode="servoL", start_pose=START_POSE, **settings):
        host = _host()
        emulator = EmulatorProcess(host, start_pose=start_pose, **settings)
        scenario.hardware.mode = mode
        scenario.hardware.robot_host = host
        control = rtde_control.RTDEControlInterface(host, 125.0)
        receive = rtde_receive.RTDEReceiveInterface(host)
        driver = URDriver(control, receive, driver_params(scenario))
        made.append((emulator, driver))
        return emulator, driver, driver.CreateDefaultContext()

    yield make
    for emulator, driver in made:
        driver.stop()
        emulator.close()


def _stream(driver, context, r, until, timeout=3.0) -> float:
    """Hand the command r every 10 ms until `until()` or the timeout; the seconds taken."""
    t0 = time.monotonic()
    while not until() and time.monotonic() - t0 < timeout:
        driver.command_port.FixValue(context, r)
        driver.ForcedPublish(context)
        time.sleep(0.01)
    return time.monotonic() - t0


def _named(emulator) -> list:
    names = {24: "servoL", 10: "speedL", 16: "servoStop", 15: "speedStop", 255: "stopScript",
             35: "setWatchdog"}  # fmt: skip
    state = emulator.state()
    return [(state["t0"] + t, names.get(c, str(c)), v) for t, c, v in state["commands"]]


@pytest.mark.parametrize(
    ("fault", "reason", "words"),
    [("drop_receive", "connection_lost", "receive link"),
     ("protective_stop", "protective_stop", "protective stop"),
     ("stop_program", "program_stopped", "not running"),
     ("freeze", "data_frozen", "timestamp stood")],
)  # fmt: skip
def test_each_fault_on_the_wire_ends_the_stream_by_name_within_a_tenth_of_a_second(
    wire, fault, reason, words
):
    emulator, driver, context = wire()
    _stream(driver, context, [0.5005, 0.06], lambda: driver.commands_sent >= 20)
    assert driver.fault == "none" and driver.commands_sent >= 20
    t_fault = time.monotonic()
    emulator.call(fault)
    took = _stream(driver, context, [0.5005, 0.06], lambda: driver.fault != "none")
    assert driver.fault == reason and words in driver.fault_message
    assert took < 0.1 + (driver.params.frozen_s if reason == "data_frozen" else 0.0)
    sent = [t for t, name, _ in _named(emulator) if name == "servoL"]
    assert len(sent) == driver.commands_sent  # every command counted reached the robot
    detected = t_fault + took
    assert not [t for t in sent if t > detected + 0.01]  # nothing after the fault was seen
    driver.stop()  # never raises, whatever the link
    names = [name for _, name, _ in _named(emulator)]
    if reason in ("connection_lost", "data_frozen"):  # the control link still works
        assert names[-2:] == ["servoStop", "stopScript"]
    assert all("Error" not in e for e in driver.stop_errors), driver.stop_errors


@pytest.mark.parametrize("trial", range(3))
def test_a_control_link_that_ur_rtde_reconnects_by_itself_is_a_fault(wire, trial):
    """ur_rtde's control side reconnects on its own after its link drops (isConnected false
    for a few ms at most, every call answered True); measured: 6 of 10 such drops went
    unseen by the driver without the links' watch. With it, a named end within the
    watch's period, nothing sent after."""
    emulator, driver, context = wire()
    _stream(driver, context, [0.5005, 0.06], lambda: driver.commands_sent >= 20)
    t_fault = time.monotonic()
    emulator.call("drop_control")
    took = _stream(driver, context, [0.5005, 0.06], lambda: driver.fault != "none")
    assert driver.fault == "connection_lost", driver.fault_message
    assert "control link" in driver.fault_message or "behind the driver's back" in (
        driver.fault_message)  # fmt: skip
    assert took < driver.params.link_check_s + 0.1
    sent = [t for t, name, _ in _named(emulator) if name == "servoL"]
    assert not [t for t in sent if t > t_fault + took + 0.01]
    driver.stop()
    assert all("Error" not in e for e in driver.stop_errors), driver.stop_errors


def test_speedl_never_moves_from_a_pose_older_than_a_period(wire):
    emulator, driver, context = wire(mode="speedL")
    _stream(driver, context, [0.53, 0.06], lambda: driver.commands_sent >= 20)
    t_freeze = time.monotonic()
    emulator.call("freeze")
    _stream(driver, context, [0.53, 0.06], lambda: driver.fault != "none")
    assert driver.fault == "data_frozen"
    period = 1.0 / driver.params.rate_hz
    late = [v[:6] for t, name, v in _named(emulator) if name == "speedL"
            and t > t_freeze + 3 * period]  # fmt: skip
    assert all(np.allclose(v, 0.0) for v in late), late  # zero velocity, or none at all
    moving = [v for t, name, v in _named(emulator) if name == "speedL" and t <= t_freeze]
    assert any(abs(v[0]) > 1e-4 for v in moving)  # it did move toward the command before


def test_urrtdes_watchdog_stops_the_arm_when_the_client_dies(tmp_path):
    """The driver sets ur_rtde's watchdog and kicks it each period: a client killed mid-run
    (no stop path at all) leaves the robot's script to stop the arm by itself."""
    host = _host()
    emulator = EmulatorProcess(host, start_pose=START_POSE)
    script = tmp_path / "client.py"
    script.write_text(
        "import sys, time\n"
        "import rtde_control, rtde_receive\n"
        "from drake_rodservo.config.build import load_scenario\n"
        "from drake_rodservo.hw.station import driver_params\n"
        "from drake_rodservo.hw.ur_driver import URDriver\n"
        f"c = rtde_control.RTDEControlInterface({host!r}, 125.0)\n"
        f"r = rtde_receive.RTDEReceiveInterface({host!r})\n"
        "d = URDriver(c, r, driver_params(load_scenario()))\n"
        "x = d.CreateDefaultContext()\n"
        "print('streaming', flush=True)\n"
        "while True:\n"
        "    d.command_port.FixValue(x, [0.5005, 0.06]); d.ForcedPublish(x); time.sleep(0.01)\n"
    )
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "streaming"
        time.sleep(0.3)
        state = emulator.state()
        assert state["watchdog_s"] == pytest.approx(0.1) and state["runtime_state"] == 2
        proc.kill()
        t_kill = time.monotonic()
        deadline = t_kill + 2.0
        while emulator.state()["runtime_state"] == 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        state = emulator.state()
        assert state["runtime_state"] == 1  # the script stopped the arm
        assert state["t0"] + state["watchdog_fired"] - t_kill < 0.1 + 0.05
    finally:
        proc.kill()
        emulator.close()


def test_an_arm_away_from_the_start_in_height_or_turn_is_refused_before_any_motion(wire):
    from drake_rodservo.config.build import load_scenario
    from drake_rodservo.run.hardware import check_start

    high = [0.5, 0.06, 0.35, math.pi, 0.0, 0.0]  # 150 mm above the start
    emulator, driver, _ = wire(start_pose=high)

    class Station:
        pass

    station = Station()
    station.driver = driver
    with pytest.raises(RigError, match=r"150.0 mm from robot.start.*dz \[0.0, 0.0, 150.0\]"):
        check_start(load_scenario(), station)
    assert all(name == "setWatchdog" for _, name, _ in _named(emulator))  # no motion


def test_no_robot_at_the_address_is_said_in_one_sentence_at_once():
    from drake_rodservo.hw.link import check_robot

    t0 = time.monotonic()
    with pytest.raises(RigError, match="refused the connection: is the robot on"):
        check_robot(_host(), timeout_s=1.0)  # nothing listens there
    assert time.monotonic() - t0 < 0.5
    # a peer that accepts and never answers
    host = _host()
    silent = socket.create_server((host, 29999))
    silent_rtde = socket.create_server((host, 30004))
    accepted = []
    threading.Thread(target=lambda: accepted.append(silent.accept()), daemon=True).start()
    try:
        t0 = time.monotonic()
        with pytest.raises(RigError, match="sent no greeting within 0.5 s"):
            check_robot(host, timeout_s=0.5)
        assert time.monotonic() - t0 < 1.5
    finally:
        silent.close()
        silent_rtde.close()


def _unshare_works() -> bool:
    try:
        return subprocess.run(["unshare", "-rn", "true"], capture_output=True).returncode == 0
    except OSError:
        return False


@pytest.mark.skipif(not _unshare_works(), reason="no user network namespaces here")
def test_no_route_and_a_silently_dropped_syn_are_said_within_the_timeout():
    """In a network namespace of the test's own (unshare -rn: only loopback): a network
    with no route, a route marked unreachable, and a route into loopback where the SYN
    to an address that is not local is dropped without an answer (ur_rtde alone waited
    135 s on that). No address outside the namespace is ever tried."""
    code = (
        "import time\n"
        "from drake_rodservo.core.rig import RigError\n"
        "from drake_rodservo.hw.link import check_robot\n"
        "for host in ('10.7.0.1', '10.8.0.1', '10.9.0.1'):\n"
        "    t0 = time.monotonic()\n"
        "    try:\n"
        "        check_robot(host, timeout_s=1.0)\n"
        "    except RigError as e:\n"
        "        print(f'{time.monotonic() - t0:.2f}', e)\n"
    )
    setup = ("ip link set lo up && ip route add unreachable 10.8.0.0/24 && "
             "ip route add 10.9.0.0/24 dev lo && exec \"$0\" -c \"$1\"")  # fmt: skip
    done = subprocess.run(["unshare", "-rn", "sh", "-c", setup, sys.executable, code],
                          capture_output=True, text=True, timeout=30)  # fmt: skip
    lines = done.stdout.splitlines()
    assert len(lines) == 3, done.stdout + done.stderr
    (t_net, net), (t_route, route), (t_syn, syn) = (line.split(" ", 1) for line in lines)
    assert "10.7.0.1: cannot reach it (Network is unreachable)" in net and float(t_net) < 0.5
    assert "10.8.0.1: cannot reach it (No route to host)" in route and float(t_route) < 0.5
    assert "10.9.0.1: no answer from port 29999 within 1 s" in syn
    assert 0.9 < float(t_syn) < 1.5


def test_remote_control_off_is_a_rig_error_that_names_the_robot():
    """ur_rtde refuses a robot in local control (PolyScope 5.6+, an address not
    127.0.0.1) with a RuntimeError; the command line's connect turns it into a RigError
    (exit 2 and the sentence, as every bad input)."""
    from drake_rodservo.app.commands.servo import _connect

    host = _host()
    emulator = EmulatorProcess(host, start_pose=START_POSE)
    emulator.call("set remote_control false")
    try:
        with pytest.raises(RigError, match=f"robot_host {host}: .*enable remote control"):
            _connect(rtde_control.RTDEControlInterface, host, 125.0)
    finally:
        emulator.close()
