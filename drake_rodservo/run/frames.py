"""The one frame runner: a closed loop run frame by frame to its end, on any station.

``run_loop`` advances a built closed loop (``servo.loop``) one camera frame at a time
until the end rules (``servo.systems.EndRuleMonitor``), the station's fault (its name is
the end reason: the rig's protective_stop, connection_lost, ...), the station's failure
(``servo.station.StationError``: simulation_failed) or a signal ends it; the station is
stopped on every way out; Drake's loggers give the history (``run.history``) and the
metrics follow (``run.metrics``). The simulated run (``run.servo``), the guided one
(``run.atlas``) and the rig's (``run.hardware``) all go through it. It imports no
station: a station is what ``servo.station`` says.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import InitializeParams, Simulator
from pydrake.systems.framework import EventStatus

from drake_rodservo.config.build import feature_basis, motion_units
from drake_rodservo.config.scenario import Scenario
from drake_rodservo.core.perception import rgb_frame
from drake_rodservo.io import signals
from drake_rodservo.run.history import History
from drake_rodservo.run.metrics import run_metrics
from drake_rodservo.servo.loop import ClosedLoop, ServoSystems
from drake_rodservo.servo.station import StationError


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


def servo_systems(s: Scenario, systems: SystemsFactory | None = None) -> ServoSystems:
    """The servo's systems for scenario s: `systems(s)`, or the scenario's own."""
    return ServoSystems.from_scenario(s) if systems is None else systems(s)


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


def run_loop(loop: ClosedLoop, context, true_centerline=None, rebuild=None,
             before: History | None = None, on_step=None, share=None,
             on_frame=None) -> ServoResult:  # fmt: skip
    """The frame runner of every run, simulated or on the rig: frames to an end rule, the
    station's fault (its name is the end reason) or a signal; the station stopped on
    every way out; the history (after `before`, the frames already run elsewhere) from
    the loggers; metrics (`true_centerline`: the target's true shape, where a simulation
    knows it). `rebuild(s)`: the loop's Diagram for scenario s (the simulation's
    finer-step retry). With `share`, keep the state after babbling."""
    station, end = loop.station, loop.end_rules
    reason, message, exit_code, failure = None, "", None, None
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
        except StationError as e:  # the simulation's solver failed, say
            reason, message, failure = e.end_reason, str(e), e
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
        if failure is not None:
            raise failure
        if reason == "interrupted":
            raise KeyboardInterrupt
        raise EmptyRunError(f"the run ended before its first frame: {reason}: {message}")
    s = loop.scenario
    metrics = run_metrics(s, history, reason, message, true_centerline, wall,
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
