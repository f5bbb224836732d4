"""The ``rodservo`` command line: demo, run, shape, extract, benchmark, noise, experiment.

Exit codes: 0 a finished command (a run, whatever its end reason); 2 bad input (a scenario
error, an unreachable or missed grip pose, an image without a rod, an output path that
cannot or must not be written, a failed simulation); 130 interrupted by Ctrl-C (a run
keeps what it computed). Every error is one line that names the culprit.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from drake_rodservo.app.outputs import (
    OutputError,
    check_output_file,
    prepare_run_folder,
    same_file,
    write_image,
    write_text,
)
from drake_rodservo.config.build import load_scenario
from drake_rodservo.config.scenario import ScenarioError
from drake_rodservo.core.gains import CRITERIA

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
LONG_RUN_WARNING_S = 600.0
MAX_TASKS = 1000  # benchmark tasks per class
MIN_NOISE_FRAMES = 10  # the noise estimate detrends the changes of this many frames at least


def _write_image(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_image(path, rgb)


def shape_record(run) -> dict:
    """JSON-ready description of the rod's current true shape (world frame, metres)."""
    s = run.scene.scenario
    pts = np.asarray(run.output("true_centerline")).reshape(-1, 2)
    a = np.radians(s.rod.clamp_angle_deg)
    end_tangent = pts[-1] - pts[-2]
    return {
        "rod_length": s.rod.length,
        "clamp": {"position": pts[0].tolist(), "tangent": [float(np.cos(a)), float(np.sin(a))]},
        "grip": {
            "position": pts[-1].tolist(),
            "tangent": (end_tangent / np.linalg.norm(end_tangent)).tolist(),
        },
        "centerline": pts.tolist(),
    }


def cmd_shape(args) -> int:
    """Move the gripper to a grip pose, check it got there, write the rod's shape."""
    from drake_rodservo.run.target import check_reached
    from drake_rodservo.sim.motion import SceneRun
    from drake_rodservo.sim.scene import build_scene, rgb_frame

    check_output_file(args.out, "--out", inputs=[args.scenario])
    if args.image is not None:
        check_output_file(args.image, "--image", inputs=[args.scenario, args.out], image=True)
    s = load_scenario(args.scenario)
    if args.yaw is not None:
        s.robot.num_commands = 3
    goal = [args.grip[0], args.grip[1]] + ([np.radians(args.yaw)] if args.yaw is not None else [])
    run = SceneRun.start(build_scene(s, with_camera=args.image is not None))
    run.move_to(goal, speed=args.speed)
    run.settle(args.settle)
    reached = np.array(run.output("gripper_pose"))
    want_yaw = np.radians(args.yaw) if args.yaw is not None else np.radians(s.robot.start[2])
    check_reached(np.array([*goal[:2], want_yaw]), reached)
    record = shape_record(run)
    record["command"] = list(map(float, goal))
    record["reached"] = reached.tolist()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text(args.out, json.dumps(record, indent=2))
    if args.image is not None:
        _write_image(args.image, rgb_frame(run.output("color_image")))
    print(f"wrote {args.out}")
    return 0


def cmd_scene_demo(args) -> int:
    """Move the gripper along a short path, saving camera frames and a plot of the shapes."""
    from drake_rodservo.app.plots import plot_world_shapes
    from drake_rodservo.config.build import start_command
    from drake_rodservo.sim.motion import SceneRun
    from drake_rodservo.sim.scene import build_scene, rgb_frame

    s = load_scenario(args.scenario)
    out = prepare_run_folder(args.out, force=args.force, inputs=[args.scenario])
    run = SceneRun.start(build_scene(s))
    r0 = start_command(s)
    path = [r0 + d for d in ([0.0, -0.06], [-0.08, -0.06], [-0.08, 0.0], [0.0, 0.0])]
    shapes = [np.asarray(run.output("true_centerline")).reshape(-1, 2)]
    _write_image(out / "frame_00.png", rgb_frame(run.output("color_image")))
    for i, r in enumerate(path, start=1):
        run.move_to(np.r_[r, r0[2:]], speed=0.05)
        run.settle(0.3)
        shapes.append(np.asarray(run.output("true_centerline")).reshape(-1, 2))
        _write_image(out / f"frame_{i:02d}.png", rgb_frame(run.output("color_image")))
    plot_world_shapes(shapes, out / "shapes.png", s)
    print(f"scene demo: {len(shapes)} frames and shapes.png in {out}")
    return 0


def _hsv_triple(values, flag: str):
    if values is None:
        return None
    h, s, v = values
    if not (0 <= h <= 180 and 0 <= s <= 255 and 0 <= v <= 255):
        raise OutputError(f"{flag}: H must lie in [0, 180], S and V in [0, 255], got {values}")
    return tuple(values)


def cmd_extract(args) -> int:
    """The servo's own perception and features (the scenario's settings) on an image file."""
    from drake_rodservo.app import video
    from drake_rodservo.config.build import feature_basis, perception_params, validate
    from drake_rodservo.core.features import reconstruct
    from drake_rodservo.core.perception import PerceptionError, rod_colors
    from drake_rodservo.core.servo import observe

    inputs = [args.image, args.scenario, args.prior]
    check_output_file(args.out, "--out", inputs=inputs)
    stream = video.is_stream(args.image)
    if args.overlay is not None:
        check_output_file(args.overlay, "--overlay", inputs=[*inputs, args.out],
                          image=not stream)  # fmt: skip
        if stream and args.overlay.suffix.lower() not in video.VIDEO_SUFFIXES:
            raise OutputError(f"--overlay {args.overlay}: a video's overlay is a video; use "
                              f"one of {', '.join(video.VIDEO_SUFFIXES)}")  # fmt: skip
    if stream:
        if not args.image.exists():
            raise PerceptionError(f"video {args.image}: no such file")
        rgb = next(video.frames(args.image))[1]
    else:
        rgb = _read_image(args.image)
    s = load_scenario(args.scenario)
    if args.basis is not None:
        s.features.basis = args.basis
    if args.order is not None:
        s.features.order = args.order
    if args.points is not None:
        s.perception.num_points = args.points
    lower = _hsv_triple(args.hsv_lower, "--hsv-lower")
    upper = _hsv_triple(args.hsv_upper, "--hsv-upper")
    colors = None
    if args.color == "auto":
        if args.start is None:
            raise OutputError("--color auto: needs --start U V, a pixel on the rod at its held "
                              "end, to learn the rod's colour from")  # fmt: skip
        if lower or upper:
            raise OutputError("--color auto: learns the thresholds; give no --hsv-lower/upper")
        colors = rod_colors(rgb, args.start)
        lower, upper = colors.lower, colors.upper
        s.perception.closing_kernel = colors.closing_kernel
    s.perception.rod_hsv_lower = list(lower or s.perception.rod_hsv_lower)
    s.perception.rod_hsv_upper = list(upper or s.perception.rod_hsv_upper)
    validate(s)  # the overrides are scenario values: same checks, same messages
    params = perception_params(s.perception)
    basis = feature_basis(s.features)
    if stream:
        counts = video.extract_stream(args.image, params, basis, args.out, args.overlay,
                                      args.start, args.length)  # fmt: skip
        skipped = counts["frames"] - counts["valid"]
        print(f"wrote {args.out}: {counts['frames']} frames, {counts['valid']} with the rod"
              + (f", {skipped} without (reported, skipped)" if skipped else ""))  # fmt: skip
        return 0
    prior = None if args.prior is None else _prior_features(args.prior, basis)
    obs = observe(rgb, params, basis, prior, length_px=args.length, start=args.start)
    if not obs.valid:
        raise PerceptionError(obs.message)
    c = obs.extraction
    coverage = obs.visible_fraction if c.coverage_known else None
    if args.length is not None:
        coverage = min(c.length_px / args.length, 1.0)
    record = {
        "image": str(args.image),
        "basis": basis.name,
        "order": basis.order,
        "centerline": obs.centerline.tolist(),
        "rho": obs.rho.tolist(),
        "marker": None if c.marker is None else c.marker.tolist(),
        "features": obs.features.tolist(),
        "reconstruction_error_px": obs.residual,
        "dropped_px": c.dropped_px,
        # of the rod's length, when that is known (a prior, or --length); else null
        "visible_fraction": coverage,
        "length_found_px": c.length_px,
        "pieces": c.pieces,
        "rod_hsv_lower": list(s.perception.rod_hsv_lower),
        "rod_hsv_upper": list(s.perception.rod_hsv_upper),
        "completed_with_prior": obs.guided,
        "note": obs.message,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text(args.out, json.dumps(record, indent=2))
    if args.overlay is not None:
        curve = reconstruct(obs.features, np.linspace(0.0, 1.0, 4 * len(obs.rho)), basis)
        _write_image(args.overlay, video.draw_overlay(rgb, obs, curve))
    dropped = f", {c.dropped_px} rod-coloured px dropped" if c.dropped_px else ""
    partial = f"; {obs.message}" if c.partial else ""
    if coverage is None:
        partial += (f"; {c.length_px:.0f} px of rod found, coverage unknown (give --length or "
                    "--prior to measure it)")  # fmt: skip
    else:
        partial += f"; {100 * coverage:.0f} % of the rod's length found"
    learned = (
        "" if colors is None else (f"; rod colour learned at {args.start}: {_colors_yaml(colors)}")
    )
    print(
        f"wrote {args.out}: {len(obs.centerline)} points, "
        f"reconstruction error {obs.residual:.3f} px{dropped}{partial}{learned}"
    )
    return 0


def _read_image(path: Path) -> np.ndarray:
    """An image file as RGB uint8, or PerceptionError saying why not."""
    import cv2

    from drake_rodservo.core.perception import PerceptionError

    _check_input_file(path, "image", PerceptionError, MAX_IMAGE_BYTES)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise PerceptionError(f"image {path}: not an image OpenCV can read")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def cmd_colors(args) -> int:
    """Suggest the rod's HSV thresholds from an image: the region grown from a rod pixel."""
    import cv2

    from drake_rodservo.core.perception import rod_colors

    if args.overlay is not None:
        check_output_file(args.overlay, "--overlay", inputs=[args.image], image=True)
    rgb = _read_image(args.image)
    colors = rod_colors(rgb, args.at)
    if args.overlay is not None:
        shown = rgb.copy()
        shown[colors.region > 0] = (255, 0, 255)
        cv2.circle(shown, tuple(int(round(x)) for x in args.at), 6, (0, 255, 0), 2)
        _write_image(args.overlay, shown)
    area = int(np.count_nonzero(colors.region))
    print(f"# rod colour at {args.at}: HSV {list(colors.seed_hsv)}, grown over {area} px; "
          "paste into a scenario:")  # fmt: skip
    print(_colors_yaml(colors))
    return 0


def _colors_yaml(colors) -> str:
    """The perception keys of learned colours, as one line of scenario YAML."""
    return (f"perception: {{rod_hsv_lower: {list(colors.lower)}, rod_hsv_upper: "
            f"{list(colors.upper)}, closing_kernel: {colors.closing_kernel}}}")  # fmt: skip


MAX_IMAGE_BYTES = 200_000_000
MAX_PRIOR_BYTES = 10_000_000


def _check_input_file(path: Path, what: str, error, max_bytes: int) -> None:
    """An input that is a regular file of at most max_bytes, or `error` saying what it is."""
    path = Path(path)
    if not path.exists():
        raise error(f"{what} {path}: no such file")
    if path.is_dir():
        raise error(f"{what} {path}: is a folder, not a file")
    if not path.is_file():
        raise error(f"{what} {path}: is not a regular file (a device or a pipe?)")
    size = path.stat().st_size
    if size == 0:
        raise error(f"{what} {path}: is empty")
    if size > max_bytes:
        raise error(f"{what} {path}: {size} bytes, more than the {max_bytes} allowed")


def _prior_features(path: Path, basis) -> np.ndarray:
    """The features of a previous `rodservo extract` output (same basis and order)."""
    _check_input_file(path, "--prior", OutputError, MAX_PRIOR_BYTES)
    try:
        data = json.loads(path.read_text())
        features = np.array(data["features"], dtype=float)
        same = data["basis"] == basis.name and data["order"] == basis.order
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise OutputError(f"--prior {path}: not the JSON of `rodservo extract` ({e})") from e
    if not same or features.shape != (basis.size,) or not np.all(np.isfinite(features)):
        raise OutputError(
            f"--prior {path}: features of {data['basis']} order {data['order']}, not the "
            f"{basis.name} order {basis.order} of this extraction"
        )
    return features


def _summary(metrics: dict, out: Path) -> str:
    m = metrics
    initial = m["initial_error_px"]
    return (
        f"{m['end_reason']}: {m['message']}\n"
        f"  servo steps {m['servo_steps']} (+{m['babbling_steps']} babbling), final error "
        f"{m['final_error_px']:.3g} px (from "
        f"{'-' if initial is None else format(initial, '.1f')} px), true shape error "
        f"{m['true_shape_error_m'] * 1e3:.3g} mm, real-time factor "
        f"{m['real_time_factor'] or 0:.2f}\n"
        f"  results in {out}/ (metrics.json, history.npz, error.png, dr.png, gain.png, "
        "shapes.png, world_shapes.png, estimator.png)"
    )


def max_frames(s) -> int:
    """The most frames a run can take: babbling, max_steps servo steps and every hold."""
    k = s.controller
    return s.babbling.steps + k.max_steps + k.hold_steps * (1 + k.hold_resumes)


def estimated_wall_time(s) -> float:
    """A worst-case wall time (s) of one run: every step up to max_steps, at the closed
    loop's measured 1.5x real time for 640 x 480 at a 2 ms plant step (scaled)."""
    sim_s = max_frames(s) / s.camera.rate_hz
    pixels = s.camera.width * s.camera.height / (640 * 480)
    per_sim_s = 0.6 * (0.3 + 0.7 * pixels * s.camera.rate_hz / 30) * (0.002 / s.plant.time_step)
    return sim_s * per_sim_s


class _Progress:
    """A progress bar on a terminal, a line per second otherwise (on stderr)."""

    def __init__(self, s):
        from tqdm import tqdm

        self.total = max_frames(s)
        self.tty = sys.stderr.isatty()
        self.bar = tqdm(total=self.total, unit="frame", disable=not self.tty, file=sys.stderr)
        self.last = time.perf_counter()

    def __call__(self, frame: int, row: dict) -> None:
        self.bar.update(1)
        self.bar.set_postfix_str(f"{row['pixel_error']:.2f} px", refresh=False)
        now = time.perf_counter()
        if not self.tty and now - self.last >= 1.0:
            self.last = now
            print(f"frame {frame}: pixel error {row['pixel_error']:.2f} px", file=sys.stderr,
                  flush=True)  # fmt: skip

    def close(self):
        self.bar.close()


def _run_scenario(s, out: Path, use_meshcat: bool, force: bool, scenario_path=None,
                  save_frames: bool = False, save_video: bool = False,
                  atlas_path: Path | None = None) -> int:  # fmt: skip
    from drake_rodservo.app.report import save_result
    from drake_rodservo.app.video import VideoSink
    from drake_rodservo.run.servo import run_servo
    from drake_rodservo.run.target import record_target, with_learned_colors

    if scenario_path is not None and same_file(out, scenario_path):
        raise OutputError(f"--out {out}: is the scenario file")
    atlas = None
    if atlas_path is not None:  # a bad atlas is named before anything is written
        from drake_rodservo.run.atlas import guided_servo, judge, open_atlas

        atlas = open_atlas(s, atlas_path)
    out = prepare_run_folder(out, force=force, inputs=[scenario_path])
    estimate = estimated_wall_time(s)
    if estimate > LONG_RUN_WARNING_S:
        print(f"rodservo: warning: this run may take up to {estimate / 60:.0f} min (camera, "
              "plant step and controller.max_steps); Ctrl-C stops it and keeps the results",
              file=sys.stderr)  # fmt: skip
    meshcat = None
    if use_meshcat:
        from pydrake.geometry import Meshcat, MeshcatParams

        meshcat = Meshcat(MeshcatParams(host="localhost"))
        print(f"meshcat: {meshcat.web_url()}")
    if s.perception.color == "auto":
        s = with_learned_colors(s)
        c = s.perception
        print(f"rod colour learned from the first frame: perception: {{rod_hsv_lower: "
              f"{c.rod_hsv_lower}, rod_hsv_upper: {c.rod_hsv_upper}, closing_kernel: "
              f"{c.closing_kernel}}}", file=sys.stderr)  # fmt: skip
    print("recording the target ...", file=sys.stderr, flush=True)
    target = record_target(s)
    if atlas is not None:
        verdict = judge(s, atlas, target.features)
        print(f"atlas: {verdict.kind}: the target is {verdict.distance_px:.1f} px from the "
              f"shapes this servo can make (reachable within {verdict.threshold_px:.1f} px)"
              + (": servoing as without an atlas" if verdict.kind == "unknown" else ""),
              file=sys.stderr)  # fmt: skip
    progress = _Progress(s)
    video = VideoSink(out / "camera.mkv", s.camera.rate_hz) if save_video else None
    try:
        seen = {"meshcat": meshcat, "on_step": progress, "on_frame": video,
                "frames_dir": out / "frames" if save_frames else None}  # fmt: skip
        if atlas is None:
            result = run_servo(s, target, **seen)
        else:  # UnreachableTargetError before any motion
            result = guided_servo(s, target, atlas, **seen)
        if video is not None:
            video.close()  # an interrupted run keeps the frames it saw
    finally:
        progress.close()
        if video is not None:
            video.discard()  # after an error: no half-written file left
    metrics = save_result(s, target, result, out)
    print(_summary(metrics, out))
    if result.end_reason == "interrupted":
        return result.exit_code or EXIT_INTERRUPTED
    if meshcat is not None and sys.stdin.isatty():
        input("press Enter to close meshcat ")
    return 0


def _atlas_path(args, s) -> Path | None:
    """--atlas, else the scenario's task.atlas, else none."""
    if args.atlas is not None:
        return args.atlas
    return Path(s.task.atlas) if s.task.atlas else None


def cmd_run(args) -> int:
    s = load_scenario(args.scenario)
    if args.estimator is not None:
        s.estimator.kind = args.estimator
    if args.gain is not None:
        s.gain.criterion = args.gain
    return _run_scenario(s, args.out, args.meshcat, args.force, args.scenario, args.save_frames,
                         args.save_video, _atlas_path(args, s))  # fmt: skip


def cmd_demo(args) -> int:
    s = load_scenario(args.scenario)
    s.estimator.kind = "ukf"
    print("demo: default scenario, UKF estimator; recording the target, then servoing ...")
    return _run_scenario(s, args.out, False, args.force, args.scenario)


def cmd_benchmark(args) -> int:
    """Seeded random reachable tasks per class, in parallel; summary.json, table, plots."""
    from drake_rodservo.app.benchmark import benchmark, table
    from drake_rodservo.app.executor import check_dask

    check_dask(args.dask)
    s = load_scenario(args.scenario)
    if args.estimator is not None:
        s.estimator.kind = args.estimator
    _unique(args.classes, "--class")
    out = prepare_run_folder(args.out, force=args.force, inputs=[args.scenario])
    summary = benchmark(s, args.classes, args.tasks, args.seed, out, args.workers, args.dask,
                        _atlas_path(args, s))  # fmt: skip
    print(table(summary))
    if summary["cached_runs"]:
        total = len(args.classes) * args.tasks
        print(f"{summary['cached_runs']} of {total} results came from the cache of an earlier "
              f"call ({out / 'cache'}); the wall time is this call's")  # fmt: skip
    print(f"results in {out}/ (summary.json, tasks.json, benchmark.md, benchmark.png)")
    return 0


def cmd_explore(args) -> int:
    """Explore the workspace from images (run.atlas.explore_scenario); write the atlas."""
    from tqdm import tqdm

    from drake_rodservo.run.atlas import explore_scenario, lattice

    if args.out.suffix != ".npz":
        raise OutputError(f"--out {args.out}: an atlas is an .npz file")
    if args.out.exists() and not args.force:
        raise OutputError(f"--out {args.out}: exists (--force replaces it)")
    _unique(args.yaw, "--yaw")
    s = load_scenario(args.scenario)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    total = len(lattice(s, args.spacing, args.yaw)[0])
    bar = tqdm(total=total, unit="stop", disable=not sys.stderr.isatty(), file=sys.stderr)
    try:
        atlas = explore_scenario(s, args.out, args.spacing, args.yaw,
                                 progress=lambda k, n: bar.update(1))  # fmt: skip
    finally:
        bar.close()
    h = atlas.header
    print(f"atlas {args.out}: {h['entries']} stops ({h['skipped']} of the lattice skipped "
          f"beyond the view), {h['valid']} with the whole rod in view, "
          f"{h['branches']} branch(es) along the path; spacing {h['spacing_px']:.1f} px; a "
          f"target within {atlas.threshold_px(2):.1f} px of the shapes it spans is reachable "
          "(x, y servo)\n"
          f"  {h['wall_time_s']:.0f} s wall for {h['simulated_time_s']:.0f} s simulated; a real "
          f"robot at the same speed: about {h['real_robot_time_s'] / 60:.1f} min")  # fmt: skip
    return 0


def cmd_noise(args) -> int:
    """Measure the features' frame-to-frame noise: the estimators' W and R."""
    from drake_rodservo.app.experiments import feature_noise

    s = load_scenario(args.scenario)
    m = feature_noise(s, frames=args.frames)
    print(
        f"{m['basis']} n = {m['order']}: per-step signal {m['signal_px']:.3f} px, noise "
        f"{m['noise_px']:.3f} px over {m['frames']} frames of {m['step_mm']:.3f} mm\n"
        f"measurement noise W = R = {m['W_px2']:.4g} px^2 "
        f"(estimator: {{ukf_W: {m['W_px2']:.3g}, lkf_R: {m['W_px2']:.3g}}})"
    )
    return 0


EXPERIMENTS = ("features", "circle", "tasks", "faults", "gains")


def cmd_reproduce(args) -> int:
    """Section IV with statistics over seeded perturbations; REPRODUCTION.md."""
    from drake_rodservo.app.executor import check_dask
    from drake_rodservo.app.reproduce import reproduce

    check_dask(args.dask)
    out = prepare_run_folder(args.out, force=args.force)
    cache = args.cache if args.cache is not None else out / ".cache"
    if cache.exists() and not cache.is_dir():
        raise OutputError(f"--cache {cache}: is a file, not a folder")
    try:
        cache.mkdir(parents=True, exist_ok=True)
        probe = cache / f".probe.{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise OutputError(f"--cache {cache}: cannot write there: {e.strerror}") from e
    plan = "quick" if args.quick else "full"
    data = reproduce(plan, args.only or EXPERIMENTS, out, args.workers, args.dask, cache)
    m = data["meta"]
    print(f"reproduce {plan}: {m['runs']} runs in {m['wall_time_s'] / 60:.1f} min "
          f"({m['workers']} workers; the runs' own times sum to {m['unit_time_s'] / 60:.1f} "
          f"min); report {out / 'REPRODUCTION.md'}")  # fmt: skip
    return 0


def cmd_experiment(args) -> int:
    """The Section IV experiments (app.experiments), one after the other."""
    from drake_rodservo.app import experiments

    s = load_scenario(args.scenario)
    out = prepare_run_folder(args.out, force=args.force, inputs=[args.scenario])
    runs = {
        "features": lambda: experiments.feature_comparison(s, out / "features", args.frames),
        "circle": lambda: experiments.jacobian_circle(s, out / "circle", args.steps),
        "tasks": lambda: experiments.servo_tasks(s, out / "tasks"),
        "faults": lambda: experiments.fault_cases(s, out / "faults"),
        "gains": lambda: experiments.gain_comparison(s, out / "gains"),
        "occlusion": lambda: experiments.occlusion_tasks(
            s, out / "occlusion", fraction=args.fraction
        ),
        "gain-map": lambda: experiments.gain_map(s, out / "gain_map"),
        "paper-sensitivity": lambda: experiments.paper_sensitivity(out / "paper_sensitivity")[
            "table"
        ],
    }
    for name in EXPERIMENTS if args.name == "all" else [args.name]:
        t0 = time.perf_counter()
        print(runs[name]())
        print(f"({name}: {time.perf_counter() - t0:.0f} s)\n", flush=True)
    return 0


def _number(kind: str, low: float | None = None, high: float | None = None):
    """An argparse type: a finite float that is positive, non-negative or any, within
    [low, high] where given."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text[:80]!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text[:80]}")
        if kind == "positive" and value <= 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text[:80]}")
        if kind == "nonnegative" and value < 0:
            raise argparse.ArgumentTypeError(f"must be >= 0, got {text[:80]}")
        if (low is not None and value < low) or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"must lie in [{low:g}, {high:g}], got {text[:80]}")
        return value

    return parse


def _whole(low: int = 1, high: int | None = None):
    """An argparse type: a whole number in [low, high]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a whole number: {text[:80]!r}") from None
        if value < low or (high is not None and value > high):
            bound = f"in [{low}, {high}]" if high is not None else f">= {low}"
            raise argparse.ArgumentTypeError(f"must be a whole number {bound}, got {text[:80]}")
        return value

    return parse


_positive_int = _whole(1)


def _unique(values: list, flag: str) -> list:
    """values, refused if one repeats (each would be counted twice)."""
    repeated = sorted({v for v in values if values.count(v) > 1})
    if repeated:
        raise OutputError(f"{flag}: {', '.join(map(str, repeated))} given more than once")
    return values


def _add_out(parser, default: str, help_text: str = "results folder (new, or one rodservo wrote)"):
    parser.add_argument("--out", type=Path, default=Path(default), help=help_text)
    parser.add_argument("--force", action="store_true",
                        help="write into --out even if it holds other files")  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rodservo",
        description="Vision-based adaptive shape servoing of an elastic rod, simulated in Drake.",
        epilog="Exit codes: 0 done, 2 bad input, 130, 143, 129 interrupted (SIGINT, TERM, HUP).",
    )
    sub = p.add_subparsers(dest="command", required=True)

    dm = sub.add_parser("demo", help="the default scenario with the UKF, end to end")
    dm.add_argument("--scenario", type=Path, default=None)
    _add_out(dm, "out/demo")
    dm.set_defaults(func=cmd_demo)

    rn = sub.add_parser("run", help="servo the rod to the scenario's target through the camera")
    rn.add_argument("scenario", type=Path, nargs="?", default=None,
                    help="scenario YAML (default: the package's default)")  # fmt: skip
    rn.add_argument("--estimator", choices=["ukf", "lkf", "rls"], default=None,
                    help="override estimator.kind")  # fmt: skip
    rn.add_argument("--gain", choices=list(CRITERIA), default=None,
                    help="override gain.criterion")  # fmt: skip
    _add_out(rn, "out/run")
    rn.add_argument("--save-frames", action="store_true",
                    help="save every camera frame the servo saw in OUT/frames/ (PNG): "
                    "`rodservo extract OUT/frames` reruns the perception on them")  # fmt: skip
    rn.add_argument("--save-video", action="store_true",
                    help="save every camera frame the servo saw as OUT/camera.mkv (FFV1, "
                    "lossless): `rodservo extract OUT/camera.mkv` sees the same")  # fmt: skip
    rn.add_argument("--atlas", type=Path, default=None,
                    help="an atlas (`rodservo explore`): refuse an unreachable target before "
                    "any motion, else drive along the atlas and servo from there")  # fmt: skip
    rn.add_argument("--meshcat", action="store_true",
                    help="show the run in Meshcat (localhost); Enter ends")  # fmt: skip
    rn.set_defaults(func=cmd_run)

    sh = sub.add_parser("shape", help="move the gripper to a grip pose and record the rod shape")
    sh.add_argument("--grip", nargs=2, type=_number("any", -2.0, 2.0), metavar=("X", "Y"),
                    required=True, help="grip point in the world frame (m)")  # fmt: skip
    sh.add_argument("--yaw", type=_number("any", -360.0, 360.0), default=None,
                    help="yaw of the held end's tangent (deg); turns the tool (q = 3)")  # fmt: skip
    sh.add_argument("--scenario", type=Path, default=None, help="scenario YAML")
    sh.add_argument("--out", type=Path, required=True, help="output JSON file")
    sh.add_argument("--image", type=Path, default=None, help="also save the camera frame (PNG)")
    sh.add_argument("--speed", type=_number("positive", 0.001, 1.0), default=0.05,
                    help="gripper speed (m/s), in [0.001, 1]")  # fmt: skip
    sh.add_argument("--settle", type=_number("nonnegative", 0.0, 60.0), default=1.0,
                    help="settling time at the goal (s), at most 60")  # fmt: skip
    sh.set_defaults(func=cmd_shape)

    ex = sub.add_parser("extract", help="centerline and features of a rod in an image or a video")
    ex.add_argument("image", type=Path,
                    help="image file (PNG, JPEG, ...), or a video (AVI, MP4, ...) or a folder "
                    "of frames: then --out gets one JSON line a frame")  # fmt: skip
    ex.add_argument("--points", type=_positive_int, default=None,
                    help="number of centerline points N (default: the scenario's)")  # fmt: skip
    ex.add_argument("--basis", default=None,
                    choices=["bspline", "polynomial", "bezier", "nurbs", "sinusoidal"],
                    help="feature basis (default: the scenario's)")  # fmt: skip
    ex.add_argument("--order", type=_positive_int, default=None,
                    help="fitting order n (default: the scenario's)")  # fmt: skip
    ex.add_argument("--scenario", type=Path, default=None,
                    help="scenario whose perception and features settings to use")  # fmt: skip
    ex.add_argument("--start", nargs=2, type=_number("any", -1e5, 1e5), metavar=("U", "V"),
                    default=None,
                    help="start the centerline at the rod end nearest this pixel "
                    "(default: nearest the red marker)")  # fmt: skip
    ex.add_argument("--hsv-lower", nargs=3, type=int, metavar=("H", "S", "V"), default=None,
                    help="lower HSV bound of the rod colour (OpenCV units)")  # fmt: skip
    ex.add_argument("--hsv-upper", nargs=3, type=int, metavar=("H", "S", "V"), default=None)
    ex.add_argument("--color", choices=["fixed", "auto"], default="fixed",
                    help="auto: learn the rod's HSV thresholds from the image at --start "
                    "(a pixel on the rod); fixed: the scenario's or --hsv-lower/upper")  # fmt: skip
    ex.add_argument("--length", type=_number("positive", 1.0, 1e5), default=None,
                    help="the rod's length in the image (px), if known: the coverage is "
                    "measured against it")  # fmt: skip
    ex.add_argument("--out", type=Path, required=True, help="output JSON file")
    ex.add_argument("--overlay", type=Path, default=None, help="save a drawing of what was found")
    ex.add_argument(
        "--prior",
        type=Path,
        default=None,
        help="the JSON `rodservo extract` wrote for the previous frame: a partial view is "
        "placed along its curve and completed with its features",
    )
    ex.set_defaults(func=cmd_extract)

    co = sub.add_parser("colors", help="suggest the rod's HSV thresholds from an image")
    co.add_argument("image", type=Path, help="image file (PNG, JPEG, ...)")
    co.add_argument("--at", nargs=2, type=_number("any", 0.0, 1e5), metavar=("U", "V"),
                    required=True, help="a pixel on the rod")  # fmt: skip
    co.add_argument("--overlay", type=Path, default=None,
                    help="save the image with the region found drawn over it")  # fmt: skip
    co.set_defaults(func=cmd_colors)

    xp = sub.add_parser("explore", help="drive the grip over the workspace and keep the "
                        "shapes seen: an atlas for --atlas")  # fmt: skip
    xp.add_argument("--scenario", type=Path, default=None, help="scenario YAML")
    xp.add_argument("--out", type=Path, default=Path("out/atlas.npz"),
                    help="atlas file (.npz); an interrupted call resumes")  # fmt: skip
    xp.add_argument("--spacing", type=_number("positive", 0.005, 0.2), default=0.03,
                    help="lattice step (m), in [0.005, 0.2]")  # fmt: skip
    xp.add_argument("--yaw", type=_number("any", -90.0, 90.0), nargs="+", default=[0.0],
                    help="tool yaws explored, in degrees from the start's (for q = 3, e.g. "
                    "-30 -15 0 15 30)")  # fmt: skip
    xp.add_argument("--force", action="store_true", help="replace an existing atlas")
    xp.set_defaults(func=cmd_explore)

    bm = sub.add_parser(
        "benchmark", help="the servo on seeded random reachable tasks (small, large, yaw)"
    )
    bm.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: default)")
    bm.add_argument("--class", dest="classes", nargs="+", default=["small", "large", "yaw"],
                    choices=["small", "large", "yaw", "far", "unreachable"],
                    help="task classes (far: 16-30 cm moves; unreachable: the tool turned "
                    "20-40 deg for the x, y servo, a success is a refusal)")  # fmt: skip
    bm.add_argument("--atlas", type=Path, default=None,
                    help="an atlas (`rodservo explore`): judge each target before servoing, "
                    "guide the reachable ones")  # fmt: skip
    bm.add_argument("--estimator", choices=["ukf", "lkf", "rls"], default=None)
    bm.add_argument("--tasks", type=_whole(1, MAX_TASKS), default=30,
                    help=f"tasks per class (at most {MAX_TASKS})")  # fmt: skip
    bm.add_argument("--seed", type=_whole(0, 2**32 - 1), default=0)
    bm.add_argument("--workers", type=_whole(1, 256), default=None, help="default: one per core")
    bm.add_argument("--dask", default=None,
                    help="Dask: 'local' (LocalCluster, 127.0.0.1) or tcp://host:port")  # fmt: skip
    _add_out(bm, "out/benchmark")
    bm.set_defaults(func=cmd_benchmark)

    ns = sub.add_parser("noise", help="measure the features' noise (sets estimator W and R)")
    ns.add_argument("--scenario", type=Path, default=None)
    ns.add_argument(
        "--frames",
        type=_whole(MIN_NOISE_FRAMES, 10_000),
        default=60,
        help=f"frames of the calibration pull, at least {MIN_NOISE_FRAMES}",
    )
    ns.set_defaults(func=cmd_noise)

    xp = sub.add_parser("experiment", help="run a Section IV experiment (single runs)")
    xp.add_argument("name", choices=[*EXPERIMENTS, "occlusion", "gain-map", "paper-sensitivity",
                                     "all"],
                    help="all: the Section IV ones; occlusion: the six IV-D tasks with the arm "
                         "rendered and an occluder mid-span; gain-map: ISE, IAE, JEU over "
                         "lambda0 x d; paper-sensitivity: the sweep that sets the fair paper "
                         "regime (all three beyond the paper)")  # fmt: skip
    xp.add_argument("--scenario", type=Path, default=None)
    _add_out(xp, "out/experiments")
    xp.add_argument("--frames", type=_positive_int, default=2000,
                    help="centerlines for 'features'")  # fmt: skip
    xp.add_argument("--steps", type=_positive_int, default=600, help="circle steps for 'circle'")
    xp.add_argument("--fraction", type=_number("positive"), default=0.2,
                    help="of the rod's length the occluder covers, for 'occlusion'")  # fmt: skip
    xp.set_defaults(func=cmd_experiment)

    rp = sub.add_parser(
        "reproduce", help="every experiment of Section IV, repeated, with statistics"
    )
    rp.add_argument(
        "--quick", action="store_true", help="2 repetitions instead of 10 (about 10 minutes)"
    )
    rp.add_argument("--only", nargs="+", choices=EXPERIMENTS, default=None)
    rp.add_argument("--workers", type=_positive_int, default=None, help="default: one per core")
    rp.add_argument("--dask", default=None,
                    help="Dask: 'local' (LocalCluster, 127.0.0.1) or tcp://host:port")  # fmt: skip
    _add_out(rp, "out/reproduce")
    rp.add_argument("--cache", type=Path, default=None,
                    help="finished runs, to resume (default: OUT/.cache)")  # fmt: skip
    rp.set_defaults(func=cmd_reproduce)

    sd = sub.add_parser("scene-demo", help="move along a short path; save frames and shapes")
    sd.add_argument("--scenario", type=Path, default=None)
    _add_out(sd, "out/scene_demo")
    sd.set_defaults(func=cmd_scene_demo)
    return p


def _bad_input_errors() -> tuple[type[Exception], ...]:
    from drake_rodservo.app.executor import ExecutorError
    from drake_rodservo.core.atlas import AtlasError
    from drake_rodservo.core.features import FeatureError
    from drake_rodservo.core.perception import PerceptionError
    from drake_rodservo.run.atlas import UnreachableTargetError
    from drake_rodservo.run.target import GripNotReachedError
    from drake_rodservo.sim.motion import SimulationError, UnreachableGripError

    return (ScenarioError, OutputError, PerceptionError, FeatureError, UnreachableGripError,
            GripNotReachedError, SimulationError, ExecutorError, AtlasError,
            UnreachableTargetError)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    from drake_rodservo.app import signals

    args = build_parser().parse_args(argv)
    prefix = f"rodservo {args.command}"
    try:
        with signals.handled_signals(prefix):
            return args.func(args)
    except KeyboardInterrupt as e:
        print(f"{prefix}: interrupted ({signals.describe(e)})", file=sys.stderr)
        return signals.exit_code(e)
    except _bad_input_errors() as e:
        kind = {"ScenarioError": "bad scenario: ", "UnreachableGripError": "unreachable: "}
        print(f"{prefix}: {kind.get(type(e).__name__, '')}{e}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
