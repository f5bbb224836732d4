"""The closed loop of the paper as one Diagram: a station's camera to its robot and back.

```
station.color_image -> feature_extractor -> features, valid, visible_fraction
features, valid, s* -> servo_supervisor -> error, directive ---------+
features, valid, visible_fraction, directive -> jacobian_estimator -> jacobian
jacobian, controller.command -> servo_supervisor -> motion, active, progress
jacobian, error, active -> gain_adapter -> gain
jacobian, error, gain, motion -> shape_controller -> dr (-> estimator), command -> station
jacobian_estimator.prediction (from its state) -> feature_extractor.prior
s* -> feature_extractor.target (its curve's length: the rod's length in the image)
servo_supervisor.progress, station.command_clipped -> end_rules -> status (the monitor)
station.true_jacobian -> jacobian_estimator.true_jacobian (an estimator that asks for it)
```

Every system updates once per camera period T at offsets 0; the order within a frame is
the dataflow (``servo.systems``). ``connect_servo`` wires the six systems by port names
(for a diagram of one's own); ``build_closed_loop(station, systems)`` wires them to a
station (``servo.station``: the simulated scene, the rig or a recording) and is pure
wiring: it builds nothing of its own. ``ServoSystems.from_scenario(s, estimator=...)``
makes the six systems of a scenario, any of them replaced by one's own. The closed loop
exports input ``target`` (s*) and the outputs named in ``LOGGED`` that exist; with
``log=True`` a ``VectorLogSink`` at period T records each of them (frame k at k T), from
which ``run.history.History.from_logs`` builds a run's history. The station's
``true_centerline``, ``gripper_pose`` and ``true_jacobian`` are logged where the station
has them and never read by the servo, but for ``true_jacobian`` by an estimator whose
``uses_true_jacobian`` is true (the oracle kind).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_rodservo.config.build import (
    camera_period,
    end_rule_params,
    perception_params,
    servo_params,
)
from drake_rodservo.config.scenario import Scenario
from drake_rodservo.core.servo import ServoState
from drake_rodservo.servo.station import Station
from drake_rodservo.servo.systems import (
    EndRuleMonitor,
    FeatureExtractor,
    GainAdapter,
    JacobianEstimator,
    ServoSupervisor,
    ShapeController,
    check_wiring,
)

STATION = "station"  # LOGGED's name for the station's own outputs

# Exported output -> (system, its port): what a run's history is made of (the station's
# outputs where the station has them).
LOGGED = {
    "features": ("feature_extractor", "features"),
    "valid": ("feature_extractor", "valid"),
    "visible_fraction": ("feature_extractor", "visible_fraction"),
    "centerline": ("feature_extractor", "centerline"),
    "rho": ("feature_extractor", "rho"),
    "jacobian": ("jacobian_estimator", "jacobian"),
    "estimator_diagnostics": ("jacobian_estimator", "diagnostics"),
    "error": ("servo_supervisor", "error"),
    "pixel_error": ("servo_supervisor", "pixel_error"),
    "supervisor_status": ("end_rules", "status"),
    "gain": ("gain_adapter", "gain"),
    "dr": ("shape_controller", "dr"),
    "controller_status": ("shape_controller", "status"),
    "command": ("shape_controller", "command"),
    "command_clipped": (STATION, "command_clipped"),
    "true_centerline": (STATION, "true_centerline"),
    "gripper_pose": (STATION, "gripper_pose"),
    "true_jacobian": (STATION, "true_jacobian"),
}


@dataclass
class ServoSystems:
    """The servo's systems, each a LeafSystem named after its piece: the card's four
    (extractor, estimator, gain adapter, controller) and, beyond the paper, the
    supervisor's motion modes and the end rules."""

    extractor: FeatureExtractor
    estimator: JacobianEstimator
    supervisor: ServoSupervisor
    adapter: GainAdapter
    controller: ShapeController
    end_rules: EndRuleMonitor

    @classmethod
    def from_scenario(cls, s: Scenario, **replacements) -> ServoSystems:
        """The systems of scenario s: the scenario's sections mapped onto each system's
        own settings (config.build), the one place a Scenario is read. `replacements`:
        systems of one's own in place of the defaults, by field name (``extractor``,
        ``estimator``, ``supervisor``, ``adapter``, ``controller``, ``end_rules``); each
        keeps the default's name and ports (``servo.systems``)."""
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(replacements) - set(names))
        if unknown:
            raise TypeError(f"ServoSystems.from_scenario: no system {', '.join(unknown)} to "
                            f"replace (these are: {', '.join(names)})")  # fmt: skip
        params = servo_params(s)
        period = params.period
        makers = {
            "extractor": lambda: FeatureExtractor(perception_params(s.perception),
                                                  params.basis, period),
            "estimator": lambda: JacobianEstimator(params.estimator, params.J0, period,
                                                   params.min_visible_fraction),
            "supervisor": lambda: ServoSupervisor(params.supervisor(), params.r0),
            "adapter": lambda: GainAdapter(params.adapter, params.p, params.q, period),
            "controller": lambda: ShapeController(params.control(), params.p),
            "end_rules": lambda: EndRuleMonitor(end_rule_params(s.controller), period),
        }  # fmt: skip
        return cls(**{name: replacements.get(name) or makers[name]() for name in names})

    def all(self) -> list:
        return [getattr(self, f.name) for f in fields(self)]

    def set_state(self, root_context, state: ServoState, frames: int = 0,
                  last_pixel_error: float = float("nan")) -> None:  # fmt: skip
        """Put a core.servo.ServoState (the pure loop's) into the systems' Contexts."""
        self.estimator.set_state(root_context, state.estimator, state.s_prev,
                                 state.dr_since_prev)  # fmt: skip
        self.adapter.set_state(root_context, state.gain)
        self.controller.set_command(root_context, state.command, state.arm)
        self.supervisor.set_state(root_context, state.supervisor)
        self.end_rules.set_state(root_context, frames=frames,
                                 last_pixel_error=last_pixel_error)  # fmt: skip

    def get_state(self, root_context) -> ServoState:
        """The systems' state as a core.servo.ServoState."""
        x, s_prev, dr_since = self.estimator.get_state(root_context)
        arm = getattr(self.controller, "get_arm_state", lambda context: None)(root_context)
        return ServoState(x, s_prev, dr_since, self.adapter.get_state(root_context),
                          self.controller.get_command(root_context),
                          self.supervisor.get_state(root_context), arm)  # fmt: skip


@dataclass
class ClosedLoop:
    """A built closed loop: its Diagram, the station and systems in it, and its loggers."""

    scenario: Scenario
    diagram: Diagram
    station: Station
    systems: ServoSystems
    period: float
    loggers: dict = field(default_factory=dict)  # LOGGED name -> VectorLogSink

    @property
    def end_rules(self) -> EndRuleMonitor:
        """The run's end: frames, end reason and message, the monitor."""
        return self.systems.end_rules


def connect_servo(builder: DiagramBuilder, systems: ServoSystems) -> None:
    """Wire the servo's systems to each other by port names (not to a camera or robot)."""
    x, est, sup, gain, ctl, end = systems.all()
    for name in ("features", "valid"):
        builder.Connect(x.GetOutputPort(name), sup.GetInputPort(name))
        builder.Connect(x.GetOutputPort(name), est.GetInputPort(name))
    builder.Connect(x.GetOutputPort("visible_fraction"), est.GetInputPort("visible_fraction"))
    builder.Connect(x.GetOutputPort("seen"), sup.GetInputPort("seen"))
    builder.Connect(est.GetOutputPort("prediction"), x.GetInputPort("prior"))
    builder.Connect(sup.GetOutputPort("directive"), est.GetInputPort("directive"))
    for system in (sup, gain, ctl):
        builder.Connect(est.GetOutputPort("jacobian"), system.GetInputPort("jacobian"))
    for system in (gain, ctl):
        builder.Connect(sup.GetOutputPort("error"), system.GetInputPort("error"))
    builder.Connect(sup.GetOutputPort("active"), gain.GetInputPort("active"))
    builder.Connect(sup.GetOutputPort("motion"), ctl.GetInputPort("motion"))
    builder.Connect(gain.GetOutputPort("gain"), ctl.GetInputPort("gain"))
    # the motion the next frame shows (dr itself but with the arm model; a controller of
    # one's own without that port gives its dr)
    seen = "seen_dr" if ctl.HasOutputPort("seen_dr") else "dr"
    builder.Connect(ctl.GetOutputPort(seen), est.GetInputPort("dr"))
    builder.Connect(ctl.GetOutputPort("command"), sup.GetInputPort("command"))
    builder.Connect(sup.GetOutputPort("progress"), end.GetInputPort("progress"))


def build_closed_loop(s: Scenario, station: Station, systems: ServoSystems,
                      log: bool = True) -> ClosedLoop:  # fmt: skip
    """The closed-loop Diagram of `systems` around `station` (see the module docstring);
    `s`: the scenario they were made from (its camera period paces the loggers)."""
    period = camera_period(s)
    builder = DiagramBuilder()
    world = builder.AddSystem(station.diagram)
    for system in systems.all():
        builder.AddSystem(system)
    connect_servo(builder, systems)
    builder.Connect(world.GetOutputPort("color_image"), systems.extractor.image_port)
    builder.Connect(systems.controller.GetOutputPort("command"), world.GetInputPort("command"))
    builder.Connect(world.GetOutputPort("command_clipped"),
                    systems.end_rules.GetInputPort("command_clipped"))  # fmt: skip
    if world.HasOutputPort("true_jacobian") and getattr(
            systems.estimator, "uses_true_jacobian", False):  # fmt: skip
        builder.Connect(world.GetOutputPort("true_jacobian"),
                        systems.estimator.GetInputPort("true_jacobian"))  # fmt: skip
    builder.ExportInput(systems.supervisor.GetInputPort("target"), "target")
    builder.ConnectInput("target", systems.extractor.GetInputPort("target"))
    by_name = {system.get_name(): system for system in systems.all()}
    loggers = {}
    for name, (system, port) in LOGGED.items():
        source = world if system == STATION else by_name[system]
        if not source.HasOutputPort(port):
            continue
        output = source.GetOutputPort(port)
        builder.ExportOutput(output, name)
        if log:
            loggers[name] = LogVectorOutput(output, builder, publish_period=period)
            loggers[name].set_name(f"log_{name}")
    builder.ExportOutput(systems.extractor.GetOutputPort("observation"), "observation")
    builder.ExportOutput(world.GetOutputPort("color_image"), "color_image")
    check_wiring(builder, systems.all())  # a required input left open: named, not defaulted
    diagram = builder.Build()
    diagram.set_name("rodservo_closed_loop")
    return ClosedLoop(s, diagram, station, systems, period, loggers)
