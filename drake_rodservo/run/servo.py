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
import yaml
from pydrake.systems.analysis import Simulator
from threadpoolctl import threadpool_limits

from drake_rodservo.config.build import feature_basis, servo_params
from drake_rodservo.config.scenario import Scenario, dump_scenario
from drake_rodservo.core.servo import initial_state, step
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


def _run_servo(s: Scenario, target: Target, meshcat, on_step, share=None) -> ServoResult:
    """One run; with `share` (a _Shared), keep the state at the end of babbling in it."""
    loop = build_closed_loop(s, meshcat=meshcat)
    context = loop.diagram.CreateDefaultContext()
    loop.scene.set_start_state(context)
    loop.diagram.GetInputPort("target").FixValue(context, target.features)
    return _finish(s, target, loop, context, [], 0, on_step, share)


def _finish(s, target, loop, context, rows, frame, on_step, share=None) -> ServoResult:
    """Run frames from `frame` on (rows: those logged before) to an end rule; metrics."""
    simulator = Simulator(loop.diagram, context)
    simulator.Initialize()
    controller_context = loop.controller.GetMyContextFromRoot(context)
    ports = {n: loop.diagram.GetOutputPort(n) for n in
             ("command_clipped", "true_centerline", "gripper_pose")}  # fmt: skip
    rules = RunEnd(s.controller)
    reason, message = None, ""
    wall0 = time.perf_counter()
    try:
        while reason is None:
            reason, message = _frame(loop, simulator, context, controller_context, ports,
                                     target, rows, rules, frame, on_step)  # fmt: skip
            frame += 1
            if share is not None and frame == share.frames:
                share.keep(loop, context, rows, loop.controller.last_step(controller_context)[1])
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
    basis = feature_basis(s.features)
    metrics = run_metrics(s, history, reason, message, target.true_centerline, wall, basis)
    return ServoResult(reason, message, history, metrics)


def run_servos(scenarios: list[Scenario], target: Target, shared: list | None = None
               ) -> list[ServoResult]:  # fmt: skip
    """run_servo for each scenario (all from the same start to the same target), the
    babbling of Remark 2 simulated once: its motions are scripted, so scenarios that differ
    only in what babbling does not use (estimator, gain criterion, lambda0) see the same
    frames. Each later scenario's controller replays the first's babbling observations
    (core.servo.step) and its run goes on from the first's time and state at the end of
    babbling, in the first's diagram with its own servo parameters
    (``ServoController.set_params``); its results are those of its own run_servo
    (tested). A scenario that differs otherwise, a babbling frame with part of the rod
    hidden (the prior would differ) or a replayed motion that differs runs on its own.
    `shared` (if given) collects the scenarios that shared. Wall times (real_time_factor)
    of the later runs leave out the shared babbling."""
    with threadpool_limits(limits=1, user_api="blas"):
        first = scenarios[0]
        share = _Shared(len(servo_params(first).babbling))
        results = [_run_servo(first, target, None, None, share if share.frames else None)]
        for s in scenarios[1:]:
            alike = share.context is not None and _babbles_alike(first, s)
            results.append(share.resume(s, target) if alike else None)
            if results[-1] is None:
                results[-1] = _run_servo(s, target, None, None)
            elif shared is not None:
                shared.append(s)
        return results


SHARED_SECTIONS = ("estimator", "gain")  # what babbling does not use (and the task's name)


def _babbles_alike(a: Scenario, b: Scenario) -> bool:
    def rest(s):
        data = yaml.safe_load(dump_scenario(s))
        data.get("task", {}).pop("name", None)
        return {k: v for k, v in data.items() if k not in SHARED_SECTIONS}

    return rest(a) == rest(b)


class _Shared:
    """The first run's loop and Context at the end of babbling, and its rows until then."""

    def __init__(self, frames: int):
        self.frames, self.loop, self.context, self.rows = frames, None, None, None
        self.observation = None

    def keep(self, loop, context, rows, observation) -> None:
        if all(r["visible_fraction"] >= 1.0 or not r["valid"] for r in rows):
            self.loop, self.context = loop, context.Clone()
            self.rows, self.observation = [dict(r) for r in rows], observation

    def resume(self, s: Scenario, target: Target) -> ServoResult | None:
        """s's run from the end of the shared babbling, or None if its replay differs."""
        params = servo_params(s)
        state, rows, out = initial_state(params), [], None
        for row in self.rows:
            s_k = row["features"] if row["valid"] else None
            state, out = step(params, state, s_k, target.features, row["visible_fraction"])
            if not (out.babbling and np.array_equal(out.dr, row["dr"])):
                return None
            rows.append({**row, **_step_fields(out)})
        # A new Context with the kept time and state, not a clone of the kept Context: that
        # would clone the used render engine in SceneGraph's parameters too, whose images
        # then differ now and then (measured: a gain run went another way from frame 112 on).
        loop, context = self.loop, self.loop.diagram.CreateDefaultContext()
        context.SetTime(self.context.get_time())
        state_from, to = self.context.get_state(), context.get_mutable_state()
        to.get_mutable_discrete_state().SetFrom(state_from.get_discrete_state())
        to.get_mutable_abstract_state().SetFrom(state_from.get_abstract_state())
        to.get_mutable_continuous_state().SetFrom(state_from.get_continuous_state())
        loop.diagram.GetInputPort("target").FixValue(context, target.features)
        controller_context = loop.controller.GetMyMutableContextFromRoot(context)
        loop.controller.set_params(controller_context, params)
        controller_context.get_mutable_abstract_state(0).set_value(state)
        controller_context.get_mutable_abstract_state(1).set_value((out, self.observation))
        return _finish(s, target, loop, context, rows, self.frames, None)


def _frame(loop, simulator, context, controller_context, ports, target, rows, rules, frame,
           on_step):  # fmt: skip
    """Advance one camera period, log the frame, apply the end rules."""
    # The controller's update for frame k runs at k T; advancing to (k + 1) T applies
    # its command for one period (an update exactly at (k + 1) T runs on the next call).
    advance_to(simulator, (frame + 1) * loop.period, f"servoing (frame {frame})")
    out, obs = loop.controller.last_step(controller_context)
    row = {
        "time": frame * loop.period,
        "visible_fraction": obs.visible_fraction,
        "features": obs.features if obs.valid else (out.error + target.features),
        **_step_fields(out),
        "holding": rules.holding,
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


def _step_fields(out) -> dict:
    """The fields of a frame's row that come from the servo step's StepOut."""
    return {
        "valid": out.valid,
        "babbling": out.babbling,
        "error": out.error,
        "pixel_error": out.pixel_error,
        "recovering": out.recovering,
        "probing": out.probing,
        "dr": out.dr,
        "command": out.command,
        "jacobian": out.jacobian.reshape(-1),
        "gain": out.gain,
        "updated": out.updated,
        "saturated": out.saturated,
        "hold": out.hold,
        "prediction_error": out.prediction_error,
        "posterior_error": out.posterior_error,
    }
