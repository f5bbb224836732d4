"""A shape-servo run: servo from robot.start to a recorded target through the camera.

A target is a grip pose (Section IV-D, ``run.target``): the robot first drives there open
loop and the image gives s*; then the closed loop (``sim.closed_loop``) starts from
robot.start and uses the image alone. Every frame is logged (``run.history.History``); the
run ends by the rules of ``run.end_rules``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import Simulator
from threadpoolctl import threadpool_limits

from drake_rodservo.config.build import feature_basis
from drake_rodservo.config.scenario import Scenario
from drake_rodservo.run.end_rules import RunEnd
from drake_rodservo.run.history import History
from drake_rodservo.run.metrics import run_metrics
from drake_rodservo.run.target import Target, record_target  # noqa: F401 (re-export)
from drake_rodservo.sim.closed_loop import build_closed_loop
from drake_rodservo.sim.motion import SimulationError, advance_to


@dataclass
class ServoResult:
    end_reason: str
    message: str
    history: History = field(repr=False)
    metrics: dict = field(default_factory=dict)


def run_servo(s: Scenario, target: Target, meshcat=None, on_step=None) -> ServoResult:
    """Servo from robot.start to target.features through the camera; log every frame.

    BLAS runs single-threaded meanwhile: the loop's matrices are tiny, and idle OpenBLAS
    threads spinning on the second core slowed the CPU renderer from 13 to 20 ms a frame
    (closed loop 1.0x instead of 1.5x real time).
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _run_servo(s, target, meshcat, on_step)


def _run_servo(s: Scenario, target: Target, meshcat, on_step) -> ServoResult:
    loop = build_closed_loop(s, meshcat=meshcat)
    basis = feature_basis(s.features)
    context = loop.diagram.CreateDefaultContext()
    loop.scene.set_start_state(context)
    loop.diagram.GetInputPort("target").FixValue(context, target.features)
    simulator = Simulator(loop.diagram, context)
    simulator.Initialize()
    controller_context = loop.controller.GetMyContextFromRoot(context)
    ports = {n: loop.diagram.GetOutputPort(n) for n in
             ("command_clipped", "true_centerline", "gripper_pose")}  # fmt: skip
    rows, rules = [], RunEnd(s.controller)
    reason, message = None, ""
    wall0 = time.perf_counter()
    frame = 0
    try:
        while reason is None:
            reason, message = _frame(loop, simulator, context, controller_context, ports,
                                     target, rows, rules, frame, on_step)  # fmt: skip
            frame += 1
    except KeyboardInterrupt:
        if not rows:
            raise
        reason, message = "interrupted", f"interrupted (Ctrl-C) after {len(rows)} frames"
    except SimulationError as e:
        if not rows:
            raise
        reason, message = "simulation_failed", str(e)
    wall = time.perf_counter() - wall0
    history = History.from_rows(rows)
    metrics = run_metrics(s, history, reason, message, target.true_centerline, wall, basis)
    return ServoResult(reason, message, history, metrics)


def _frame(loop, simulator, context, controller_context, ports, target, rows, rules, frame,
           on_step):  # fmt: skip
    """Advance one camera period, log the frame, apply the end rules."""
    # The controller's update for frame k runs at k T; advancing to (k + 1) T applies
    # its command for one period (an update exactly at (k + 1) T runs on the next call).
    advance_to(simulator, (frame + 1) * loop.period, f"servoing (frame {frame})")
    out, obs = loop.controller.last_step(controller_context)
    row = {
        "time": frame * loop.period,
        "valid": out.valid,
        "visible_fraction": obs.visible_fraction,
        "babbling": out.babbling,
        "features": obs.features if obs.valid else (out.error + target.features),
        "error": out.error,
        "pixel_error": out.pixel_error,
        "recovering": out.recovering,
        "probing": out.probing,
        "holding": rules.holding,
        "dr": out.dr,
        "command": out.command,
        "jacobian": out.jacobian.reshape(-1),
        "gain": out.gain,
        "updated": out.updated,
        "saturated": out.saturated,
        "hold": out.hold,
        "prediction_error": out.prediction_error,
        "posterior_error": out.posterior_error,
        # a frame without a rod repeats the last centerline seen (valid says which)
        "centerline": obs.centerline.reshape(-1)
        if obs.valid or not rows
        else rows[-1]["centerline"],
        "rho": obs.rho if obs.valid or not rows else rows[-1]["rho"],
        "command_clipped": bool(ports["command_clipped"].Eval(context)[0] > 0.5),
        "true_centerline": np.array(ports["true_centerline"].Eval(context)),
        "gripper_pose": np.array(ports["gripper_pose"].Eval(context)),
    }
    rows.append(row)
    if on_step is not None:
        on_step(frame, row)
    if out.babbling:
        return None, ""
    return rules.update(out.pixel_error, out.valid, row["command_clipped"], out.probing)
