"""LeafSystems of the servo loop: estimator, gain adapter, babbling, controller, command.

All update at the camera period T from discrete state, with offsets that pipeline one
frame through the loop within a period (see closed_loop.py). Motions dr are in controller
units (``controller.motion_unit`` metres each); only CartesianCommand converts to metres.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_rodservo.control import ControlError, bound_command, damped_command
from drake_rodservo.estimators import EstimatorError
from drake_rodservo.gains import GainAdapter, GainError


class JacobianEstimatorSystem(LeafSystem):
    """Features s_k and the last motion dr_k-1 -> estimate of J (eq. 15-21).

    .. pydrake_system::

        name: JacobianEstimatorSystem
        input_ports:
        - features
        - valid
        - dr
        output_ports:
        - jacobian
        - prediction_error
        - updated
    """

    def __init__(self, estimator, J0: np.ndarray, period: float, offset: float):
        super().__init__()
        self._est = estimator
        p, q = estimator.p, estimator.q
        self.features_port = self.DeclareVectorInputPort("features", p)
        self.valid_port = self.DeclareVectorInputPort("valid", 1)
        self.dr_port = self.DeclareVectorInputPort("dr", q)
        self._state = self.DeclareDiscreteState(estimator.initial_state(J0))
        self._s_prev = self.DeclareDiscreteState(p)
        self._has_prev = self.DeclareDiscreteState(1)
        self._jacobian = self.DeclareDiscreteState(np.asarray(J0, dtype=float).reshape(-1))
        self._t2 = self.DeclareDiscreteState(1)  # ||ds - J_k-1 dr|| of eq. (24), a priori
        self._updated = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._update)
        self.DeclareStateOutputPort("jacobian", self._jacobian)
        self.DeclareStateOutputPort("prediction_error", self._t2)
        self.DeclareStateOutputPort("updated", self._updated)

    def _update(self, context, state):
        state.get_mutable_vector(self._updated).SetAtIndex(0, 0.0)
        if self.valid_port.Eval(context)[0] < 0.5:
            return
        s = np.asarray(self.features_port.Eval(context))
        had_prev = state.get_vector(self._has_prev).GetAtIndex(0) > 0.5
        s_prev = np.array(state.get_vector(self._s_prev).value())  # a copy: overwritten next
        state.get_mutable_vector(self._s_prev).SetFromVector(s)
        state.get_mutable_vector(self._has_prev).SetAtIndex(0, 1.0)
        if not had_prev:
            return
        dr = np.asarray(self.dr_port.Eval(context))
        ds = s - s_prev
        est_state = np.array(state.get_vector(self._state).value())
        J_prior = self._est.jacobian(est_state)
        try:
            new_state, updated = self._est.update(est_state, ds, dr)
        except EstimatorError:
            return  # a NaN upstream: keep the last estimate
        if updated:
            state.get_mutable_vector(self._t2).SetAtIndex(0, np.linalg.norm(ds - J_prior @ dr))
            state.get_mutable_vector(self._state).SetFromVector(new_state)
            state.get_mutable_vector(self._jacobian).SetFromVector(
                self._est.jacobian(new_state).reshape(-1)
            )
            state.get_mutable_vector(self._updated).SetAtIndex(0, 1.0)


class GainAdapterSystem(LeafSystem):
    """J, s, s* -> lambda_k = max(eps, lambda_k-1 - d grad H) (eq. 33) while servoing.

    .. pydrake_system::

        name: GainAdapterSystem
        input_ports:
        - jacobian
        - features
        - target
        - valid
        - babbling
        output_ports:
        - gain
    """

    def __init__(self, adapter: GainAdapter, p: int, q: int, period: float, offset: float):
        super().__init__()
        self._adapter = adapter
        self._shape = (p, q)
        self.jacobian_port = self.DeclareVectorInputPort("jacobian", p * q)
        self.features_port = self.DeclareVectorInputPort("features", p)
        self.target_port = self.DeclareVectorInputPort("target", p)
        self.valid_port = self.DeclareVectorInputPort("valid", 1)
        self.babbling_port = self.DeclareVectorInputPort("babbling", 1)
        self._gain = self.DeclareDiscreteState([adapter.lambda0])
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._update)
        self.DeclareStateOutputPort("gain", self._gain)

    def _update(self, context, state):
        if self.valid_port.Eval(context)[0] < 0.5 or self.babbling_port.Eval(context)[0] > 0.5:
            return
        J = np.asarray(self.jacobian_port.Eval(context)).reshape(self._shape)
        e = np.asarray(self.features_port.Eval(context)) - self.target_port.Eval(context)
        lam = state.get_vector(self._gain).GetAtIndex(0)
        try:
            state.get_mutable_vector(self._gain).SetAtIndex(0, self._adapter.step(lam, J, e))
        except (GainError, np.linalg.LinAlgError):
            return  # keep lambda


def babbling_offsets(steps: int, amplitude: float, yaw_amplitude: float, q: int) -> np.ndarray:
    """Offsets (steps + 1, q) from the start pose along a closed babbling loop.

    The grip point runs once around a circle of radius `amplitude` through the start pose;
    with q = 3 the yaw swings by +-yaw_amplitude twice. The loop ends where it began.
    """
    theta = 2 * np.pi * np.arange(steps + 1) / max(steps, 1)
    offsets = np.c_[amplitude * (np.cos(theta) - 1), amplitude * np.sin(theta)]
    if q == 3:
        offsets = np.c_[offsets, yaw_amplitude * np.sin(2 * theta)]
    return offsets


class BabblingSource(LeafSystem):
    """Small motions around the start pose for the first `steps` periods (Remark 2).

    .. pydrake_system::

        name: BabblingSource
        output_ports:
        - dr
        - active
    """

    def __init__(self, offsets: np.ndarray, period: float, offset: float):
        super().__init__()
        self._increments = np.diff(offsets, axis=0)
        q = offsets.shape[1]
        self._step = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._update)
        ticket = {self.xd_ticket()}
        self.DeclareVectorOutputPort("dr", q, self._calc_dr, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("active", 1, self._calc_active, prerequisites_of_calc=ticket)

    def _k(self, context) -> int:
        return int(context.get_discrete_state(self._step).GetAtIndex(0))

    def _calc_dr(self, context, output):
        k = self._k(context)
        output.SetFromVector(
            self._increments[k] if k < len(self._increments) else 0 * output.value()
        )

    def _calc_active(self, context, output):
        output.SetAtIndex(0, float(self._k(context) < len(self._increments)))

    def _update(self, context, state):
        k = self._k(context)
        state.get_mutable_vector(self._step).SetAtIndex(0, min(k + 1, len(self._increments)))


class ShapeServoController(LeafSystem):
    """e = s - s*, J, lambda -> dr = bound(-(lambda I + J^T J)^-1 J^T e) (eq. 30).

    While babbling is active it passes the babbling motion (bounded the same way); with an
    invalid frame or a singular Phi it commands no motion and sets `hold`.

    .. pydrake_system::

        name: ShapeServoController
        input_ports:
        - features
        - valid
        - jacobian
        - gain
        - target
        - babbling_dr
        - babbling
        output_ports:
        - dr
        - error
        - saturated
        - hold
        - babbled
    """

    def __init__(self, p: int, q: int, bound, period: float, offset: float):
        super().__init__()
        self._shape, self._bound = (p, q), np.broadcast_to(np.asarray(bound, float), (q,))
        self.features_port = self.DeclareVectorInputPort("features", p)
        self.valid_port = self.DeclareVectorInputPort("valid", 1)
        self.jacobian_port = self.DeclareVectorInputPort("jacobian", p * q)
        self.gain_port = self.DeclareVectorInputPort("gain", 1)
        self.target_port = self.DeclareVectorInputPort("target", p)
        self.babbling_dr_port = self.DeclareVectorInputPort("babbling_dr", q)
        self.babbling_port = self.DeclareVectorInputPort("babbling", 1)
        self._dr = self.DeclareDiscreteState(q)
        self._error = self.DeclareDiscreteState(p)
        self._saturated = self.DeclareDiscreteState(1)
        self._hold = self.DeclareDiscreteState(1)
        self._babbled = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._update)
        for name, index in (
            ("dr", self._dr),
            ("error", self._error),
            ("saturated", self._saturated),
            ("hold", self._hold),
            ("babbled", self._babbled),
        ):
            self.DeclareStateOutputPort(name, index)

    def _update(self, context, state):
        e = np.asarray(self.features_port.Eval(context)) - self.target_port.Eval(context)
        state.get_mutable_vector(self._error).SetFromVector(e)
        hold = 0.0
        babbling = self.babbling_port.Eval(context)[0] > 0.5
        state.get_mutable_vector(self._babbled).SetAtIndex(0, float(babbling))
        if babbling:
            dr = np.asarray(self.babbling_dr_port.Eval(context))
        elif self.valid_port.Eval(context)[0] < 0.5:
            dr, hold = np.zeros(self._shape[1]), 1.0
        else:
            J = np.asarray(self.jacobian_port.Eval(context)).reshape(self._shape)
            try:
                dr = damped_command(J, e, self.gain_port.Eval(context)[0])  # eq. (30)
            except ControlError:
                dr, hold = np.zeros(self._shape[1]), 1.0
        dr, saturated = bound_command(dr, self._bound)
        state.get_mutable_vector(self._dr).SetFromVector(dr)
        state.get_mutable_vector(self._saturated).SetAtIndex(0, float(saturated))
        state.get_mutable_vector(self._hold).SetAtIndex(0, hold)


class CartesianCommand(LeafSystem):
    """dr_k (controller units) -> r_k = r_k-1 + motion_unit dr_k (metres, radians).

    .. pydrake_system::

        name: CartesianCommand
        input_ports:
        - dr
        output_ports:
        - command
    """

    def __init__(self, r0: np.ndarray, motion_unit: float, period: float, offset: float):
        super().__init__()
        self._unit = motion_unit
        self.dr_port = self.DeclareVectorInputPort("dr", len(r0))
        self._r = self.DeclareDiscreteState(np.asarray(r0, dtype=float))
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._update)
        self.DeclareStateOutputPort("command", self._r)

    def _update(self, context, state):
        r = np.array(context.get_discrete_state(self._r).value())
        state.get_mutable_vector(self._r).SetFromVector(r + self._unit * self.dr_port.Eval(context))
