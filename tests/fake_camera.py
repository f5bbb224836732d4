"""A Drake stand-in for the scene and the extractor: features from the held command.

``FeatureStream`` reads the controller's ``command`` (r_k-1) and outputs the features a
fake rod shows there (``rod.features(r)``), spoiled on chosen frames, as the extractor's
``features``, ``valid`` and ``visible_fraction`` would be. A rod with branches keeps its
branch in discrete state (latched each frame), so a frame's features are computed once
whatever reads them. ``servo_diagram`` wires it to the servo's four numeric systems.
"""

import numpy as np
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from drake_rodservo.config.build import end_rule_params
from drake_rodservo.core.control import ERROR_POINTS
from drake_rodservo.servo.loop import ServoSystems, connect_servo
from drake_rodservo.servo.systems import (
    EndRuleMonitor,
    GainAdapter,
    JacobianEstimator,
    ServoSupervisor,
    ShapeController,
)


def seen_for(visible: float) -> np.ndarray:
    """A partial view's seen mask: the first `visible` of the curve seen, the rest hidden."""
    grid = np.linspace(0.0, 1.0, ERROR_POINTS)
    return (grid <= visible + 1e-12).astype(float) if visible < 1.0 else np.ones(ERROR_POINTS)


class FeatureStream(LeafSystem):
    """command r -> features s = rod(r, branch), valid, visible_fraction, frame by frame.

    `spoil(k, s) -> (s or None, visible)`: frame k's features as seen (None: no rod)."""

    def __init__(self, rod, r0, period, spoil=None):
        super().__init__()
        self.set_name("feature_stream")
        self._rod, self._period, self._spoil = rod, period, spoil
        p = len(rod.features(r0))
        self.command_port = self.DeclareVectorInputPort("command", BasicVector(np.asarray(r0)))
        self.DeclareVectorInputPort("prior", p)  # the estimator's prediction: unused
        self._branch = self.DeclareDiscreteState([0.0])
        self.DeclareVectorOutputPort("features", p, lambda c, o: o.SetFromVector(self._seen(c)[0]))
        self.DeclareVectorOutputPort("valid", 1, lambda c, o: o.SetAtIndex(0, self._seen(c)[1]))
        self.DeclareVectorOutputPort(
            "visible_fraction", 1, lambda c, o: o.SetAtIndex(0, self._seen(c)[2])
        )
        self.DeclareVectorOutputPort(
            "seen", ERROR_POINTS, lambda c, o: o.SetFromVector(seen_for(self._seen(c)[2]))
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def frame(self, context) -> int:
        return int(round(context.get_time() / self._period))

    def _branch_after(self, context) -> bool:
        r = self.command_port.Eval(context)
        return bool(self._rod.branch(r, context.get_discrete_state(self._branch)[0] > 0.5))

    def _seen(self, context):
        r = self.command_port.Eval(context)
        s = self._rod.features_on(r, self._branch_after(context))
        visible = 1.0
        if self._spoil is not None:
            s, visible = self._spoil(self.frame(context), s)
        if s is None:
            return np.zeros(len(self._rod.s0)), 0.0, 0.0
        return s, 1.0, visible

    def _update(self, context, state):
        state.get_mutable_vector(self._branch).SetAtIndex(0, float(self._branch_after(context)))


LOGGED = {
    "dr": ("shape_controller", "dr"),
    "command": ("shape_controller", "command"),
    "status": ("shape_controller", "status"),
    "jacobian": ("jacobian_estimator", "jacobian"),
    "diagnostics": ("jacobian_estimator", "diagnostics"),
    "gain": ("gain_adapter", "gain"),
    "error": ("servo_supervisor", "error"),
    "pixel_error": ("servo_supervisor", "pixel_error"),
    "supervisor_status": ("end_rules", "status"),
}


def servo_diagram(params, controller_config, rod, target, spoil=None):
    """The numeric servo systems fed by a FeatureStream, with loggers at the period."""

    builder = DiagramBuilder()
    estimator = JacobianEstimator(params.estimator, params.J0, params.period,
                                  params.min_visible_fraction)  # fmt: skip
    supervisor = ServoSupervisor(params.supervisor(), params.r0)
    adapter = GainAdapter(params.adapter, params.p, params.q, params.period)
    controller = ShapeController(params.control(), params.p)
    end_rules = EndRuleMonitor(end_rule_params(controller_config), params.period)
    systems = [estimator, supervisor, adapter, controller, end_rules]
    stream = FeatureStream(rod, params.r0, params.period, spoil)
    servo = ServoSystems(stream, estimator, supervisor, adapter, controller, end_rules)
    for system in servo.all():
        builder.AddSystem(system)
    connect_servo(builder, servo)
    builder.Connect(controller.GetOutputPort("command"), stream.command_port)
    s_star = builder.AddSystem(ConstantVectorSource(np.asarray(target, dtype=float)))
    builder.Connect(s_star.get_output_port(), supervisor.GetInputPort("target"))
    by_name = {system.get_name(): system for system in systems}
    logs = {name: LogVectorOutput(by_name[system].GetOutputPort(port), builder, params.period)
            for name, (system, port) in LOGGED.items()}  # fmt: skip
    return builder.Build(), servo, logs
