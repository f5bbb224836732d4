"""A fake of ur_rtde's ``rtde_control`` for tests: the real names and signatures, no robot.

Every call is appended to ``CALLS`` as (time, name, args) and, when the environment names
a file in FAKE_RTDE_LOG, written there as a JSON line (for a test that runs the command
line in another process). The arm is a point that follows the servoL target with a
first-order lag (the real control script's lookahead), in the robot's base frame; the
shared state lives in rtde_receive's ARM.
"""

from __future__ import annotations

import json
import os
import threading
import time

CALLS: list = []
_LOCK = threading.Lock()


def _log(name: str, *args) -> None:
    entry = (time.time(), name, [list(a) if isinstance(a, (list, tuple)) else a for a in args])
    with _LOCK:
        CALLS.append(entry)
        path = os.environ.get("FAKE_RTDE_LOG")
        if path:
            with open(path, "a") as f:
                f.write(json.dumps(entry) + "\n")


class RTDEControlInterface:
    """rtde_control.RTDEControlInterface(hostname, frequency=-1.0, flags=..., ur_cap_port=
    50002, rt_priority=..., gui_priority=...)."""

    FLAG_UPLOAD_SCRIPT = 1  # the real values (ur_rtde 1.6.5, read on the wire)
    FLAG_USE_EXT_UR_CAP = 2
    FLAG_VERBOSE = 4

    def __init__(self, hostname: str, frequency: float = -1.0, flags: int = 1,
                 ur_cap_port: int = 50002, rt_priority: int = 0,
                 gui_priority: int = 0):  # fmt: skip
        from rtde_receive import ARM

        if os.environ.get("FAKE_RTDE_REFUSE"):
            raise RuntimeError(f"ur_rtde: could not connect to the robot at {hostname}")
        self.hostname, self.frequency, self._arm = hostname, frequency, ARM
        self._connected, self._running = True, True
        _log("RTDEControlInterface", hostname, frequency)

    def servoL(self, pose, speed, acceleration, time_, lookahead_time, gain) -> bool:  # noqa: N803
        _log("servoL", list(pose), speed, acceleration, time_, lookahead_time, gain)
        self._arm.command(list(pose), lookahead_time)
        return self._connected and not self._arm.protective_stop

    def speedL(self, xd, acceleration=0.25, time_=0.0) -> bool:
        _log("speedL", list(xd), acceleration, time_)
        self._arm.speed(list(xd))
        return self._connected and not self._arm.protective_stop

    def servoStop(self, a: float = 10.0) -> bool:
        _log("servoStop", a)
        self._arm.stop()
        return True

    def speedStop(self, a: float = 10.0) -> bool:
        _log("speedStop", a)
        self._arm.stop()
        return True

    def stopScript(self) -> None:
        _log("stopScript")
        self._running = False

    def isProgramRunning(self) -> bool:
        return self._running

    def initPeriod(self):
        """As ur_rtde's: a datetime.timedelta (steady clock), for waitPeriod."""
        import datetime

        return datetime.timedelta(seconds=time.monotonic())

    def waitPeriod(self, t_cycle_start) -> None:
        period = 1.0 / (self.frequency if self.frequency > 0 else 125.0)
        delay = period - (time.monotonic() - t_cycle_start.total_seconds())
        if delay > 0:
            time.sleep(delay)

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        _log("setWatchdog", min_frequency)
        return True

    def kickWatchdog(self) -> bool:
        return True

    def isConnected(self) -> bool:
        return self._connected

    def disconnect(self) -> None:
        _log("disconnect")
        self._connected = False
