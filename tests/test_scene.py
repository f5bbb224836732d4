"""The world diagram: ports, quasi-static motion, weld gap, camera image."""

import numpy as np
import pytest

from drake_rodservo.config.build import start_command
from drake_rodservo.sim.motion import SceneRun, UnreachableGripError
from drake_rodservo.sim.scene import build_scene

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def moved_run():
    """One camera scene moved along a short path; samples of gap, length and pose."""
    from drake_rodservo.config.build import validate
    from drake_rodservo.config.scenario import Scenario

    scene = build_scene(validate(Scenario()))
    run = SceneRun.start(scene)
    samples = []

    def sample(r):
        pts = np.asarray(r.output("true_centerline")).reshape(-1, 2)
        samples.append((r.scene.weld_gap(r.context), pts, np.asarray(r.output("gripper_pose"))))

    r0 = start_command(scene.scenario)
    run.move_to(r0 + [-0.06, -0.05], speed=0.05, on_step=sample)
    run.move_to(r0 + [0.02, -0.10], speed=0.05, on_step=sample)
    run.settle(0.5)
    return run, samples


def test_default_context_holds_the_rod_at_the_gripper(scenario):
    """The plant's default positions are the start pose: no set-up call needed."""
    scene = build_scene(scenario, with_camera=False)
    context = scene.diagram.CreateDefaultContext()
    assert scene.weld_gap(context) < 1e-3
    pts = np.asarray(scene.diagram.GetOutputPort("true_centerline").Eval(context)).reshape(-1, 2)
    assert len(pts) == scenario.rod.num_links + 2
    np.testing.assert_allclose(pts[-1], scenario.robot.start[:2], atol=1e-3)


def test_quasi_static_motion_keeps_the_weld_tight_and_the_length(moved_run, scenario):
    run, samples = moved_run
    assert len(samples) > 50
    gaps = np.array([g for g, _, _ in samples])
    assert np.all(np.isfinite(gaps))
    assert gaps.max() < 0.5e-3, f"weld gap reached {gaps.max() * 1e3:.3f} mm"
    for _, pts, pose in samples:
        assert np.all(np.isfinite(pts)) and np.all(np.isfinite(pose))
        length = np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))
        assert length == pytest.approx(scenario.rod.length, abs=1e-9)
        np.testing.assert_allclose(pts[0], scenario.rod.clamp_position, atol=1e-6)


def test_gripper_tracks_the_command(moved_run):
    run, _ = moved_run
    pose = np.asarray(run.output("gripper_pose"))
    assert np.linalg.norm(pose[:2] - run.command[:2]) < 1e-3
    assert pose[2] == pytest.approx(np.pi / 2, abs=5e-3)


def _project(scene, p_W):
    """Pixel (u, v) of world points, using the camera's true pose and intrinsics."""
    from pydrake.math import RigidTransform, RollPitchYaw

    c = scene.scenario.camera
    X_WC = RigidTransform(RollPitchYaw(np.radians(c.rpy_deg)), c.position)
    info = scene.camera.default_color_render_camera().core().intrinsics()
    p_C = X_WC.inverse().multiply(np.asarray(p_W).T)
    u = info.focal_x() * p_C[0] / p_C[2] + info.center_x()
    v = info.focal_y() * p_C[1] / p_C[2] + info.center_y()
    return np.c_[u, v]


def test_camera_sees_the_rod_along_its_true_centerline_and_the_marker(moved_run):
    run, _ = moved_run
    scene = run.scene
    rgb = np.array(run.output("color_image").data)[:, :, :3].astype(int)
    blue = (rgb[:, :, 2] > 150) & (rgb[:, :, 0] < 100) & (rgb[:, :, 1] < 140)
    red = (rgb[:, :, 0] > 150) & (rgb[:, :, 1] < 80) & (rgb[:, :, 2] < 80)
    pts = np.asarray(run.output("true_centerline")).reshape(-1, 2)
    # Points along the rod, but not under the gripper's end (the last 1.5 cm).
    dense = np.array(
        [
            np.interp(np.linspace(0, 1, 200)[:-6], np.linspace(0, 1, len(pts)), pts[:, k])
            for k in range(2)
        ]
    ).T
    p_W = np.c_[dense, np.full(len(dense), scene.scenario.rod.height)]
    hits = 0
    for u, v in _project(scene, p_W):
        iu, iv = int(round(u)), int(round(v))
        hits += blue[iv - 2 : iv + 3, iu - 2 : iu + 3].any()
    assert hits / len(dense) > 0.97
    assert blue.sum() > 200
    # The marker: red pixels near the projection of the gripper's marker point.
    from drake_rodservo.sim import ur5_model

    pose = np.asarray(run.output("gripper_pose"))
    p_marker = pose[:2] + ur5_model.MARKER_OFFSET * np.array([np.cos(pose[2]), np.sin(pose[2])])
    ((u, v),) = _project(scene, [[*p_marker, scene.scenario.rod.height + 0.01]])
    iu, iv = int(round(u)), int(round(v))
    assert red[iv - 3 : iv + 4, iu - 3 : iu + 4].sum() > 20
    assert red.sum() < 2000  # only the marker is red


def test_unreachable_grip_is_refused_before_moving(scenario):
    scene = build_scene(scenario, with_camera=False)
    run = SceneRun.start(scene)
    with pytest.raises(UnreachableGripError, match="from the clamp"):
        run.move_to([0.55, 0.30])
    assert run.time == 0.0


def test_command_guard_reports_clipping(scenario):
    scene = build_scene(scenario, with_camera=False)
    run = SceneRun.start(scene)
    assert run.output("command_clipped")[0] == 0.0
    run.set_command([0.55, 0.40])
    assert run.output("command_clipped")[0] == 1.0


def test_table_as_background_gives_the_same_image(scenario):
    scenario.camera.render_robot = False  # with the arm drawn the table always is
    scenario.camera.crop_render = False
    images = []
    for as_background in (True, False):
        scenario.camera.table_as_background = as_background
        run = SceneRun.start(build_scene(scenario))
        images.append(np.array(run.output("color_image").data).astype(int))
    assert np.abs(images[0] - images[1]).max() <= 1


def _full_and_cropped(scenario, move):
    """Scenes with and without the cropped render, at the start and after `move` (m): per
    pose the full image, the cropped one and the cropped camera's window."""
    from drake_rodservo.sim.cropped_camera import CroppedColorCamera

    runs = {}
    for crop in (True, False):
        scenario.camera.crop_render = crop
        runs[crop] = SceneRun.start(build_scene(scenario))
    (cropped,) = [s for s in runs[True].scene.diagram.GetSystems()
                  if isinstance(s, CroppedColorCamera)]  # fmt: skip
    assert cropped.background is not None  # it crops
    frames = []
    for step in (0, 1):
        if step:
            for run in runs.values():
                run.move_to(start_command(scenario) + move, speed=0.05)
        full = np.array(runs[False].output("color_image").data).astype(int)
        crop = np.array(runs[True].output("color_image").data).astype(int)
        query = cropped.get_input_port().Eval(cropped.GetMyContextFromRoot(runs[True].context))
        frames.append((full, crop, cropped.window(query)))
    return frames


def test_cropped_render_is_the_full_render_but_for_a_few_edge_pixels(scenario):
    """At the start and after a 6 cm move: the window holds every pixel that is not the
    background, inside it at most 0.1 % of the pixels differ (edge pixels: 4 of 73 700 by
    up to 12 grey levels, measured), and the features differ by less than 0.02 px."""
    from drake_rodservo.config.build import feature_basis, perception_params
    from drake_rodservo.core.control import pixel_error
    from drake_rodservo.core.perception import rgb_frame
    from drake_rodservo.core.servo import observe

    params, basis = perception_params(scenario.perception), feature_basis(scenario.features)
    scenario.camera.render_robot = False
    for full, crop, (x0, y0, w, h) in _full_and_cropped(scenario, [-0.06, 0.0]):
        assert w * h < 0.5 * full.shape[0] * full.shape[1]  # it saves pixels
        outside = np.ones(full.shape[:2], dtype=bool)
        outside[y0 : y0 + h, x0 : x0 + w] = False
        assert np.all(full[outside] == full[outside][0])  # only background out there
        assert (np.abs(full - crop).sum(axis=2) > 0).sum() <= 1e-3 * w * h
        seen = [observe(rgb_frame(im.astype(np.uint8)), params, basis)
                for im in (full, crop)]  # fmt: skip
        assert pixel_error(basis, seen[0].features, seen[1].features) < 0.02


@pytest.mark.parametrize("occluded", [False, True], ids=["arm", "arm_and_occluder"])
def test_cropped_render_with_the_arm_is_the_full_render_in_the_window(scenario, occluded):
    """The default (arm drawn; and with an occluder over the rod): the window holds the
    rod and the marker and is the full render's but for a few edge pixels of the arm's dark
    cylinders (at most 0.2 %; measured 51-75 of 56 320), the rod's and the marker's
    colour masks identical; outside it the table's colour (the arm is not drawn there); the
    features the perception finds differ by less than 0.02 px."""
    from drake_rodservo.config.build import feature_basis, perception_params
    from drake_rodservo.config.scenario import OccluderConfig
    from drake_rodservo.core.control import pixel_error
    from drake_rodservo.core.perception import _hsv, _in_range, rgb_frame
    from drake_rodservo.core.servo import observe

    params, basis = perception_params(scenario.perception), feature_basis(scenario.features)
    scenario.camera.render_robot = True
    if occluded:
        scenario.occluders = [OccluderConfig(center=[0.40, -0.125, 0.2], size=[0.03, 0.06, 0.01])]
    for step, (full, crop, (x0, y0, w, h)) in enumerate(_full_and_cropped(scenario, [-0.05, 0.03])):
        assert w * h < 0.6 * full.shape[0] * full.shape[1]  # it saves pixels
        inside = (slice(y0, y0 + h), slice(x0, x0 + w))
        differ = (np.abs(full[inside] - crop[inside]).sum(axis=2) > 0).sum()
        assert differ <= 2e-3 * w * h, differ
        for lower, upper in ((params.rod_hsv_lower, params.rod_hsv_upper),
                             (params.marker_hsv_lower, params.marker_hsv_upper)):  # fmt: skip
            masks = [_in_range(_hsv(im.astype(np.uint8)[:, :, :3]), lower, upper)
                     for im in (full, crop)]  # fmt: skip
            assert np.array_equal(*masks)
        seen = [observe(rgb_frame(im.astype(np.uint8)), params, basis) for im in (full, crop)]
        assert seen[0].valid and seen[1].valid
        assert pixel_error(basis, seen[0].features, seen[1].features) < 0.02
        if occluded and step == 0:
            assert seen[0].extraction.pieces == seen[1].extraction.pieces == 2  # cut in two
