"""A shape-servo run: servo from robot.start to a recorded target through the camera.

A target is a grip pose (Section IV-D, ``run.target``): the robot first drives there open
loop and the image gives s*; then the closed loop (``servo.loop`` around the simulated
station, ``sim.station``) starts from robot.start, from a default Context, and uses the
image alone, run frame by frame by the one frame runner of every run, simulated or on
the rig (``run.frames.run_loop``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from pydrake.systems.analysis import InitializeParams, Simulator

from drake_rodservo.config.build import servo_params
from drake_rodservo.config.scenario import Scenario, dump_scenario
from drake_rodservo.core.servo import initial_state, step
from drake_rodservo.io.outputs import write_image
from drake_rodservo.run.frames import (
    ServoResult,
    SystemsFactory,
    frame_history,
    run_loop,
    servo_systems,
)
from drake_rodservo.run.target import (  # noqa: F401 (record_target: re-export)
    Target,
    record_target,
    with_learned_colors,
)
from drake_rodservo.run.threads import single_threaded
from drake_rodservo.servo.loop import ClosedLoop, build_closed_loop
from drake_rodservo.sim.motion import SceneRun
from drake_rodservo.sim.scene import build_scene
from drake_rodservo.sim.station import make_sim_station


def build_loop(s: Scenario, systems: SystemsFactory | None = None, meshcat=None,
               log: bool = True) -> ClosedLoop:  # fmt: skip
    """The simulated closed loop of scenario s: its station (sim.station) and `systems(s)`
    (default: the scenario's own)."""
    return build_closed_loop(s, make_sim_station(s, meshcat), servo_systems(s, systems), log)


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
        return run_loop(loop, context, target.true_centerline, loop_rebuilder(systems, meshcat),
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
        results = [run_loop(loop, context, target.true_centerline, loop_rebuilder(),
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
        return run_loop(loop, context, target.true_centerline, loop_rebuilder(), before=before)
