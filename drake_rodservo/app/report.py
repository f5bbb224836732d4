"""One servo task end to end: record the target, servo, write metrics, log and plots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from drake_rodservo.app import plots
from drake_rodservo.config.build import command_bound, motion_units
from drake_rodservo.config.scenario import Scenario, dump_scenario
from drake_rodservo.io.outputs import write_image, write_text
from drake_rodservo.run.metrics import jacobian_errors
from drake_rodservo.run.servo import ServoResult, run_servo
from drake_rodservo.run.target import Target, record_target


def save_result(s: Scenario, target: Target, result: ServoResult, out: Path) -> dict:
    """Write metrics.json, history.npz, scenario.yaml and the plots of a run into out/."""
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "metrics.json", json.dumps(result.metrics, indent=2))
    write_text(out / "scenario.yaml", dump_scenario(s))
    known = {} if target.true_centerline is None else {
        "target_true_centerline": target.true_centerline}  # fmt: skip
    result.history.save(
        out / "history.npz",
        target_features=target.features,
        target_centerline=target.centerline,
        **known,
    )
    unit = s.controller.motion_unit
    bound = command_bound(s)[0] * unit  # the x, y bound of one period (m)
    title = f"{s.task.name}: {s.estimator.kind.upper()}, {s.gain.criterion.upper()}"
    plots.plot_error(result.history, out / "error.png", s.controller.tolerance_px, title)
    plots.plot_motion(result.history, out / "dr.png", motion_units(s), bound)
    plots.plot_gain(result.history, out / "gain.png")
    plots.plot_image_shapes(result.history, target.centerline, out / "shapes.png", title=title)
    plots.plot_estimator_metrics(
        {s.estimator.kind.upper(): (result.history.T1, result.history.prediction_error)},
        out / "estimator.png",
        f"{title}: T1, T2 (a priori) of eq. (24)",
    )
    true_final = result.history.true_centerline[-1].reshape(-1, 2)
    true_start = result.history.true_centerline[0].reshape(-1, 2)
    shapes, labels = [true_start, true_final], ["start", "final"]
    if target.true_centerline is not None:  # unknown for a target from an image
        shapes, labels = shapes + [target.true_centerline], labels + ["target"]
    plots.plot_world_shapes(
        shapes,
        out / "world_shapes.png",
        s,
        labels=labels,
        title="True rod shapes (evaluation only)",
    )
    errors = jacobian_errors(result.history)
    if np.isfinite(errors).any():
        plots.plot_jacobian_error(errors, result.history, out / "jacobian_error.png",
                                  f"{title}: the estimate against the true J")  # fmt: skip
    write_image(out / "target.png", target.image)
    return result.metrics


def run_task(s: Scenario, out: Path, meshcat=None, target: Target | None = None) -> dict:
    """Record task.target's s* (unless given), servo to it from robot.start, save all."""
    target = record_target(s) if target is None else target
    result = run_servo(s, target, meshcat=meshcat)
    return save_result(s, target, result, Path(out))
