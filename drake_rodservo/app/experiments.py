"""The experiments of Section IV, each a function that writes its figures and a table.

- ``feature_comparison`` (IV-B): reconstruction error and fit time of every basis and
  order over centerlines observed while the robot deforms the rod;
- ``jacobian_circle`` (IV-C): T1 and T2 (eq. 24) of UKF, LKF and RLS along a circle;
- ``servo_tasks`` (IV-D): six shape-servo tasks with each estimator, fixed lambda = 2.8;
- ``fault_cases`` (IV-D): no babbling with a wrong J0; an infeasible target;
- ``gain_comparison`` (IV-E): FIX, ISE, IAE and three JEU weightings with the LKF.

The scripts in examples/ call these with their defaults; every number in a table is
measured by the run that writes it.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drake_rodservo.app import plots
from drake_rodservo.app.report import save_result
from drake_rodservo.config.build import (
    babbling_motions,
    camera_period,
    feature_basis,
    motion_units,
    perception_params,
    servo_params,
    start_command,
    validate,
)
from drake_rodservo.config.scenario import Scenario, dump_scenario
from drake_rodservo.core import servo
from drake_rodservo.core.features import BASES, FeatureBasis, fit_batch
from drake_rodservo.core.perception import PerceptionError, extract_centerline, rgb_frame
from drake_rodservo.io.outputs import write_text
from drake_rodservo.run.metrics import t1_open_loop
from drake_rodservo.run.servo import run_servo, run_servos
from drake_rodservo.run.target import record_target
from drake_rodservo.sim.motion import SceneRun
from drake_rodservo.sim.scene import build_scene


@dataclass(frozen=True)
class Task:
    name: str
    start: tuple[float, float, float]  # grip pose x, y (m), yaw (deg) where the servo starts
    target: tuple[float, float, float]  # grip pose whose image gives s*


# Six tasks with varied initial and target shapes (cf. Fig. 16), all inside the set the
# default rod allows.
TASKS = (
    Task("task1", (0.50, 0.06, 90.0), (0.44, -0.02, 90.0)),
    Task("task2", (0.50, 0.06, 90.0), (0.46, 0.10, 90.0)),
    Task("task3", (0.46, 0.00, 90.0), (0.52, -0.04, 90.0)),
    Task("task4", (0.45, -0.05, 90.0), (0.40, -0.02, 90.0)),
    Task("task5", (0.52, -0.02, 90.0), (0.50, 0.05, 90.0)),
    Task("task6", (0.42, 0.06, 90.0), (0.47, 0.02, 90.0)),
)


def for_task(s: Scenario, task: Task) -> Scenario:
    s = copy.deepcopy(s)
    s.robot.start = list(task.start)
    s.task.target = list(task.target)
    s.task.name = task.name
    return validate(s)


def _write_table(rows: list[dict], columns: list[str], path: Path, title: str) -> str:
    """A Markdown table of rows (and the same rows as JSON beside it)."""
    lines = [f"# {title}", "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in rows:
        cells = []
        for c in columns:
            v = row.get(c)
            cells.append(f"{v:.4g}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, text)
    write_text(path.with_suffix(".json"), json.dumps(rows, indent=2))
    return text


def _wander(k: int, count: int, r0: np.ndarray, amplitude: float) -> np.ndarray:
    """A smooth Lissajous wander of the grip point around r0 (k of count steps)."""
    t = 2 * np.pi * k / count
    offset = amplitude * np.array(
        [np.sin(3 * t) - 0.3, 0.8 * np.sin(2 * t + 0.5) - 0.5 * np.sin(t)]
    )
    return np.r_[r0[:2] + offset, r0[2:]]


def observe_centerlines(s: Scenario, frames: int, amplitude: float = 0.07):
    """Centerlines (frames, N, 2) and rho seen while the gripper wanders (Section IV-B)."""
    run = SceneRun.start(build_scene(s))
    params, r0 = perception_params(s.perception), start_command(s)
    run.move_to(_wander(0, frames, r0, amplitude), speed=0.05)
    points, rhos = [], []
    for k in range(frames):
        run.set_command(_wander(k, frames, r0, amplitude))
        run.advance(camera_period(s))
        try:
            c = extract_centerline(rgb_frame(run.output("color_image")), params)
        except PerceptionError:
            continue
        points.append(c.points)
        rhos.append(c.rho)
    return np.array(points), np.array(rhos)


def feature_noise(s: Scenario, frames: int = 60, step_m: float | None = None) -> dict:
    """The frame-to-frame noise of the features, the procedure that sets the estimators'
    measurement noise (estimator.ukf.W, lkf.R).

    The gripper moves from robot.start along x at a constant step_m per frame (default:
    the servo's bound, v_max T) for `frames` frames; ds_k = s_k - s_k-1 is the
    measurement y_k of eq. (18). Each coordinate of ds is detrended by a straight line in
    k (J changes slowly along the motion); the mean variance of the residuals is the
    measurement noise variance W (px^2) that a Kalman filter on y = M x should assume.
    Returns W, and the signal (norm of the mean ds) and noise (norm of the residuals'
    standard deviations) in pixels.
    """
    step_m = s.controller.v_max / s.camera.rate_hz if step_m is None else step_m
    run = SceneRun.start(build_scene(s))
    params, basis, r0 = perception_params(s.perception), feature_basis(s.features), start_command(s)
    run.settle(0.2)
    feats = []
    for k in range(frames + 1):
        run.set_command(np.r_[r0[:1] - k * step_m, r0[1:]])
        run.advance(camera_period(s))
        obs = servo.observe(rgb_frame(run.output("color_image")), params, basis)
        if not obs.valid:
            raise PerceptionError(f"frame {k} of the noise measurement: {obs.message}")
        feats.append(obs.features)
    ds = np.diff(np.array(feats), axis=0)
    k = np.arange(len(ds))
    trend = np.polynomial.polynomial.polyfit(k, ds, 1)
    residual = ds - np.polynomial.polynomial.polyval(k, trend).T
    return {
        "basis": s.features.basis,
        "order": s.features.order,
        "frames": frames,
        "step_mm": step_m * 1e3,
        "W_px2": float(np.mean(residual.var(axis=0))),
        "signal_px": float(np.linalg.norm(ds.mean(axis=0))),
        "noise_px": float(np.linalg.norm(residual.std(axis=0))),
    }


# (label, basis name, settings) of every basis the feature comparison measures
FEATURE_VARIANTS = [(name, name, {}) for name in BASES] + [
    ("sinusoidal (x pi)", "sinusoidal", {"frequency_scale": float(np.pi)})
]


def feature_comparison(s: Scenario, out: Path, frames: int = 2000, orders=range(2, 13)) -> str:
    """Mean reconstruction error mean(||c - B s||) and fit time per basis and order."""
    points, rhos = observe_centerlines(s, frames)
    rows, curves = [], {}
    for label, name, kw in FEATURE_VARIANTS:
        errors, times = [], []
        for n in orders:
            basis = FeatureBasis(name, n, degree=min(3, n - 1), **kw)
            t0 = time.perf_counter()
            _, residuals = fit_batch(points, rhos, basis)
            elapsed = (time.perf_counter() - t0) / len(points)
            errors.append(float(np.mean(residuals)))
            times.append(elapsed)
            rows.append({"basis": label, "order": n, "mean_error_px": errors[-1],
                         "fit_time_us": elapsed * 1e6})  # fmt: skip
        curves[label] = (list(orders), errors, times)
    out.mkdir(parents=True, exist_ok=True)
    plots.plot_feature_comparison(curves, out / "feature_comparison.png", len(points))
    return _write_table(
        rows,
        ["basis", "order", "mean_error_px", "fit_time_us"],
        out / "feature_comparison.md",
        f"Feature comparison over {len(points)} observed centerlines (IV-B)",
    )


def jacobian_circle_curves(
    s: Scenario, steps: int = 600, radius: float = 0.04, shapes: dict | None = None
) -> dict:
    """T1, a priori T2 and a posteriori T2 (eq. 24) per step along the circle of Section
    IV-C, for UKF, LKF and RLS: {name: (t1, t2_prior, t2_posterior)}.

    The motion is prescribed: the scenario's babbling (Remark 2), then the circle. Each
    estimator runs inside the one servo step (core.servo.step) with that whole motion as
    its "babbling", so it updates exactly as in a servo run. The estimators do not move
    the robot, so running them on the recorded stream of observations equals running them
    side by side online. s^ of T1 is anchored at the circle's start.
    """
    units, r0, q = motion_units(s), start_command(s), s.robot.num_commands
    center = r0[:2] - [radius, 0.0]
    phases = 2 * np.pi * np.arange(steps + 1) / steps
    circle = np.array([np.r_[center + radius * np.array([np.cos(a), np.sin(a)]), r0[2:]]
                       for a in phases])  # fmt: skip
    motions = np.vstack([babbling_motions(s), np.diff(circle, axis=0) / units])
    run = SceneRun.start(build_scene(s))
    params, basis = perception_params(s.perception), feature_basis(s.features)
    observations, r = [], r0.copy()
    for dr in [np.zeros(q), *motions]:  # frame k is seen after motion k - 1
        r = r + units * dr
        run.set_command(r)
        run.advance(camera_period(s))
        frame = rgb_frame(run.output("color_image"))
        observations.append(servo.observe(frame, params, basis))
    if not all(o.valid for o in observations):
        bad = next(o for o in observations if not o.valid)
        raise PerceptionError(f"a frame along the circle holds no rod: {bad.message}")
    start = len(babbling_motions(s)) + 1  # first frame of the circle
    curves = {}
    for kind in ("ukf", "lkf", "rls"):
        # the prescribed motion, unbounded (the robot moved by exactly these)
        sp = dataclasses.replace(
            servo_params(_with_kind(s, kind)),
            babbling=np.vstack([motions, np.zeros((1, q))]),
            bound=np.full(q, np.inf),
            workspace=None,
        )
        state, log = servo.initial_state(sp), []
        for obs in observations:
            state, step_out = servo.step(sp, state, obs.features, obs.features)
            log.append(step_out)
        tail, obs_tail = log[start:], observations[start:]
        t1 = t1_open_loop(
            np.array([o.features for o in obs_tail]),
            np.array([o.dr for o in tail]),
            np.array([o.jacobian.reshape(-1) for o in tail]),
            np.array([o.rho for o in obs_tail]),
            np.array([o.centerline.reshape(-1) for o in obs_tail]),
            basis,
        )
        curves[kind.upper()] = (
            t1,
            np.array([o.prediction_error for o in tail]),
            np.array([o.posterior_error for o in tail]),
        )
        if shapes is not None:  # Fig. 14: measured against the estimated model's shape
            shapes[kind.upper()] = _model_shapes(obs_tail, tail, basis)
    return curves


def _model_shapes(observations, log, basis, count: int = 4) -> list:
    """(measured centerline, B(rho_k) s^_k) at `count` steps spread along the circle, s^_k
    integrated open loop from the circle's first frame as T1's (run.metrics.t1_open_loop)."""
    picks = set(np.linspace(len(observations) // count, len(observations) - 1, count).astype(int))
    q = len(log[0].dr)
    s_hat, out = observations[0].features.copy(), []
    for k in range(1, len(observations)):
        s_hat = s_hat + log[k].jacobian.reshape(-1, q) @ log[k - 1].dr
        if k in picks:
            model = basis.matrix(observations[k].rho) @ s_hat.reshape(-1, 2)
            out.append((observations[k].centerline.reshape(-1, 2), model))
    return out


def settle_index(x: np.ndarray, window: int | None = None, factor: float = 1.2) -> int:
    """The first step from which the running mean of x (over `window` steps, default a
    tenth of the profile: a noisy flat profile's running mean then stays near its level)
    stays within `factor` times x's second-half mean: when a profile has "converged"
    (len(x) if never)."""
    x = np.asarray(x, dtype=float)
    window = window or max(10, len(x) // 10)
    x = np.where(np.isfinite(x), x, np.nanmax(x) if np.isfinite(x).any() else 0.0)
    if len(x) < 2 * window:
        return len(x)
    level = factor * x[len(x) // 2 :].mean()
    running = np.convolve(x, np.ones(window) / window, mode="valid")
    above = np.nonzero(running > level)[0]
    return int(above[-1] + 1) if len(above) else 0


def _circle_rows(curves: dict) -> list[dict]:
    """Per estimator: means over the circle's second half of T1 and both forms of T2, the
    standard deviation of the a priori T2 there (its fluctuation), and the step from which
    T1 and T2 stay near that level (settle_index: how fast they converge)."""
    rows = []
    for name, (t1, prior, post) in curves.items():
        half = len(t1) // 2
        rows.append({
            "estimator": name,
            "steps": len(t1),
            "T1_mean_second_half_px": float(t1[half:].mean()),
            "T2_prior_mean_second_half_px": float(np.nanmean(prior[half:])),
            "T2_posterior_mean_second_half_px": float(np.nanmean(post[half:])),
            "T2_prior_std_second_half_px": float(np.nanstd(prior[half:])),
            "T1_settle_step": settle_index(t1),
            "T2_prior_settle_step": settle_index(prior),
        })  # fmt: skip
    return rows


def jacobian_circle_rows(s: Scenario, steps: int = 600, radius: float = 0.04) -> list[dict]:
    """The rows of _circle_rows for one circle run."""
    return _circle_rows(jacobian_circle_curves(s, steps, radius))


def jacobian_circle(s: Scenario, out: Path, steps: int = 600, radius: float = 0.04) -> str:
    """Section IV-C, one run: the table of jacobian_circle_rows and the plot of its curves."""
    shapes = {}
    curves = jacobian_circle_curves(s, steps, radius, shapes)
    rows = _circle_rows(curves)
    out.mkdir(parents=True, exist_ok=True)
    plots.plot_model_shapes(shapes, out / "fig14_model_shapes.png")
    plots.plot_estimator_metrics(
        {name: (c[0], c[1]) for name, c in curves.items()},
        out / "jacobian_circle.png",
        f"J estimation along a {radius * 100:.0f} cm circle ({s.features.basis})",
    )
    return _write_table(
        rows,
        list(rows[0]),
        out / "jacobian_circle.md",
        f"Jacobian estimation along a circle, {steps} steps, {s.features.basis} features (IV-C)",
    )


def _with_kind(s: Scenario, kind: str) -> Scenario:
    s = copy.deepcopy(s)
    s.estimator.kind = kind
    return s


METRIC_COLUMNS = ["end_reason", "servo_steps", "settling_step", "initial_error_px",
                  "final_error_px", "true_shape_error_m", "max_abs_dr_m", "smoothness_m",
                  "final_gain"]  # fmt: skip


def servo_tasks(s: Scenario, out: Path, tasks=TASKS, estimators=("rls", "lkf", "ukf")) -> str:
    """Each task with each estimator at fixed lambda (Section IV-D, Fig. 16 and 17)."""
    rows, histories = [], {}
    for task in tasks:
        st = for_task(s, task)
        target = record_target(st)
        for kind in estimators:
            sk = _with_kind(st, kind)
            result = run_servo(sk, target)
            save_result(sk, target, result, out / task.name / kind)
            rows.append({**result.metrics, "task": task.name, "estimator": kind.upper()})
            histories[(task.name, kind.upper())] = (result.history, target.centerline)
    plots.plot_task_grid(histories, out / "servo_tasks_shapes.png")
    plots.plot_task_profiles(histories, out / "servo_tasks_profiles.png", s.controller.motion_unit)
    return _write_table(
        rows,
        ["task", "estimator", *METRIC_COLUMNS],
        out / "servo_tasks.md",
        "Shape servoing, six tasks x three estimators, fixed lambda (IV-D)",
    )


def occluder_over(s: Scenario, fraction: float = 0.2, at: float = 0.5):
    """An occluder over `fraction` of the rod's length centred at arc length `at` (0: held
    end, 1: clamp end) of the rod's start shape: a box along the rod there, 4 cm across,
    5 cm above it."""
    from drake_rodservo.config.build import rod_geometry
    from drake_rodservo.config.scenario import OccluderConfig
    from drake_rodservo.core.rod_statics import chain_points, static_equilibrium

    r, start = s.rod, s.robot.start
    geo, base = rod_geometry(r), np.radians(r.clamp_angle_deg)
    clamp = np.array(r.clamp_position)
    theta = static_equilibrium(geo, clamp, base, np.array(start[:2]), np.radians(start[2]))
    pts = chain_points(geo, theta, clamp, base)[::-1]  # from the held end
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))] / r.length
    mid = np.array([np.interp(at, arc, pts[:, i]) for i in (0, 1)])
    ahead = np.array([np.interp(min(at + 0.05, 1), arc, pts[:, i]) for i in (0, 1)])
    behind = np.array([np.interp(max(at - 0.05, 0), arc, pts[:, i]) for i in (0, 1)])
    yaw = np.degrees(np.arctan2(*(ahead - behind)[::-1]))
    return OccluderConfig(center=[float(mid[0]), float(mid[1]), r.height + 0.05],
                          size=[fraction * r.length, 0.04, 0.01], yaw_deg=float(yaw))  # fmt: skip


def _task_refusals() -> tuple[type[Exception], ...]:
    from drake_rodservo.core.features import FeatureError
    from drake_rodservo.core.perception import PerceptionError
    from drake_rodservo.run.target import GripNotReachedError
    from drake_rodservo.sim.motion import SimulationError, UnreachableGripError

    return (PerceptionError, FeatureError, GripNotReachedError, UnreachableGripError,
            SimulationError)  # fmt: skip


TASK_REFUSALS = _task_refusals()  # why a task's target cannot be recorded or seen


def occlusion_tasks(
    s: Scenario, out: Path, tasks=TASKS, fraction: float = 0.2, workers: int | None = None
) -> str:
    """The six IV-D tasks with the arm rendered and an occluder over `fraction` of the rod
    mid-span (of its start shape): the paper's limitation 3, handled (default estimator)."""
    from drake_rodservo.app.executor import map_tasks

    out.mkdir(parents=True, exist_ok=True)
    units = [
        {"task": t.name, "fraction": fraction, "scenario": dump_scenario(s), "out": str(out)}
        for t in tasks
    ]
    results = map_tasks(_occlusion_unit, units, workers=workers, desc="occlusion")
    rows = [{"task": u["task"], **m} for u, m in zip(units, results, strict=True)]
    return _write_table(
        rows,
        ["task", "end_reason", "servo_steps", "final_error_px", "true_shape_error_m",
         "min_visible_fraction", "partial_view_fraction", "lost_frames"],
        out / "occlusion_tasks.md",
        f"Six IV-D tasks, arm rendered, an occluder over {100 * fraction:.0f} % of the rod "
        "mid-span",
    )  # fmt: skip


def _occlusion_unit(unit: dict) -> dict:
    from drake_rodservo.config.build import load_scenario

    s = load_scenario(text=unit["scenario"])
    task = next(t for t in TASKS if t.name == unit["task"])
    st = for_task(s, task)
    st.camera.render_robot = True
    st.occluders = [occluder_over(st, unit["fraction"])]
    st = validate(st)
    keys = ("end_reason", "servo_steps", "final_error_px", "true_shape_error_m",
            "min_visible_fraction", "partial_view_fraction", "lost_frames", "message")  # fmt: skip
    try:
        target = record_target(st)
    except TASK_REFUSALS as e:  # this task's end; the sweep goes on
        return {**dict.fromkeys(keys), "end_reason": "target_refused", "message": str(e)}
    result = run_servo(st, target)
    plots.plot_partial_view(target.image, target.centerline, result.history,
                            Path(unit["out"]) / f"{task.name}.png")  # fmt: skip
    return {k: result.metrics[k] for k in keys}


FAULTS = {
    "fault1": "1: no babbling, confident random J0",
    "fault1_uncertain": "1b: no babbling, uncertain random J0",
    "fault2": "2: infeasible target",
}


def fault_case(st: Scenario, case: str) -> tuple[Scenario, list[float]]:
    """The scenario of a fault case on task st, and the grip pose whose image is s*.

    fault1: no babbling and a wrong J0 held with confidence (random entries of std 3,
    initial covariance 0.01); fault1_uncertain: the same J0 scale 1 with the scenario's
    initial covariance; fault2: a target made with the tool turned by 35 degrees, which
    x, y motions cannot reproduce (an infeasible shape)."""
    f = copy.deepcopy(st)
    f.task.name = case
    grip = list(st.task.target)
    if case in ("fault1", "fault1_uncertain"):
        f.babbling.steps = 0
        f.estimator.initial_jacobian = "random"
        f.estimator.initial_jacobian_scale = 3.0 if case == "fault1" else 1.0
        if case == "fault1":
            f.estimator.initial_covariance = 0.01
    elif case == "fault2":
        grip[2] += 35.0
    else:
        raise ValueError(f"case: unknown fault case {case!r}; choose one of {list(FAULTS)}")
    return f, grip


def fault_cases(s: Scenario, out: Path) -> str:
    """The fault cases of Section IV-D on task 1 (see fault_case)."""
    rows = []
    st = for_task(s, TASKS[0])
    for case, label in FAULTS.items():
        f, grip = fault_case(st, case)
        target = record_target(f, grip=grip)
        result = run_servo(f, target)
        save_result(f, target, result, out / case)
        rows.append({**result.metrics, "case": label})
    return _write_table(
        rows, ["case", *METRIC_COLUMNS, "message"], out / "fault_cases.md", "Fault cases (IV-D)"
    )


GAIN_SETTINGS = (
    ("FIX", "fix", 0.5, 0.5),
    ("ISE", "ise", 0.5, 0.5),
    ("IAE", "iae", 0.5, 0.5),
    ("JEU-1", "jeu", 0.5, 0.5),
    ("JEU-2", "jeu", 0.1, 0.9),
    ("JEU-3", "jeu", 0.9, 0.1),
)


IVE_D_FACTOR = 0.3  # d of the paper's criteria in the unit-free scaling: where they separate most
# with no step clipped (task 2, a perturbation not evaluated; `rodservo experiment gain-map`)


def gain_scenario(st: Scenario, label: str) -> Scenario:
    """Section IV-E's setting on task st: the LKF, v_max = 0.02 m/s, and the criterion and
    weights of GAIN_SETTINGS' `label`. With st's gain scaling "fixed" (the paper regime) the
    paper's numbers: lambda0 = 7.2 (times the ratio st.gain.lambda0 / 2.8, so a perturbed
    lambda stays perturbed), d = 0.001. With scaling "bound" (the default regime; core.gains)
    the paper's intent in any units: lambda0 = st.gain.lambda0 (about 1) x the lambda at
    which the first step just fits the bound, so that no step is clipped at lambda0, and
    d = IVE_D_FACTOR x rho / b^2; FIX keeps that lambda0."""
    _, criterion, w1, w2 = next(g for g in GAIN_SETTINGS if g[0] == label)
    sg = copy.deepcopy(st)
    sg.estimator.kind = "lkf"
    sg.controller.v_max = 0.02
    if st.gain.scaling == "fixed":
        sg.gain.lambda0, sg.gain.d = 7.2 * st.gain.lambda0 / 2.8, 0.001
    else:
        sg.gain.d = IVE_D_FACTOR
    sg.gain.criterion, sg.gain.w1, sg.gain.w2 = criterion, w1, w2
    sg.task.name = label
    return sg


def _gain_setting_text(s: Scenario) -> str:
    if s.gain.scaling == "fixed":
        return "lambda0 = 7.2, d = 0.001"
    return f"lambda0 = lambda_b (first step fits the bound), d = {IVE_D_FACTOR:g} rho / b^2"


def gain_comparison(s: Scenario, out: Path, task: Task = TASKS[1]) -> str:
    """FIX against ISE, IAE, JEU-1..3 in gain_scenario's setting, with the LKF and
    v_max = 0.02 m/s (Section IV-E, Fig. 18 and 19)."""
    st = for_task(s, task)
    target = record_target(st)
    rows, histories = [], {}
    for label, *_ in GAIN_SETTINGS:
        sg = gain_scenario(st, label)
        result = run_servo(sg, target)
        save_result(sg, target, result, out / label)
        rows.append({**result.metrics, "gain": label})
        histories[label] = result.history
    plots.plot_gain_comparison(histories, out / "gain_comparison.png", st.controller.motion_unit)
    return _write_table(
        rows,
        ["gain", *METRIC_COLUMNS],
        out / "gain_comparison.md",
        f"Gain criteria with the LKF, {_gain_setting_text(s)} (IV-E)",
    )


GAIN_MAP_LAMBDA0 = (0.5, 1.0, 2.0)  # lambda0 / lambda_b
GAIN_MAP_D = (0.03, 0.1, 0.3, 1.0, 3.0)  # d / (rho / b^2)
GAIN_MAP_CRITERIA = ("ISE", "IAE", "JEU-1", "JEU-3")
GAIN_MAP_METRICS = ("end_reason", "settling_step", "approach_steps",
                    "approach_saturated_fraction", "approach_gain_first", "approach_gain_last",
                    "final_gain", "smoothness_m")  # fmt: skip


def _gain_map_row(job: dict) -> list[dict]:
    """The runs of one lambda0 factor of the gain map (one babbling shared by all)."""
    from drake_rodservo.config.build import load_scenario

    st = load_scenario(text=job["scenario"])
    target = record_target(gain_scenario(st, "FIX"))
    configs = [("FIX", 0.0)] + [(c, d) for c in GAIN_MAP_CRITERIA for d in GAIN_MAP_D]
    scenarios = []
    for label, d in configs:
        sg = gain_scenario(st, label)
        sg.gain.lambda0, sg.gain.d = job["lambda0"], d
        scenarios.append(sg)
    rows = []
    for (label, d), result in zip(configs, run_servos(scenarios, target), strict=True):
        m = result.metrics
        row = {"criterion": label, "lambda0_factor": job["lambda0"], "d_factor": d}
        rows.append({**row, **{k: m[k] for k in GAIN_MAP_METRICS}})
    return rows


def gain_map(s: Scenario, out: Path, task: Task = TASKS[1], workers: int | None = None) -> str:
    """Where the gain criteria separate: settling step and clipped approach steps of ISE,
    IAE, JEU-1 and JEU-3 over lambda0 / lambda_b x d / (rho / b^2) (scaling "bound", the
    IV-E setting otherwise), beside FIX at each lambda0 (this project's, not the paper's)."""
    from drake_rodservo.app.executor import map_tasks

    st = for_task(s, task)
    st.gain.scaling = "bound"
    text = dump_scenario(st)
    jobs = [{"scenario": text, "lambda0": f} for f in GAIN_MAP_LAMBDA0]
    rows = [r for part in map_tasks(_gain_map_row, jobs, workers=workers, desc="gain map")
            for r in part]  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "gain_map.json", json.dumps(rows, indent=2))
    plots.plot_gain_map(rows, out / "gain_map.png")
    lines = [
        "| criterion | lambda0 / lambda_b | d / (rho/b^2) | end | settling step | "
        "approach clipped | lambda first -> last |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        g0, g1 = r["approach_gain_first"], r["approach_gain_last"]
        lam = f"{g0:.3g} -> {g1:.3g}" if g0 is not None and g1 is not None else "-"
        lines.append(f"| {r['criterion']} | {r['lambda0_factor']:g} | {r['d_factor']:g} | "
                     f"{r['end_reason']} | {r['settling_step']} | "
                     f"{r['approach_saturated_fraction']:.2f} | {lam} |")  # fmt: skip
    text = "\n".join(lines) + "\n"
    write_text(out / "gain_map.md", text)
    return text


# The paper leaves these open; the sweep sets each in the paper's favour (one at a time from
# the literal regime, models/paper.scenarios.yaml) on calibration tasks that are none of the
# evaluated six: benchmark small tasks of seed SENSITIVITY_SEED.
SENSITIVITY = {
    "perception.num_points": (50, 100, 150),  # the 640 x 480 skeleton has about 166 pixels
    "camera.resolution": ((640, 480), (1280, 960)),
    "babbling.amplitude": (0.002, 0.005, 0.01),
    "estimator.ukf.U": (1e-4, 1e-3, 1e-2),  # and ukf.dU, the same
}
SENSITIVITY_SEED = 5


def with_choice(s: Scenario, key: str, value) -> Scenario:
    """s with one of SENSITIVITY's choices set (and the measurement noise W re-measured
    when the choice changes the features: points or resolution)."""
    s = copy.deepcopy(s)
    if key == "combined":  # every choice of `value` ({key: value}) at once
        for k, v in value.items():
            s = with_choice(s, k, v)
        return s
    if key == "perception.num_points":
        s.perception.num_points = int(value)
    elif key == "camera.resolution":
        s.camera.width, s.camera.height = (int(v) for v in value)
    elif key == "babbling.amplitude":
        s.babbling.amplitude = float(value)
    elif key == "estimator.ukf.U":
        s.estimator.ukf.U = s.estimator.ukf.dU = float(value)
    else:
        raise ValueError(f"key: no sensitivity choice {key!r}")
    if key in ("perception.num_points", "camera.resolution"):
        s.estimator.ukf.W = s.estimator.lkf.R = measured_noise(s)
    return s


def measured_noise(s: Scenario) -> float:
    """W of `rodservo noise` for s's perception and camera: the calibration pull from the
    regime's own start (none of the evaluated runs), without the camera noise."""
    from drake_rodservo.app.regimes import regime_scenario

    quiet = copy.deepcopy(s)
    quiet.camera.noise_std = 0.0
    quiet.robot.start = list(regime_scenario("paper").robot.start)
    quiet.robot.num_commands = 2
    return float(f"{feature_noise(quiet)['W_px2']:.3g}")


def _sensitivity_run(job: dict) -> dict:
    from drake_rodservo.app.benchmark import task_scenario
    from drake_rodservo.app.regimes import perturbed, regime_scenario

    task = job["task"]
    st = task_scenario(regime_scenario("paper"), task)
    st = perturbed(st, ("sensitivity", task["index"]), 0)
    try:
        st = with_choice(st, job["key"], job["value"])
        m = run_servo(st, record_target(st)).metrics
    except Exception as e:  # a task that cannot run is recorded, the sweep goes on
        return {**job, "end_reason": type(e).__name__, "message": str(e)[:200],
                "reached_tolerance": False}  # fmt: skip
    return {**job, "W": st.estimator.ukf.W, **{k: m[k] for k in (
        "end_reason", "reached_tolerance", "final_error_px", "settling_step")}}  # fmt: skip


def _choice_score(rows: list[dict], key: str, value) -> dict:
    """The runs of one choice's value: their count, how many reached the tolerance and
    converged and held, the median final error (inf without one), the W used."""
    same = json.dumps(value)  # a tuple and the list it becomes in a cached JSON row
    runs = [r for r in rows if r["key"] == key and json.dumps(r["value"]) == same]
    final = [r["final_error_px"] for r in runs if r.get("final_error_px") is not None]
    return {"runs": len(runs), "reached": sum(bool(r["reached_tolerance"]) for r in runs),
            "held": sum(r["end_reason"] == "converged" for r in runs),
            "median": float(np.median(final)) if final else float("inf"),
            "W": sorted({r["W"] for r in runs if r.get("W") is not None})}  # fmt: skip


def _choose(rows: list[dict]) -> dict:
    """Per choice, the value with the most runs that reached the tolerance (ties: the lower
    median final error)."""
    chosen = {}
    for key, values in SENSITIVITY.items():
        scores = [_choice_score(rows, key, v) for v in values]
        best = max(range(len(values)), key=lambda i: (scores[i]["reached"], -scores[i]["median"]))
        chosen[key] = values[best]
    return chosen


def paper_sensitivity(out: Path, tasks: int = 5, workers: int | None = None) -> dict:
    """The sensitivity sweep that sets the fair paper regime: each open choice varied alone
    from the literal regime (UKF, the reproduction's perturbation) on `tasks` calibration
    tasks; per choice the value with the most runs that reached the tolerance (ties: the
    lower median final error). Writes sensitivity.json and .md; returns the choices."""
    from drake_rodservo.app.benchmark import sample_tasks
    from drake_rodservo.app.executor import map_tasks
    from drake_rodservo.app.regimes import regime_scenario

    calibration = sample_tasks(regime_scenario("paper"), "small", tasks, SENSITIVITY_SEED)
    jobs = [{"key": k, "value": v, "task": t} for k, values in SENSITIVITY.items()
            for v in values for t in calibration]  # fmt: skip
    rows = map_tasks(_sensitivity_run, jobs, workers=workers, desc="paper sensitivity")
    chosen = _choose(rows)
    combined = [{"key": "combined", "value": chosen, "task": t} for t in calibration]
    rows += map_tasks(_sensitivity_run, combined, workers=workers, desc="the combination")
    lines = ["| choice | value | reached tolerance | converged and held | median final px | "
             "W px^2 |", "|---|---|---|---|---|---|"]  # fmt: skip
    for key, values in [*SENSITIVITY.items(), ("combined", [chosen])]:
        for v in values:
            c = _choice_score(rows, key, v)
            lines.append(f"| {key} | {v} | {c['reached']}/{c['runs']} | {c['held']}/{c['runs']} | "
                         f"{c['median']:.2f} | {', '.join(map(str, c['W'])) or '-'} |")  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "sensitivity.json", json.dumps({"rows": rows, "chosen": chosen}, indent=2))
    text = "\n".join(lines) + "\n\nchosen: " + json.dumps(chosen) + "\n"
    write_text(out / "sensitivity.md", text)
    return {"chosen": chosen, "table": text}
