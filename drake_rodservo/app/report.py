"""One servo task end to end: record the target, servo, write metrics, log and plots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from drake_rodservo.app import plots
from drake_rodservo.config.build import command_bound, motion_units
from drake_rodservo.config.scenario import Scenario, dump_scenario
from drake_rodservo.io.outputs import write_image, write_text
from drake_rodservo.run.frames import ServoResult
from drake_rodservo.run.metrics import jacobian_errors
from drake_rodservo.run.servo import run_servo
from drake_rodservo.run.target import Target, record_target


def run_title(s: Scenario) -> str:
    """A plot's title from the run's own settings."""
    g = s.gain
    gain = g.criterion.upper() + (f" (margin {g.trust_margin:g})" if g.criterion == "trust"
                                  else f" (lambda0 {g.lambda0:g}, {g.scaling})")  # fmt: skip
    return (
        f"{s.task.name}: {s.estimator.kind.upper()}, {gain}, {s.features.basis} "
        f"n={s.features.order}, law {s.controller.law}"
    )


def step_rule(s: Scenario) -> str:
    """What sets a step's size, in words (for dr.png)."""
    g = s.gain
    if g.criterion == "trust":
        return (
            f"trust: lambda puts each approach step at {100 * (1 - g.trust_margin):.0f} % "
            "of the bound (by design, not clipped); near the target lambda falls to eps"
        )
    return (
        f"{g.criterion.upper()}: lambda from eq. (33); a step eq. (30) puts past the bound "
        "is clipped to it"
    )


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
    title = run_title(s)
    plots.plot_error(result.history, out / "error.png", s.controller.tolerance_px, title)
    plots.plot_motion(result.history, out / "dr.png", motion_units(s), bound, title,
                      step_rule(s))  # fmt: skip
    plots.plot_gain(result.history, out / "gain.png", title)
    plots.plot_summary(result.history, result.metrics, out / "summary.png", title,
                       s.controller.tolerance_px, bound, unit)  # fmt: skip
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
