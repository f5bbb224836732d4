"""``rodservo benchmark``: the servo on seeded random reachable tasks, as distributions.

Task classes (grip moves of the held end, from a start to a target grip pose):

- ``small``: 2-8 cm moves at the start's yaw (q = 2);
- ``large``: 8-16 cm moves at the start's yaw (q = 2);
- ``yaw``: 2-8 cm moves with the tool turned by 5-30 degrees (q = 3);
- ``far``: 16-30 cm moves across folds; ``unreachable``: the tool turned for an x, y servo;
- ``nonuniform`` and ``precurved`` (docs/RODS.md): small's moves on a rod drawn per task,
  a taper of E I to a factor 0.3-0.7 at the held end or a section 2-5 x stiffer (its
  centre at s / L 0.3-0.7, 0.15-0.25 long), or a rest curvature linear along the rod from
  kappa_0 to kappa_1, each in [-6, 6] 1/m (``draw_rod``); ``plastic``: the same moves on
  a rod that yields (rod.yield_stress 2-6 MPa, hardening 0.05). A plastic rod changes under
  the servo: its target is recorded on a fresh rod driven straight from the start, and the
  servo starts from a fresh rod at the start, so what it measures is whether the servo
  reaches the shape that path left, along its own path (a rod bent otherwise may keep
  another rest shape there: reached or not is the measurement, not a guarantee).

Start and target lie in the workspace the rod allows (with margins: 1 cm inside the
stretch limit, 4 cm outside the clamp clearance), the rod's static shape at both is in
the camera's view (every chain point 20 px inside the image; the projection uses the
simulated camera and serves only the sampler) and fully seen: rendered with the arm there
(``camera.render_robot``), perception finds the whole rod in one piece, its held end by the
marker, as long as its projected static shape (within 3 %); a pose where the arm hides
part of the rod at the start or the target is no task of these classes (the servo needs a
full first frame; ``rodservo experiment occlusion`` is about hidden parts). Each target
is recorded by driving
there from the start, so it is reachable by construction. A target that cannot be posed
so (the robot did not reach it within 1 mm and 1 degree: ``unreached``; Drake's solver
failed on the way, at every recording speed: ``simulation_failed``; its image holds no
usable rod, the path having left the rod on another branch than the sampler's static
shape: ``unobserved``) makes the task **void**: it is kept in tasks.json with its reason,
never counted as a servo result, and replaced by the class' next task (at most
MAX_VOID_FRACTION of a class), so each class holds ``--tasks`` posed tasks.
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections import Counter
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from drake_rodservo.config.build import (
    RANGES,
    load_scenario,
    project_to_image,
    rod_geometry,
    validate,
    workspace_guard,
)
from drake_rodservo.config.scenario import Scenario, dump_scenario
from drake_rodservo.core.rod_statics import chain_points, static_equilibrium
from drake_rodservo.io.outputs import write_text

CLASSES = {
    "small": dict(move=(0.02, 0.08), yaw_deg=(0.0, 0.0)),
    "large": dict(move=(0.08, 0.16), yaw_deg=(0.0, 0.0)),
    "yaw": dict(move=(0.02, 0.08), yaw_deg=(5.0, 30.0)),
    # far moves, across folds: the straight path between start and target stays inside
    "far": dict(move=(0.16, 0.30), yaw_deg=(0.0, 0.0), straight_inside=True),
    # the tool turned for an x, y servo (q = 2): a shape it cannot reach (fault case 2);
    # a success is a refusal before servoing (with an atlas), never a convergence
    "unreachable": dict(move=(0.02, 0.08), yaw_deg=(20.0, 40.0), servo_yaw=False),
    # rods the paper left out, drawn per task (draw_rod; docs/RODS.md)
    "nonuniform": dict(move=(0.02, 0.08), yaw_deg=(0.0, 0.0), rod="nonuniform"),
    "precurved": dict(move=(0.02, 0.08), yaw_deg=(0.0, 0.0), rod="precurved"),
    "plastic": dict(move=(0.02, 0.08), yaw_deg=(0.0, 0.0), rod="plastic"),
}


def draw_rod(kind: str, rng: np.random.Generator) -> dict:
    """A rod's profile keys for a task of class `kind` (the module docstring's ranges)."""
    if kind == "nonuniform":
        if rng.uniform() < 0.5:
            end = float(rng.uniform(0.3, 0.7))
            return {"stiffness_profile": [[0.0, 1.0], [1.0, round(end, 4)]]}
        factor, centre, width = (
            rng.uniform(2.0, 5.0),
            rng.uniform(0.3, 0.7),
            rng.uniform(0.15, 0.25),
        )
        a, b = round(centre - width / 2, 4), round(centre + width / 2, 4)
        f = round(float(factor), 4)
        return {"stiffness_profile": [[0.0, 1.0], [a, 1.0], [a, f], [b, f], [b, 1.0], [1.0, 1.0]]}
    if kind == "plastic":
        return {"yield_stress": round(float(rng.uniform(2.0e6, 6.0e6)), 1)}
    k0, k1 = (round(float(k), 4) for k in rng.uniform(-6.0, 6.0, 2))
    return {"rest_curvature_profile": [[0.0, k0], [1.0, k1]]}


def with_rod(s: Scenario, rod: dict | None) -> Scenario:
    """s with a task's rod keys (None: s itself)."""
    if not rod:
        return s
    s = copy.deepcopy(s)
    _set_rod(s, rod)
    return validate(s)


def _set_rod(s: Scenario, rod: dict | None) -> None:
    """Set a task's rod keys (draw_rod's) on s in place."""
    for key, value in (rod or {}).items():
        setattr(s.rod, key, value)


REFUSE = ("unreachable",)  # classes whose success is the refusal
MAX_VOID_FRACTION = 0.2  # void tasks of a class replaced, at most this share of --tasks
VIEW_MARGIN_PX = 20.0


def rod_in_view(s: Scenario, grip: tuple[float, float, float]) -> bool:
    """The rod's static shape at a grip pose exists and is in the camera's view."""
    geo = rod_geometry(s.rod)
    base, angle = np.array(s.rod.clamp_position), math.radians(s.rod.clamp_angle_deg)
    try:
        theta = static_equilibrium(geo, base, angle, np.array(grip[:2]), math.radians(grip[2]))
    except ValueError:
        return False
    pts = chain_points(geo, theta, base, angle)
    uv = project_to_image(s, np.c_[pts, np.full(len(pts), s.rod.height)])
    m = VIEW_MARGIN_PX
    return bool(
        np.all((uv[:, 0] > m) & (uv[:, 0] < s.camera.width - m))
        and np.all((uv[:, 1] > m) & (uv[:, 1] < s.camera.height - m))
    )


class FullView:
    """Does the camera see the whole rod at a grip pose (the arm there by IK, the rod at
    its static shape)? One scene is built and re-posed for every question."""

    def __init__(self, s: Scenario):
        from drake_rodservo.config.build import feature_basis, perception_params
        from drake_rodservo.sim.scene import build_scene

        self.s, self.scene = s, build_scene(s)
        self.context = self.scene.diagram.CreateDefaultContext()
        self.params, self.basis = perception_params(s.perception), feature_basis(s.features)

    def __call__(self, grip: tuple[float, float, float], rod=None) -> bool:
        """`rod`: another RodConfig of the same length and links (a task's profile)."""
        from drake_rodservo.core.perception import rgb_frame
        from drake_rodservo.core.servo import observe
        from drake_rodservo.sim.scene import start_positions

        posed = copy.deepcopy(self.s)
        posed.robot.start = list(grip)
        if rod is not None:
            posed.rod = rod
        try:
            q_ur5, angles = start_positions(posed, self.scene.controller_plant, self.scene.rod)
        except ValueError:  # the arm cannot reach it, or the rod cannot take it
            return False
        plant = self.scene.plant
        plant_context = plant.GetMyMutableContextFromRoot(self.context)
        plant.SetPositions(plant_context, self.scene.ur5, q_ur5)
        plant.SetPositions(plant_context, self.scene.rod.instance, angles)
        image = self.scene.diagram.GetOutputPort("color_image").Eval(self.context)
        obs = observe(rgb_frame(image), self.params, self.basis)
        if not obs.valid or obs.visible_fraction < 1.0:
            return False
        geo = rod_geometry(posed.rod)
        base = np.array(self.s.rod.clamp_position)
        pts = chain_points(geo, angles, base, math.radians(self.s.rod.clamp_angle_deg))
        uv = project_to_image(self.s, np.c_[pts, np.full(len(pts), self.s.rod.height)])
        expected = np.linalg.norm(np.diff(uv, axis=0), axis=1).sum()
        seen = np.linalg.norm(np.diff(obs.centerline, axis=0), axis=1).sum()
        return bool(seen >= 0.97 * expected)


def _inside(s: Scenario, xy) -> bool:
    guard = workspace_guard(s)
    d = math.dist(xy, guard.clamp_xy)
    return guard.min_distance + 0.04 <= d <= guard.max_distance - 0.01


def sample_tasks(s: Scenario, cls: str, count: int, seed: int) -> list[dict]:
    """`count` tasks of class `cls`, the same for the same seed (see the module docstring)."""
    spec = CLASSES[cls]
    rng = np.random.default_rng([seed, list(CLASSES).index(cls)])
    clamp = np.array(s.rod.clamp_position)
    tangent = math.radians(s.rod.clamp_angle_deg)
    tasks, seen = [], FullView(s)
    while len(tasks) < count:
        rod = draw_rod(spec["rod"], rng) if "rod" in spec else None
        on = with_rod(s, rod)
        d = rng.uniform(0.15, s.rod.length - s.robot.stretch_margin - 0.01)
        a = tangent + rng.uniform(-0.7, 0.7)
        start_xy = clamp + d * np.array([math.cos(a), math.sin(a)])
        step = rng.uniform(*spec["move"])
        b = rng.uniform(0, 2 * math.pi)
        target_xy = start_xy + step * np.array([math.cos(b), math.sin(b)])
        start_yaw = s.robot.start[2]
        turn = rng.uniform(*spec["yaw_deg"]) * rng.choice([-1.0, 1.0])
        start = (float(start_xy[0]), float(start_xy[1]), float(start_yaw))
        target = (float(target_xy[0]), float(target_xy[1]), float(start_yaw + turn))
        if not (_inside(s, start_xy) and _inside(s, target_xy)):
            continue
        if spec.get("straight_inside") and not all(
            _inside(s, start_xy + f * (target_xy - start_xy)) for f in np.linspace(0, 1, 11)
        ):
            continue
        if not (rod_in_view(on, start) and rod_in_view(on, target)):
            continue
        if not (seen(start, on.rod) and seen(target, on.rod)):
            continue
        task = {"class": cls, "index": len(tasks), "start": start, "target": target}
        tasks.append({**task, "rod": rod} if rod else task)
    return tasks


def task_scenario(base: Scenario, task: dict) -> Scenario:
    s = copy.deepcopy(base)
    s.robot.start = list(task["start"])
    s.task.target = list(task["target"])
    s.task.name = f"{task['class']}_{task['index']:03d}"
    _set_rod(s, task.get("rod"))  # the task's own rod
    if CLASSES[task["class"]]["yaw_deg"][1] > 0 and CLASSES[task["class"]].get("servo_yaw", True):
        s.robot.num_commands = 3
    return validate(s)


def run_task(job: dict) -> dict:
    """One benchmark run (in a worker process): record the target, check it, servo. A task
    that cannot run ends as this task's end (unreached, unobserved, target_refused,
    simulation_failed or task_failed, with its message); the sweep goes on. A target that
    cannot be posed (recording it fails) makes the task ``void``: no servo result."""
    from drake_rodservo.app.own_systems import resolve_systems
    from drake_rodservo.run.servo import run_servo
    from drake_rodservo.run.target import record_target

    s = task_scenario(load_scenario(text=job["scenario"]), job["task"])
    systems = resolve_systems(job.get("systems"))  # one's own, or None: the scenario's
    t0 = time.perf_counter()
    result = {**job["task"], "estimator": job.get("label") or s.estimator.kind,
              "converged": False}  # fmt: skip
    try:
        target = record_target(s)
    except Exception as e:  # not posed: void, unless a bug
        end = _failed_end(e)
        return {**result, **end, "void": end["end_reason"] != "task_failed"}
    result["target_settle_s"] = target.settled_s  # until the rod rested at the target pose
    try:
        if job.get("atlas") is not None and not job["task"].get("rod"):  # (an atlas is of
            # the scenario's rod: a task on a rod of its own servos without it)
            from drake_rodservo.run.atlas import UnreachableTargetError, guided_servo

            try:
                run = guided_servo(s, target, _atlas(s, job["atlas"]), systems=systems)
            except UnreachableTargetError as e:
                return {**result, "end_reason": "unreachable", "message": str(e),
                        "atlas_verdict": "unreachable", "atlas_distance_px": e.verdict.distance_px,
                        "wall_time_s": time.perf_counter() - t0}  # fmt: skip
        else:
            run = run_servo(s, target, systems=systems)
    except Exception as e:
        return {**result, **_failed_end(e)}
    m = run.metrics
    return {
        **result,
        "end_reason": m["end_reason"],
        "converged": m["end_reason"] == "converged",
        "message": m["message"],
        "servo_steps": m["servo_steps"],
        "settling_step": m["settling_step"],
        "initial_error_px": m["initial_error_px"],
        "final_error_px": m["final_error_px"],
        "true_shape_error_mm": m["true_shape_error_m"] * 1e3,
        "holding_error_max_px": m["holding_error_max_px"],
        "holds_resumed": m["holds_resumed"],
        "recoveries": m["recoveries"],
        "probe_steps": m["probe_steps"],
        "min_visible_fraction": m["min_visible_fraction"],
        "partial_view_fraction": m["partial_view_fraction"],
        "lost_frames": m["lost_frames"],
        "approach_steps": m["approach_steps"],
        "approach_saturated_fraction": m["approach_saturated_fraction"],
        "approach_gain_first": m["approach_gain_first"],
        "approach_gain_last": m["approach_gain_last"],
        "held_1s": m["held_1s"],
        "time_to_threshold_s": m["time_to_threshold_s"],
        "jacobian_error_median": m["jacobian_error_median"],
        "jacobian_error_final": m["jacobian_error_final"],
        "simulation_retries": m.get("simulation_retries", 0),
        "wall_time_s": time.perf_counter() - t0,
        **{
            k: m[k]
            for k in (
                "atlas_verdict",
                "atlas_distance_px",
                "guidance_stops",
                "guidance_time_s",
                "guidance_at_rest",
                "guidance_rest_s",
                "after_stall",
            )
            if k in m
        },  # fmt: skip
    }


def _failed_end(e: Exception) -> dict:
    """The end reason and message of a task that raised `e`."""
    from drake_rodservo.core.features import FeatureError
    from drake_rodservo.core.perception import PerceptionError
    from drake_rodservo.run.target import GripNotReachedError
    from drake_rodservo.sim.motion import SimulationError, UnreachableGripError

    for kind, reason in ((GripNotReachedError, "unreached"), (PerceptionError, "unobserved"),
                         ((UnreachableGripError, FeatureError), "target_refused"),
                         (SimulationError, "simulation_failed")):  # fmt: skip
        if isinstance(e, kind):
            return {"end_reason": reason, "message": str(e)}
    # a bug: recorded with the task, the others still run
    return {"end_reason": "task_failed", "message": f"{type(e).__name__}: {e}"}


_ATLASES: dict = {}


def _atlas(s: Scenario, path: str):
    """The atlas file (checked against the task's scene), read once per worker."""
    from drake_rodservo.run.atlas import open_atlas

    if path not in _ATLASES:
        _ATLASES[path] = open_atlas(s, Path(path))
    return _ATLASES[path]


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success rate."""
    if n == 0:
        return (0.0, 1.0)
    ci = binomtest(successes, n).proportion_ci(confidence_level=0.95, method="wilson")
    return (float(ci.low), float(ci.high))


def _median(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else None


def _iqr(values) -> list[float] | None:
    values = [v for v in values if v is not None]
    return [float(np.percentile(values, 25)), float(np.percentile(values, 75))] if values else None


def fmt(v, spec=".2f") -> str:
    """A table's number, "-" where there is none."""
    return "-" if v is None else format(v, spec)


def spread(iqr, spec=".2f") -> str:
    """A table's interquartile range, " (low-high)", empty where there is none."""
    return "" if not iqr else f" ({format(iqr[0], spec)}-{format(iqr[1], spec)})"


def summarize(results: list[dict]) -> dict:
    """Per class: tasks, converged, success rate with its 95 % interval, medians."""
    summary = {}
    for cls in dict.fromkeys(r["class"] for r in results):
        void = [r for r in results if r["class"] == cls and r.get("void")]
        rows = [r for r in results if r["class"] == cls and not r.get("void")]
        ok = [r for r in rows if r["converged"]]
        refused = [r for r in rows if r["end_reason"] == "unreachable"]
        success = refused if cls in REFUSE else ok
        low, high = wilson_interval(len(success), len(rows))
        reasons = dict(Counter(r["end_reason"] for r in rows))
        void_reasons = dict(Counter(r["end_reason"] for r in void))
        summary[cls] = {
            "tasks": len(rows),  # posed: the void ones are not servo tasks
            "void": len(void),  # targets that could not be posed (replaced by the next)
            "void_reasons": void_reasons,
            "converged": len(ok),
            "refused": len(refused),  # before servoing, by the atlas' verdict
            "success": "refused" if cls in REFUSE else "converged",
            "success_rate": len(success) / len(rows) if rows else 0.0,
            "success_rate_ci95": [low, high],
            "end_reasons": reasons,
            "median_servo_steps": _median([r.get("servo_steps") for r in ok]),
            "median_final_error_px": _median([r.get("final_error_px") for r in rows]),
            "median_true_shape_error_mm": _median([r.get("true_shape_error_mm") for r in rows]),
            "median_holding_error_max_px": _median([r.get("holding_error_max_px") for r in ok]),
            # the share of approach steps (before the tolerance) the bound clipped
            "median_approach_saturated_fraction": _median(
                [r.get("approach_saturated_fraction") for r in rows]
            ),
            "median_wall_time_s": _median([r.get("wall_time_s") for r in rows]),
            # the field's protocol (Yu et al. 2023): below the tolerance held for 1 s, the
            # steps and time to the tolerance, the final error with its spread, J's error
            "held_1s": sum(1 for r in rows if r.get("held_1s")),
            "median_approach_steps": _median(
                [r.get("approach_steps") for r in rows if r.get("time_to_threshold_s") is not None]
            ),
            "approach_steps_iqr": _iqr(
                [r.get("approach_steps") for r in rows if r.get("time_to_threshold_s") is not None]
            ),
            "median_time_to_threshold_s": _median([r.get("time_to_threshold_s") for r in rows]),
            "final_error_px_iqr": _iqr([r.get("final_error_px") for r in rows]),
            "median_jacobian_error": _median([r.get("jacobian_error_median") for r in rows]),
            # failed plant steps retried with a finer step (run.servo), over the class
            "simulation_retries": sum(r.get("simulation_retries", 0) for r in rows),
        }
    return summary


def atlas_job(atlas: Path | None) -> dict:
    """What a benchmark task holds of its atlas: the path it is read from and the SHA-256
    of its content (the cache key's part: a replaced atlas file is a new key); none
    without an atlas (the cache keys as before)."""
    from drake_rodservo.app.executor import file_digest

    if atlas is None:
        return {}
    return {"atlas": str(atlas), "atlas_sha256": file_digest(atlas)}


def benchmark(
    base: Scenario,
    classes: list[str],
    count: int,
    seed: int,
    out: Path,
    workers: int | None = None,
    dask: str | None = None,
    atlas: Path | None = None,
    systems=None,
    label: str | None = None,
) -> dict:
    """Sample, run (in parallel), summarise; write summary.json, tasks.json, a table, plots.
    With `atlas` (a file ``rodservo explore`` wrote for this scenario) every task is first
    judged by it and, if reachable, guided (``run.atlas.guided_servo``). `systems`: a
    servo of one's own (a module-level function s -> ServoSystems, or its "module:function"
    reference: app.own_systems) in place of the scenario's; `label`: its name in the
    tables (default the estimator's kind)."""
    from drake_rodservo.app import plots
    from drake_rodservo.app.executor import map_tasks
    from drake_rodservo.app.own_systems import systems_digest, systems_ref

    text = dump_scenario(base)
    own = {}
    if systems is not None:
        ref = systems_ref(systems)
        own = {"systems": ref, "systems_sha256": systems_digest(ref), "label": label or ref}
    label = own.get("label", label) or base.estimator.kind
    if atlas is not None:
        from drake_rodservo.run.atlas import open_atlas

        open_atlas(base, atlas)  # refused here, before any task, if foreign
    with_atlas = atlas_job(atlas)
    t0 = time.perf_counter()
    stats, results, drawn = {"cached": 0}, [], dict.fromkeys(classes, 0)
    cap = math.ceil(MAX_VOID_FRACTION * count)
    while True:  # a void task (its target cannot be posed) is replaced by the class' next
        posed = {cls: sum(1 for r in results if r["class"] == cls and not r.get("void"))
                 for cls in classes}  # fmt: skip
        voids = {cls: drawn[cls] - posed[cls] for cls in classes}
        more = {cls: count - posed[cls] for cls in classes
                if posed[cls] < count and voids[cls] <= cap}  # fmt: skip
        if not more:
            break
        jobs = [{"scenario": text, "task": task, **with_atlas, **own} for cls, n in more.items()
                for task in sample_tasks(base, cls, drawn[cls] + n, seed)[drawn[cls]:]]  # fmt: skip
        for cls, n in more.items():
            drawn[cls] += n
        done: dict = {}
        results += map_tasks(run_task, jobs, workers=workers, dask=dask, cache=out / "cache",
                             desc=f"benchmark {label}", stats=done)  # fmt: skip
        stats["cached"] += done["cached"]
    results.sort(key=lambda r: (classes.index(r["class"]), r["index"]))
    wall = time.perf_counter() - t0
    summary = {
        "estimator": label,
        "systems": own.get("systems"),
        "features": base.features.basis,
        "law": base.controller.law,
        "seed": seed,
        "atlas": None if atlas is None else str(atlas),
        "wall_time_s": wall,
        "cached_runs": stats["cached"],  # results an earlier call computed (the wall time's not)
        "classes": summarize(results),
    }
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "summary.json", json.dumps(summary, indent=2))
    write_text(out / "tasks.json", json.dumps(results, indent=2))
    write_text(out / "scenario.yaml", text)
    write_text(out / "benchmark.md", table(summary))
    plots.plot_benchmark(results, summary, out / "benchmark.png")
    return summary


def _void_cell(c: dict) -> str:
    if not c.get("void"):
        return "-"
    return f"{c['void']} (" + ", ".join(f"{k} {v}" for k, v in c["void_reasons"].items()) + ")"


def table(summary: dict) -> str:
    """The summary as a Markdown table."""

    lines = [
        f"{summary['estimator'].upper()}, {summary['features']} features, law "
        f"{summary['law']}, seed {summary['seed']}, {summary['wall_time_s'] / 60:.1f} min"
        + (f", atlas {summary['atlas']}" if summary.get("atlas") else "")
        + (
            f" ({summary['cached_runs']} results from the cache of an earlier call)"
            if summary.get("cached_runs")
            else ""
        ),
        "",
        "| class | converged | refused | success rate (95 % CI) | median steps | median final px "
        "| median shape error mm | median holding px | median wall s | other ends | void |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cls, c in summary["classes"].items():
        lo, hi = c["success_rate_ci95"]
        others = ", ".join(f"{k} {v}" for k, v in c["end_reasons"].items()
                           if k not in ("converged", "unreachable"))  # fmt: skip
        if c.get("simulation_retries"):  # failed plant steps the run survived (run.servo)
            others = (others + ", " if others else "") + (
                f"{c['simulation_retries']} plant step(s) retried")  # fmt: skip
        lines.append(
            f"| {cls} | {c['converged']}/{c['tasks']} | {c.get('refused', 0)}/{c['tasks']} | "
            f"{c['success_rate']:.2f} "
            f"({lo:.2f}-{hi:.2f}) | {fmt(c['median_servo_steps'], '.0f')} | "
            f"{fmt(c['median_final_error_px'])} | {fmt(c['median_true_shape_error_mm'])} | "
            f"{fmt(c['median_holding_error_max_px'])} | {fmt(c['median_wall_time_s'], '.0f')} | "
            f"{others or '-'} | {_void_cell(c)} |"
        )
    lines.append("")
    lines.append("Success: converged and held; in the unreachable class, refused before "
                 "servoing (by an atlas' verdict). Void: tasks whose target could not be "
                 "posed (recording it failed), each replaced by the class' next task, at most "
                 f"{MAX_VOID_FRACTION:.0%} of a class; not in its count.")  # fmt: skip
    return "\n".join(lines) + "\n"


def compare(
    base: Scenario,
    kinds: list[str],
    classes: list[str],
    count: int,
    seed: int,
    out: Path,
    workers: int | None = None,
    dask: str | None = None,
    atlas: Path | None = None,
    own: dict | None = None,
) -> dict:
    """The same tasks (one seed: the same starts and targets) for several estimators, each
    benchmarked into out/KIND/; then one table (comparison.md), one figure (comparison.png)
    and comparison.json, with a paired Wilcoxon test of each estimator's steps to the
    tolerance against the first estimator's (the reference, ``ukf`` where given). `own`:
    label -> a servo of one's own (``benchmark``'s `systems`), run beside the kinds on the
    same tasks into out/LABEL/."""
    variants = {}
    for kind in kinds:
        variants[kind] = copy.deepcopy(base)
        variants[kind].estimator.kind = kind
    for label, systems in (own or {}).items():
        if label in variants:
            raise ValueError(f"compare: {label!r} names both a kind and a servo of one's own")
        variants[label] = (copy.deepcopy(base), systems)
    reference = "ukf" if "ukf" in kinds else kinds[0]
    return side_by_side(variants, reference, classes, count, seed, out, workers, dask, atlas)


def twin(
    base: Scenario,
    classes: list[str],
    count: int,
    seed: int,
    out: Path,
    workers: int | None = None,
    dask: str | None = None,
    atlas: Path | None = None,
) -> dict:
    """The ideal simulation and its latency twin (sim.twin: old frames, a lagging arm) on
    the same tasks, side by side: what the rig's latency costs."""
    ideal, lagged = copy.deepcopy(base), copy.deepcopy(base)
    ideal.twin.enabled, lagged.twin.enabled = False, True
    return side_by_side({"ideal": ideal, "twin": lagged}, "ideal", classes, count, seed, out,
                        workers, dask, atlas, column="station")  # fmt: skip


def side_by_side(variants: dict, reference: str, classes: list[str], count: int, seed: int,
                 out: Path, workers=None, dask=None, atlas=None,
                 column: str = "estimator") -> dict:  # fmt: skip
    """Each variant (label -> a Scenario, or (Scenario, systems): a servo of one's own, as
    ``benchmark``'s `systems`) benchmarked on the same tasks into out/LABEL/, then paired
    against `reference` (comparison.md, .json, .png)."""
    from drake_rodservo.app import plots

    summaries, results = {}, {}
    for label, variant in variants.items():
        s, systems = variant if isinstance(variant, tuple) else (variant, None)
        summaries[label] = benchmark(validate(s), classes, count, seed, out / label, workers,
                                     dask, atlas, systems=systems,
                                     label=label if systems is not None else None)  # fmt: skip
        results[label] = json.loads((out / label / "tasks.json").read_text())
    data = {"seed": seed, "tasks": count, "reference": reference, "summaries": summaries,
            "paired": paired_steps(results, reference, classes), "column": column}  # fmt: skip
    write_text(out / "comparison.json", json.dumps(data, indent=2))
    write_text(out / "comparison.md", comparison_table(data))
    plots.plot_estimator_comparison(data, out / "comparison.png")
    return data


def paired_steps(results: dict, reference: str, classes: list[str]) -> dict:
    """Per class and estimator: the steps to the tolerance on the tasks both it and the
    reference reached, paired by task (median ratio to the reference, Wilcoxon p)."""
    from scipy.stats import wilcoxon

    def steps(rows, cls):
        return {r["index"]: r["approach_steps"] for r in rows
                if r["class"] == cls and not r.get("void")
                and r.get("time_to_threshold_s") is not None}  # fmt: skip

    paired = {}
    for cls in classes:
        ref = steps(results[reference], cls)
        for kind, rows in results.items():
            if kind == reference:
                continue
            mine = steps(rows, cls)
            both = sorted(set(ref) & set(mine))
            a = np.array([mine[i] for i in both], dtype=float)
            b = np.array([ref[i] for i in both], dtype=float)
            p = None
            if len(both) >= 6 and np.any(a != b):
                p = float(wilcoxon(a, b).pvalue)
            paired[f"{cls}/{kind}"] = {
                "pairs": len(both),
                "median_ratio": float(np.median(a / b)) if len(both) else None,
                "wilcoxon_p": p,
            }
    return paired


def comparison_table(data: dict) -> str:
    """The estimators side by side, a row per class and estimator (Markdown)."""

    ref, column = data["reference"], data.get("column", "estimator")
    lines = [
        f"{column.capitalize()}s on the same tasks (seed {data['seed']}, {data['tasks']} per "
        f"class); paired against {ref.upper()}",
        "",
        f"| class | {column} | converged | held 1 s | median steps to tol (IQR) | median s "
        f"to tol | median final px (IQR) | median J error | steps / {ref.upper()} (p) | "
        "wall min |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    classes = list(next(iter(data["summaries"].values()))["classes"])
    for cls in classes:
        for kind, summary in data["summaries"].items():
            c = summary["classes"][cls]
            pair = data["paired"].get(f"{cls}/{kind}")
            vs = "-" if pair is None or pair["median_ratio"] is None else (
                f"{pair['median_ratio']:.2f} (p {fmt(pair['wilcoxon_p'], '.2g')})")  # fmt: skip
            lines.append(
                f"| {cls} | {kind} | {c['converged']}/{c['tasks']} | {c['held_1s']}/{c['tasks']}"
                f" | {fmt(c['median_approach_steps'], '.0f')}"
                f"{spread(c['approach_steps_iqr'], '.0f')}"
                f" | {fmt(c['median_time_to_threshold_s'], '.1f')}"
                f" | {fmt(c['median_final_error_px'])}{spread(c['final_error_px_iqr'], '.2f')}"
                f" | {fmt(c['median_jacobian_error'])} | {vs}"
                f" | {summary['wall_time_s'] / 60:.1f} |"
            )
    lines += [
        "",
        "Steps to tol: servo steps until the pixel error first fell below "
        "controller.tolerance_px (tasks that reached it). Held 1 s: below it for a camera "
        "second (the field's success rule); converged: the project's (held for "
        "controller.hold_steps). J error: ||J - J*||_F / ||J*||_F against the simulated rod's "
        "true Jacobian (sim.oracle), the median over each run's evaluations, then over runs. "
        "Steps / reference: the median ratio on the tasks both reached, Wilcoxon signed-rank p.",
    ]
    return "\n".join(lines) + "\n"


def kinematic_floor_s(task: dict, v_max: float, v_max_yaw: float) -> float:
    """A task's straight-line time at the bound (s): the longest coordinate's move over its
    per-coordinate velocity bound (x, y at v_max; the yaw at v_max_yaw where it is
    servoed), the time no servo can beat."""
    (x0, y0, yaw0), (x1, y1, yaw1) = task["start"], task["target"]
    floor = max(abs(x1 - x0), abs(y1 - y0)) / v_max
    cls = CLASSES[task["class"]]
    if cls["yaw_deg"][1] > 0 and cls.get("servo_yaw", True):
        floor = max(floor, math.radians(abs(yaw1 - yaw0)) / v_max_yaw)
    return floor


def sweep_scenarios(base: Scenario, kinds: list[str], v: float, twin: bool = False,
                    compensate: bool = False) -> list[tuple[str, Scenario]]:  # fmt: skip
    """The speed sweep's (label, scenario) at the velocity bound v (m/s; the yaw bound
    scaled with it): each estimator on the ideal station; with `twin` also on the latency
    twin ("KIND twin"); with `compensate` too, on the twin with the servo's latency model
    set to the twin's nominal latency ("KIND twin+model": controller.frame_age the mean
    of twin.frame_delay, controller.arm_lag_s twin.command_lag_s; core.latency)."""
    lags = ((False, False),) + (((True, False),) if twin else ()) + (
        ((True, True),) if twin and compensate else ())  # fmt: skip
    made = []
    for kind in kinds:
        for lag, model in lags:
            s = copy.deepcopy(base)
            s.estimator.kind, s.twin.enabled = kind, lag
            if model:
                s.controller.frame_age = float(np.mean(s.twin.frame_delay))
                s.controller.arm_lag_s = float(s.twin.command_lag_s)
            s.controller.v_max = v
            # the yaw bound scaled with it, within its range (0.2 m/s from the default
            # 0.01 and 0.1 rad/s gave 2.0000000000000004, over the range's 2: refused)
            s.controller.v_max_yaw = min(base.controller.v_max_yaw * v / base.controller.v_max,
                                         RANGES["controller.v_max_yaw"][1])  # fmt: skip
            made.append((kind + (" twin" if lag else "") + ("+model" if model else ""), s))
    return made


def speed_sweep(base: Scenario, kinds: list[str], speeds: list[float], classes: list[str],
                count: int, seed: int, out: Path, workers: int | None = None,
                dask: str | None = None, twin: bool = False,
                compensate: bool = False) -> dict:  # fmt: skip
    """The same seeded tasks at several velocity bounds (controller.v_max, m/s; the yaw
    bound scaled with it) for each estimator, each benchmarked into out/vSPEED/KIND/; per
    cell (speed, estimator, class) the tasks held for a camera second (the field's rule),
    the time to the tolerance and its ratio to the task's kinematic floor (its straight
    line at the bound), the final error and J's error against the true Jacobian; written
    as speeds.json, speeds.md and speeds.png. `twin`, `compensate`: the stations beside
    the ideal one (``sweep_scenarios``)."""
    from drake_rodservo.app import plots

    labels = [label for label, _ in sweep_scenarios(base, kinds, 0.01, twin, compensate)]
    cells = []
    for v in speeds:
        for label, s in sweep_scenarios(base, kinds, float(v), twin, compensate):
            folder = out / f"v{v:g}" / label.replace(" ", "_").replace("+", "_")
            benchmark(validate(s), classes, count, seed, folder, workers, dask)
            rows = json.loads((folder / "tasks.json").read_text())
            for cls in classes:
                posed = [r for r in rows if r["class"] == cls and not r.get("void")]
                ratios = [r["time_to_threshold_s"] / kinematic_floor_s(
                    r, s.controller.v_max, s.controller.v_max_yaw) for r in posed
                    if r.get("time_to_threshold_s") is not None]  # fmt: skip
                times = [r.get("time_to_threshold_s") for r in posed]
                cells.append({
                    "v_max": float(v), "estimator": label, "class": cls, "tasks": len(posed),
                    "held_1s": sum(bool(r.get("held_1s")) for r in posed),
                    "converged": sum(bool(r.get("converged")) for r in posed),
                    "median_time_to_tol_s": _median(times), "time_to_tol_iqr_s": _iqr(times),
                    "median_floor_ratio": _median(ratios), "floor_ratio_iqr": _iqr(ratios),
                    "median_final_px": _median([r.get("final_error_px") for r in posed]),
                    "median_jacobian_error": _median(
                        [r.get("jacobian_error_median") for r in posed]),
                    "ends": dict(Counter(r["end_reason"] for r in posed)),
                })  # fmt: skip
    data = {"seed": seed, "tasks": count, "speeds": [float(v) for v in speeds],
            "estimators": labels, "classes": classes, "cells": cells}  # fmt: skip
    write_text(out / "speeds.json", json.dumps(data, indent=2))
    write_text(out / "speeds.md", speed_table(data))
    plots.plot_speed_sweep(data, out / "speeds.png")
    return data


def speed_table(data: dict) -> str:
    """The speed sweep as a Markdown table, a row per speed, estimator and class."""

    lines = [f"The same tasks at each velocity bound (seed {data['seed']}, {data['tasks']} per "
             "class)", "",
             "| v_max m/s | estimator | class | held 1 s | converged | median s to tol (IQR) "
             "| time / kinematic floor (IQR) | median final px | median J error | ends |",
             "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in data["cells"]:
        ends = ", ".join(f"{k} {n}" for k, n in sorted(c["ends"].items()))
        lines.append(
            f"| {c['v_max']:g} | {c['estimator']} | {c['class']} | {c['held_1s']}/{c['tasks']} "
            f"| {c['converged']}/{c['tasks']} | {fmt(c['median_time_to_tol_s'])}"
            f"{spread(c['time_to_tol_iqr_s'])} | {fmt(c['median_floor_ratio'])}"
            f"{spread(c['floor_ratio_iqr'])} | {fmt(c['median_final_px'])} | "
            f"{fmt(c['median_jacobian_error'])} | {ends} |")  # fmt: skip
    lines += ["", "Held 1 s: below controller.tolerance_px for a camera second (the field's "
              "success rule). Kinematic floor: the task's straight-line time at the bound (the "
              "longest coordinate's move over its velocity bound); a ratio of 1 is a servo at "
              "its floor. J error: against the simulated rod's true Jacobian."]  # fmt: skip
    return "\n".join(lines) + "\n"
