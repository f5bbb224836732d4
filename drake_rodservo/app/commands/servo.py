"""``rodservo demo``, ``run``, ``shape``, ``noise`` and ``scene-demo``: one scenario, one run."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from drake_rodservo.app.commands.common import (
    ESTIMATOR_KINDS,
    EXIT_INTERRUPTED,
    add_out,
    atlas_path,
    number,
    save_image,
    whole,
)
from drake_rodservo.config.build import load_scenario
from drake_rodservo.core.gains import CRITERIA
from drake_rodservo.io.outputs import (
    RUN_FILES,
    OutputError,
    check_output_file,
    marked,
    prepare_run_folder,
    same_file,
    write_text,
)

LONG_RUN_WARNING_S = 600.0


MIN_NOISE_FRAMES = 10  # the noise estimate detrends the changes of this many frames at least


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
    from drake_rodservo.core.perception import rgb_frame
    from drake_rodservo.run.target import check_reached
    from drake_rodservo.sim.motion import SceneRun
    from drake_rodservo.sim.scene import build_scene

    check_output_file(args.out, "--out", inputs=[args.scenario], force=args.force)
    if args.image is not None:
        check_output_file(args.image, "--image", inputs=[args.scenario, args.out], image=True,
                          force=args.force)  # fmt: skip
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
    write_text(args.out, json.dumps(marked(record), indent=2))
    if args.image is not None:
        save_image(args.image, rgb_frame(run.output("color_image")))
    print(f"wrote {args.out}")
    return 0


def cmd_scene_demo(args) -> int:
    """Move the gripper along a short path, saving camera frames and a plot of the shapes."""
    from drake_rodservo.app.plots import plot_world_shapes
    from drake_rodservo.config.build import start_command
    from drake_rodservo.core.perception import rgb_frame
    from drake_rodservo.sim.motion import SceneRun
    from drake_rodservo.sim.scene import build_scene

    s = load_scenario(args.scenario)
    out = prepare_run_folder(args.out, force=args.force, inputs=[args.scenario])
    run = SceneRun.start(build_scene(s))
    r0 = start_command(s)
    path = [r0 + d for d in ([0.0, -0.06], [-0.08, -0.06], [-0.08, 0.0], [0.0, 0.0])]
    shapes = [np.asarray(run.output("true_centerline")).reshape(-1, 2)]
    save_image(out / "frame_00.png", rgb_frame(run.output("color_image")))
    for i, r in enumerate(path, start=1):
        run.move_to(np.r_[r, r0[2:]], speed=0.05)
        run.settle(0.3)
        shapes.append(np.asarray(run.output("true_centerline")).reshape(-1, 2))
        save_image(out / f"frame_{i:02d}.png", rgb_frame(run.output("color_image")))
    plot_world_shapes(shapes, out / "shapes.png", s)
    print(f"scene demo: {len(shapes)} frames and shapes.png in {out}")
    return 0


def _mm(metres) -> str:
    return "unknown (a target from an image)" if metres is None else f"{metres * 1e3:.3g} mm"


def _summary(metrics: dict, out: Path) -> str:
    m = metrics
    initial = m["initial_error_px"]
    return (
        f"{m['end_reason']}: {m['message']}\n"
        f"  servo steps {m['servo_steps']} (+{m['babbling_steps']} babbling), final error "
        f"{m['final_error_px']:.3g} px (from "
        f"{'-' if initial is None else format(initial, '.1f')} px), true shape error "
        f"{_mm(m['true_shape_error_m'])}, real-time factor "
        f"{m['real_time_factor'] or 0:.2f}\n"
        f"  results in {out}/ (summary.png: the run at a glance; metrics.json, history.npz, "
        "error.png, dr.png, gain.png, shapes.png, world_shapes.png, estimator.png)"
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
    if save_frames and (out / "frames").is_dir():  # the frames of the run this one replaces
        import shutil

        shutil.rmtree(out / "frames")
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
    if not s.task.target_image:  # a photograph is read, not recorded (and fails at once)
        print("recording the target ...", file=sys.stderr, flush=True)
    target = record_target(s)
    if atlas is not None:
        verdict = judge(s, atlas, target.features)
        print(f"atlas: {verdict.kind}: the target is {verdict.distance_px:.1f} px from the "
              f"shapes this servo can make (reachable within {verdict.threshold_px:.1f} px)"
              + (": servoing as without an atlas" if verdict.kind == "unknown" else "")
              + (f"\n  (this atlas is coarse: {verdict.caveat})" if verdict.caveat else ""),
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


def cmd_run(args) -> int:
    s = load_scenario(args.scenario)
    if args.estimator is not None:
        s.estimator.kind = args.estimator
    if args.gain is not None:
        s.gain.criterion = args.gain
    if args.hardware:
        return _run_on_the_rig(s, args)
    return _run_scenario(s, args.out, args.meshcat, args.force, args.scenario, args.save_frames,
                         args.save_video, atlas_path(args, s))  # fmt: skip


def _rig_modules():
    """ur_rtde's two modules, or OutputError saying how to install them."""
    try:
        import rtde_control
        import rtde_receive
    except ImportError as e:
        raise OutputError("--hardware: ur_rtde is not installed (pip install "
                          f"'drake_rodservo[hardware]'): {e}") from e  # fmt: skip
    return rtde_control, rtde_receive


def _approach(s, control, receive, confirmed: bool) -> None:
    """`--approach`: an arm away from robot.start is brought there by one slow straight
    moveL, after a confirmation (or --yes); within the start tolerance, nothing moves."""
    import numpy as np

    from drake_rodservo.core.rig import start_offset
    from drake_rodservo.hw.station import rig_frames
    from drake_rodservo.hw.ur_driver import approach

    h = s.hardware
    goal, offset, turn = start_offset(rig_frames(s), s.robot.start, receive.getActualTCPPose())
    miss = float(np.linalg.norm(offset))
    if miss <= h.start_tolerance_m and turn <= h.start_tolerance_deg:
        return
    speed = h.approach_speed_m_s
    print(f"--approach: the TCP stands {miss * 1e3:.0f} mm and {turn:.1f} deg from robot.start; "
          f"one straight moveL there at {speed * 1e3:.0f} mm/s ({miss / speed:.1f} s); keep "
          "the path clear", file=sys.stderr)  # fmt: skip
    if not confirmed:
        if not sys.stdin.isatty():
            raise OutputError("--approach: no terminal to confirm on: pass --yes")
        if input("approach the start? type yes: ").strip() != "yes":
            raise OutputError("--approach: not confirmed; the arm did not move")
    moved = approach(control, receive, goal, h.approach_speed_m_s)
    print(f"--approach: moved {moved['distance_m'] * 1e3:.0f} mm, turned "
          f"{moved['turn_deg']:.1f} deg", file=sys.stderr)  # fmt: skip


def _connect(interface, host: str, *args):
    """An ur_rtde interface; its errors (remote control off, a script that does not start)
    as a RigError that names the robot."""
    from drake_rodservo.core.rig import RigError

    try:
        return interface(host, *args)
    except RuntimeError as e:
        raise RigError(f"hardware.robot_host {host}: {interface.__name__}: {e}") from e


def _check_rig_scenario(s) -> None:
    """What the scenario alone decides about a rig run, refused before a camera or a
    robot is opened: the oracle (it needs the simulated rod), a start outside the
    workspace box, a step bound below one servo step."""
    from drake_rodservo.config.build import camera_period

    h = s.hardware
    if s.estimator.kind == "oracle":
        raise OutputError(
            "--hardware: estimator.kind oracle needs the simulated rod's true "
            "Jacobian; a rig has none: choose ukf, lkf, rls, broyden or window"
        )
    x0, x1, y0, y1 = h.workspace
    x, y = s.robot.start[:2]
    if not (x0 <= x <= x1 and y0 <= y <= y1):
        raise OutputError(f"--hardware: robot.start ({x}, {y}) lies outside hardware."
                          f"workspace x [{x0}, {x1}], y [{y0}, {y1}]: no command could be "
                          "sent")  # fmt: skip
    step = s.controller.v_max * camera_period(s)
    if h.max_step_m < step:
        raise OutputError(f"--hardware: hardware.max_step_m {h.max_step_m} m is below one "
                          f"servo step (controller.v_max x T = {step:.4g} m): every full "
                          "step would be refused")  # fmt: skip


def _run_on_the_rig(s, args) -> int:
    """`rodservo run --hardware`: the same Diagram on a UR arm and a camera (run.hardware)."""
    from drake_rodservo.app.report import save_result
    from drake_rodservo.app.video import VideoSink
    from drake_rodservo.hw.link import check_robot
    from drake_rodservo.hw.station import open_camera
    from drake_rodservo.hw.ur_driver import stop_arm
    from drake_rodservo.run.hardware import run_hardware
    from drake_rodservo.run.station import make_station
    from drake_rodservo.run.target import target_from_image

    h = s.hardware
    if not h.robot_host:
        raise OutputError("--hardware: set hardware.robot_host, the robot's address")
    if not s.task.target_image:
        raise OutputError("--hardware: on the rig s* comes from a photograph of the desired "
                          "shape: set task.target_image")  # fmt: skip
    _check_rig_scenario(s)  # everything the scenario alone decides, before any device
    if s.perception.color == "auto":
        learn = "`rodservo colors FRAME --at U V`"
        raise OutputError("--hardware: perception.color auto learns from a simulated frame; "
                          f"on the rig set the thresholds ({learn})")  # fmt: skip
    control_module, receive_module = _rig_modules()
    target = target_from_image(s, Path(s.task.target_image))  # named before any motion
    x0, x1, y0, y1 = h.workspace
    turn = f", {h.max_step_deg:g} deg" if s.robot.num_commands > 2 else ""
    speed = (f" (speedL at most {h.max_speed_m_s * 1e3:.0f} mm/s)" if h.mode == "speedL"
             else "")  # fmt: skip
    print(f"rig: {h.robot_host}, camera {h.camera}; commands at {s.camera.rate_hz:g} Hz streamed "
          f"as {h.mode} at {h.rate_hz:g} Hz{speed}; workspace x [{x0}, {x1}] m, y [{y0}, {y1}] "
          f"m; tool at z {h.tool_height} m (base frame); at most {h.max_step_m * 1e3:.1f} mm"
          f"{turn} a command, {s.controller.v_max * 1e3:.0f} mm/s; start at robot.start "
          f"{s.robot.start[:2]}; keep the speed slider low for a first run",
          file=sys.stderr)  # fmt: skip
    if not args.yes:
        if not sys.stdin.isatty():
            raise OutputError("--hardware: no terminal to confirm on: pass --yes")
        if input("start the arm? type yes: ").strip() != "yes":
            print("not started", file=sys.stderr)
            return 0
    out = prepare_run_folder(args.out, force=args.force, inputs=[args.scenario])
    # the camera first (a missing one must not start and stop the robot's program), then
    # the robot's ports checked with a timeout (ur_rtde has none), then ur_rtde
    camera = open_camera(s)
    try:
        check_robot(h.robot_host)
        control = _connect(control_module.RTDEControlInterface, h.robot_host, h.rate_hz)
    except BaseException:
        camera.stop()
        raise
    try:
        receive = _connect(receive_module.RTDEReceiveInterface, h.robot_host)
        if args.approach:  # before the driver: its watchdog would stop a long moveL
            _approach(s, control, receive, args.yes)
        station = make_station(s, hardware=(control, receive), camera=camera)
    except BaseException:
        camera.stop()
        for failed in stop_arm(control, h.mode):  # the link may be gone: say it, go on
            print(f"--hardware: {failed}", file=sys.stderr)
        raise
    video = VideoSink(out / "camera.mkv", s.camera.rate_hz)  # every frame, for a replay
    try:
        result = run_hardware(s, target, station, on_frame=video)
        video.close()
    finally:
        video.discard()
    metrics = save_result(s, target, result, out)
    rig = metrics["hardware"]
    rate = rig["achieved_realtime_rate"] or 0.0
    print(f"{result.end_reason}: {result.message}\n  {rig['commands_sent']} servoL commands, "
          f"{rig['camera_frames']} camera frames, real-time rate {rate:.2f}; the arm "
          f"stopped; results in {out}/")  # fmt: skip
    return result.exit_code or EXIT_INTERRUPTED if result.end_reason == "interrupted" else 0


def _setting(text: str):
    """--set SECTION.KEY=VALUE (VALUE as YAML) -> (section, key, value)."""
    import yaml

    name, sep, value = text.partition("=")
    section, dot, key = name.partition(".")
    if not (sep and dot and section and key):
        raise OutputError(f"--set {text}: expected SECTION.KEY=VALUE, e.g. estimator.kind=lkf")
    try:
        return section, key, yaml.safe_load(value)
    except yaml.YAMLError as e:
        raise OutputError(f"--set {text}: the value is not YAML ({e})") from e


def cmd_replay(args) -> int:
    """Re-run the servo systems on a run's recorded frames; compare the commands."""
    from drake_rodservo.run.replay import check_changes, replay

    changes: dict = {}
    for text in args.set or []:
        section, key, value = _setting(text)
        changes.setdefault(section, {})[key] = value
    check_changes(changes)  # refused before any work, as the output path
    if args.out is not None:  # checked before the replay runs, not after
        run = Path(args.run_dir)
        check_output_file(args.out, "--out", inputs=[run / n for n in RUN_FILES],
                          force=args.force)  # fmt: skip
    r = replay(args.run_dir, changes)
    same = r["first_different_frame"] is None
    compared = r["frames_compared"]
    print(f"compared {compared} frames ({'the run' if not changes else f'with {changes}'}; "
          f"the log holds {r['frames_logged']}, the video {r['frames_in_video']}"
          + (f": {r['shortfall']}, only {compared} compared" if r["shortfall"] else "") + "): "
          + ("the same commands" if same else f"the commands part at frame "
             f"{r['first_different_frame']}")
          + f" (max |delta r| {r['max_command_difference_m']:.3g} m, max |delta dr| "
          f"{r['max_dr_difference']:.3g} units); end {r['end_reason'] or 'none (frames ran out)'}"
          f", recorded {r['recorded_end_reason']}")  # fmt: skip
    if args.out is not None:
        write_text(args.out, json.dumps(marked(r), indent=2))
    return 0


def cmd_demo(args) -> int:
    s = load_scenario(args.scenario)
    s.estimator.kind = "ukf"
    print("demo: default scenario, UKF estimator; recording the target, then servoing ...")
    return _run_scenario(s, args.out, False, args.force, args.scenario)


def cmd_noise(args) -> int:
    """Measure the features' frame-to-frame noise: the estimators' W and R."""
    from drake_rodservo.app.experiments import feature_noise

    s = load_scenario(args.scenario)
    m = feature_noise(s, frames=args.frames)
    print(
        f"{m['basis']} n = {m['order']}: per-step signal {m['signal_px']:.3f} px, noise "
        f"{m['noise_px']:.3f} px over {m['frames']} frames of {m['step_mm']:.3f} mm\n"
        f"measurement noise W = R = {m['W_px2']:.4g} px^2 "
        f"(estimator: {{ukf: {{W: {m['W_px2']:.3g}}}, lkf: {{R: {m['W_px2']:.3g}}}}})"
    )
    return 0


def register(sub) -> None:
    """Add this module's commands to the `rodservo` subparsers."""
    dm = sub.add_parser("demo", help="the default scenario with the UKF, end to end")
    dm.add_argument("--scenario", type=Path, default=None)
    add_out(dm, "out/demo")
    dm.set_defaults(func=cmd_demo)

    rn = sub.add_parser("run", help="servo the rod to the scenario's target through the camera")
    rn.add_argument("scenario", type=Path, nargs="?", default=None,
                    help="scenario YAML (default: the package's default)")  # fmt: skip
    rn.add_argument("--estimator", choices=list(ESTIMATOR_KINDS), default=None,
                    help="override estimator.kind")  # fmt: skip
    rn.add_argument("--gain", choices=list(CRITERIA), default=None,
                    help="override gain.criterion")  # fmt: skip
    add_out(rn, "out/run")
    rn.add_argument("--save-frames", action="store_true",
                    help="save every camera frame the servo saw in OUT/frames/ (PNG): "
                    "`rodservo extract OUT/frames` reruns the perception on them")  # fmt: skip
    rn.add_argument("--save-video", action="store_true",
                    help="save every camera frame the servo saw as OUT/camera.mkv (FFV1, "
                    "lossless): `rodservo extract OUT/camera.mkv` sees the same")  # fmt: skip
    rn.add_argument("--atlas", type=Path, default=None,
                    help="an atlas (`rodservo explore`): refuse an unreachable target before "
                    "any motion, else drive along the atlas and servo from there")  # fmt: skip
    rn.add_argument("--hardware", action="store_true",
                    help="run on the rig (the scenario's hardware section: a UR arm through "
                    "ur_rtde, a camera through OpenCV) at real time; s* from task.target_image; "
                    "docs/HARDWARE.md")  # fmt: skip
    rn.add_argument("--yes", action="store_true",
                    help="with --hardware: start without asking to confirm")  # fmt: skip
    rn.add_argument("--approach", action="store_true",
                    help="with --hardware: bring an arm standing elsewhere to robot.start by "
                    "one straight moveL at hardware.approach_speed_m_s, after a "
                    "confirmation (or --yes); without it such a start is refused")  # fmt: skip
    rn.add_argument("--meshcat", action="store_true",
                    help="show the run in Meshcat (localhost); Enter ends")  # fmt: skip
    rn.set_defaults(func=cmd_run)

    rp = sub.add_parser("replay", help="re-run the servo on a run's recorded frames and "
                        "compare its commands (a --save-video or --hardware run)")  # fmt: skip
    rp.add_argument("run_dir", type=Path, help="the run's --out folder")
    rp.add_argument("--set", nargs="+", metavar="SECTION.KEY=VALUE", default=None,
                    help="settings changed for the replay, e.g. gain.criterion=ise")  # fmt: skip
    rp.add_argument("--out", type=Path, default=None, help="also write the comparison (JSON)")
    rp.add_argument("--force", action="store_true",
                    help="replace an --out file this tool did not write")  # fmt: skip
    rp.set_defaults(func=cmd_replay)

    sh = sub.add_parser("shape", help="move the gripper to a grip pose and record the rod shape")
    sh.add_argument("--grip", nargs=2, type=number("any", -2.0, 2.0), metavar=("X", "Y"),
                    required=True, help="grip point in the world frame (m)")  # fmt: skip
    sh.add_argument("--yaw", type=number("any", -360.0, 360.0), default=None,
                    help="yaw of the held end's tangent (deg); turns the tool (q = 3)")  # fmt: skip
    sh.add_argument("--scenario", type=Path, default=None, help="scenario YAML")
    sh.add_argument("--out", type=Path, required=True, help="output JSON file")
    sh.add_argument("--image", type=Path, default=None, help="also save the camera frame (PNG)")
    sh.add_argument("--speed", type=number("positive", 0.001, 1.0), default=0.05,
                    help="gripper speed (m/s), in [0.001, 1]")  # fmt: skip
    sh.add_argument("--settle", type=number("nonnegative", 0.0, 60.0), default=1.0,
                    help="settling time at the goal (s), at most 60")  # fmt: skip
    sh.add_argument("--force", action="store_true",
                    help="replace existing output files that rodservo did not write")  # fmt: skip
    sh.set_defaults(func=cmd_shape)

    ns = sub.add_parser("noise", help="measure the features' noise (sets estimator W and R)")
    ns.add_argument("--scenario", type=Path, default=None)
    ns.add_argument(
        "--frames",
        type=whole(MIN_NOISE_FRAMES, 10_000),
        default=60,
        help=f"frames of the calibration pull, at least {MIN_NOISE_FRAMES}",
    )
    ns.set_defaults(func=cmd_noise)

    sd = sub.add_parser("scene-demo", help="move along a short path; save frames and shapes")
    sd.add_argument("--scenario", type=Path, default=None)
    add_out(sd, "out/scene_demo")
    sd.set_defaults(func=cmd_scene_demo)
