"""The whole closed loop of the paper as one Diagram: camera to robot and back.

```
scene.color_image -> feature_extractor -> features, valid, visible_fraction
features, valid, s* -> servo_supervisor -> error, directive ---------+
features, valid, visible_fraction, directive -> jacobian_estimator -> jacobian
jacobian, controller.command -> servo_supervisor -> motion, active
jacobian, error, active -> gain_adapter -> gain
jacobian, error, gain, motion -> shape_controller -> dr (-> estimator), command -> scene
jacobian_estimator.prediction (from its state) -> feature_extractor.prior
s* -> feature_extractor.target (its curve's length: the rod's length in the image)
scene.command_clipped -> servo_supervisor (the end rules)
scene.true_centerline -> true_jacobian (-> jacobian_estimator.true_jacobian: oracle kind only)
```

Every system updates once per camera period T at offsets 0; the order within a frame is
the dataflow (``sim.systems``). ``connect_servo`` wires the five systems by port names
(for a diagram of one's own). The closed loop exports input ``target`` (s*) and the
outputs named in ``LOGGED``; with ``log=True`` a ``VectorLogSink`` at period T records
each of them (frame k at k T), from which ``run.history.History.from_logs`` builds a run's
history. The scene's evaluation outputs ``true_centerline`` and ``gripper_pose`` are
never read by the servo; ``true_jacobian`` (sim.oracle, where estimator.oracle_every > 0 or
the estimator is the oracle) reads the true centerline: it is the oracle estimator's J and,
logged, the truth the other estimates' error is measured against.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_rodservo.config.build import (
    end_rule_params,
    oracle_frames,
    perception_params,
    servo_params,
)
from drake_rodservo.config.scenario import Scenario
from drake_rodservo.core.servo import ServoState
from drake_rodservo.sim.oracle import TrueJacobian
from drake_rodservo.sim.scene import Scene, build_scene
from drake_rodservo.sim.systems import (
    FeatureExtractor,
    GainAdapter,
    JacobianEstimator,
    ServoSupervisor,
    ShapeController,
    check_wiring,
)

# Exported output -> (system, its port): what a run's history is made of.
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
    "supervisor_status": ("servo_supervisor", "status"),
    "gain": ("gain_adapter", "gain"),
    "dr": ("shape_controller", "dr"),
    "controller_status": ("shape_controller", "status"),
    "command": ("shape_controller", "command"),
    "command_clipped": ("rodservo_scene", "command_clipped"),
    "true_centerline": ("rodservo_scene", "true_centerline"),
    "gripper_pose": ("rodservo_scene", "gripper_pose"),
}


@dataclass
class ServoSystems:
    """The five systems of the servo, each a LeafSystem named after its piece."""

    extractor: FeatureExtractor
    estimator: JacobianEstimator
    supervisor: ServoSupervisor
    adapter: GainAdapter
    controller: ShapeController

    @classmethod
    def from_scenario(cls, s: Scenario) -> ServoSystems:
        """The five systems of scenario s: the scenario's sections mapped onto each
        system's own settings (config.build), the one place a Scenario is read."""
        params = servo_params(s)
        period = params.period
        return cls(
            FeatureExtractor(perception_params(s.perception), params.basis, period),
            JacobianEstimator(
                params.estimator, params.J0, period, params.min_visible_fraction
            ),  # fmt: skip
            ServoSupervisor(params.supervisor(), end_rule_params(s.controller), params.r0),
            GainAdapter(params.adapter, params.p, params.q, period),
            ShapeController(params.control(), params.p),
        )

    def all(self) -> list:
        return [self.extractor, self.estimator, self.supervisor, self.adapter, self.controller]

    def set_state(self, root_context, state: ServoState, frames: int = 0,
                  last_pixel_error: float = float("nan")) -> None:  # fmt: skip
        """Put a core.servo.ServoState (the pure loop's) into the systems' Contexts."""
        self.estimator.set_state(root_context, state.estimator, state.s_prev,
                                 state.dr_since_prev)  # fmt: skip
        self.adapter.set_state(root_context, state.gain)
        self.controller.set_command(root_context, state.command)
        self.supervisor.set_state(root_context, state.supervisor, frames=frames,
                                  last_pixel_error=last_pixel_error)  # fmt: skip

    def get_state(self, root_context) -> ServoState:
        """The systems' state as a core.servo.ServoState."""
        x, s_prev, dr_since = self.estimator.get_state(root_context)
        return ServoState(x, s_prev, dr_since, self.adapter.get_state(root_context),
                          self.controller.get_command(root_context),
                          self.supervisor.get_state(root_context))  # fmt: skip


@dataclass
class ClosedLoop:
    scenario: Scenario
    diagram: Diagram
    scene: Scene | None  # None for a hardware station
    systems: ServoSystems
    period: float
    loggers: dict = field(default_factory=dict)  # LOGGED name -> VectorLogSink
    oracle: TrueJacobian | None = None  # the true Jacobian, where the scenario asks for it
    rebuild: object = None  # s -> the Diagram of scenario s built like this one's (None: rig)

    @property
    def supervisor(self) -> ServoSupervisor:
        return self.systems.supervisor


def connect_servo(builder: DiagramBuilder, systems: ServoSystems) -> None:
    """Wire the five systems to each other by port names (not to a camera or robot)."""
    x, est, sup, gain, ctl = systems.all()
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
    builder.Connect(ctl.GetOutputPort("dr"), est.GetInputPort("dr"))
    builder.Connect(ctl.GetOutputPort("command"), sup.GetInputPort("command"))


def build_closed_loop(s: Scenario, meshcat=None, log: bool = True, station=None) -> ClosedLoop:
    """The closed-loop Diagram for scenario s (see the module docstring). `station`: a
    Diagram with the scene's ports (input command; outputs color_image, command_clipped,
    gripper_pose), e.g. hw.station's rig, in place of the simulated scene (then no truth
    is logged and there is no oracle)."""
    period = 1.0 / s.camera.rate_hz
    scene = build_scene(s, with_camera=True, meshcat=meshcat) if station is None else None
    builder = DiagramBuilder()
    world = builder.AddSystem(scene.diagram if station is None else station)
    systems = ServoSystems.from_scenario(s)
    for system in systems.all():
        builder.AddSystem(system)
    connect_servo(builder, systems)
    builder.Connect(world.GetOutputPort("color_image"), systems.extractor.image_port)
    builder.Connect(systems.controller.GetOutputPort("command"), world.GetInputPort("command"))
    builder.Connect(world.GetOutputPort("command_clipped"),
                    systems.supervisor.GetInputPort("command_clipped"))  # fmt: skip
    builder.ExportInput(systems.supervisor.GetInputPort("target"), "target")
    builder.ConnectInput("target", systems.extractor.GetInputPort("target"))
    by_name = {system.get_name(): system for system in systems.all()}
    by_name[world.get_name()] = world
    logged = {name: (world.get_name() if system == "rodservo_scene" else system, port)
              for name, (system, port) in LOGGED.items()
              if system != "rodservo_scene" or world.HasOutputPort(port)}  # fmt: skip
    oracle = None
    if station is None and oracle_frames(s) > 0:  # the simulation's truth: the oracle
        oracle = builder.AddSystem(TrueJacobian.from_scenario(s))
        builder.Connect(world.GetOutputPort("true_centerline"), oracle.centerline_port)
        if s.estimator.kind == "oracle":  # else only logged: the servo never sees it
            builder.Connect(oracle.GetOutputPort("true_jacobian"),
                            systems.estimator.GetInputPort("true_jacobian"))  # fmt: skip
        by_name[oracle.get_name()] = oracle
        logged["true_jacobian"] = (oracle.get_name(), "true_jacobian")
    loggers = {}
    for name, (system, port) in logged.items():
        output = by_name[system].GetOutputPort(port)
        builder.ExportOutput(output, name)
        if log:
            loggers[name] = LogVectorOutput(output, builder, publish_period=period)
            loggers[name].set_name(f"log_{name}")
    builder.ExportOutput(systems.extractor.GetOutputPort("observation"), "observation")
    builder.ExportOutput(world.GetOutputPort("color_image"), "color_image")
    check_wiring(builder, systems.all())  # a required input left open: named, not defaulted
    diagram = builder.Build()
    diagram.set_name("rodservo_closed_loop")
    rebuild = None if station is not None else (
        lambda s2: build_closed_loop(s2, meshcat=meshcat, log=log).diagram)  # fmt: skip
    return ClosedLoop(s, diagram, scene, systems, period, loggers, oracle, rebuild)
