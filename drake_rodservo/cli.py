"""The ``rodservo`` command line: shape, extract, run and demo."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from drake_rodservo.scenario import ScenarioError, load_scenario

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
    from drake_rodservo.motion import SceneRun, UnreachableGripError
    from drake_rodservo.scene import build_scene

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
    from drake_rodservo.motion import SceneRun
    from drake_rodservo.plots import plot_world_shapes
    from drake_rodservo.scene import build_scene, start_command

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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rodservo",
        description="Vision-based adaptive shape servoing of an elastic rod, simulated in Drake.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    sh = sub.add_parser("shape", help="move the gripper to a grip pose and record the rod shape")
    sh.add_argument("--grip", nargs=2, type=float, metavar=("X", "Y"), required=True,
                    help="grip point in the world frame (m)")
    sh.add_argument("--yaw", type=float, default=None,
                    help="yaw of the held end's tangent (deg); turns the tool (q = 3)")
    sh.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: models/)")
    sh.add_argument("--out", type=Path, required=True, help="output JSON file")
    sh.add_argument("--image", type=Path, default=None, help="also save the camera frame (PNG)")
    sh.add_argument("--speed", type=float, default=0.05, help="gripper speed (m/s)")
    sh.add_argument("--settle", type=float, default=1.0, help="settling time at the goal (s)")
    sh.set_defaults(func=cmd_shape)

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
