"""Rods the paper left out (issue 33): E I along the rod and a shaped rest curve, each
matched to its own truth, the elastica with E I(s) and kappa0(s) (core.elastica)."""

import math

import numpy as np
import pytest

from drake_rodservo.config.build import load_scenario, rod_geometry
from drake_rodservo.config.scenario import ScenarioError
from drake_rodservo.core.elastica import chain_arc_lengths, solve_elastica
from drake_rodservo.core.rod_statics import chain_points, static_equilibrium

# docs/RODS.md's kinds (the same knots)
KINDS = {
    "taper": "stiffness_profile: [[0, 1], [1, 0.3]]",
    "stiff_section": "stiffness_profile: [[0, 1], [0.4, 1], [0.4, 4], [0.6, 4], [0.6, 1], [1, 1]]",
    "precurved": "rest_curvature_profile: [[0, 6.0], [1, -6.0]]",
}
POSES = [(0.50, 0.06, 90), (0.45, 0.02, 100), (0.56, 0.0, 80), (0.47, 0.10, 70)]
TOLERANCE = 0.003  # of L: the issue's bar


def _rod(kind: str, links: int = 30):
    extra = f", {KINDS[kind]}" if kind in KINDS else ""
    return load_scenario(text=f"rod: {{num_links: {links}{extra}}}").rod


def _truth(r, pose, guess_s, guess_points):
    EI = r.youngs_modulus * math.pi * r.diameter**4 / 64
    return solve_elastica(r.length, EI, r.clamp_position, math.radians(r.clamp_angle_deg),
                          pose[:2], math.radians(pose[2]), guess_s, guess_points,
                          r.stiffness_profile, r.rest_curvature_profile,
                          r.rest_curvature)  # fmt: skip


def _statics(r, pose):
    geo = rod_geometry(r)
    base = math.radians(r.clamp_angle_deg)
    th = static_equilibrium(geo, np.array(r.clamp_position), base, np.array(pose[:2]),
                            math.radians(pose[2]))  # fmt: skip
    return geo, chain_points(geo, th, np.array(r.clamp_position), base)


def test_a_profile_sets_each_joints_stiffness_and_rest_angle():
    uniform, taper, section = (rod_geometry(_rod(k)) for k in ("uniform", "taper",
                                                                  "stiff_section"))  # fmt: skip
    k0 = uniform.stiffness[0]
    assert np.all(uniform.stiffness == k0)
    # the taper: 1 at the clamp to 0.3 at the held end; each joint the span's compliance
    assert taper.stiffness[0] == pytest.approx(k0 * (1 - 0.7 / 60), rel=1e-3)
    assert taper.stiffness[-1] == pytest.approx(k0 * (0.3 + 0.7 / 60), rel=2e-3)
    assert np.all(np.diff(taper.stiffness) < 0)
    # the stiff section, 4x over s / L in [0.4, 0.6]: joints 13-18 of 30 (spans inside)
    ratio = section.stiffness / k0
    np.testing.assert_allclose(ratio[12:18], 4.0, rtol=1e-9)
    np.testing.assert_allclose(np.r_[ratio[:12], ratio[18:]], 1.0, rtol=1e-9)
    pre = rod_geometry(_rod("precurved"))  # kappa 6 -> -6 1/m: the rest turn cancels
    assert pre.rest_angles[0] == pytest.approx(6.0 * (1 - 1 / 30) * 0.5 / 30, rel=1e-6)
    assert abs(pre.rest_angles.sum()) < 1e-12 and np.all(np.diff(pre.rest_angles) < 0)


@pytest.mark.parametrize(("text", "says"), [
    ("stiffness_profile: [[0.5, 1], [0.2, 2]]", "must be sorted"),
    ("stiffness_profile: [[0, 0]]", "every value must lie in [0.01, 100]"),
    ("stiffness_profile: [[0, 1, 2]]", "each knot must be [s / L, value]"),
    ("stiffness_profile: [[1.5, 1]]", "every s / L must lie in [0, 1]"),
    ("rest_curvature_profile: [[0, 3]], rest_curvature: 1.0", "not both"),
    ("rest_curvature_profile: [[0, 20], [1, 20]]", "less than 180 degrees from the clamp"),
])  # fmt: skip
def test_a_bad_profile_is_named(text, says):
    with pytest.raises(ScenarioError, match=r"rod\.(stiffness|rest_curvature)_profile") as e:
        load_scenario(text=f"rod: {{{text}}}")
    assert says in str(e.value)


@pytest.mark.parametrize("kind", ["uniform", *KINDS])
def test_the_chains_statics_match_the_elastica_of_its_kind(kind):
    """Both ends held, four poses: the chain's joints within 0.3 % L of the elastica with
    E I(s) and kappa0(s) at the same arc length (30 links; at the default 20 the error is
    0.25 % for the uniform rod and 0.42 % for the taper: it falls as 1 / N^2)."""
    r = _rod(kind)
    for pose in POSES:
        geo, points = _statics(r, pose)
        s = chain_arc_lengths(geo.link_lengths)
        truth = _truth(r, pose, s, points)
        error = np.linalg.norm(truth.at(s) - points, axis=1).max() / r.length
        assert error < TOLERANCE, (kind, pose, error)


def test_the_profiles_change_the_shape_the_elastica_says_they_do():
    """Each kind's shape at a pose differs from the uniform rod's (a profile that changed
    nothing would pass the match above trivially): by millimetres, in both truths."""
    pose = POSES[1]
    _, uniform = _statics(_rod("uniform"), pose)
    for kind in KINDS:
        _, shaped = _statics(_rod(kind), pose)
        assert np.linalg.norm(shaped - uniform, axis=1).max() > 1e-3, kind


@pytest.mark.slow
@pytest.mark.parametrize("kind", list(KINDS))
def test_the_simulated_rod_matches_the_elastica_of_its_kind(kind):
    """The Drake rod (per-joint PD stiffness and rest angles) moved by the arm from the
    start to each pose and settled: its centerline within 0.3 % L of the elastica."""
    from drake_rodservo.sim.motion import SceneRun
    from drake_rodservo.sim.scene import build_scene

    s = load_scenario(text=f"rod: {{num_links: 30, {KINDS[kind]}}}\n"
                      "camera: {render_robot: false}\nrobot: {num_commands: 3}\n")  # fmt: skip
    run = SceneRun.start(build_scene(s, with_camera=False))
    geo = rod_geometry(s.rod)
    arc = chain_arc_lengths(geo.link_lengths)
    for pose in POSES[1:]:
        run.move_to([pose[0], pose[1], math.radians(pose[2])], speed=0.05)
        run.settle(1.0)
        points = np.asarray(run.output("true_centerline")).reshape(-1, 2)
        held = np.asarray(run.output("gripper_pose"))
        reached = (held[0], held[1], math.degrees(held[2]))  # the arm's own pose
        truth = _truth(s.rod, reached, arc, points)
        error = np.linalg.norm(truth.at(arc) - points, axis=1).max() / s.rod.length
        assert error < TOLERANCE, (kind, pose, error)


def test_an_atlas_made_before_the_profiles_serves_the_uniform_rod_not_a_profiled_one():
    from drake_rodservo.run.atlas import scene_hashes, scene_sections

    s = load_scenario()
    sections = scene_sections(s)
    assert "stiffness_profile" not in sections["rod"]  # at their defaults: left out
    assert "retries" not in sections["plant"]  # never shapes an atlas
    tapered = load_scenario(text=f"rod: {{{KINDS['taper']}}}")
    assert scene_sections(tapered)["rod"]["stiffness_profile"] == [[0.0, 1.0], [1.0, 0.3]]
    assert scene_hashes(tapered)["rod"] != scene_hashes(s)["rod"]


# --- plastic bending ----------------------------------------------------------------------


def test_a_joint_loaded_past_its_yield_moment_keeps_the_laws_residual_bend():
    from drake_rodservo.core.plasticity import plastic_step, residual_bend

    k, m_y, h = 1.5, 0.05, 0.05
    for theta_max in (0.02, 0.05, 0.1, -0.08):  # k theta: 0.03 (below M_y), 0.075, 0.15, -0.12
        theta_p, alpha = np.zeros(1), np.zeros(1)
        for theta in np.linspace(0.0, theta_max, 400):  # loaded monotonically
            theta_p, alpha = plastic_step([theta], theta_p, alpha, k, m_y, h)
        kept = theta_p.copy()
        theta_p, alpha = plastic_step(kept, theta_p, alpha, k, m_y, h)  # released: m = 0
        np.testing.assert_allclose(theta_p, kept)
        expected = residual_bend(theta_max, 0.0, k, m_y, h)
        assert theta_p[0] == pytest.approx(expected, abs=1e-12)
        if abs(k * theta_max) <= m_y:
            assert theta_p[0] == 0.0  # below yield: none
        else:
            assert abs(theta_p[0]) > 0 and np.sign(theta_p[0]) == np.sign(theta_max)


def test_the_plastic_rod_system_moves_its_rest_angles_by_the_law():
    from drake_rodservo.core.plasticity import residual_bend
    from drake_rodservo.sim.plastic import PlasticRod

    k = np.array([1.5, 1.5, 3.0])
    system = PlasticRod(k, np.zeros(3), yield_moment=0.05, hardening=0.05, period=0.002)
    context = system.CreateDefaultContext()
    theta = np.array([0.02, 0.1, -0.1])  # joint 0 below yield, 1 and 2 past it
    system.state_port.FixValue(context, np.r_[theta, np.zeros(3)])
    update = system.EvalUniquePeriodicDiscreteUpdate(context)
    rest = np.array(update.get_vector(0).get_value())
    expected = [residual_bend(t, 0.0, kj, 0.05, 0.05) for t, kj in zip(theta, k, strict=True)]
    np.testing.assert_allclose(rest, expected, atol=1e-12)  # one step: the closed form
    assert rest[0] == 0.0
    context.SetDiscreteState(0, rest)
    np.testing.assert_allclose(system.get_output_port().Eval(context), np.r_[rest, np.zeros(3)])


@pytest.mark.slow
def test_a_plastic_rod_bent_and_brought_back_keeps_a_bend_an_elastic_one_does_not():
    from drake_rodservo.sim.motion import SceneRun
    from drake_rodservo.sim.scene import build_scene

    shapes = {}
    for name, extra in (("elastic", ""), ("plastic", ", yield_stress: 2.4e6")):
        s = load_scenario(text=f"rod: {{num_links: 20{extra}}}\ncamera: {{render_robot: "
                          "false}\nrobot: {num_commands: 3}\n")  # fmt: skip
        run = SceneRun.start(build_scene(s, with_camera=False))
        start = np.array([*s.robot.start[:2], math.radians(s.robot.start[2])])
        shapes[name, "start"] = np.asarray(run.output("true_centerline")).reshape(-1, 2)
        run.move_to([0.42, 0.02, math.radians(120)], speed=0.05)  # bent hard
        run.settle(0.5)
        run.move_to(start, speed=0.05)  # and back
        run.settle(1.0)
        shapes[name, "back"] = np.asarray(run.output("true_centerline")).reshape(-1, 2)
    elastic = np.linalg.norm(shapes["elastic", "back"] - shapes["elastic", "start"], axis=1)
    plastic = np.linalg.norm(shapes["plastic", "back"] - shapes["plastic", "start"], axis=1)
    assert elastic.max() < 1e-3, elastic.max()  # the elastic rod returns to its shape
    assert plastic.max() > 5e-3, plastic.max()  # the plastic one keeps millimetres of it


def test_the_rod_classes_draw_a_rod_per_task_and_leave_the_other_classes_as_they_were():
    from drake_rodservo.app.benchmark import sample_tasks, task_scenario

    s = load_scenario()
    for cls, key in (("nonuniform", "stiffness_profile"), ("precurved", "rest_curvature_profile"),
                     ("plastic", "yield_stress")):  # fmt: skip
        tasks = sample_tasks(s, cls, 2, 21)
        assert tasks == sample_tasks(s, cls, 2, 21)  # seeded
        for task in tasks:
            rod = task_scenario(s, task).rod
            assert getattr(rod, key) == task["rod"][key] != getattr(s.rod, key)
    # small's draws are untouched by the new classes (seed 13: the tasks before them)
    assert sample_tasks(s, "small", 1, 13)[0]["start"] == (
        0.47072087310026633, -0.1314297205029316, 90.0)  # fmt: skip
