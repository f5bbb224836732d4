"""``rodservo reproduce``: every experiment of Section IV, repeated, as distributions.

Each configuration runs ``reps`` times (10 in the full plan; in ``--quick`` each servo
configuration once and the circle twice: see PLANS) under seeded
perturbations: the start grip pose jittered within 3 mm, lambda (lambda0) by up to +-1 %,
and the camera's pixel noise (1 grey level) seeded per repetition; a run ends as
max_steps after 900 servo steps (converging runs take 100-500). The perturbation of a
repetition is the same for every estimator and gain criterion (paired comparisons). Three
regimes run side by side: ``paper`` (models/paper.scenarios.yaml: FPS sampling, NURBS
n = 8, the clipped law of eq. 30, no recovery), ``fair`` (the same with the choices the
paper leaves open set in its favour by a stated sweep, models/paper_fair.scenarios.yaml)
and ``default`` (the well-conditioned default scenario); all without the arm rendered, as
the paper assumes a full view.
The estimators' measurement noise of each regime is set by
``rodservo noise`` on a calibration motion from the default start (a straight 2 cm pull),
which is none of the evaluated runs; RLS has no noise setting (forgetting 0.95).

Every run is an independent unit given to the executor (``app.executor``), cached by its
description, so an interrupted reproduction resumes. ``report.write_report`` turns the
results into REPRODUCTION.md: each claim of Section IV with its status.
"""

from __future__ import annotations

import copy
import json
import platform
import time
from datetime import date
from pathlib import Path

import numpy as np

from drake_rodservo.app.regimes import REGIMES, perturbed, regime_scenario

EXPERIMENTS = ("features", "circle", "tasks", "faults", "gains")
ESTIMATORS = ("rls", "lkf", "ukf")
PLANS = {
    "full": {"reps": 10, "circle_reps": 10, "feature_frames": 10000, "circle_steps": 600},
    # quick: a look at every claim, each servo configuration once (six tasks per estimator
    # and regime: six pairs), the circle twice (a claim of one circle run flipped): 8.6 min
    # on 2 cores (2026-12-20; two repetitions took 14.8). Claims decided by few pairs read
    # "not distinguishable" more often: the statuses that need many come from the full plan.
    "quick": {"reps": 1, "circle_reps": 2, "feature_frames": 600, "circle_steps": 300},
    # a few short runs, for the test of the executors and the report
    "tiny": {"reps": 1, "circle_reps": 1, "feature_frames": 6, "circle_steps": 8},
}


def plan_units(plan: str, only=EXPERIMENTS) -> list[dict]:
    """The units of a plan: JSON-able descriptions of independent work. A servo unit runs
    every configuration (estimator, fault case, gain criterion) of one perturbed task, so
    they share its target recording: {"runs": {config: metrics}}."""
    from drake_rodservo.app.experiments import FAULTS, GAIN_SETTINGS, TASKS

    p, tiny = PLANS[plan], plan == "tiny"
    reps = range(p["reps"])
    tasks = TASKS[:1] if tiny else TASKS
    units = []
    if "features" in only:
        units.append({"exp": "features", "frames": p["feature_frames"], "tiny": tiny})
    for regime in REGIMES:
        if "circle" in only:
            units += [
                {
                    "exp": "circle",
                    "regime": regime,
                    "rep": r,
                    "steps": p["circle_steps"],
                    "tiny": tiny,
                }
                for r in range(p["circle_reps"])
            ]
        if "tasks" in only:
            units += [
                {
                    "exp": "tasks",
                    "regime": regime,
                    "task": t.name,
                    "rep": r,
                    "tiny": tiny,
                    "configs": list(ESTIMATORS),
                }
                for t in tasks
                for r in reps
            ]
        if "faults" in only:
            units += [
                {"exp": "faults", "regime": regime, "rep": r, "tiny": tiny, "configs": list(FAULTS)}
                for r in reps
            ]
        if "gains" in only:
            units += [
                {
                    "exp": "gains",
                    "regime": regime,
                    "rep": r,
                    "tiny": tiny,
                    "configs": [g[0] for g in GAIN_SETTINGS],
                }
                for r in reps
            ]
    return units


def _servo_metrics(m: dict) -> dict:
    keys = (
        "end_reason",
        "servo_steps",
        "settling_step",
        "final_error_px",
        "smoothness_m",
        "final_gain",
        "saturated_fraction",
        "max_abs_dr_m",
        "recoveries",
        "T2_prior_mean_px",
        "T2_posterior_mean_px",
        "approach_steps",
        "approach_saturated_fraction",
        "approach_gain_first",
        "approach_gain_last",
        "reached_tolerance",
        "final_error_features",
        "theorem1_radius",
        "gain_rate_small_error",
        "gain_rate_large_error",
    )
    out = {k: m.get(k) for k in keys}
    out["true_shape_error_mm"] = m["true_shape_error_m"] * 1e3
    return out


def _shapes(history, target, transitions: int = 3) -> dict:
    """Fig. 16's centerlines (image px, rounded to 0.1): the first servo frame, a few
    transitions, the last frame and the target."""
    servo = np.nonzero(history.servo & history.valid)[0]
    if len(servo) == 0:
        return {}
    picks = np.linspace(servo[0], servo[-1], transitions + 2).round().astype(int)

    def line(k):
        return np.round(history.centerline[k].reshape(-1, 2), 1).tolist()

    return {
        "initial": line(picks[0]),
        "transitions": [line(k) for k in picks[1:-1]],
        "final": line(picks[-1]),
        "target": np.round(np.asarray(target.centerline), 1).tolist(),
    }


def run_unit(unit: dict) -> dict:
    """One run of the reproduction (in a worker process); its result depends on unit only.
    A unit whose target or scene cannot be had (a refusal of the perception or the
    features, a failed simulation, an unreachable grip) is recorded with its error and no
    runs; the reproduction goes on and the report counts it."""
    from drake_rodservo.core.features import FeatureError
    from drake_rodservo.core.perception import PerceptionError
    from drake_rodservo.run.target import GripNotReachedError
    from drake_rodservo.sim.motion import SimulationError, UnreachableGripError

    try:
        return _run_unit(unit)
    except (PerceptionError, FeatureError, SimulationError, GripNotReachedError,
            UnreachableGripError) as e:  # fmt: skip
        empty = {"estimators": []} if unit["exp"] == "circle" else {"runs": {}}
        return {**empty, "error": f"{type(e).__name__}: {str(e)[:300]}"}


def _run_unit(unit: dict) -> dict:
    from drake_rodservo.app import experiments as ex
    from drake_rodservo.run.servo import run_servo, run_servos
    from drake_rodservo.run.target import record_target

    if unit["exp"] == "features":
        return _features(unit)
    s = regime_scenario(unit["regime"], unit["tiny"])
    # No claim of Section IV reads the simulated rod's true Jacobian: its evaluations (a
    # static equilibrium every 10 frames, 1.3 ms a frame on average) are spared; the servo
    # runs bit for bit the same without them.
    s.estimator.oracle_every = 0
    if unit["exp"] == "circle":
        s = perturbed(s, ("circle", unit["regime"]), unit["rep"])
        return {"estimators": ex.jacobian_circle_rows(s, unit["steps"])}
    if unit["exp"] == "tasks":
        task = next(t for t in ex.TASKS if t.name == unit["task"])
        st = perturbed(ex.for_task(s, task), ("tasks", unit["regime"], task.name), unit["rep"])
        target = record_target(st)
        configs = []
        for kind in unit["configs"]:
            configs.append(copy.deepcopy(st))
            configs[-1].estimator.kind = kind
        results = run_servos(configs, target)  # one babbling for all (same results)
        out = {
            "runs": {
                k: _servo_metrics(r.metrics) for k, r in zip(unit["configs"], results, strict=True)
            }
        }
        if unit["rep"] == 0:  # the shapes of Fig. 16, once per task
            out["shapes"] = {k: _shapes(r.history, target)
                             for k, r in zip(unit["configs"], results, strict=True)}  # fmt: skip
        return out
    if unit["exp"] == "faults":
        st = perturbed(ex.for_task(s, ex.TASKS[0]), ("faults", unit["regime"]), unit["rep"])
        st.estimator.seed = unit["rep"]  # the random J0 of fault 1
        runs, targets = {}, {}
        for case in unit["configs"]:
            f, grip = ex.fault_case(st, case)
            if tuple(grip) not in targets:
                targets[tuple(grip)] = record_target(f, grip=grip)
            runs[case] = _servo_metrics(run_servo(f, targets[tuple(grip)]).metrics)
        return {"runs": runs}
    if unit["exp"] == "gains":
        st = perturbed(ex.for_task(s, ex.TASKS[1]), ("gains", unit["regime"]), unit["rep"])
        target = record_target(st)
        results = run_servos([ex.gain_scenario(st, label) for label in unit["configs"]], target)
        return {
            "runs": {
                k: _servo_metrics(r.metrics) for k, r in zip(unit["configs"], results, strict=True)
            }
        }
    raise ValueError(f"exp: unknown experiment {unit['exp']!r}")


def _features(unit: dict) -> dict:
    """IV-B: reconstruction error (all points, and held out: fit on the even-indexed points,
    measure at the odd ones), and fit time, of every basis and order."""
    from drake_rodservo.app.experiments import FEATURE_VARIANTS, observe_centerlines
    from drake_rodservo.core.features import (
        FeatureBasis,
        FeatureError,
        fit_batch,
        fit_batch_normal_equations,
    )

    s = regime_scenario("paper", unit["tiny"])  # the paper's perception (FPS sampling)
    points, rhos = observe_centerlines(s, unit["frames"])
    rows = []
    for label, name, kw in FEATURE_VARIANTS:
        for n in range(2, 13):
            basis = FeatureBasis(name, n, degree=min(3, n - 1), **kw)
            t0 = time.perf_counter()
            _, residuals = fit_batch(points, rhos, basis)
            elapsed = (time.perf_counter() - t0) / len(points)
            try:
                _, literal = fit_batch_normal_equations(points, rhos, basis)
                literal_error = float(np.mean(literal))
            except FeatureError:  # (B^T B) singular to working precision (cond > 1 / eps)
                literal_error = None
            s_even, _ = fit_batch(points[:, ::2], rhos[:, ::2], basis)
            held = []
            for k in range(len(points)):
                recon = basis.matrix(rhos[k, 1::2]) @ s_even[k].reshape(-1, 2)
                held.append(np.mean(np.linalg.norm(points[k, 1::2] - recon, axis=1)))
            rows.append(
                {
                    "basis": label,
                    "order": n,
                    "mean_error_px": float(np.mean(residuals)),
                    "error_iqr_px": [
                        float(np.percentile(residuals, 25)),
                        float(np.percentile(residuals, 75)),
                    ],
                    "held_out_error_px": float(np.median(held)),
                    "literal_eq7_error_px": literal_error,  # (B^T B)^-1 B^T c, explicitly
                    "fit_time_us": elapsed * 1e6,
                }
            )
    return {"frames": int(len(points)), "rows": rows}


def unit_cost(unit: dict) -> float:
    """A unit's expected run time, relative: servo runs in it, the paper regime's runs
    about twice as long (they seldom converge and end by the stall rule)."""
    if unit["exp"] == "features":
        return unit["frames"] / 100
    if unit["exp"] == "circle":
        return unit["steps"] / 300
    return len(unit["configs"]) * (2.0 if unit["regime"] == "paper" else 1.0)


def reproduce(plan: str, only, out: Path, workers=None, dask=None, cache: Path | None = None,
              peers: dict | None = None):  # fmt: skip
    """Run a plan (see PLANS) over the executor; write results.json, figures, REPRODUCTION.md
    (with `peers`, the comparison.json of ``rodservo benchmark --estimator ...``, as its
    section on the estimators beside their peers)."""
    from drake_rodservo.app.executor import cache_file, default_workers, map_tasks
    from drake_rodservo.app.reproduction_report import write_report

    units = plan_units(plan, only)
    cached = 0 if cache is None else sum(cache_file(cache, u).is_file() for u in units)
    t0, seconds = time.perf_counter(), []
    results = map_tasks(
        run_unit,
        units,
        workers=workers,
        dask=dask,
        cache=cache,
        desc=f"reproduce {plan}",
        cost=unit_cost,
        seconds=seconds,
    )
    wall = time.perf_counter() - t0
    meta = {
        "command": f"rodservo reproduce{' --quick' if plan == 'quick' else ''}"
        + (f" --only {' '.join(only)}" if tuple(only) != EXPERIMENTS else ""),
        "plan": plan,
        "date": date.today().isoformat(),
        "machine": f"{platform.system()} {platform.machine()}, {default_workers()} cores, "
        f"Python {platform.python_version()}",
        "workers": workers or (default_workers() if dask is None else f"dask {dask}"),
        "wall_time_s": wall,
        "runs": len(units),
        "cached_runs": cached,  # results an earlier call computed (resumed from the cache)
        # the sum of the units' times in their workers: about the time with one worker
        "unit_time_s": sum(x for x in seconds if x is not None),
        "unit_times_s": seconds,
        # what the report needs to know of each regime's scenario
        "regimes": list(REGIMES),
        "recovery_attempts": {r: regime_scenario(r).recovery.max_attempts for r in REGIMES},
        "gain_scaling": {r: regime_scenario(r).gain.scaling for r in REGIMES},
    }
    out.mkdir(parents=True, exist_ok=True)
    data = {"meta": meta, "units": units, "results": results}
    if peers is not None:
        data["peers"] = peers
    (out / "reproduction_results.json").write_text(json.dumps(data, indent=1))
    write_report(data, out)
    return data
