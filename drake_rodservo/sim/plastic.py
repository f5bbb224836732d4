"""The rod's plastic bending as a Drake system (core.plasticity): the rest angles it keeps.

``PlasticRod`` reads the plant's rod state (joint angles and rates), applies the
elastoplastic return mapping every ``period`` and outputs the PD stiffness' desired state
[theta_p, 0] (the plant's desired-state input for the rod), in place of the constant rest
angles of an elastic rod. Discrete state: ``rest`` theta_p (N) and ``plastic`` alpha (N).
Off (rod.yield_stress 0) the scene keeps the elastic rod's constant source, bit for bit.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_rodservo.core.plasticity import plastic_step


class PlasticRod(LeafSystem):
    """.. pydrake_system::

    name: plastic_rod
    input_ports:
    - rod_state
    output_ports:
    - desired_state
    """

    def __init__(self, stiffness, rest_angles, yield_moment: float, hardening: float,
                 period: float):  # fmt: skip
        super().__init__()
        self.set_name("plastic_rod")
        n = len(rest_angles)
        self._k = np.broadcast_to(np.asarray(stiffness, dtype=float), (n,)).copy()
        self._yield, self._hardening = float(yield_moment), float(hardening)
        self.state_port = self.DeclareVectorInputPort("rod_state", BasicVector(2 * n))
        self._rest = self.DeclareDiscreteState(np.asarray(rest_angles, dtype=float))
        self._plastic = self.DeclareDiscreteState(np.zeros(n))
        self.DeclareVectorOutputPort("desired_state", 2 * n, self._calc_desired,
                                     prerequisites_of_calc={self.xd_ticket()})  # fmt: skip
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def rest_angles(self, root_context) -> np.ndarray:
        context = self.GetMyContextFromRoot(root_context)
        return np.array(context.get_discrete_state(self._rest).get_value())

    def _calc_desired(self, context, output):
        rest = context.get_discrete_state(self._rest).get_value()
        output.SetFromVector(np.r_[rest, np.zeros(len(rest))])

    def _update(self, context, state):
        n = len(self._k)
        theta = self.state_port.Eval(context)[:n]
        rest, alpha = plastic_step(theta, context.get_discrete_state(self._rest).get_value(),
                                   context.get_discrete_state(self._plastic).get_value(),
                                   self._k, self._yield, self._hardening)  # fmt: skip
        state.get_mutable_vector(self._rest).SetFromVector(rest)
        state.get_mutable_vector(self._plastic).SetFromVector(alpha)
