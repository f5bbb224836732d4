"""What a camera frame costs beside the physics: the default loop against the scene alone.

Each of ``--repeat`` calls (default 3; the machine's speed varies by up to 2x from call to
call, so every figure is given as min / median over them) measures the real-time factor
of the default closed loop (``run_servo`` on the default task), that of the scene without
a camera on the same motion budget (the plant and the differential IK only), their ratio
(issue 19's figure: 1 would mean the frame costs nothing beyond the physics), and a
per-frame profile of the loop: the render (the camera image, noise and copies included),
the perception (``core.servo.observe``), the servo's four numeric systems, and the rest
(plant, IK, loggers, the Simulator). The parts are timed by wrapping the systems' own
calculations; each wrap costs about a microsecond. The plant is also timed alone on the
loop's own commands (the same motion, replayed frame by frame without a camera): the rest
less that is the loop's glue (Drake's events, the loggers, the Python systems of the
scene), and perception + servo + glue is issue 34's figure.

    .venv/bin/python benchmarks/bench_frame.py [--full-render] [--renderer raster] [--repeat N]

``--full-render`` renders every frame whole (camera.crop_render false), the figure before
the cropped render with the arm drawn.
"""

from __future__ import annotations

import time
from collections import defaultdict
from statistics import median

from drake_rodservo.config.build import load_scenario
from drake_rodservo.servo import systems
from drake_rodservo.sim import oracle
from drake_rodservo.sim.motion import SceneRun
from drake_rodservo.sim.scene import build_scene

SECONDS = defaultdict(float)


def _timed(cls, name: str, part: str):
    original = getattr(cls, name)

    def wrapper(self, *args):
        t0 = time.perf_counter()
        try:
            return original(self, *args)
        finally:
            SECONDS[part] += time.perf_counter() - t0

    setattr(cls, name, wrapper)


def _instrument() -> None:
    """Perception inside the extractor's calculation; the image's evaluation (the render)
    is what remains of it."""
    original_observe = systems.observe

    def observe(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return original_observe(*args, **kwargs)
        finally:
            SECONDS["perception"] += time.perf_counter() - t0

    systems.observe = observe
    _timed(systems.FeatureExtractor, "_calc_observation", "extractor")
    for cls, names in ((systems.JacobianEstimator, ("_calc_estimate", "_update")),
                       (systems.ServoSupervisor, ("_calc_assessment", "_calc_plan", "_update")),
                       (systems.GainAdapter, ("_calc_gain", "_update")),
                       (systems.ShapeController, ("_calc_frame", "_update")),
                       (systems.EndRuleMonitor, ("_update",))):  # fmt: skip
        for name in names:
            _timed(cls, name, "servo")
    _timed(oracle.TrueJacobian, "_update", "oracle")  # the truth for J's error (sim only)


def scene_rtf(seconds: float) -> float:
    """The scene without a camera, the grip holding still then moving slowly."""
    s = load_scenario()
    run = SceneRun.start(build_scene(s, with_camera=False))
    t0 = time.perf_counter()
    run.move_to(run.command + [0.02, 0.0], speed=0.01)
    run.advance(max(seconds - run.time, 0.0))
    return run.time / (time.perf_counter() - t0)


def replayed_plant_ms(s, commands) -> float:
    """ms per frame of the scene without a camera (plant, differential IK) driven by the
    loop's own commands, frame by frame: the physics of the very motion the loop made,
    the baseline its "rest" is measured against."""
    from drake_rodservo.run.threads import single_threaded

    period = 1.0 / s.camera.rate_hz
    with single_threaded():  # as run_servo
        run = SceneRun.start(build_scene(s, with_camera=False))
        t0 = time.perf_counter()
        for command in commands:
            run.set_command(command)
            run.advance(period)
        return 1e3 * (time.perf_counter() - t0) / len(commands)


def measure(s, target, run_servo) -> dict:
    """One call: the loop's real-time factor, the scene's, and the per-frame ms of each
    part (the wrapped systems, the rest, the plant on the loop's commands, the glue)."""
    SECONDS.clear()
    result = run_servo(s, target)
    frames, wall = len(result.history), result.metrics["wall_time_s"]
    sim = result.metrics["sim_time_s"]
    plant_rtf = scene_rtf(min(sim, 6.0))
    plant_ms = replayed_plant_ms(s, result.history.command)
    ms = {part: 1e3 * SECONDS[part] / frames for part in ("perception", "servo", "oracle")}
    ms["render"] = 1e3 * (SECONDS["extractor"] - SECONDS["perception"]) / frames
    ms["rest"] = 1e3 * wall / frames - sum(ms.values())
    ms["plant_alone"] = 1e3 / s.camera.rate_hz / plant_rtf
    ms["plant_replayed"] = plant_ms
    ms["glue"] = ms["rest"] - plant_ms
    ms["goal_sum"] = ms["perception"] + ms["servo"] + ms["glue"]
    return {"loop_rtf": sim / wall, "scene_rtf": plant_rtf, "ms": ms, "frames": frames,
            "end": result.end_reason}  # fmt: skip


ROWS = (
    ("render", "render (image, noise, copies)"),
    ("perception", "perception (observe)"),
    ("servo", "servo systems (5)"),
    ("oracle", "oracle (true J, sim only)"),
    ("rest", "rest (plant, IK, loggers, ...)"),
    ("plant_alone", "the plant alone would take"),
    ("plant_replayed", "the plant on the loop commands"),
    ("glue", "glue (rest - that)"),
    ("goal_sum", "perception + servo + glue"),
)


def main() -> None:
    import argparse

    from drake_rodservo.run.servo import run_servo
    from drake_rodservo.run.target import record_target

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--full-render", action="store_true",
                        help="render every frame whole (camera.crop_render false)")  # fmt: skip
    parser.add_argument("--renderer", choices=("vtk", "gl", "raster"), default="vtk",
                        help="camera.renderer (default vtk)")  # fmt: skip
    parser.add_argument("--repeat", type=int, default=3,
                        help="calls of the loop (default 3): the machine's spread from call "
                        "to call is up to 2x, so each part is given as min / median")  # fmt: skip
    args = parser.parse_args()
    s = load_scenario()
    s.camera.crop_render = not args.full_render
    s.camera.renderer = args.renderer
    target = record_target(s)
    _instrument()
    calls = [measure(s, target, run_servo) for _ in range(max(args.repeat, 1))]
    how = f"{args.renderer}, " + ("full render" if args.full_render or args.renderer == "raster"
                                  else "cropped render")  # fmt: skip
    first = calls[0]

    def spread(values) -> str:
        return f"{min(values):6.2f} / {median(values):6.2f}"

    loop = [c["loop_rtf"] for c in calls]
    scene = [c["scene_rtf"] for c in calls]
    ratio = [c["loop_rtf"] / c["scene_rtf"] for c in calls]
    print(f"default loop ({how}), {first['frames']} frames ({first['end']}), {len(calls)} "
          "calls; min / median:")  # fmt: skip
    print(f"  loop real-time factor {spread(loop)} x; scene without a camera (plant + IK) "
          f"{spread(scene)} x")  # fmt: skip
    print(f"  ratio loop / scene {spread(ratio)} (issue 19: bar 0.28, goal 0.5)")
    print("per frame (ms), min / median:")
    for key, label in ROWS:
        print(f"  {label:32s} {spread([c['ms'][key] for c in calls])}")
    print("  (issue 34's goal: perception + servo + glue <= 3 ms)")


if __name__ == "__main__":
    main()
