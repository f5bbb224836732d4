"""The true Jacobian as a LeafSystem: the simulated rod's J = ds/dr (core.oracle).

Simulation only: it reads the plant's ground truth (``true_centerline``), which a real rig
does not have; ``build_closed_loop`` adds it when the scenario asks for the oracle
estimator or for the estimate's error (``estimator.oracle_every``).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_rodservo.core.oracle import OracleError, OracleParams, true_jacobian


class TrueJacobian(LeafSystem):
    """The true J at the rod's present shape, every `period`; NaN where none exists.

    Discrete state: J (p q, rows of J; NaN before the first evaluation or where the statics
    found no shape at a perturbed pose), the frames seen and the count of failed
    evaluations. Its update runs at the camera period like every servo system's (the same
    event times, so adding it changes no other system's trajectory) and evaluates J every
    `params.every` frames (frame 0 first). The output is the state (the J of the last
    evaluation), so it adds no algebraic loop.

    .. pydrake_system::

        name: true_jacobian
        input_ports:
        - true_centerline
        output_ports:
        - true_jacobian
    """

    def __init__(self, params: OracleParams, num_chain_points: int):
        super().__init__()
        self.set_name("true_jacobian")
        self._params = params
        p, q = params.basis.size, len(params.motion_units)
        self._shape = (p, q)
        self.centerline_port = self.DeclareVectorInputPort(
            "true_centerline", BasicVector(np.zeros(2 * num_chain_points))
        )
        self._J = self.DeclareDiscreteState(np.full(p * q, np.nan))
        self._counts = self.DeclareDiscreteState(np.zeros(2))  # frames seen, failures
        self.DeclareStateOutputPort("true_jacobian", self._J)
        self.DeclarePeriodicDiscreteUpdateEvent(params.period, 0.0, self._update)

    @classmethod
    def from_scenario(cls, s, every: int | None = None) -> TrueJacobian:
        """From a scenario; `every` frames between evaluations (default: every frame for
        the oracle estimator, else estimator.oracle_every)."""
        from drake_rodservo.config.build import oracle_params

        return cls(oracle_params(s, every), s.rod.num_links + 2)

    def get_state(self, root_context) -> tuple[np.ndarray, np.ndarray]:
        """(J, [frames seen, failures]) of a Context."""
        context = self.GetMyContextFromRoot(root_context)
        return (np.array(context.get_discrete_state(self._J).get_value()),
                np.array(context.get_discrete_state(self._counts).get_value()))  # fmt: skip

    def set_state(self, root_context, J, counts) -> None:
        """Put (J, [frames seen, failures]) into a Context (a run resumed mid-way)."""
        context = self.GetMyMutableContextFromRoot(root_context)
        context.SetDiscreteState(int(self._J), np.asarray(J, dtype=float))
        context.SetDiscreteState(int(self._counts), np.asarray(counts, dtype=float))

    def failures(self, root_context) -> int:
        """Evaluations that found no shape at a perturbed pose (their J is NaN)."""
        context = self.GetMyContextFromRoot(root_context)
        return int(context.get_discrete_state(self._counts).get_value()[1])

    def _update(self, context, state):
        pr = self._params
        frames, failures = context.get_discrete_state(self._counts).get_value()
        if frames % pr.every == 0:
            points = np.asarray(self.centerline_port.Eval(context)).reshape(-1, 2)
            try:
                J = true_jacobian(pr.geometry, points, pr.project, pr.basis, pr.num_points,
                                  pr.motion_units, pr.step)  # fmt: skip
            except OracleError:
                J, failures = np.full(self._shape, np.nan), failures + 1
            state.get_mutable_vector(self._J).SetFromVector(J.reshape(-1))
        state.get_mutable_vector(self._counts).SetFromVector([frames + 1, failures])
