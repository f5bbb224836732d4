"""When a servo run ends, and why (every threshold is a ``controller`` scenario key).

- ``converged``: the RMS pixel distance between B s and B s* stayed below
  tolerance_px for settle_steps steps, and then below it for the hold_steps of holding;
- ``drifted``: it converged, but while holding the error rose above tolerance_px;
- ``diverged``: the error grew to diverged_ratio times its value at the start of
  servoing and by diverged_px: the Jacobian estimate points the wrong way (fault case 1);
- ``workspace``: the workspace guard clipped a command (with stop_on_clip);
- ``lost_rod``: lost_rod_frames consecutive frames without a usable rod;
- ``stalled``: over stall_window steps the best error improved by less than
  stall_improvement: the target is probably unreachable (fault case 2; the method cannot
  tell feasible shapes);
- ``max_steps``: max_steps servo steps without any of the above;
- ``interrupted``: the user pressed Ctrl-C (what was computed is kept);
- ``simulation_failed``: Drake's physics solver failed (the message says when).
"""

from __future__ import annotations

from drake_rodservo.config.scenario import ControllerConfig

END_REASONS = ("converged", "drifted", "diverged", "workspace", "lost_rod", "stalled",
               "max_steps", "interrupted", "simulation_failed")  # fmt: skip


def end_check(
    k: ControllerConfig, errors_px: list[float], servo_steps: int, lost: int, clipped: bool
) -> tuple[str | None, str]:
    """(end reason, message) after a servo step, or (None, "") to go on."""
    if len(errors_px) >= k.settle_steps and max(errors_px[-k.settle_steps :]) < k.tolerance_px:
        return "converged", f"pixel error below {k.tolerance_px} px for {k.settle_steps} steps"
    if errors_px[-1] > max(k.diverged_ratio * errors_px[0], errors_px[0] + k.diverged_px):
        return "diverged", (
            f"the error grew from {errors_px[0]:.1f} px to {errors_px[-1]:.1f} px: the Jacobian "
            "estimate drives the rod the wrong way (was babbling skipped?)"
        )
    if clipped and k.stop_on_clip:
        return "workspace", "the workspace guard clipped a command (rod stretch or clamp)"
    if lost >= k.lost_rod_frames:
        return "lost_rod", f"no rod found in {lost} consecutive frames"
    w = k.stall_window
    if servo_steps > w:  # a best error before the window exists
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


class RunEnd:
    """The end rules over a run, one servo step at a time, with the holding phase."""

    def __init__(self, k: ControllerConfig):
        self.k = k
        self.errors_px: list[float] = []
        self.lost = 0
        self.hold_errors_px: list[float] = []
        self.converged_message: str | None = None

    @property
    def holding(self) -> bool:
        return self.converged_message is not None

    def update(
        self, error_px: float, valid: bool, clipped: bool, probing: bool = False
    ) -> tuple[str | None, str]:
        """(end reason, message) after a servo step, or (None, "") to go on. A probe's
        frames (core.servo: scripted, bounded excursions) count only toward lost_rod and
        the workspace: its error is not the servo's, it neither stalls nor diverges."""
        k = self.k
        if probing and not self.holding:
            self.lost = 0 if valid else self.lost + 1
            if self.lost >= k.lost_rod_frames:
                return "lost_rod", f"no rod found in {self.lost} consecutive frames"
            if clipped and k.stop_on_clip:
                return "workspace", "the workspace guard clipped a command (rod stretch or clamp)"
            return None, ""
        if self.holding:
            self.hold_errors_px.append(error_px)
            if len(self.hold_errors_px) < k.hold_steps:
                return None, ""
            worst = max(self.hold_errors_px)
            if worst < k.tolerance_px:
                return "converged", (
                    f"{self.converged_message}, then held {k.hold_steps} steps "
                    f"(holding error at most {worst:.2f} px)"
                )
            return "drifted", (
                f"{self.converged_message}, but while holding the error rose to "
                f"{worst:.2f} px (tolerance {k.tolerance_px} px)"
            )
        self.lost = 0 if valid else self.lost + 1
        self.errors_px.append(error_px)
        reason, message = end_check(k, self.errors_px, len(self.errors_px), self.lost, clipped)
        if reason == "converged" and k.hold_steps > 0:
            self.converged_message = message
            return None, ""
        return reason, message
