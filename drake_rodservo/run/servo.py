"""A shape-servo run: servo from robot.start to a recorded target through the camera.

A target is a grip pose (Section IV-D, ``run.target``): the robot first drives there open
loop and the image gives s*; then the closed loop (``servo.loop`` around the simulated
station, ``sim.station``) starts from robot.start, from a default Context, and uses the
image alone. ``run_loop`` is the one frame runner of every run, simulated or on the rig
(``run.hardware``). Drake's loggers record every frame (``run.history.History.from_logs``);
the end rules (``core.end_rules``, servo.systems.EndRuleMonitor) and the station's faults end the
simulation through the Simulator's monitor.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.systems.analysis import InitializeParams, Simulator
from pydrake.systems.framework import EventStatus

from drake_rodservo.config.build import feature_basis, motion_units, servo_params
from drake_rodservo.config.scenario import Scenario, dump_scenario
from drake_rodservo.core.servo import initial_state, step
from drake_rodservo.io import signals
from drake_rodservo.io.outputs import write_image
from drake_rodservo.run.history import History
from drake_rodservo.run.metrics import run_metrics
from drake_rodservo.run.target import (  # noqa: F401 (record_target: re-export)
    Target,
    record_target,
    with_learned_colors,
)
from drake_rodservo.run.threads import single_threaded
from drake_rodservo.servo.loop import ClosedLoop, ServoSystems, build_closed_loop
from drake_rodservo.sim.motion import SceneRun, SimulationError
from drake_rodservo.sim.scene import build_scene, rgb_frame
from drake_rodservo.sim.station import make_sim_station


@dataclass
class ServoResult:
    end_reason: str
    message: str
    history: History = field(repr=False)
    metrics: dict = field(default_factory=dict)
    exit_code: int | None = None  # of the signal that interrupted the run (130, 143, 129)


SystemsFactory = Callable[[Scenario], ServoSystems]
"""How a runner makes the servo's systems for a scenario: ``ServoSystems.from_scenario``
by default, or one's own (``lambda s: ServoSystems.from_scenario(s, estimator=...)``)."""


def build_loop(s: Scenario, systems: SystemsFactory | None = None, meshcat=None,
               log: bool = True) -> ClosedLoop:  # fmt: skip
    """The simulated closed loop of scenario s: its station (sim.station) and `systems(s)`
    (default: the scenario's own)."""
    make = ServoSystems.from_scenario if systems is None else systems
    return build_closed_loop(s, make_sim_station(s, meshcat), make(s), log)


def loop_rebuilder(systems: SystemsFactory | None = None, meshcat=None, log: bool = True):
    """s -> the Diagram of scenario s built like build_loop's (the retry's rebuild)."""
    return lambda s2: build_loop(s2, systems, meshcat, log).diagram


def run_servo(s: Scenario, target: Target, meshcat=None, on_step=None,
              frames_dir: Path | None = None, on_frame=None,
              systems: SystemsFactory | None = None) -> ServoResult:  # fmt: skip
    """Servo from robot.start to target.features through the camera; log every frame.

    `on_step(frame, {"pixel_error": px})` is called after each frame; `on_frame(k, rgb)`
    with every camera frame the servo saw (frame k, an RGB uint8 array) as the extractor
    saw it; with `frames_dir`, those frames are saved there (frame_00000.png, ...).
    `systems(s)`: the servo's systems (default the scenario's; one's own estimator, gain
    rule or controller: ``ServoSystems.from_scenario(s, estimator=...)``). BLAS and
    OpenCV run on this thread meanwhile (``run.threads.single_threaded``: their pools' idle
    threads slowed the renderer and the perception).
    """
    s = with_learned_colors(s)
    with single_threaded():
        loop = build_loop(s, systems, meshcat)
        context = loop.diagram.CreateDefaultContext()
        loop.diagram.GetInputPort("target").FixValue(context, target.features)
        return run_loop(loop, context, target, loop_rebuilder(systems, meshcat),
                        on_step=on_step, on_frame=frame_saver(frames_dir, on_frame))  # fmt: skip


def frame_saver(frames_dir: Path | None, on_frame=None):
    """`on_frame`, with every frame also written to `frames_dir` (frame_00000.png, ...)
    when given; None when neither is."""
    if frames_dir is None:
        return on_frame
    Path(frames_dir).mkdir(parents=True, exist_ok=True)

    def save(k, rgb):
        write_image(Path(frames_dir) / f"frame_{k:05d}.png", rgb)
        if on_frame is not None:
            on_frame(k, rgb)

    return save


def frame_reporter(loop: ClosedLoop, context, on_frame):
    """A function that gives on_frame(k, rgb) frame k at k T as the extractor saw it (the
    cached image of that instant), when the Context stands at a frame's time."""

    def report():
        if on_frame is not None:
            k = loop.end_rules.frames(context)
            if abs(context.get_time() - k * loop.period) < 1e-9:
                image = loop.diagram.GetOutputPort("color_image").Eval(context)
                on_frame(k, np.asarray(rgb_frame(image)))

    return report


def start_simulator(loop: ClosedLoop, context, resume: bool = False) -> Simulator:
    """A Simulator of the closed loop whose monitor ends it at the end rules' end or at
    the station's first fault, prepared by the station (the rig: real time). `resume`:
    the Context holds a run's state; no initialisation event may reset it (the
    differential IK starts from the measured joints at initialisation)."""
    simulator = Simulator(loop.diagram, context)
    station, end = loop.station, loop.end_rules

    def monitor(root_context):
        fault = station.fault[0]
        if fault != "none":
            return EventStatus.ReachedTermination(loop.diagram, fault)
        return end.monitor(root_context)

    simulator.set_monitor(monitor)
    station.prepare(simulator)
    simulator.Initialize(InitializeParams(suppress_initialization_events=resume))
    return simulator


def run_loop(loop: ClosedLoop, context, target: Target, rebuild=None,
             before: History | None = None, on_step=None, share=None,
             on_frame=None) -> ServoResult:  # fmt: skip
    """The frame runner of every run, simulated or on the rig: frames to an end rule, the
    station's fault (its name is the end reason) or a signal; the station stopped on
    every way out; the history (after `before`, the frames already run elsewhere) from
    the loggers; metrics. `rebuild(s)`: the loop's Diagram for scenario s (the
    simulation's finer-step retry). With `share`, keep the state after babbling."""
    station, end = loop.station, loop.end_rules
    reason, message, exit_code = None, "", None
    try:
        simulator = start_simulator(loop, context, resume=before is not None)
        advancer = station.advancer(rebuild)  # a failed plant step: retried, counted
        save_frame = frame_reporter(loop, context, on_frame)
        save_frame()
        wall0 = time.perf_counter()
        try:
            with signals.deferred() as check_signal:
                reason, message = _run_frames(loop, context, simulator, on_step, share,
                                              save_frame, check_signal, advancer)  # fmt: skip
        except KeyboardInterrupt as e:  # Ctrl-C, SIGTERM, SIGHUP (io.signals)
            reason, exit_code = "interrupted", signals.exit_code(e)
            message = (f"interrupted ({signals.describe(e)}) after "
                       f"{end.frames(context)} frames")  # fmt: skip
        except SimulationError as e:
            reason, message = "simulation_failed", str(e)
        wall = time.perf_counter() - wall0
    finally:
        station.stop()  # the arm stopped on every way out
    if reason is None:
        reason = end.end_reason(context)
        message = end.end_message(context)
    history = frame_history(loop, context)
    if before is not None:
        history = History.concatenate([before, history])
    if len(history) == 0:
        if reason == "simulation_failed":
            raise SimulationError(message)
        if reason == "interrupted":
            raise KeyboardInterrupt
        raise EmptyRunError(f"the run ended before its first frame: {reason}: {message}")
    s = loop.scenario
    metrics = run_metrics(s, history, reason, message, target.true_centerline, wall,
                          feature_basis(s.features))  # fmt: skip
    metrics["simulation_retries"] = advancer.used
    metrics["simulation_retry_times_s"] = [round(t, 6) for t, _ in advancer.events]
    return ServoResult(reason, message, history, metrics, exit_code)


class EmptyRunError(RuntimeError):
    """A run that ended (a station's fault) before its first frame; the message says why."""


def _run_frames(loop, context, simulator, on_step, share, save_frame, check_signal,
                advancer) -> tuple[str | None, str]:  # fmt: skip
    """Advance frame by frame until the end rules end the run (None, '') or
    the station faults (its fault and message); a signal noted meanwhile is raised
    between frames (``io.signals.deferred``)."""
    end, station = loop.end_rules, loop.station
    while True:
        frame = end.frames(context)
        advancer.advance(simulator, (frame + 1) * loop.period, f"servoing (frame {frame})")
        if on_step is not None:
            on_step(frame, {"pixel_error": end.last_pixel_error(context)})
        if share is not None and end.frames(context) == share.frames:
            share.keep(loop, context)
        fault, why = station.fault
        if fault != "none":
            return fault, why
        if end.end_reason(context) is not None:
            return None, ""
        save_frame()
        check_signal()


def frame_history(loop: ClosedLoop, context) -> History:
    """The frames whose update ran, from the closed loop's loggers."""
    frames = loop.end_rules.frames(context)
    logs = {name: sink.FindLog(context) for name, sink in loop.loggers.items()}
    t0 = min((log.sample_times()[0] for log in logs.values() if log.num_samples()), default=0)
    first = int(round(t0 / loop.period))
    count = min([frames - first] + [log.num_samples() for log in logs.values()])
    data = {name: log.data()[:, :count] for name, log in logs.items()}
    times = logs["features"].sample_times()[:count]
    target = loop.diagram.GetInputPort("target").Eval(context)
    return History.from_logs(data, times, target, motion_units(loop.scenario))


def run_servos(scenarios: list[Scenario], target: Target, shared: list | None = None
               ) -> list[ServoResult]:  # fmt: skip
    """run_servo for each scenario (all from the same start to the same target), the
    babbling of Remark 2 simulated once: its motions are scripted, so scenarios that differ
    only in what babbling does not use (estimator, gain criterion, lambda0) see the same
    frames. Each later scenario replays the first's babbling observations through
    core.servo.step (the same pieces the systems run) and goes on, in a closed loop of its
    own, from the first's time and scene state at the end of babbling with the replayed
    servo state; its results are those of its own run_servo (tested). A scenario that
    differs otherwise, a babbling frame with part of the rod hidden (the prior would
    differ) or a replayed motion that differs runs on its own. `shared` (if given) collects
    the scenarios that shared. Wall times (real_time_factor) of the later runs leave out
    the shared babbling."""
    scenarios = [with_learned_colors(s) for s in scenarios]
    with single_threaded():
        first = scenarios[0]
        share = _Shared(len(servo_params(first).babbling))
        loop = build_loop(first)
        context = loop.diagram.CreateDefaultContext()
        loop.diagram.GetInputPort("target").FixValue(context, target.features)
        results = [run_loop(loop, context, target, loop_rebuilder(),
                            share=share if share.frames else None)]  # fmt: skip
        for s in scenarios[1:]:
            alike = share.history is not None and _babbles_alike(first, s)
            results.append(share.resume(s, target) if alike else None)
            if results[-1] is None:
                results[-1] = run_servo(s, target)
            elif shared is not None:
                shared.append(s)
        return results


SHARED_SECTIONS = ("estimator", "gain")  # what babbling does not use (and the task's name)


def _babbles_alike(a: Scenario, b: Scenario) -> bool:
    def rest(s):
        data = yaml.safe_load(dump_scenario(s))
        data.get("task", {}).pop("name", None)
        return {k: v for k, v in data.items() if k not in SHARED_SECTIONS}

    return rest(a) == rest(b)


def copy_scene_state(scene, root_context, to_scene, to_root_context) -> None:
    """Put a scene's state (robot, rod, IK; from the Context `root_context` holds it in)
    into another scene built for the same scenario (`to_root_context` holds its Context;
    a closed loop's scene: ``loop.station.scene``)."""
    kept = scene.diagram.GetMyContextFromRoot(root_context).get_state()
    to = to_scene.diagram.GetMyMutableContextFromRoot(to_root_context).get_mutable_state()
    to.get_mutable_discrete_state().SetFrom(kept.get_discrete_state())
    to.get_mutable_abstract_state().SetFrom(kept.get_abstract_state())
    to.get_mutable_continuous_state().SetFrom(kept.get_continuous_state())


def scene_run_of(loop: ClosedLoop, context):
    """A SceneRun (sim.motion) that goes on from a closed loop's scene where `context`
    left it: its state, time and grip command (the controller's last), without camera
    work between (the scene's own camera renders when asked)."""
    scene, at = build_scene(loop.scenario), loop.station.scene
    command = at.diagram.GetInputPort("command").Eval(at.diagram.GetMyContextFromRoot(context))
    scene_context = scene.diagram.CreateDefaultContext()
    scene_context.SetTime(context.get_time())
    copy_scene_state(at, context, scene, scene_context)
    scene.diagram.GetInputPort("command").FixValue(scene_context, np.asarray(command, float))
    simulator = Simulator(scene.diagram, scene_context)
    simulator.Initialize(InitializeParams(suppress_initialization_events=True))
    return SceneRun(scene, simulator)


class _Shared:
    """The first run's time, scene state and frames at the end of babbling."""

    def __init__(self, frames: int):
        self.frames, self.history, self.time = frames, None, None
        self.scene = self.context = self.oracle = None

    def keep(self, loop: ClosedLoop, context) -> None:
        history = frame_history(loop, context)
        if np.all((history.visible_fraction >= 1.0) | ~history.valid):
            self.history, self.time = history, context.get_time()
            self.scene, self.context = loop.station.scene, context.Clone()  # for its state
            oracle = loop.station.oracle
            self.oracle = None if oracle is None else oracle.get_state(context)

    def resume(self, s: Scenario, target: Target) -> ServoResult | None:
        """s's run from the end of the shared babbling, or None if its replay differs."""
        params = servo_params(s)
        state, h = initial_state(params), self.history
        steps = []
        for k in range(len(h)):
            state, out = step(params, state, h.features[k] if h.valid[k] else None,
                              target.features, h.visible_fraction[k])  # fmt: skip
            if not (out.babbling and np.array_equal(out.dr, h.dr[k])):
                return None
            steps.append(out)
        before = h.rows()
        for name in ("jacobian", "gain", "updated", "prediction_error", "posterior_error"):
            values = [getattr(o, name) for o in steps]
            setattr(before, name, np.array([np.ravel(v) for v in values]).reshape(
                getattr(h, name).shape))  # fmt: skip
        # A new loop and Context (a clone of the used one would clone the used render
        # engine too, whose images then differ now and then), the scene's state copied.
        loop = build_loop(s)
        context = loop.diagram.CreateDefaultContext()
        context.SetTime(self.time)
        copy_scene_state(self.scene, self.context, loop.station.scene, context)
        loop.diagram.GetInputPort("target").FixValue(context, target.features)
        loop.systems.set_state(context, state, frames=len(h), last_pixel_error=h.pixel_error[-1])
        if loop.station.oracle is not None and self.oracle is not None:  # its count goes on
            loop.station.oracle.set_state(context, *self.oracle)
        return run_loop(loop, context, target, loop_rebuilder(), before=before)
