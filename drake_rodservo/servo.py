"""Shape-servo runs: record a target, servo to it through the camera, log, end, measure.

A target is a grip pose (Section IV-D): the robot first drives there open loop, the image
gives s* (and, for evaluation only, the true centerline); then the closed loop starts from
robot.start and uses the image alone. A run ends as

- ``converged``: the RMS pixel distance between B s and B s* stayed below
  controller.tolerance_px for controller.settle_steps steps;
- ``stalled``: over controller.stall_window steps the best error improved by less than
  controller.stall_improvement: the target is probably unreachable (the paper's fault
  case 2 and its stated limitation: the method cannot tell whether a shape is feasible);
- ``diverged``: the error grew to 1.5 times its value at the start of servoing (and by
  10 px): the Jacobian estimate points the wrong way (the paper's fault case 1);
- ``workspace``: the workspace guard clipped a command (controller.stop_on_clip);
- ``lost_rod``: perception failed for 30 consecutive frames;
- ``max_steps``: controller.max_steps servo steps without any of the above.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import Simulator
from threadpoolctl import threadpool_limits

from drake_rodservo.closed_loop import build_closed_loop
from drake_rodservo.control import pixel_error
from drake_rodservo.features import fit
from drake_rodservo.motion import SceneRun
from drake_rodservo.perception import extract_centerline
from drake_rodservo.scenario import Scenario, feature_basis, perception_params
from drake_rodservo.scene import build_scene

LOST_ROD_FRAMES = 30
DIVERGED_PX = 10.0
LOGGED = (
    "features", "error", "dr", "gain", "jacobian", "prediction_error", "saturated", "hold",
    "babbling", "command", "command_clipped", "feature_valid", "true_centerline",
    "centerline", "rho", "gripper_pose",
)  # fmt: skip


@dataclass
class Target:
    grip: np.ndarray  # x, y (m), yaw (rad) of the grip pose that made the shape
    features: np.ndarray  # s*
    centerline: np.ndarray  # (N, 2) pixels
    rho: np.ndarray
    true_centerline: np.ndarray  # (M, 2) world metres, for evaluation only
    image: np.ndarray  # RGB frame


def record_target(s: Scenario, grip=None, speed: float = 0.05, settle: float = 1.0) -> Target:
    """Drive to a grip pose (default: task.target) and record s* from the camera image.

    The tool turns to the target's yaw even when the servo commands only x, y, so a target
    of another yaw is a shape the servo cannot reach (fault case 2). Raises
    UnreachableGripError (from motion.py) for a pose the rod does not allow.
    """
    x, y, yaw_deg = s.task.target if grip is None else grip
    recorder = copy.deepcopy(s)
    recorder.robot.num_commands = 3
    run = SceneRun.start(build_scene(recorder))
    run.move_to([x, y, np.radians(yaw_deg)], speed=speed)
    run.settle(settle)
    image = np.array(run.output("color_image").data)[:, :, :3]
    c = extract_centerline(image, perception_params(s.perception))
    f = fit(c.points, c.rho, feature_basis(s.features))
    true = np.asarray(run.output("true_centerline")).reshape(-1, 2)
    return Target(np.array([x, y, np.radians(yaw_deg)]), f.features, c.points, c.rho, true, image)


@dataclass
class ServoResult:
    end_reason: str
    message: str
    history: dict = field(repr=False)
    metrics: dict = field(default_factory=dict)


def end_check(s: Scenario, errors_px: list[float], servo_steps: int, lost: int, clipped: bool):
    k = s.controller
    if len(errors_px) >= k.settle_steps and max(errors_px[-k.settle_steps :]) < k.tolerance_px:
        return "converged", f"pixel error below {k.tolerance_px} px for {k.settle_steps} steps"
    if errors_px[-1] > max(1.5 * errors_px[0], errors_px[0] + DIVERGED_PX):
        return "diverged", (
            f"the error grew from {errors_px[0]:.1f} px to {errors_px[-1]:.1f} px: the Jacobian "
            "estimate drives the rod the wrong way (was babbling skipped?)"
        )
    if clipped and k.stop_on_clip:
        return "workspace", "the workspace guard clipped a command (rod stretch or clamp)"
    if lost >= LOST_ROD_FRAMES:
        return "lost_rod", f"no rod found in {lost} consecutive frames"
    w = k.stall_window
    if servo_steps >= 2 * w:
        before, recent = min(errors_px[:-w]), min(errors_px[-w:])
        if recent > (1 - k.stall_improvement) * before:
            return "stalled", (
                f"no progress in {w} steps (best {recent:.2f} px vs {before:.2f} px before): "
                "the target is probably unreachable (or the Jacobian estimate is poor); the "
                "method cannot tell feasible shapes"
            )
    if servo_steps >= k.max_steps:
        return "max_steps", f"{k.max_steps} servo steps without converging"
    return None, ""


def run_servo(s: Scenario, target: Target, meshcat=None, on_step=None) -> ServoResult:
    """Servo from robot.start to target.features through the camera; log every step.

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
    ports = {name: loop.diagram.GetOutputPort(name) for name in LOGGED}
    history = {name: [] for name in (*LOGGED, "time", "pixel_error")}
    errors_px, servo_steps, lost = [], 0, 0
    reason, message = None, ""
    wall0 = time.perf_counter()
    step = 0
    while reason is None:
        simulator.AdvanceTo(step * loop.period + loop.pipeline_delay)
        sample = {name: np.array(port.Eval(context), copy=True) for name, port in ports.items()}
        sample["time"] = context.get_time()
        sample["pixel_error"] = pixel_error(basis, sample["features"], target.features)
        for name, value in sample.items():
            history[name].append(value)
        if on_step is not None:
            on_step(step, sample)
        step += 1
        if sample["babbling"][0] > 0.5:
            continue
        servo_steps += 1
        lost = lost + 1 if sample["feature_valid"][0] < 0.5 else 0
        errors_px.append(sample["pixel_error"])
        reason, message = end_check(
            s, errors_px, servo_steps, lost, sample["command_clipped"][0] > 0.5
        )
    wall = time.perf_counter() - wall0
    history = {name: np.array(values) for name, values in history.items()}
    result = ServoResult(reason, message, history)
    result.metrics = run_metrics(s, result, target, wall)
    return result


def estimator_metrics(history: dict, basis) -> tuple[np.ndarray, np.ndarray]:
    """T1 and T2 of eq. (24) per step from a run's log.

    T2_k = ||ds_k - J_k dr_k-1|| with the estimate after step k; T1_k = ||B(rho_k) s^_k - c_k||
    with s^_k = s^_k-1 + J_k dr_k-1 integrated open loop from s^_0 = s_0.
    """
    s, dr, J = history["features"], history["dr"], history["jacobian"]
    p = s.shape[1]
    q = dr.shape[1]
    t1, t2 = np.zeros(len(s)), np.zeros(len(s))
    s_hat = s[0].copy()
    for k in range(1, len(s)):
        Jk = J[k].reshape(p, q)
        predicted = Jk @ dr[k - 1]
        t2[k] = np.linalg.norm(s[k] - s[k - 1] - predicted)
        s_hat = s_hat + predicted
        c_hat = basis.matrix(history["rho"][k]) @ s_hat.reshape(-1, 2)
        t1[k] = np.linalg.norm(c_hat.reshape(-1) - history["centerline"][k])
    return t1, t2


def run_metrics(s: Scenario, result: ServoResult, target: Target, wall: float) -> dict:
    h = result.history
    servo = h["babbling"][:, 0] < 0.5
    err_px = h["pixel_error"][servo]
    unit = s.controller.motion_unit
    dr_m = h["dr"][servo] * unit
    tol = s.controller.tolerance_px
    above = np.nonzero(err_px >= tol)[0]
    settling = None
    if len(err_px) and err_px[-1] < tol:
        settling = int(above[-1] + 1) if len(above) else 0
    t1, t2 = estimator_metrics(h, feature_basis(s.features))
    h["T1"], h["T2"] = t1, t2  # eq. (24) per step, saved with the log
    true_final = h["true_centerline"][-1].reshape(-1, 2)
    sim_time = float(h["time"][-1]) if len(h["time"]) else 0.0
    return {
        "end_reason": result.end_reason,
        "message": result.message,
        "estimator": s.estimator.kind,
        "gain": s.gain.criterion,
        "steps": int(len(h["time"])),
        "babbling_steps": int(np.sum(~servo)),
        "servo_steps": int(np.sum(servo)),
        "final_error_features": float(np.linalg.norm(h["error"][-1])),
        "final_error_px": float(h["pixel_error"][-1]),
        "initial_error_px": float(err_px[0]) if len(err_px) else None,
        "settling_step": settling,
        "max_abs_dr_m": float(np.abs(dr_m).max()) if len(dr_m) else 0.0,
        "smoothness_m": float(np.mean(np.linalg.norm(np.diff(dr_m, axis=0), axis=1)))
        if len(dr_m) > 1
        else 0.0,
        "final_gain": float(h["gain"][-1, 0]),
        "true_shape_error_m": float(
            np.sqrt(np.mean(np.sum((true_final - target.true_centerline) ** 2, axis=1)))
        ),
        "T1_final": float(t1[-1]),
        "T2_mean": float(np.mean(t2[1:])) if len(t2) > 1 else 0.0,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall > 0 else None,
    }
