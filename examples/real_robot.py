"""The servo on a real UR5 and camera: the hardware station and the same Diagram.

No loop of its own: ``run.station.make_station(s, hardware=...)`` puts the arm (ur_rtde)
and the camera (OpenCV) behind the simulated station's port names, ``run.hardware.run_hardware``
wires the five servo systems to it (``servo.loop.build_closed_loop(s, station, systems)``)
and runs Drake's Simulator at real time; the arm is stopped on every way out. What
``rodservo run SCENARIO --hardware`` does, without its checks and outputs: read
docs/HARDWARE.md before a first run.

    pip install -e ".[hardware]"
    python examples/real_robot.py my_rig.yaml   # hardware: {robot_host: ..., camera: ...}

Without a robot: ``PYTHONPATH=tests/fake_rtde`` stands in for ur_rtde (a video as the
camera: ``hardware.camera: recorded.mkv``), as the tests do.
"""

from __future__ import annotations

import sys
from pathlib import Path

import rtde_control
import rtde_receive

from drake_rodservo.config.build import load_scenario
from drake_rodservo.run.hardware import run_hardware
from drake_rodservo.run.station import make_station
from drake_rodservo.run.target import target_from_image


def main(path: str) -> int:
    s = load_scenario(path)
    target = target_from_image(s, Path(s.task.target_image))  # a photograph of the goal
    h = s.hardware
    control = rtde_control.RTDEControlInterface(h.robot_host, h.rate_hz)
    receive = rtde_receive.RTDEReceiveInterface(h.robot_host)
    station = make_station(s, hardware=(control, receive))
    result = run_hardware(s, target, station)  # stops the arm however it ends
    print(f"{result.end_reason}: {result.message}")
    print(f"final error {result.metrics['final_error_px']:.2f} px after "
          f"{result.metrics['servo_steps']} servo steps")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
