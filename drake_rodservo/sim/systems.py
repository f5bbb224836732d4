"""The servo loop's two LeafSystems: thin shells around the pure cores.

- ``FeatureExtractor``: camera image (and, for a partial view, the controller's
  prediction of the features as the prior) -> Observation (centerline, rho, features s,
  valid, visible fraction), by ``core.servo.observe``; a cached output, computed when
  someone asks (the controller, once per camera period), so the camera renders only at
  the control rate.
- ``ServoController``: one periodic update at the camera period that calls
  ``core.servo.step`` on the current observation; its ``ServoState`` and the last
  ``StepOut`` live in the Context (abstract state), its ``ServoParams`` too (an abstract
  parameter: ``set_params`` servos with others in a built diagram), and its outputs are
  read from them
  (never fed through from the inputs). The loop's order is the order of the code in
  ``step``: no stage offsets.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from drake_rodservo.core.features import FeatureBasis
from drake_rodservo.core.perception import PerceptionParams
from drake_rodservo.core.servo import (
    Observation,
    ServoParams,
    ServoState,
    StepOut,
    curve_length,
    initial_state,
    observe,
    prediction,
    step,
)


class FeatureExtractor(LeafSystem):
    """RGBA camera image -> Observation (eq. 1 centerline, eq. 7 features, valid).

    .. pydrake_system::

        name: FeatureExtractor
        input_ports:
        - color_image
        - prior (optional)
        - target (optional)
        output_ports:
        - observation
        - features
        - valid
    """

    def __init__(self, perception: PerceptionParams, basis: FeatureBasis, camera=None):
        """`camera(image, time) -> RGB array`: the camera's delivery of a rendered frame
        (e.g. sim.scene.camera_frame with noise); None takes the image as rendered."""
        super().__init__()
        self._perception, self._basis, self._camera = perception, basis, camera
        self.image_port = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U())
        )
        # The features this frame should show (NaN: none); unconnected: no prior.
        self.prior_port = self.DeclareVectorInputPort("prior", basis.size)
        # s*: its curve's length is the rod's length in the image (for partial views).
        self.target_port = self.DeclareVectorInputPort("target", basis.size)
        self.observation_port = self.DeclareAbstractOutputPort(
            "observation",
            lambda: AbstractValue.Make(Observation.invalid(basis.size, perception.num_points, "")),
            self._calc_observation,
        )
        ticket = {
            self.input_port_ticket(self.image_port.get_index()),
            self.input_port_ticket(self.prior_port.get_index()),
            self.input_port_ticket(self.target_port.get_index()),
        }
        self.DeclareVectorOutputPort(
            "features", basis.size, self._calc_features, prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort("valid", 1, self._calc_valid, prerequisites_of_calc=ticket)

    def _calc_observation(self, context, output):
        image = self.image_port.Eval(context)
        rgb = (
            np.asarray(image.data)
            if self._camera is None
            else self._camera(image, context.get_time())
        )
        prior = self.prior_port.Eval(context) if self.prior_port.HasValue(context) else None
        length = None  # 24 us a frame: not worth a cache beside the Context
        if self.target_port.HasValue(context):
            length = curve_length(self.target_port.Eval(context), self._basis)
        output.set_value(observe(rgb, self._perception, self._basis, prior, length))

    def _calc_features(self, context, output):
        output.SetFromVector(self.observation_port.Eval(context).features)

    def _calc_valid(self, context, output):
        output.SetAtIndex(0, float(self.observation_port.Eval(context).valid))


class ServoController(LeafSystem):
    """Observation s_k, target s* -> command r_k, every camera period (core.servo.step).

    .. pydrake_system::

        name: ServoController
        input_ports:
        - observation
        - target
        output_ports:
        - command
        - dr
        - jacobian
        - gain
        - prediction
        - step
    """

    def __init__(self, params: ServoParams, period: float):
        """`params`: the default of the context's parameter (``set_params`` changes it)."""
        super().__init__()
        self._p, self._q = p, q = params.p, params.q
        self._params = self.DeclareAbstractParameter(AbstractValue.Make(params))
        self.observation_port = self.DeclareAbstractInputPort(
            "observation", AbstractValue.Make(Observation.invalid(p, 2, ""))
        )
        self.target_port = self.DeclareVectorInputPort("target", p)
        self._servo_state = self.DeclareAbstractState(AbstractValue.Make(initial_state(params)))
        self._last = self.DeclareAbstractState(AbstractValue.Make(_NoStepYet()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        ticket = {self.all_state_ticket()}
        for name, size, calc in (
            ("command", q, self._calc_command),
            ("dr", q, self._calc_dr),
            ("jacobian", p * q, self._calc_jacobian),
            ("gain", 1, self._calc_gain),
            ("prediction", p, self._calc_prediction),
        ):
            self.DeclareVectorOutputPort(name, size, calc, prerequisites_of_calc=ticket)
        self.DeclareAbstractOutputPort(
            "step",
            lambda: AbstractValue.Make(_NoStepYet()),
            self._calc_step,
            prerequisites_of_calc=ticket,
        )

    def params(self, context) -> ServoParams:
        return context.get_abstract_parameter(self._params).get_value()

    def set_params(self, context, params: ServoParams) -> None:
        """Servo with other parameters (estimator, gain criterion, ...) in this context,
        without building another diagram, from their initial state (the estimator's state
        is laid out by its kind); the feature and command sizes must stay."""
        if (params.p, params.q) != (self._p, self._q):
            raise ValueError(
                f"set_params: {params.p} features and {params.q} commands, but this "
                f"controller was built for {self._p} and {self._q}"
            )
        context.get_mutable_abstract_parameter(self._params).set_value(params)
        context.get_mutable_abstract_state(self._servo_state).set_value(initial_state(params))
        context.get_mutable_abstract_state(self._last).set_value(_NoStepYet())

    def servo_state(self, context) -> ServoState:
        return context.get_abstract_state(self._servo_state).get_value()

    def last_step(self, context) -> tuple[StepOut, Observation] | None:
        """This period's StepOut and the Observation it used (None before the first)."""
        value = context.get_abstract_state(self._last).get_value()
        return None if isinstance(value, _NoStepYet) else value

    def _update(self, context, state):
        obs = self.observation_port.Eval(context)
        s_k = obs.features if obs.valid else None
        new, out = step(
            self.params(context),
            self.servo_state(context),
            s_k,
            self.target_port.Eval(context),
            obs.visible_fraction,
        )
        state.get_mutable_abstract_state(self._servo_state).set_value(new)
        state.get_mutable_abstract_state(self._last).set_value((out, obs))

    def _calc_command(self, context, output):
        output.SetFromVector(self.servo_state(context).command)

    def _calc_dr(self, context, output):
        last = self.last_step(context)
        output.SetFromVector(np.zeros(self._q) if last is None else last[0].dr)

    def _calc_jacobian(self, context, output):
        J = self.params(context).estimator.jacobian(self.servo_state(context).estimator)
        output.SetFromVector(J.reshape(-1))

    def _calc_gain(self, context, output):
        output.SetAtIndex(0, self.servo_state(context).gain)

    def _calc_prediction(self, context, output):
        s = prediction(self.params(context), self.servo_state(context))
        output.SetFromVector(np.full(self._p, np.nan) if s is None else s)

    def _calc_step(self, context, output):
        last = self.last_step(context)
        output.set_value(_NoStepYet() if last is None else last)


class _NoStepYet:
    """Marker value of the controller's last-step state before its first update."""
