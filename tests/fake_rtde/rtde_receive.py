"""A fake of ur_rtde's ``rtde_receive`` (see rtde_control): the arm's state, shared.

FAKE_RTDE_PROTECTIVE_STOP_AFTER=N in the environment: a protective stop after N servoL
commands (the arm stops; isProtectiveStopped() turns true, getSafetyMode() 3).
"""

from __future__ import annotations

import os
import threading
import time


class _Arm:
    def __init__(self):
        self.lock = threading.Lock()
        self.pose = None  # [x, y, z, rx, ry, rz] in the base frame, set by the first command
        self.target = None
        self.tau = 0.1
        self.last = time.perf_counter()
        self.commands = 0
        self.protective_stop = False
        self.emergency_stop = False
        self.velocity = None  # speedL's [vx, vy, vz, wx, wy, wz], base frame
        self.stop_after = int(os.environ.get("FAKE_RTDE_PROTECTIVE_STOP_AFTER", "0") or 0)

    def _advance(self):
        now = time.perf_counter()
        halted = self.protective_stop or self.emergency_stop
        if self.pose is not None and self.velocity is not None and not halted:
            dt = now - self.last  # speedL: the linear part only (a planar tool)
            self.pose = [p + dt * v for p, v in zip(self.pose[:3], self.velocity[:3],
                                                    strict=True)] + self.pose[3:]  # fmt: skip
        elif self.pose is not None and self.target is not None and not halted:
            a = min(1.0, (now - self.last) / max(self.tau, 1e-3))
            self.pose = [p + a * (t - p) for p, t in zip(self.pose, self.target, strict=True)]
        self.last = now

    def command(self, pose, lookahead):
        with self.lock:
            self._advance()
            if self.protective_stop:
                return
            self.target, self.tau = list(pose), lookahead
            if self.pose is None:
                self.pose = list(pose)
            self.commands += 1
            if self.stop_after and self.commands >= self.stop_after:
                self.protective_stop = True

    def speed(self, xd):
        with self.lock:
            self._advance()
            if not (self.protective_stop or self.emergency_stop):
                self.velocity = list(xd)
                self.commands += 1

    def stop(self):
        with self.lock:
            self._advance()
            self.target, self.velocity = self.pose, None

    def read(self):
        with self.lock:
            self._advance()
            return None if self.pose is None else list(self.pose)


ARM = _Arm()


class RTDEReceiveInterface:
    """rtde_receive.RTDEReceiveInterface(hostname, frequency=-1.0, variables=[], verbose=
    False, use_upper_range_registers=False, rt_priority=0)."""

    def __init__(self, hostname: str, frequency: float = -1.0, variables=None,
                 verbose: bool = False, use_upper_range_registers: bool = False,
                 rt_priority: int = 0):  # fmt: skip
        self.hostname = hostname
        start = os.environ.get("FAKE_RTDE_START", "0,0,0,0,0,0")
        self.initial_pose = [float(v) for v in start.split(",")]
        with ARM.lock:
            if ARM.pose is None:
                ARM.pose = list(self.initial_pose)

    def getActualTCPPose(self):
        return ARM.read()

    def isProtectiveStopped(self) -> bool:
        return ARM.protective_stop

    def isEmergencyStopped(self) -> bool:
        return ARM.emergency_stop

    def getSafetyMode(self) -> int:
        return 3 if ARM.protective_stop else 1  # 1 NORMAL, 3 PROTECTIVE_STOP

    def isConnected(self) -> bool:
        return True

    def getTimestamp(self) -> float:
        """The robot's clock (s): it advances as a live robot's does."""
        return time.monotonic()

    def disconnect(self) -> None:
        pass
