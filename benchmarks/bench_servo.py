"""Servo-loop speed: one UKF update (p = 18, q = 2), and the closed loop in real time.

Goals (issue 4): UKF update < 100 us median; closed loop with the camera at 640x480 and
30 Hz at least 1.5x real time. Run: .venv/bin/python benchmarks/bench_servo.py
"""

from __future__ import annotations

import dataclasses
import os
import timeit

import numpy as np

from drake_rodservo.config.build import estimator_of, load_scenario
from drake_rodservo.run.servo import run_servo
from drake_rodservo.run.target import record_target
from drake_rodservo.run.threads import single_threaded


def update_time(est) -> float:
    """Median time of one update, with single-threaded BLAS as in the servo loop."""
    with single_threaded():
        return _update_time(est)


def _update_time(est) -> float:
    rng = np.random.default_rng(0)
    state = est.initial_state(rng.normal(size=(est.p, est.q)))
    ds, dr = rng.normal(size=est.p), np.array([0.3, -0.2])
    timeit.repeat(lambda: est.update(state, ds, dr), number=500, repeat=3)  # warm up
    runs = timeit.repeat(lambda: est.update(state, ds, dr), number=500, repeat=15)
    return float(np.median(runs) / 500)


def step_time(law: str, q: int) -> float:
    """Median time of one core.servo.step after babbling (law qp or clip), at a state
    where the error pulls the grip point against the bound."""
    from drake_rodservo.config.build import servo_params
    from drake_rodservo.core import servo, supervisor

    s = load_scenario()
    s.controller.law, s.robot.num_commands = law, q
    params = servo_params(s)
    rng = np.random.default_rng(1)
    A = rng.normal(0, 2, (params.p, q))
    state = servo.initial_state(params)
    layout = supervisor.SupervisorLayout(params.p, params.q)
    state = dataclasses.replace(  # babbling done
        state,
        supervisor=layout.set(state.supervisor.copy(), kind=supervisor.NO_SCRIPT),
        estimator=params.estimator.initial_state(A),
    )
    s_k, target = rng.normal(200, 30, params.p), rng.normal(200, 30, params.p)
    state, _ = servo.step(params, state, s_k, target)  # now s_prev is set
    with single_threaded():
        runs = timeit.repeat(lambda: servo.step(params, state, s_k, target), number=200, repeat=7)
    return float(np.median(runs) / 200)


def closed_loop_rtf(renderer: str, rod_only: bool = False, crop: bool = True) -> tuple[float, str]:
    """Real-time factor of the default run; rod_only: without the arm drawn (the
    reproduction's view, where the table is the clear colour and the render is cropped
    unless crop is False)."""
    s = load_scenario()
    s.camera.renderer = renderer
    s.camera.render_robot = not rod_only
    s.camera.crop_render = crop
    target = record_target(s)
    result = run_servo(s, target)
    return result.metrics["real_time_factor"], result.end_reason


def main() -> None:
    print("servo loop (goals: UKF update < 100 us; closed loop 640x480 @ 30 Hz >= 1.5x)")
    for kind in ("ukf", "lkf", "rls"):
        s = load_scenario()
        s.estimator.kind = kind
        est = estimator_of(s)
        print(f"  {kind.upper():4s} update p={est.p} q={est.q} : {update_time(est) * 1e6:7.1f} us")
    for law, q in (("clip", 2), ("qp", 2), ("qp", 3)):
        print(f"  one servo step, law {law}, q = {q}   : {step_time(law, q) * 1e6:7.1f} us")
    rtf, reason = closed_loop_rtf("vtk")
    print(f"  closed loop, vtk 640x480 @ 30 Hz: {rtf:5.2f} x real time ({reason})")
    for crop in (False, True):
        rtf, reason = closed_loop_rtf("vtk", rod_only=True, crop=crop)
        label = "cropped render" if crop else "full render   "
        print(f"  closed loop, rod only, {label}: {rtf:5.2f} x real time ({reason})")
    if os.environ.get("DISPLAY"):
        rtf, reason = closed_loop_rtf("gl")
        print(f"  closed loop, gl  640x480 @ 30 Hz: {rtf:5.2f} x real time ({reason})")
    else:
        print("  closed loop, gl: skipped (no DISPLAY; run under Xvfb to measure it)")


if __name__ == "__main__":
    main()
