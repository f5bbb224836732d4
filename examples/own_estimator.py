"""An estimator of one's own, outside the package, benchmarked beside the UKF on the same tasks.

    .venv/bin/python examples/own_estimator.py [--tasks 3] [--seed 13] [--out out/own]

The estimator is a scaled secant update: after each motion dr with feature change ds,

    J <- J + rate (ds - J dr) (D dr)^T / (dr^T D dr),   D = diag(1 / sqrt(g)),

g the motion energy accumulated per coordinate (AdaGrad's scaling, Duchi et al. 2011): a
coordinate the servo rarely moves gets the larger share of a correction. With rate 1 it
satisfies the secant condition J dr = ds as Broyden's update does, in another direction.
It is a core estimator (``core.estimators.EstimatorBase``, no pydrake), run in the loop
by the package's own ``JacobianEstimator`` system; ``make_systems`` puts it into the
scenario's five systems. The benchmark gives it the History, metrics, end rules, retry,
table and figure that the UKF gets.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drake_rodservo.config.build import load_scenario, servo_params
from drake_rodservo.core.estimators import EstimatorBase
from drake_rodservo.servo.loop import ServoSystems
from drake_rodservo.servo.systems import JacobianEstimator


@dataclass(frozen=True, kw_only=True)
class ScaledSecant(EstimatorBase):
    """The scaled secant update of the module docstring; P holds g on its diagonal."""

    rate: float = 1.0

    @property
    def covariance_size(self) -> int:
        return self.q

    def _step(self, x, P, ds, dr, weight):
        g = np.diag(P) + weight * dr**2
        d_dr = dr / np.sqrt(g)
        J = x.reshape(self.p, self.q)
        J = J + self.rate * weight * np.outer(ds - J @ dr, d_dr) / float(dr @ d_dr)
        return J.reshape(-1), np.diag(g)

    def inflate(self, state, factor):
        """A recovery forgets the accumulated motion: the next corrections are large."""
        x, _ = self.unpack(np.asarray(state, dtype=float))
        return self._pack(x, self.initial_covariance * np.eye(self.q))


def make_systems(s) -> ServoSystems:
    """The scenario's five systems with the scaled secant estimator."""
    p = servo_params(s)
    e = s.estimator
    estimator = ScaledSecant(p=p.p, q=p.q, initial_covariance=e.initial_covariance,
                             min_motion=e.min_motion)  # fmt: skip
    system = JacobianEstimator(estimator, p.J0, p.period, p.min_visible_fraction)
    return ServoSystems.from_scenario(s, estimator=system)


def main() -> None:
    from drake_rodservo.app.benchmark import compare

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=3, help="tasks per class")
    parser.add_argument("--seed", type=int, default=13, help="seed of the tasks")
    parser.add_argument("--class", dest="classes", nargs="+", default=["small", "large"])
    parser.add_argument("--out", type=Path, default=Path("out/own_estimator"))
    args = parser.parse_args()
    data = compare(load_scenario(), ["ukf"], args.classes, args.tasks, args.seed, args.out,
                   own={"scaled_secant": make_systems})  # fmt: skip
    print((args.out / "comparison.md").read_text())
    print(f"results in {args.out}/ ({len(data['summaries'])} estimators)")


if __name__ == "__main__":
    main()
