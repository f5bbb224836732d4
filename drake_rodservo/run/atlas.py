"""The atlas in the scene: ``rodservo explore``, the verdict before servoing, guided runs.

``explore_scenario`` drives the grip of the simulated robot along ``core.atlas``'s ring
sweeps over the workspace the rod allows and keeps, at each stop, the pose it commanded
and the features the camera gave (the servo's own perception): no physics model is
read. ``judge`` gives the verdict on a target; ``guided_servo`` drives along the
atlas to the target's nearest entry, starts the estimator from the atlas' Jacobian there
(no babbling; the supervisor's recovery babbles if that J disagrees), then servos.
"""

from __future__ import annotations

import copy
import json
import math
import time
from pathlib import Path

import numpy as np
import yaml

from drake_rodservo.config.build import (
    feature_basis,
    motion_units,
    perception_params,
    validate,
    workspace_guard,
)
from drake_rodservo.config.scenario import MODELS_DIR, Scenario, dump_scenario
from drake_rodservo.core.atlas import (
    DEFAULT_YAWS_DEG,
    Atlas,
    AtlasError,
    check_made_for,
    curves,
    explore,
    load_atlas,
    ring_sweeps,
    section_hashes,
    sweep_order,
    visited_stops,
)
from drake_rodservo.core.control import ERROR_POINTS
from drake_rodservo.io import signals
from drake_rodservo.io.outputs import atomic_path
from drake_rodservo.run.threads import single_threaded

ATLAS_SECTIONS = ("rod", "camera", "perception", "features", "plant", "occluders", "robot")
ROBOT_FREE = ("start", "num_commands")  # robot keys an atlas does not depend on
PLANT_FREE = ("retries", "retry_factor")  # nor these: they act only on a failed step
# Keys added after atlases were first made: left out while at these values (the shapes
# then are those of the rod before the key), so an atlas made before them still serves
ADDED_KEYS = {"rod": {"stiffness_profile": [], "rest_curvature_profile": []}}
MODEL_FILES = ("ur5/ur5.sdf", "clamp.sdf", "table.sdf", "scene.dmd.yaml")  # what is drawn
HALF_ANGLE = 1.8  # rad about the clamp's tangent, each way; each sweep turns back where the
# rod leaves the view (core.atlas.ViewCut). At 0.9 (the last atlas) the sector missed the
# seen side past 52 deg, where 15 of 30 far targets of seed 3 lie, and spent 30 % of its
# stops on the side the camera does not see (below -20 deg)
INNER_MARGIN, OUTER_MARGIN = 0.04, 0.01  # m inside the workspace (as the benchmark's tasks)


def scene_sections(s: Scenario) -> dict:
    """The values of the sections the rod's shapes in the image depend on (robot: but its
    start and q; plant: but its retries), as an atlas keeps them to name what differs."""
    data = yaml.safe_load(dump_scenario(s))
    for section, keys in (("robot", ROBOT_FREE), ("plant", PLANT_FREE)):
        for key in keys:
            data.get(section, {}).pop(key, None)
    for section, added in ADDED_KEYS.items():
        for key, unset in added.items():
            if data.get(section, {}).get(key, unset) == unset:
                data.get(section, {}).pop(key, None)
    return {k: data.get(k) for k in ATLAS_SECTIONS}


def scene_hashes(s: Scenario) -> dict[str, str]:
    """A hash per section the rod's shapes in the image depend on (robot: but its start),
    and of the models drawn ("models": the arm's looks change what it hides of the rod)."""
    sections = {k: json.dumps(v, sort_keys=True) for k, v in scene_sections(s).items()}
    sections["models"] = "".join((MODELS_DIR / f).read_text() for f in MODEL_FILES)
    return section_hashes(sections)


def basis_matrix(s: Scenario) -> np.ndarray:
    return feature_basis(s.features).matrix(np.linspace(0.0, 1.0, ERROR_POINTS))


def lattice(s: Scenario, spacing: float, yaw_offsets_deg=DEFAULT_YAWS_DEG):
    """The exploration's stops, their segments and offsets: ``core.atlas.ring_sweeps`` over the
    annulus sector the rod allows (with the benchmark's margins), HALF_ANGLE about the
    clamp's tangent, at the start's yaw plus each offset (``core.atlas.sweep_order``)."""
    guard = workspace_guard(s)
    radii = (guard.min_distance + INNER_MARGIN, guard.max_distance - OUTER_MARGIN)
    yaws = np.radians(s.robot.start[2] + np.asarray(sweep_order(yaw_offsets_deg)))
    return ring_sweeps(guard.clamp_xy, math.radians(s.rod.clamp_angle_deg), radii,
                       HALF_ANGLE, spacing, yaws)  # fmt: skip


def explore_scenario(s: Scenario, out: Path, spacing: float = 0.03,
                     yaw_offsets_deg=DEFAULT_YAWS_DEG, speed: float = 0.05, settle: float = 0.3,
                     progress=None) -> Atlas:  # fmt: skip
    """Explore the scenario's workspace and write the atlas to `out` (see the module
    docstring). Progress is kept in `out`'s ``.partial.npz`` sibling every stop; a later
    call with the same arguments resumes from it (driving the path up to where it
    stopped, without frames), so an interrupted exploration loses at most one stop."""
    from drake_rodservo.core.perception import rgb_frame
    from drake_rodservo.core.servo import observe
    from drake_rodservo.run.target import with_learned_colors
    from drake_rodservo.sim.motion import SceneRun, SimulationError, UnreachableGripError
    from drake_rodservo.sim.scene import build_scene

    out = Path(out)
    poses, segments, offsets = lattice(s, spacing, yaw_offsets_deg)
    seeing = with_learned_colors(s)  # perception.color auto: as the servo will see
    params, basis = perception_params(seeing.perception), feature_basis(s.features)
    explorer = copy.deepcopy(seeing)
    explorer.robot.num_commands = 3  # the tool's yaw is commanded too
    partial = out.with_name(f".{out.stem}.partial.npz")
    key = json.dumps({"hashes": scene_hashes(s), "poses": poses.round(9).tolist(),
                      "speed": speed, "settle": settle})  # fmt: skip
    seen = _resume(partial, key)
    t0, sim = time.perf_counter(), {"time": 0.0, "frames": 0, "unreached": 0, "failed": 0}
    with single_threaded():
        scene = {"run": None, "segment": None}
        at = {"k": 0}  # the next stop

        def drive(k):
            """To stop k; a segment begins from the rod at rest at its first pose with the
            tool at the start's yaw (placed there, as a task's start is), then turned in
            place to the segment's yaw (as a turn from the start is made): the folds of
            one ring do not carry over."""
            at["k"] = k + 1
            if scene["run"] is None or segments[k] != scene["segment"]:
                scene["segment"] = segments[k]
                placed = copy.deepcopy(explorer)
                x, y, _ = poses[k]
                placed.robot.start = [float(x), float(y), float(s.robot.start[2])]
                if scene["run"] is not None:
                    sim["time"] += scene["run"].time
                try:
                    scene["run"] = SceneRun.start(build_scene(placed))
                except ValueError as e:  # the arm cannot take it: try the segment's next
                    scene["run"] = None
                    raise UnreachableGripError(str(e)) from e
            scene["run"].move_to(poses[k], speed=speed)

        first = len(seen) and int(np.flatnonzero(segments == segments[len(seen) - 1])[0])
        replay = np.flatnonzero(visited_stops(segments, offsets, seen))
        for k in replay[replay >= first]:  # back to where an interrupted exploration stopped
            try:
                drive(k)
            except UnreachableGripError:
                pass
        at["k"] = len(seen)

        def see(pose):
            try:
                drive(at["k"])
                run = scene["run"]
                run.settle(settle)
            except UnreachableGripError:
                sim["unreached"] += 1
                return None
            except SimulationError:  # the next stop places the rod at rest anew
                sim["time"] += scene["run"].time
                scene["run"], sim["failed"] = None, sim["failed"] + 1
                return None
            image = np.array(rgb_frame(run.output("color_image")))[:, :, :3]
            sim["frames"] += 1
            obs = observe(image, params, basis)
            return obs.features if obs.valid and obs.visible_fraction >= 1.0 else None

        def keep(k, features):
            at["k"] = k + 1  # the next stop (this one may not have been visited)
            seen.append(features)
            _save_partial(partial, key, seen)
            if progress is not None:
                progress(k, len(poses))
            check_signal()  # a signal noted during the stop: raised here, the stop kept

        header = {"hashes": scene_hashes(s), "sections": scene_sections(s), "speed": speed,
                  "settle": settle,
                  "yaw_offsets_deg": list(map(float, yaw_offsets_deg))}  # fmt: skip
        resumed = len(seen)
        layers = sorted(set(map(float, yaw_offsets_deg)))
        yaw_step = float(np.radians(np.min(np.diff(layers)))) if len(layers) > 1 else 0.0
        with signals.deferred() as check_signal:
            atlas = explore(poses, see, spacing, yaw_step, motion_units(explorer),
                            basis_matrix(s), header, seen=list(seen), on_entry=keep,
                            segments=segments, offsets=offsets)  # fmt: skip
    sim["time"] += scene["run"].time if scene["run"] is not None else 0.0
    path_m = float(np.linalg.norm(np.diff(atlas.poses[:, :2], axis=0), axis=1).sum())
    atlas.header.update(
        wall_time_s=time.perf_counter() - t0, simulated_time_s=sim["time"],
        resumed_entries=resumed, frames=sim["frames"], unreached=sim["unreached"],
        simulation_failures=sim["failed"],
        path_length_m=path_m,
        # a real robot at the same speed and settling (placing the rod at each sweep's
        # start not counted)
        real_robot_time_s=path_m / speed + len(atlas.poses) * settle,
    )  # fmt: skip
    with atomic_path(out) as tmp:
        atlas.save(tmp)
    partial.unlink(missing_ok=True)
    return atlas


def _resume(partial: Path, key: str) -> list:
    if not partial.is_file():
        return []
    try:
        with np.load(partial, allow_pickle=False) as data:
            if str(data["key"]) != key:
                return []  # another exploration's progress: start again
            F, valid = np.array(data["features"]), np.array(data["valid"])
    except Exception:  # a progress file cut by the interruption itself: start again
        return []
    return [f if ok else None for f, ok in zip(F, valid, strict=True)]


def _save_partial(partial: Path, key: str, seen: list) -> None:
    p = next((len(f) for f in seen if f is not None), 0)
    F = np.array([np.zeros(p) if f is None else f for f in seen]).reshape(len(seen), p)
    with atomic_path(partial) as tmp:
        np.savez(tmp, key=key, features=F, valid=np.array([f is not None for f in seen]))


def open_atlas(s: Scenario, path: Path) -> Atlas:
    """The atlas at `path`, checked to be made for this scenario's scene."""
    atlas = load_atlas(path)
    check_made_for(atlas, scene_hashes(s), path, scene_sections(s))
    p = feature_basis(s.features).size
    if atlas.features.shape[1] != p:  # the hashes match, the arrays do not: an edited file
        mine = f"this scenario's {s.features.basis} n = {s.features.order} has {p}"
        raise AtlasError(f"atlas {path}: {atlas.features.shape[1]} features per entry, {mine}")
    if atlas.curves.shape[1] != 2 * ERROR_POINTS:
        raise AtlasError(f"atlas {path}: curves of {atlas.curves.shape[1]} columns, expected "
                         f"{2 * ERROR_POINTS}")  # fmt: skip
    return atlas


def servo_yaw(s: Scenario) -> float | None:
    """The yaw an x, y servo keeps (None: the servo commands yaw too)."""
    return math.radians(s.robot.start[2]) if s.robot.num_commands == 2 else None


def judge(s: Scenario, atlas: Atlas, target_features: np.ndarray):
    """The atlas' verdict on a target (core.atlas.Verdict)."""
    target = curves(np.asarray(target_features)[None], basis_matrix(s))[0]
    return atlas.verdict(target, yaw=servo_yaw(s))


class UnreachableTargetError(ValueError):
    """The atlas' verdict: the target is not among the shapes the servo can reach."""

    def __init__(self, verdict):
        self.verdict = verdict
        super().__init__(
            f"unreachable: the target is {verdict.distance_px:.1f} px from the shapes this "
            f"servo can make (reachable within {verdict.threshold_px:.1f} px, calibrated on "
            f"the atlas' own entries); it is a shape of the tool turned by "
            f"{math.degrees(verdict.turn):.0f} deg (atlas entry {verdict.entry}), which an "
            "x, y servo cannot turn"
        )


def guided_servo(s: Scenario, target, atlas: Atlas, meshcat=None, on_step=None,
                 frames_dir: Path | None = None, on_frame=None, systems=None):  # fmt: skip
    """Verdict, then (reachable) guidance along the atlas to the target's entry, on to
    where that entry's plane puts the target (``Verdict.pose``), and the servo from there;
    raises UnreachableTargetError before any motion for an unreachable one. A target the
    atlas knows nothing of (``unknown``) is servoed as without an atlas; if that servo
    stalls (a local minimum: another branch, or a fold between), the atlas is the way
    out: from the stall, along the atlas to its entry nearest the target (farther than
    the threshold: the best it has), and the servo again from there (one history, the
    stall's run first). The result's metrics add the verdict and the guidance (stops,
    simulated time, wall time; ``after_stall``). `meshcat`, `on_step`, `frames_dir`,
    `on_frame`, `systems`: as ``run_servo``'s, for the servo."""
    from drake_rodservo.core.perception import rgb_frame
    from drake_rodservo.core.servo import observe
    from drake_rodservo.run.history import History
    from drake_rodservo.run.metrics import run_metrics
    from drake_rodservo.run.servo import (
        build_loop,
        copy_scene_state,
        frame_saver,
        loop_rebuilder,
        run_loop,
        scene_run_of,
        with_learned_colors,
    )
    from drake_rodservo.sim.motion import RodNotAtRestError, SceneRun, UnreachableGripError
    from drake_rodservo.sim.scene import build_scene

    s = with_learned_colors(s)
    verdict = judge(s, atlas, target.features)
    if verdict.kind == "unreachable":
        raise UnreachableTargetError(verdict)
    metrics = {"atlas_verdict": verdict.kind, "atlas_distance_px": verdict.distance_px,
               "atlas_threshold_px": verdict.threshold_px,
               "atlas_caveat": verdict.caveat}  # fmt: skip
    saver = frame_saver(frames_dir, on_frame)
    with single_threaded():
        if verdict.kind == "reachable":
            run, before = SceneRun.start(build_scene(s)), None
        else:
            loop = build_loop(s, systems, meshcat)
            context = loop.diagram.CreateDefaultContext()
            loop.diagram.GetInputPort("target").FixValue(context, target.features)
            result = run_loop(loop, context, target.true_centerline,
                              loop_rebuilder(systems, meshcat), on_step=on_step,
                              on_frame=saver)  # fmt: skip
            if result.end_reason != "stalled":
                result.metrics.update(metrics)
                return result
            run, before = scene_run_of(loop, context), result.history
            before_wall = result.metrics["wall_time_s"]
            metrics["after_stall"] = True
        t0, t_sim = time.perf_counter(), run.time
        image = np.array(rgb_frame(run.output("color_image")))[:, :, :3]
        params, basis = perception_params(s.perception), feature_basis(s.features)
        obs = observe(image, params, basis)
        pose = np.array(run.command, dtype=float)
        if len(pose) == 2:
            pose = np.r_[pose, math.radians(s.robot.start[2])]
        allowed = set(atlas.commandable(servo_yaw(s)).tolist())
        # located by pose and shape; by pose alone when the frame holds no usable rod
        seen = curves(obs.features[None], basis_matrix(s))[0] if obs.valid else None
        start = atlas.locate(pose, seen, allowed)
        route = atlas.route(start, verdict.entry, allowed)
        q = s.robot.num_commands
        for k in route:
            run.move_to(atlas.poses[k][:q], speed=0.05)
        end = atlas.poses[verdict.entry]
        if verdict.pose is not None:  # on, to where the entry's plane puts the target
            try:
                run.move_to(verdict.pose[:q], speed=0.05)
                there = np.array(rgb_frame(run.output("color_image")))[:, :, :3]
                if observe(there, params, basis).valid:
                    end = verdict.pose
                else:  # no usable rod there (the arm hides it?): back to the entry
                    run.move_to(end[:q], speed=0.05)
            except UnreachableGripError:  # outside the workspace or the arm's reach
                pass
        try:  # the servo starts from rest (the estimator's model is quasi-static)
            rest_s = run.settle_to_rest(0.5)
        except RodNotAtRestError:  # still moving after the longest settle: servo from
            rest_s = None  # where it is, and say so (guidance_at_rest false)
        guided = copy.deepcopy(s)
        x, y, yaw = end
        guided.robot.start = [float(x), float(y), math.degrees(yaw)]
        try:
            J0 = atlas.jacobian(verdict.entry, q)
        except AtlasError:  # too few neighbours there: the servo babbles for J, as without
            J0 = None
        if J0 is not None:
            guided.babbling.steps = 0  # the atlas' J instead (a recovery babbles if wrong)
        validate(guided)
        loop = build_loop(guided, systems, meshcat)
        context = loop.diagram.CreateDefaultContext()
        copy_scene_state(run.scene, run.context, loop.station.scene, context)
        if J0 is not None:
            system = loop.systems.estimator
            system.set_state(context, system.estimator.initial_state(J0))
        loop.diagram.GetInputPort("target").FixValue(context, target.features)
        guidance_wall = time.perf_counter() - t0
        shift = 0 if before is None else len(before)  # the stall's frames come first
        result = run_loop(loop, context, target.true_centerline, loop_rebuilder(systems, meshcat),
                          on_step=on_step, on_frame=None if saver is None else (
                              lambda k, rgb: saver(k + shift, rgb)))  # fmt: skip
    if before is not None:  # one history: the stall's run, then this one's (times after)
        result.history.time = result.history.time + run.time
        result.history = History.concatenate([before, result.history])
        wall = result.metrics["wall_time_s"] + before_wall + guidance_wall
        result.metrics = run_metrics(guided, result.history, result.end_reason,
                                     result.message, target.true_centerline, wall,
                                     feature_basis(s.features))  # fmt: skip
    result.metrics.update(metrics, guidance_stops=len(route), guidance_time_s=run.time - t_sim,
                          guidance_wall_s=guidance_wall, guidance_at_rest=rest_s is not None,
                          guidance_rest_s=rest_s, atlas_jacobian=J0 is not None,
                          guided_to_plane_pose=end is verdict.pose,
                          located_by_image=seen is not None)  # fmt: skip
    return result
