"""The ``rodservo`` command line: shape, extract, run and demo."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from drake_rodservo.config.build import load_scenario
from drake_rodservo.config.scenario import ScenarioError

EXIT_BAD_INPUT = 2


def _write_png(path: Path, rgb: np.ndarray) -> None:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write image {path}")


def rgb_of(image) -> np.ndarray:
    """The RGB channels (H, W, 3, uint8) of a Drake ImageRgba8U."""
    return np.array(image.data, copy=True)[:, :, :3]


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
    from drake_rodservo.sim.motion import SceneRun, UnreachableGripError
    from drake_rodservo.sim.scene import build_scene

    s = load_scenario(args.scenario)
    if args.yaw is not None:
        s.robot.num_commands = 3
    goal = [args.grip[0], args.grip[1]] + ([np.radians(args.yaw)] if args.yaw is not None else [])
    scene = build_scene(s, with_camera=args.image is not None)
    run = SceneRun.start(scene)
    try:
        run.move_to(goal, speed=args.speed)
    except UnreachableGripError as e:
        print(f"rodservo shape: unreachable grip pose: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    run.settle(args.settle)
    record = shape_record(run)
    record["command"] = list(map(float, goal))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2))
    if args.image is not None:
        _write_png(args.image, rgb_of(run.output("color_image")))
    print(f"wrote {args.out}")
    return 0


def cmd_scene_demo(args) -> int:
    """Move the gripper along a short path, saving camera frames and a plot of the shapes."""
    from drake_rodservo.app.plots import plot_world_shapes
    from drake_rodservo.config.build import start_command
    from drake_rodservo.sim.motion import SceneRun
    from drake_rodservo.sim.scene import build_scene

    s = load_scenario(args.scenario)
    out = Path(args.out)
    scene = build_scene(s)
    run = SceneRun.start(scene)
    r0 = start_command(s)
    path = [r0 + d for d in ([0.0, -0.06], [-0.08, -0.06], [-0.08, 0.0], [0.0, 0.0])]
    shapes = [np.asarray(run.output("true_centerline")).reshape(-1, 2)]
    _write_png(out / "frame_00.png", rgb_of(run.output("color_image")))
    for i, r in enumerate(path, start=1):
        run.move_to(np.r_[r, r0[2:]], speed=0.05)
        run.settle(0.3)
        shapes.append(np.asarray(run.output("true_centerline")).reshape(-1, 2))
        _write_png(out / f"frame_{i:02d}.png", rgb_of(run.output("color_image")))
    plot_world_shapes(shapes, out / "shapes.png", s)
    print(f"scene demo: {len(shapes)} frames and shapes.png in {out}")
    return 0


def draw_overlay(rgb: np.ndarray, centerline, reconstruction: np.ndarray) -> np.ndarray:
    """The image with the skeleton path (yellow), the N points (green), the first point
    (magenta ring), the marker (cyan cross) and the reconstruction B s (red)."""
    import cv2

    out = np.ascontiguousarray(rgb.copy())
    cv2.polylines(out, [centerline.path.astype(np.int32)], False, (255, 220, 0), 1)
    cv2.polylines(out, [np.round(reconstruction).astype(np.int32)], False, (255, 0, 0), 1)
    for u, v in np.round(centerline.points).astype(int):
        cv2.circle(out, (int(u), int(v)), 2, (0, 200, 0), -1)
    u0, v0 = np.round(centerline.points[0]).astype(int)
    cv2.circle(out, (int(u0), int(v0)), 6, (255, 0, 255), 2)
    if centerline.marker is not None:
        mu, mv = np.round(centerline.marker).astype(int)
        cv2.drawMarker(out, (int(mu), int(mv)), (0, 255, 255), cv2.MARKER_CROSS, 12, 2)
    return out


def cmd_extract(args) -> int:
    """The servo's own perception and features (the scenario's settings) on an image file."""
    import dataclasses

    import cv2

    from drake_rodservo.config.build import feature_basis, perception_params
    from drake_rodservo.core.features import FeatureError, fit
    from drake_rodservo.core.perception import PerceptionError, extract_centerline

    bgr = cv2.imread(str(args.image), cv2.IMREAD_COLOR)
    if bgr is None:
        print(f"rodservo extract: cannot read image {args.image}", file=sys.stderr)
        return EXIT_BAD_INPUT
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    s = load_scenario(args.scenario)
    overrides = {
        "num_points": args.points,
        "rod_hsv_lower": None if args.hsv_lower is None else tuple(args.hsv_lower),
        "rod_hsv_upper": None if args.hsv_upper is None else tuple(args.hsv_upper),
    }
    if args.basis is not None:
        s.features.basis = args.basis
    if args.order is not None:
        s.features.order = args.order
    try:
        params = dataclasses.replace(
            perception_params(s.perception),
            **{k: v for k, v in overrides.items() if v is not None},
        )
        basis = feature_basis(s.features)
        centerline = extract_centerline(rgb, params, start=args.start)
        result = fit(centerline.points, centerline.rho, basis)
    except (PerceptionError, FeatureError) as e:
        print(f"rodservo extract: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    record = {
        "image": str(args.image),
        "basis": basis.name,
        "order": basis.order,
        "centerline": centerline.points.tolist(),
        "rho": centerline.rho.tolist(),
        "marker": None if centerline.marker is None else centerline.marker.tolist(),
        "features": result.features.tolist(),
        "reconstruction_error_px": result.residual,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2))
    if args.overlay is not None:
        _write_png(args.overlay, draw_overlay(rgb, centerline, result.reconstruction))
    print(
        f"wrote {args.out}: {len(centerline.points)} points, "
        f"reconstruction error {result.residual:.3f} px"
    )
    return 0


def _summary(metrics: dict, out: Path) -> str:
    m = metrics
    return (
        f"{m['end_reason']}: {m['message']}\n"
        f"  servo steps {m['servo_steps']} (+{m['babbling_steps']} babbling), final error "
        f"{m['final_error_px']:.2f} px (from {m['initial_error_px']:.1f} px), true shape error "
        f"{m['true_shape_error_m'] * 1e3:.2f} mm, real-time factor {m['real_time_factor']:.2f}\n"
        f"  results in {out}/ (metrics.json, history.npz, error.png, dr.png, gain.png, "
        "shapes.png, world_shapes.png, estimator.png)"
    )


def _run_scenario(s, out: Path, use_meshcat: bool) -> int:
    from drake_rodservo.app.report import run_task
    from drake_rodservo.core.perception import PerceptionError
    from drake_rodservo.sim.motion import UnreachableGripError

    meshcat = None
    if use_meshcat:
        from pydrake.geometry import Meshcat, MeshcatParams

        meshcat = Meshcat(MeshcatParams(host="localhost"))
        print(f"meshcat: {meshcat.web_url()}")
    try:
        metrics = run_task(s, out, meshcat=meshcat)
    except UnreachableGripError as e:
        print(f"rodservo: unreachable target: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except PerceptionError as e:
        print(f"rodservo: the target image has no usable rod: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(_summary(metrics, out))
    if meshcat is not None and sys.stdin.isatty():
        input("press Enter to close meshcat ")
    return 0


def cmd_run(args) -> int:
    s = load_scenario(args.scenario)
    if args.estimator is not None:
        s.estimator.kind = args.estimator
    if args.gain is not None:
        s.gain.criterion = args.gain
    return _run_scenario(s, args.out, args.meshcat)


def cmd_demo(args) -> int:
    s = load_scenario(args.scenario)
    s.estimator.kind = "ukf"
    print("demo: default scenario, UKF estimator; recording the target, then servoing ...")
    return _run_scenario(s, args.out, False)


def cmd_benchmark(args) -> int:
    """Seeded random reachable tasks per class, in parallel; summary.json, table, plots."""
    from drake_rodservo.app.benchmark import benchmark, table

    s = load_scenario(args.scenario)
    if args.estimator is not None:
        s.estimator.kind = args.estimator
    out = args.out / s.estimator.kind if args.out_per_estimator else args.out
    summary = benchmark(s, args.classes, args.tasks, args.seed, out, args.workers)
    print(table(summary))
    print(f"results in {out}/ (summary.json, tasks.json, benchmark.md, benchmark.png)")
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


def cmd_experiment(args) -> int:
    """The Section IV experiments (app.experiments), one after the other."""
    import time

    from drake_rodservo.app import experiments

    s = load_scenario(args.scenario)
    out = args.out
    runs = {
        "features": lambda: experiments.feature_comparison(s, out / "features", args.frames),
        "circle": lambda: experiments.jacobian_circle(s, out / "circle", args.steps),
        "tasks": lambda: experiments.servo_tasks(s, out / "tasks"),
        "faults": lambda: experiments.fault_cases(s, out / "faults"),
        "gains": lambda: experiments.gain_comparison(s, out / "gains"),
    }
    for name in EXPERIMENTS if args.name == "all" else [args.name]:
        t0 = time.perf_counter()
        print(runs[name]())
        print(f"({name}: {time.perf_counter() - t0:.0f} s)\n", flush=True)
    return 0


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rodservo",
        description="Vision-based adaptive shape servoing of an elastic rod, simulated in Drake.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    sh = sub.add_parser("shape", help="move the gripper to a grip pose and record the rod shape")
    sh.add_argument(
        "--grip",
        nargs=2,
        type=float,
        metavar=("X", "Y"),
        required=True,
        help="grip point in the world frame (m)",
    )
    sh.add_argument(
        "--yaw",
        type=float,
        default=None,
        help="yaw of the held end's tangent (deg); turns the tool (q = 3)",
    )
    sh.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: models/)")
    sh.add_argument("--out", type=Path, required=True, help="output JSON file")
    sh.add_argument("--image", type=Path, default=None, help="also save the camera frame (PNG)")
    sh.add_argument("--speed", type=float, default=0.05, help="gripper speed (m/s)")
    sh.add_argument("--settle", type=float, default=1.0, help="settling time at the goal (s)")
    sh.set_defaults(func=cmd_shape)

    ex = sub.add_parser("extract", help="centerline and features of a rod in any image file")
    ex.add_argument("image", type=Path, help="image file (PNG, JPEG, ...)")
    ex.add_argument(
        "--points",
        type=int,
        default=None,
        help="number of centerline points N (default: the scenario's, 50)",
    )
    ex.add_argument(
        "--basis",
        default=None,
        help="polynomial, bezier, nurbs, sinusoidal or bspline (default: the scenario's, nurbs)",
    )
    ex.add_argument(
        "--order", type=int, default=None, help="fitting order n (default: the scenario's, 8)"
    )
    ex.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="scenario whose perception and features settings to use",
    )
    ex.add_argument(
        "--start",
        nargs=2,
        type=float,
        metavar=("U", "V"),
        default=None,
        help="start the centerline at the rod end nearest this pixel "
        "(default: nearest the red marker)",
    )
    ex.add_argument(
        "--hsv-lower",
        nargs=3,
        type=int,
        metavar=("H", "S", "V"),
        default=None,
        help="lower HSV bound of the rod colour (OpenCV units)",
    )
    ex.add_argument("--hsv-upper", nargs=3, type=int, metavar=("H", "S", "V"), default=None)
    ex.add_argument("--out", type=Path, required=True, help="output JSON file")
    ex.add_argument("--overlay", type=Path, default=None, help="save a drawing of what was found")
    ex.set_defaults(func=cmd_extract)

    rn = sub.add_parser("run", help="servo the rod to the scenario's target through the camera")
    rn.add_argument(
        "scenario",
        type=Path,
        nargs="?",
        default=None,
        help="scenario YAML (default: models/default.scenarios.yaml)",
    )
    rn.add_argument(
        "--estimator", choices=["ukf", "lkf", "rls"], default=None, help="override estimator.kind"
    )
    rn.add_argument(
        "--gain", choices=["fix", "ise", "iae", "jeu"], default=None, help="override gain.criterion"
    )
    rn.add_argument("--out", type=Path, default=Path("out/run"), help="results folder")
    rn.add_argument(
        "--meshcat",
        action="store_true",
        help="show the run in Meshcat (localhost) and wait for Enter at the end",
    )
    rn.set_defaults(func=cmd_run)

    dm = sub.add_parser("demo", help="the default scenario with the UKF, end to end")
    dm.add_argument("--scenario", type=Path, default=None)
    dm.add_argument("--out", type=Path, default=Path("out/demo"))
    dm.set_defaults(func=cmd_demo)

    bm = sub.add_parser(
        "benchmark", help="the servo on seeded random reachable tasks (small, large, yaw)"
    )
    bm.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: default)")
    bm.add_argument("--class", dest="classes", nargs="+", default=["small", "large", "yaw"],
                    choices=["small", "large", "yaw"], help="task classes")  # fmt: skip
    bm.add_argument("--estimator", choices=["ukf", "lkf", "rls"], default=None)
    bm.add_argument("--tasks", type=_positive_int, default=30, help="tasks per class")
    bm.add_argument("--seed", type=int, default=0)
    bm.add_argument("--workers", type=_positive_int, default=None, help="default: one per core")
    bm.add_argument("--out", type=Path, default=Path("out/benchmark"))
    bm.add_argument("--out-per-estimator", action="store_true",
                    help="write into OUT/ESTIMATOR/")  # fmt: skip
    bm.set_defaults(func=cmd_benchmark)

    ns = sub.add_parser("noise", help="measure the features' noise (sets estimator W and R)")
    ns.add_argument("--scenario", type=Path, default=None)
    ns.add_argument("--frames", type=_positive_int, default=60)
    ns.set_defaults(func=cmd_noise)

    xp = sub.add_parser("experiment", help="run a Section IV experiment (single runs)")
    xp.add_argument("name", choices=[*EXPERIMENTS, "all"])
    xp.add_argument("--scenario", type=Path, default=None)
    xp.add_argument("--out", type=Path, default=Path("out/experiments"))
    xp.add_argument("--frames", type=int, default=2000, help="centerlines for 'features'")
    xp.add_argument("--steps", type=int, default=600, help="circle steps for 'circle'")
    xp.set_defaults(func=cmd_experiment)

    sd = sub.add_parser("scene-demo", help="move along a short path; save frames and shapes")
    sd.add_argument("--scenario", type=Path, default=None)
    sd.add_argument("--out", type=Path, default=Path("out/scene_demo"))
    sd.set_defaults(func=cmd_scene_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ScenarioError as e:
        print(f"rodservo: bad scenario: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
