"""When a servo run ends, and why (every threshold is a ``controller`` scenario key).

- ``converged``: the RMS pixel distance between B s and B s* stayed below
  tolerance_px for settle_steps steps, and then below it for the hold_steps of holding;
- ``drifted``: it converged, but while holding the error rose above tolerance_px (after
  hold_resumes holds that ended so and resumed the servo: the servo settles again and
  holds again, under the same rules, so that a convergence the rod does not keep is
  neither a success nor the end);
- ``diverged``: the error grew to diverged_ratio times its value at the start of
  servoing and by diverged_px: the Jacobian estimate points the wrong way (fault case 1);
- ``workspace``: the workspace guard clipped a command (with stop_on_clip);
- ``lost_rod``: lost_rod_frames consecutive frames without a usable rod;
- ``stalled``: over stall_window steps the best error improved by less than
  stall_improvement: the target is probably unreachable (fault case 2; the method cannot
  tell feasible shapes);
- ``max_steps``: max_steps servo steps without any of the above;
- ``interrupted``: the user pressed Ctrl-C (what was computed is kept);
- ``simulation_failed``: Drake's physics solver failed, and failed again when retried with
  a finer plant step (plant.retries, run.servo; the message says when);
- ``target_refused`` (a sweep's task, not a run): its target could not be recorded or
  seen (the message says why); the sweep goes on with the other tasks.

The rules run one servo step at a time on a flat state vector (``EndRules``), so that the
Drake supervisor keeps them as discrete state; no pydrake here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

END_REASONS = ("converged", "drifted", "diverged", "workspace", "lost_rod", "stalled",
               "max_steps", "interrupted", "simulation_failed", "target_refused")  # fmt: skip
NOT_ENDED = -1

_WORKSPACE_MESSAGE = "the workspace guard clipped a command (rod stretch or clamp)"


@dataclass(frozen=True)
class EndRuleParams:
    """The end rules' thresholds: the scenario's ``controller`` keys of the same names
    (docs/CONFIG.md), mapped by ``config.build.end_rule_params``."""

    tolerance_px: float
    settle_steps: int
    hold_steps: int
    hold_resumes: int
    stall_window: int
    stall_improvement: float
    max_steps: int
    diverged_ratio: float
    diverged_px: float
    lost_rod_frames: int
    stop_on_clip: bool


class EndRules:
    """The end rules over a run for the thresholds `k` (an EndRuleParams, or any object
    with its fields, such as a scenario's ControllerConfig).

    State layout: steps, first error, steps below tolerance in a row, frames without a rod
    in a row, the least error before the stall window, holding, holding steps, the worst
    holding error, the holds that ended early and resumed the servo, the end code (index
    of END_REASONS, NOT_ENDED), two numbers for its message, and the last stall_window
    errors (a ring).
    """

    NAMES = ("steps", "first", "below", "lost", "min_before", "holding", "hold_count",
             "hold_worst", "resumes", "code", "a", "b")  # fmt: skip
    RING = "recent"  # the name of the last stall_window errors, after NAMES

    def slices(self) -> dict[str, slice]:
        """Each named part of the flat state: one entry per NAMES, then the ring."""
        parts = {name: slice(i, i + 1) for i, name in enumerate(self.NAMES)}
        parts[self.RING] = slice(len(self.NAMES), self.size)
        return parts

    def __init__(self, k):
        self.k = k
        self.index = {name: i for i, name in enumerate(self.NAMES)}
        self.size = len(self.NAMES) + k.stall_window

    def initial(self) -> np.ndarray:
        x = np.zeros(self.size)
        x[self.index["min_before"]] = np.inf
        x[self.index["code"]] = NOT_ENDED
        x[len(self.NAMES) :] = np.inf
        return x

    def get(self, x, name: str) -> float:
        return float(x[self.index[name]])

    def holding(self, x) -> bool:
        return self.get(x, "holding") > 0

    def reason(self, x) -> str | None:
        return self.reason_of(self.get(x, "code"))

    @staticmethod
    def reason_of(code: float) -> str | None:
        """The end reason of an end code (None: not ended)."""
        return None if int(code) == NOT_ENDED else END_REASONS[int(code)]

    def update(
        self, x, error_px: float, valid: bool, clipped: bool, probing: bool = False
    ) -> np.ndarray:
        """The state after a servo step (its reason: ``reason``, its text: ``message``).
        A probe's frames (core.supervisor: scripted, bounded excursions) count only toward
        lost_rod and the workspace: its error is not the servo's. An ended state stays."""
        x, k, i = np.array(x, dtype=float), self.k, self.index
        if self.reason(x) is not None:
            return x

        def end(reason, a=0.0, b=0.0):
            x[i["code"]], x[i["a"]], x[i["b"]] = END_REASONS.index(reason), a, b
            return x

        if probing and not self.holding(x):
            x[i["lost"]] = 0 if valid else x[i["lost"]] + 1
            if x[i["lost"]] >= k.lost_rod_frames:
                return end("lost_rod", x[i["lost"]])
            return end("workspace") if clipped and k.stop_on_clip else x
        if self.holding(x):  # a frame without a rod is lost while holding too
            x[i["lost"]] = 0 if valid else x[i["lost"]] + 1
            if x[i["lost"]] >= k.lost_rod_frames:
                return end("lost_rod", x[i["lost"]])
            x[i["hold_count"]] += 1
            x[i["hold_worst"]] = max(x[i["hold_worst"]], error_px)
            if error_px >= k.tolerance_px and x[i["resumes"]] < k.hold_resumes:
                x[i["resumes"]] += 1  # the shape was not kept: servo on, settle again
                x[i["holding"]] = x[i["hold_count"]] = x[i["hold_worst"]] = x[i["below"]] = 0
                return x
            if x[i["hold_count"]] < k.hold_steps:
                return x
            worst = x[i["hold_worst"]]
            return end("converged" if worst < k.tolerance_px else "drifted", worst)
        x[i["lost"]] = 0 if valid else x[i["lost"]] + 1
        n = int(x[i["steps"]]) + 1
        x[i["steps"]] = n
        if n == 1:
            x[i["first"]] = error_px
        x[i["below"]] = x[i["below"]] + 1 if error_px < k.tolerance_px else 0
        w, ring = k.stall_window, x[len(self.NAMES) :]  # the last w errors
        if n - 1 >= w:  # the error leaving the window joins those before it
            x[i["min_before"]] = min(x[i["min_before"]], ring[(n - 1) % w])
        ring[(n - 1) % w] = error_px
        first = x[i["first"]]
        if x[i["below"]] >= k.settle_steps:
            if k.hold_steps > 0:
                x[i["holding"]] = 1
                return x
            return end("converged")
        if error_px > max(k.diverged_ratio * first, first + k.diverged_px):
            return end("diverged", first, error_px)
        if clipped and k.stop_on_clip:
            return end("workspace")
        if x[i["lost"]] >= k.lost_rod_frames:
            return end("lost_rod", x[i["lost"]])
        if n > w:  # a best error before the window exists
            before, recent = x[i["min_before"]], float(np.min(ring))
            if recent > (1 - k.stall_improvement) * before:
                return end("stalled", recent, before)
        return end("max_steps") if n >= k.max_steps else x

    def _stall_text(self, best: float, before: float, resumes: int = 0) -> str:
        """A stall's message, claiming no more than its errors say: at the tolerance (the
        target reached; settled there and each hold lost, or never kept for settle_steps),
        near it (under twice it), or far from it (then the target is probably unreachable,
        or J poor)."""
        k = self.k
        what = (
            f"no progress in {k.stall_window} steps (best {best:.2f} px vs {before:.2f} px before)"
        )
        if resumes:
            return (f"{what}: the servo settled below the tolerance ({k.tolerance_px} px for "
                    f"{k.settle_steps} steps) {resumes} time{'s' if resumes > 1 else ''}, "
                    "and each hold was lost (the error rose above it while holding); the "
                    "target is reachable, the shape was not kept")  # fmt: skip
        if best < k.tolerance_px:
            return (f"{what}: the tolerance was reached ({best:.2f} px < {k.tolerance_px} px) "
                    f"but the error did not stay below it for {k.settle_steps} steps in a row; "
                    "the target is reachable")  # fmt: skip
        if best < 2 * k.tolerance_px:
            return (f"{what}: within {best / k.tolerance_px:.1f} x the tolerance of the target; "
                    "the last pixel was not closed (feature noise or a poor Jacobian near the "
                    "goal), not evidence that the target is unreachable")  # fmt: skip
        return (f"{what}: the target is probably unreachable (or the Jacobian estimate is "
                "poor); the method cannot tell feasible shapes")  # fmt: skip

    def message(self, x) -> str:
        """Why the run ended (the reason's text, with its numbers)."""
        k, reason, a, b = self.k, self.reason(x), self.get(x, "a"), self.get(x, "b")
        settled = f"pixel error below {k.tolerance_px} px for {k.settle_steps} steps"
        n = int(self.get(x, "resumes"))
        resumed = f", after {n} hold{'s' if n > 1 else ''} the error left" if n else ""
        texts = {
            "converged": settled if k.hold_steps == 0 else (
                f"{settled}, then held {k.hold_steps} steps (holding error at most {a:.2f} px)"
                f"{resumed}"
            ),
            "drifted": f"{settled}, but while holding the error rose to {a:.2f} px "
            f"(tolerance {k.tolerance_px} px){resumed}",
            "diverged": f"the error grew from {a:.1f} px to {b:.1f} px: the Jacobian estimate "
            "drives the rod the wrong way (was babbling skipped?)",
            "workspace": _WORKSPACE_MESSAGE,
            "lost_rod": f"no rod found in {a:.0f} consecutive frames",
            "stalled": self._stall_text(a, b, n),
            "max_steps": f"{k.max_steps} servo steps without converging",
        }  # fmt: skip
        return texts.get(reason, "")
