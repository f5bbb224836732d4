"""A UR arm as a LeafSystem, on ur_rtde: servoL or speedL streamed by a thread, faults on
a port.

The thread streams, at the robot's rate (hardware.rate_hz), either ``servoL`` to the
latest command it was handed (hardware.mode servoL: the robot's own tracking) or
``speedL`` toward it (speedL: a TCP velocity, ``speed_toward``); it reads the actual TCP
pose, and turns a protective stop, an
emergency stop, a lost connection or a stale command (none for stale_command_s: the
watchdog) into a fault; then it stops streaming. Every command is checked before it is
handed over (core.rig.check_command): a refused one is never sent, and is a fault that
names it. ``stop()`` (idempotent; the runner calls it on every way out: the end, an
exception, a signal, a fault) ends the thread and stops the arm: servoStop (speedStop in
speedL mode), then stopScript.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem
from scipy.spatial.transform import Rotation

from drake_rodservo.core.rig import (
    CommandLimits,
    RigError,
    RigFrames,
    check_command,
    pose_offset,
)
from drake_rodservo.hw.link import reconnected, rtde_links

FAULTS = ("none", "protective_stop", "emergency_stop", "connection_lost", "command_refused",
          "stale_command", "camera_lost", "program_stopped", "data_frozen",
          "command_failed")  # fmt: skip
PLAYING = 2  # RTDE's runtime_state while a program runs


@dataclass(frozen=True)
class URDriverParams:
    frames: RigFrames
    limits: CommandLimits
    num_commands: int  # q
    period: float  # s: the servo's (camera's) period, at which commands are handed over
    rate_hz: float = 125.0
    lookahead_s: float = 0.1
    gain: float = 300.0
    stale_command_s: float = 0.5
    mode: str = "servoL"  # or "speedL"
    speed_gain: float = 5.0  # 1/s (speedL)
    max_speed: float = 0.05  # m/s (speedL)
    max_yaw_rate: float = 1.0  # rad/s (speedL)
    acceleration: float = 0.5  # m/s^2 (speedL's)
    frozen_s: float = 0.1  # s without a new robot timestamp: the data froze (data_frozen)
    watchdog_hz: float = 10.0  # ur_rtde's watchdog: the script stops the arm below this rate
    robot_host: str | None = None  # where set, the RTDE links are watched for a reconnect
    link_check_s: float = 0.2  # s between two looks at the links (psutil: ~5 ms a look)


def speed_toward(p: URDriverParams, pose, target) -> list[float]:
    """speedL's TCP velocity [vx, vy, vz, wx, wy, wz] (base frame) from the actual pose
    toward the target: speed_gain times the error, the linear part at most max_speed, the
    angular at most max_yaw_rate (a proportional law, like servoL's, without lookahead)."""
    v = p.speed_gain * (np.asarray(target[:3], dtype=float) - np.asarray(pose[:3], dtype=float))
    turn = Rotation.from_rotvec(target[3:6]) * Rotation.from_rotvec(pose[3:6]).inv()
    w = p.speed_gain * turn.as_rotvec()
    for part, cap in ((v, p.max_speed), (w, p.max_yaw_rate)):
        norm = float(np.linalg.norm(part))
        if norm > cap:
            part *= cap / norm
    return [*v.tolist(), *w.tolist()]


def approach(control, receive, goal, speed: float, acceleration: float = 0.1) -> dict:
    """Bring the TCP to the base-frame pose `goal` by one straight moveL at `speed` (m/s),
    before any servo (ur_rtde's moveL waits until it arrives); what it moved. RigError
    when the robot refuses it (a stop, the program not running)."""
    miss, turn = pose_offset(receive.getActualTCPPose(), goal)
    distance = float(np.linalg.norm(miss))
    if not control.moveL(list(map(float, goal)), float(speed), float(acceleration)):
        raise RigError(f"the approach to robot.start (moveL {distance * 1e3:.0f} mm at "
                       f"{speed * 1e3:.0f} mm/s) was refused by the robot")  # fmt: skip
    return {"distance_m": distance, "turn_deg": turn, "speed_m_s": float(speed)}


def stop_arm(control, mode: str) -> list[str]:
    """servoStop (speedStop in speedL mode), then stopScript; never raises: a call that
    fails (the link gone) is named in the list returned and the next is still made."""
    errors = []
    first = "speedStop" if mode == "speedL" else "servoStop"
    for name, args in ((first, (2.0,)), ("stopScript", ())):
        try:
            getattr(control, name)(*args)
        except Exception as e:  # noqa: BLE001 (the stop path goes on, and says so)
            errors.append(f"{name}: {type(e).__name__}: {e}")
    return errors


def _timestamp(receive) -> float | None:
    """The robot's own clock (RTDE's timestamp, s), None where the client has none."""
    get = getattr(receive, "getTimestamp", None)
    return None if get is None else float(get())


class _Streamer:
    """The thread that talks to the robot (every ur_rtde call is made from it, but the stop)."""

    def __init__(self, control, receive, p: URDriverParams):
        self.control, self.receive, self.p = control, receive, p
        self.lock = threading.Lock()
        self.target, self.handed = None, 0.0
        self.pose = receive.getActualTCPPose()
        self.stamp = (_timestamp(receive), time.perf_counter())  # robot time, when it moved
        self.pose_at = time.perf_counter()  # when self.pose was read with a fresh stamp
        self.fault, self.fault_message = "none", ""
        self.sent = 0
        self.stop_errors: list[str] = []  # stop calls that failed (the link gone), said
        # ur_rtde's watchdog: the control script stops the arm if this process stalls
        # (kicked every period below)
        self.watchdog = bool(getattr(control, "setWatchdog", None)) and control.setWatchdog(
            p.watchdog_hz)  # fmt: skip
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, name=f"ur_{p.mode}", daemon=True)
        self.thread.start()
        if p.robot_host:  # in a thread of its own: a look costs ~5 ms
            threading.Thread(target=self._watch_links, name="ur_links", daemon=True).start()

    def _watch_links(self) -> None:
        """ur_rtde's control side reconnects by itself (and may re-upload its script,
        which drops the watchdog): a link whose local end changed is a fault."""
        before = rtde_links(self.p.robot_host)
        while not self.done.wait(self.p.link_check_s) and self.fault == "none":
            why = reconnected(before, rtde_links(self.p.robot_host))
            if why is not None:
                return self.set_fault("connection_lost", why)
        return None

    def hand(self, pose) -> None:
        with self.lock:
            self.target, self.handed = list(pose), time.perf_counter()

    def set_fault(self, fault: str, message: str) -> None:
        with self.lock:
            if self.fault == "none":
                self.fault, self.fault_message = fault, message

    def health(self) -> tuple[str, str] | None:
        """The robot's first fault seen on the wire, or None: a dead link either way, data
        that stopped (the robot's timestamp frozen for frozen_s), a protective or emergency
        stop, the control program not running."""
        p, c, r = self.p, self.control, self.receive
        if not r.isConnected():
            return "connection_lost", "the receive link (RTDE, port 30004) is down"
        if not c.isConnected():
            return "connection_lost", "the control link (RTDE, port 30004) is down"
        stamp, now = _timestamp(r), time.perf_counter()
        if stamp is not None and stamp != self.stamp[0]:
            self.stamp = (stamp, now)
        elif stamp is not None and now - self.stamp[1] > p.frozen_s:
            return "data_frozen", (f"the robot's data stopped: its timestamp stood at "
                                   f"{stamp:.3f} s for {now - self.stamp[1]:.2f} s")  # fmt: skip
        if r.isProtectiveStopped():
            return "protective_stop", ("the robot reports a protective stop (clear it on the "
                                       "teach pendant)")  # fmt: skip
        if r.isEmergencyStopped():
            return "emergency_stop", "the robot reports an emergency stop"
        running = getattr(c, "isProgramRunning", None)
        running = True if running is None else running()
        state = getattr(r, "getRuntimeState", None)  # the receive link's own view
        state = None if state is None else state()
        if state not in (None, PLAYING) or (not running and state is None):
            return "program_stopped", (
                "the control script is not running on the robot (a stop on the pendant, "
                f"another program, a script error; runtime state {state})"
            )
        if not running:  # the robot plays, the control link does not see it: ur_rtde is
            return "connection_lost", (  # reconnecting that link behind the driver's back
                "the control link (RTDE, port 30004) lost the robot's program while the "
                "receive link sees it playing: ur_rtde is reconnecting it"
            )
        return None

    def _run(self) -> None:
        p, c, r = self.p, self.control, self.receive
        try:
            while not self.done.is_set():
                t0 = c.initPeriod()
                fault = self.health()
                if fault is not None:
                    return self.set_fault(*fault)
                pose = r.getActualTCPPose()
                with self.lock:
                    self.pose, self.pose_at = pose, self.stamp[1]
                    target, handed, fault = self.target, self.handed, self.fault
                if fault != "none":
                    return None
                if target is not None:
                    if time.perf_counter() - handed > p.stale_command_s:
                        why = f"no new command for {p.stale_command_s} s (the loop stalled)"
                        return self.set_fault("stale_command", why)
                    if not self._send(target):  # the robot refused it: say why, stop
                        refused = ("command_failed", f"{p.mode} returned False (the robot "
                                   "refused the command)")  # fmt: skip
                        return self.set_fault(*(self.health() or refused))
                    self.sent += 1
                if self.watchdog:
                    c.kickWatchdog()
                c.waitPeriod(t0)
        except Exception as e:  # the driver library failed: the connection, for the run
            self.set_fault("connection_lost", f"ur_rtde: {type(e).__name__}: {e}")
        finally:
            if p.mode == "speedL" and self.fault != "none":
                try:  # a velocity persists: stop it now, not at the runner's stop()
                    c.speedStop(2.0)
                except Exception:  # noqa: BLE001 (the connection may be gone; stop() tries again)
                    pass
        return None

    def _send(self, target) -> bool:
        p, c = self.p, self.control
        if p.mode == "speedL":
            with self.lock:
                pose, age = self.pose, time.perf_counter() - self.pose_at
            if age > 2.0 / p.rate_hz:  # no fresh pose this period: a velocity from an old
                return c.speedL([0.0] * 6, p.acceleration, 1.0 / p.rate_hz)  # one runs away
            return c.speedL(speed_toward(p, pose, target), p.acceleration, 1.0 / p.rate_hz)
        return c.servoL(target, 0.0, 0.0, 1.0 / p.rate_hz, p.lookahead_s, p.gain)

    def stop_arm(self) -> None:
        """stop_arm(control, mode), its failures kept in ``stop_errors``. The links are
        not closed here: ur_rtde 1.6.5's ``disconnect()`` crashed the process (SIGSEGV) in
        2 of 6 runs while its control link was reconnecting; its own teardown closes them."""
        self.stop_errors += stop_arm(self.control, self.p.mode)


class URDriver(LeafSystem):
    """Commands r_k -> the arm; its measured pose and faults.

    .. pydrake_system::

        name: ur_driver
        input_ports:
        - command
        output_ports:
        - gripper_pose
        - command_clipped
        - status

    ``command`` (q: x, y[, yaw], world) is read at each period T by a periodic publish
    event, checked and handed to the streaming thread; ``gripper_pose`` (x, y, yaw) is the
    measured TCP pose in the world; ``command_clipped`` 1 once a command was refused (the
    supervisor's workspace rule ends the run); ``status`` the fault's index in FAULTS.
    """

    def __init__(self, control, receive, params: URDriverParams):
        super().__init__()
        self.set_name("ur_driver")
        self.params = params
        self._streamer = _Streamer(control, receive, params)
        self._previous = None
        self._stopped = False
        q = params.num_commands
        self.command_port = self.DeclareVectorInputPort("command", BasicVector(np.zeros(q)))
        self.DeclareVectorOutputPort("gripper_pose", 3, self._calc_pose)
        self.DeclareVectorOutputPort("command_clipped", 1, self._calc_refused)
        self.DeclareVectorOutputPort("status", 1, self._calc_status)
        self.DeclarePeriodicPublishEvent(params.period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)  # the same, on request (tests)

    # -- the seam's state, read by the runner -------------------------------------------
    @property
    def fault(self) -> str:
        return self._streamer.fault

    @property
    def fault_message(self) -> str:
        return self._streamer.fault_message

    @property
    def commands_sent(self) -> int:
        return self._streamer.sent

    @property
    def stop_errors(self) -> list[str]:
        """Stop calls that failed on the way out (the link gone), each named."""
        return list(self._streamer.stop_errors)

    def measured_pose(self) -> np.ndarray:
        return self.params.frames.to_world(self.measured_base_pose())

    def measured_base_pose(self) -> np.ndarray:
        """The TCP pose [x, y, z, rx, ry, rz] in the robot's base frame, as read."""
        with self._streamer.lock:
            return np.array(self._streamer.pose, dtype=float)

    def stop(self) -> None:
        """End the streaming and stop the arm (servoStop or speedStop, then stopScript);
        idempotent."""
        if self._stopped:
            return
        self._stopped = True
        s = self._streamer
        s.done.set()
        s.thread.join(timeout=2.0)
        s.stop_arm()

    # -- the system ---------------------------------------------------------------------
    def _publish(self, context):
        if self._stopped or self.fault != "none":
            return EventStatus.DidNothing()
        r = np.array(self.command_port.Eval(context), dtype=float)
        why = check_command(self.params.limits, self._previous, r)
        if why is not None:
            self._streamer.set_fault("command_refused", f"{why}: not sent")
            return EventStatus.Succeeded()
        self._previous = r
        self._streamer.hand(self.params.frames.to_base(r))
        return EventStatus.Succeeded()

    def _calc_pose(self, context, output):
        output.SetFromVector(self.measured_pose())

    def _calc_refused(self, context, output):
        output.SetFromVector([1.0 if self.fault == "command_refused" else 0.0])

    def _calc_status(self, context, output):
        output.SetFromVector([float(FAULTS.index(self.fault))])
