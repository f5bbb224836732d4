"""The servo's LeafSystems, each alone: ports, known input to known output, state rules.

Every system is driven with ``FixValue`` and ``EvalUniquePeriodicDiscreteUpdate`` (no
Simulator); a cache test per system checks that a Context changed in one input, state or
its time gives the outputs of a fresh Context set to the same values.
"""

import dataclasses

import numpy as np
import pytest
from fake_robot import LinearRod
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageRgba8U
from synthetic import draw_rod

from drake_rodservo.config.build import (
    end_rule_params,
    feature_basis,
    perception_params,
    servo_params,
)
from drake_rodservo.core import gains, supervisor
from drake_rodservo.core.control import HOLD, SCRIPTED, SERVO, bound_command, damped_command
from drake_rodservo.core.servo import Observation, observe
from drake_rodservo.servo.loop import ServoSystems
from drake_rodservo.servo.systems import (
    EndRuleMonitor,
    EstimatorDirective,
    GainAdapter,
    JacobianEstimator,
    MotionRequest,
    ServoProgress,
    ServoSupervisor,
    ShapeController,
)
from drake_rodservo.sim.camera_noise import CameraNoise
from drake_rodservo.sim.oracle import TrueJacobian
from drake_rodservo.sim.scene import PlanarMotionCommand


def _rgba(rgb):
    image = ImageRgba8U(rgb.shape[1], rgb.shape[0])
    image.mutable_data[:, :, :3] = rgb
    image.mutable_data[:, :, 3] = 255
    return image


def _step(system, context):
    """Run the system's periodic discrete update once on its own Context."""
    context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
    context.SetTime(context.get_time() + system.GetUniquePeriodicDiscreteUpdateAttribute()
                    .period_sec())  # fmt: skip


MESSAGES = (EstimatorDirective, MotionRequest, ServoProgress)  # on abstract ports


def _fix(system, context, **values):
    for name, value in values.items():
        message = isinstance(value, MESSAGES)
        system.GetInputPort(name).FixValue(
            context, value if message else np.atleast_1d(np.asarray(value, float)))  # fmt: skip


@pytest.fixture
def params(scenario):
    return servo_params(scenario)


# --- FeatureExtractor -------------------------------------------------------------------


def test_feature_extractor_is_observe(scenario):
    extractor = ServoSystems.from_scenario(scenario).extractor
    context = extractor.CreateDefaultContext()
    rgb, _, _ = draw_rod(thickness=5)
    extractor.image_port.FixValue(context, _rgba(rgb))
    obs = extractor.observation_port.Eval(context)
    expected = observe(rgb, perception_params(scenario.perception),
                       feature_basis(scenario.features))  # fmt: skip
    assert obs.valid and extractor.get_name() == "feature_extractor"
    np.testing.assert_array_equal(obs.features, expected.features)
    np.testing.assert_array_equal(extractor.GetOutputPort("features").Eval(context), obs.features)
    np.testing.assert_array_equal(extractor.GetOutputPort("centerline").Eval(context),
                                  obs.centerline.reshape(-1))  # fmt: skip
    assert extractor.GetOutputPort("visible_fraction").Eval(context)[0] == 1.0
    # A frame without the rod: invalid, with the reason, never NaN.
    extractor.image_port.FixValue(context, _rgba(np.full_like(rgb, 200)))
    obs = extractor.observation_port.Eval(context)
    assert not obs.valid and "no rod" in obs.message
    assert extractor.GetOutputPort("valid").Eval(context)[0] == 0.0


def test_feature_extractor_latches_the_frame_for_late_readers(scenario):
    extractor = ServoSystems.from_scenario(scenario).extractor
    context = extractor.CreateDefaultContext()
    assert extractor.GetOutputPort("last_observation").Eval(context).message == "no frame yet"
    extractor.image_port.FixValue(context, _rgba(draw_rod(thickness=5)[0]))
    simulator = Simulator(extractor, context)
    simulator.AdvanceTo(0.5 / scenario.camera.rate_hz)  # the update at t = 0 ran
    latched = extractor.GetOutputPort("last_observation").Eval(context)
    assert latched.valid
    np.testing.assert_array_equal(latched.features,
                                  extractor.observation_port.Eval(context).features)  # fmt: skip


# --- JacobianEstimator -----------------------------------------------------------------


@pytest.mark.parametrize("kind", ["ukf", "lkf", "rls", "broyden", "window"])
def test_estimator_alone_recovers_the_jacobian_of_a_linear_rod(scenario, kind, rng):
    scenario.estimator.kind = kind
    scenario.estimator.window.min_excitation = 0.3  # these motions are small: 20 x 0.17 units
    params = servo_params(scenario)
    estimator = ServoSystems.from_scenario(scenario).estimator
    assert estimator.get_name() == "jacobian_estimator"
    context = estimator.CreateDefaultContext()
    rod = LinearRod(params, rng)
    r = params.r0.copy()
    for _ in range(80):
        dr = rng.uniform(-0.3, 0.3, params.q)
        _fix(estimator, context, features=rod.features(r), valid=1.0, dr=dr)
        _step(estimator, context)
        r = r + params.motion_units * dr
    _fix(estimator, context, features=rod.features(r), valid=1.0, dr=np.zeros(params.q))
    J = estimator.GetOutputPort("jacobian").Eval(context).reshape(params.p, params.q)
    np.testing.assert_allclose(J, rod.A, atol=0.05 * np.abs(rod.A).max())
    updated, t2_prior, t2_post = estimator.GetOutputPort("diagnostics").Eval(context)
    assert updated == 1.0 and t2_post <= t2_prior + 1e-9
    # the prediction (from state only) is s_prev + J dr_since
    assert not estimator.HasDirectFeedthrough(estimator.GetOutputPort("prediction").get_index())


def test_estimator_skips_or_inflates_as_told_and_waits_without_a_rod(params, rng):
    estimator = JacobianEstimator(params.estimator, params.J0, params.period)
    context = estimator.CreateDefaultContext()
    rod = LinearRod(params, rng)
    s0, dr = rod.features(params.r0), np.array([0.3, -0.2])
    _fix(estimator, context, features=s0, valid=1.0, dr=dr)
    _step(estimator, context)  # s_prev = s0, dr_since = dr
    x0 = estimator.get_state(context)[0]
    s1 = rod.features(params.r0 + params.motion_units * dr)
    for directive, moved in ((EstimatorDirective(skip=True), False), (EstimatorDirective(), True)):
        _fix(estimator, context, features=s1, directive=directive)
        J = estimator.GetOutputPort("jacobian").Eval(context)
        assert moved != np.array_equal(J, params.estimator.jacobian(x0).reshape(-1))
    _fix(estimator, context, directive=EstimatorDirective(inflation=10.0))  # P -> 10 P + P0
    state = estimator.EvalUniquePeriodicDiscreteUpdate(context)
    x_new = state.get_vector(0).get_value()
    updated, _ = params.estimator.update(x0, s1 - s0, dr)
    np.testing.assert_allclose(
        params.estimator.covariance(x_new),
        params.estimator.covariance(params.estimator.inflate(updated, 10)),
    )
    # A frame without a rod: no update, and the motion since s_prev adds up.
    _fix(estimator, context, directive=EstimatorDirective(), valid=0.0, dr=[0.1, 0.1])
    _step(estimator, context)
    x, s_prev, dr_since = estimator.get_state(context)
    np.testing.assert_array_equal(x, x0)
    np.testing.assert_array_equal(s_prev, s0)
    np.testing.assert_allclose(dr_since, dr + [0.1, 0.1])


# --- GainAdapter -----------------------------------------------------------------------


@pytest.mark.parametrize("criterion", ["ise", "iae"])
def test_adapter_moves_lambda_by_eq_40_and_43(params, criterion, rng):
    core = gains.GainAdapter(criterion=criterion, lambda0=2.0, d=0.5)
    adapter = GainAdapter(core, params.p, params.q, params.period)
    context = adapter.CreateDefaultContext()
    J, e = rng.normal(0, 2, (params.p, params.q)), rng.normal(0, 5, params.p)
    _fix(adapter, context, jacobian=J.reshape(-1), error=e, active=1.0)
    grad = (gains.ise_gradient if criterion == "ise" else gains.iae_gradient)(J, e, 2.0)
    assert adapter.GetOutputPort("gain").Eval(context)[0] == max(core.eps, 2.0 - 0.5 * grad)
    _fix(adapter, context, active=0.0)  # not servoing: lambda stays
    assert adapter.GetOutputPort("gain").Eval(context)[0] == 2.0


def test_adapter_jeu_drives_lambda_to_w2_over_w1(params, rng):
    core = gains.GainAdapter(criterion="jeu", lambda0=5.0, d=2.0, w1=0.75, w2=0.25)
    adapter = GainAdapter(core, params.p, params.q, params.period)
    context = adapter.CreateDefaultContext()
    J = rng.normal(0, 0.5, (params.p, params.q))
    for _ in range(3000):
        _fix(adapter, context, jacobian=J.reshape(-1), error=rng.normal(0, 3, params.p))
        _step(adapter, context)
    assert adapter.get_gain(context) == pytest.approx(0.25 / 0.75, rel=0.02)


# --- ShapeController ---------------------------------------------------------------------


def test_controller_dr_is_eq_30_bounded_and_its_command_is_held(params, rng):
    controller = ShapeController(dataclasses.replace(params.control(), law="clip"), params.p)
    context = controller.CreateDefaultContext()
    J, e = rng.normal(0, 2, (params.p, params.q)), rng.normal(0, 30, params.p)
    _fix(controller, context, jacobian=J.reshape(-1), error=e, gain=2.8)
    expected, saturated = bound_command(damped_command(J, e, 2.8), params.bound)
    dr = controller.GetOutputPort("dr").Eval(context)
    np.testing.assert_array_equal(dr, expected)
    assert saturated and np.all(np.abs(dr) <= params.bound)
    assert controller.GetOutputPort("status").Eval(context)[0] == 1.0
    _fix(controller, context, error=0.01 * e)  # small: eq. (30) unclipped
    np.testing.assert_array_equal(controller.GetOutputPort("dr").Eval(context),
                                  damped_command(J, 0.01 * e, 2.8))  # fmt: skip
    command = controller.GetOutputPort("command")
    np.testing.assert_array_equal(command.Eval(context), params.r0)
    for i in range(controller.num_input_ports()):
        assert not controller.HasDirectFeedthrough(i, command.get_index())
    _step(controller, context)
    np.testing.assert_array_equal(command.Eval(context), params.r0 + params.motion_units
                                  * damped_command(J, 0.01 * e, 2.8))  # fmt: skip


def test_controller_runs_scripted_motions_bounded_and_holds(params):
    controller = ShapeController(params.control(), params.p)
    context = controller.CreateDefaultContext()
    _fix(
        controller,
        context,
        jacobian=np.ones(params.p * params.q),
        error=np.ones(params.p),
        gain=1.0,
        motion=MotionRequest(SCRIPTED, tuple(10 * params.bound)),
    )
    np.testing.assert_allclose(controller.GetOutputPort("dr").Eval(context), params.bound)
    _fix(controller, context, motion=MotionRequest(HOLD, tuple(params.bound)))
    np.testing.assert_array_equal(controller.GetOutputPort("dr").Eval(context), 0.0)
    assert controller.GetOutputPort("status").Eval(context)[1] == 1.0


# --- ServoSupervisor ----------------------------------------------------------------------


def _supervisor(params, scenario, **changes):
    """The supervisor and the end rules it feeds, each with its own Context."""
    p = dataclasses.replace(params, **changes)
    system = ServoSupervisor(p.supervisor(), p.r0)
    end = EndRuleMonitor(end_rule_params(scenario.controller), p.period)
    return system, end, system.CreateDefaultContext(), end.CreateDefaultContext(), p


def _frame(system, end, context, end_context, s, target, J=None, command=None):
    """One frame of both: the supervisor's progress handed to the end rules."""
    p, q = system.settings.settings.p, system.settings.settings.q
    _fix(system, context, features=s, valid=1.0, target=target,
         jacobian=np.zeros(p * q) if J is None else J, command=command)  # fmt: skip
    progress = system.GetOutputPort("progress").Eval(context)
    end.GetInputPort("progress").FixValue(end_context, progress)
    status = end.GetOutputPort("status").Eval(end_context).copy()
    motion = system.GetOutputPort("motion").Eval(context)
    directive = system.GetOutputPort("directive").Eval(context)
    _step(system, context)
    _step(end, end_context)
    return status, motion, directive


def test_supervisor_modes_babbling_servo_recovery_holding_end(params, scenario, rng):
    scenario.controller.settle_steps, scenario.controller.hold_steps = 2, 2
    system, end, context, end_context, p = _supervisor(
        params, scenario, babbling=params.babbling[:3], max_recoveries=1)  # fmt: skip
    both = (system, end, context, end_context)
    target = rng.normal(200, 20, p.p)
    e = rng.normal(0, 1, p.p)
    e *= 10 / supervisor.pixel_error(p.basis, target + e, target)  # 10 px
    r = p.r0
    for k in range(3):
        status, motion, _ = _frame(*both, target + e, target, command=r)
        assert status[0] == 1 and motion.mode == SCRIPTED
        np.testing.assert_array_equal(motion.scripted, p.babbling[k])
    status, motion, directive = _frame(*both, target + e, target, command=r)
    assert status[0] == 0 and motion.mode == SERVO and directive.inflation == 0
    # The error grows by 30 % and 5 px: a recovery, with the covariance inflated.
    status, motion, directive = _frame(*both, target + 1.6 * e, target,
                                       command=r + 0.01)  # fmt: skip
    assert status[1] == 1 and motion.mode == SCRIPTED
    assert directive == EstimatorDirective(skip=False, inflation=p.covariance_inflation)
    while system.GetOutputPort("motion").Eval(context).mode == SCRIPTED:
        status, motion, _ = _frame(*both, target + e, target, command=r)
    for _ in range(2):  # settle below tolerance, then hold
        _frame(*both, target + 0.01 * e, target, command=r)
    progress = system.GetOutputPort("progress").Eval(context)
    end.GetInputPort("progress").FixValue(end_context, progress)
    assert end.GetOutputPort("status").Eval(end_context)[3] == 1  # holding
    assert end.end_reason(end_context) is None
    for _ in range(2):
        _frame(*both, target + 0.01 * e, target, command=r)
    assert end.end_reason(end_context) == "converged"
    assert "held 2 steps" in end.end_message(end_context)


@pytest.mark.parametrize(("growth", "recovers"), [(1.4 * 10, False), (10 + 6.0, True),
                                                  (100 + 6.0, False)])  # fmt: skip
def test_a_recovery_needs_both_a_relative_and_an_absolute_growth(params, growth, recovers):
    """recovery_ratio 1.3 and recovery_px 5: 10 -> 14 px (x1.4, +4) and 100 -> 106 (x1.06,
    +6) start none, 10 -> 16 (x1.6, +6) does."""
    best = 100.0 if growth > 50 else 10.0
    p = dataclasses.replace(params, max_recoveries=1).supervisor()
    assert supervisor.needs_recovery(p, growth, best, 0, 0) == ("grown" if recovers else None)


def test_a_stall_recovers_at_exactly_stall_steps_without_progress(params, rng):
    p = dataclasses.replace(
        params,
        max_recoveries=1,
        stall_steps=5,
        floor_px=1.0,
        babbling=params.babbling[:0],
        probe_radius=0.0,
    ).supervisor()
    layout = supervisor.SupervisorLayout(params.p, params.q)
    x = layout.initial(p, params.r0)
    target = rng.normal(200, 20, params.p)
    s = target + 3.0
    starts = []
    for _ in range(8):
        a = supervisor.assess(p, layout, x, s, target)
        starts.append(a.start)
        x, _ = supervisor.plan(p, layout, x, a, np.zeros((params.p, params.q)), params.r0, s)
        if a.start:
            break
    assert starts == [None] * 5 + ["stalled"]  # the mark at frame 0, then 5 without progress


def _curve(bend):
    return lambda t: np.c_[520 - 400 * t, 240 + bend * t]


# --- the cache test ------------------------------------------------------------------------


def _outputs(system, context):
    values = []
    for i in range(system.num_output_ports()):
        v = system.get_output_port(i).Eval(context)
        if isinstance(v, Observation):
            v = np.r_[v.features, float(v.valid), v.visible_fraction]
        elif isinstance(v, ImageRgba8U):
            v = np.array(v.data, dtype=float)
        elif hasattr(v, "GetAsMatrix4"):  # a RigidTransform
            v = v.GetAsMatrix4()
        elif isinstance(v, EstimatorDirective):
            v = [float(v.skip), v.inflation]
        elif isinstance(v, MotionRequest):
            v = [v.mode, *v.scripted]
        elif isinstance(v, ServoProgress):
            v = [v.pixel_error, v.valid, v.babbling, v.recovering, v.probing]
        values.append(np.array(v, dtype=float, copy=True))
    return values


def _assert_cache_consistent(system, inputs: dict, steps: int = 2):
    """Change each input, the state (by an update) and the time of a used Context in turn;
    after each change its outputs equal those of a fresh Context set to the same values."""
    used = system.CreateDefaultContext()
    current = {name: values[0] for name, values in inputs.items()}

    def fix(context, values):
        for name, value in values.items():
            port = system.GetInputPort(name)
            kept = isinstance(value, (ImageRgba8U, *MESSAGES))
            port.FixValue(context, value if kept else np.atleast_1d(np.asarray(value, float)))

    def check():
        fresh = system.CreateDefaultContext()
        fresh.SetTimeStateAndParametersFrom(used)
        fix(fresh, current)
        for a, b in zip(_outputs(system, used), _outputs(system, fresh), strict=True):
            np.testing.assert_array_equal(a, b)

    fix(used, current)
    _outputs(system, used)  # fill the caches
    for name, values in inputs.items():
        for value in values[1:]:
            current[name] = value
            fix(used, {name: value})
            check()
    for _ in range(steps):  # state changes by the system's own update
        if system.num_discrete_state_groups():
            used.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(used))
        check()
    used.SetTime(used.get_time() + 0.37)
    check()


def test_every_system_gives_a_used_context_the_outputs_of_a_fresh_one(params, scenario, rng):
    p, q = params.p, params.q
    J = [rng.normal(0, 1, p * q) for _ in range(3)]
    s = [rng.normal(200, 30, p) for _ in range(3)]
    images = [_rgba(draw_rod(thickness=5, curve=_curve(b))[0]) for b in (40, 60)]
    _assert_cache_consistent(
        ServoSystems.from_scenario(scenario).extractor,
        {"color_image": images, "target": s[:2], "prior": [np.full(p, np.nan), s[2]]},
    )
    _assert_cache_consistent(CameraNoise(8.0, 3), {"color_image": images})
    _assert_cache_consistent(
        PlanarMotionCommand(scenario),
        {"command": [params.r0, params.r0 + [0.3, 0.0], params.r0 + [0.01, 0.02]]},
    )
    for kind in ("ukf", "broyden", "window", "oracle"):
        scenario.estimator.kind = kind
        _assert_cache_consistent(
            ServoSystems.from_scenario(scenario).estimator,
            {
                "features": s,
                "valid": [1.0, 0.0, 1.0],
                "visible_fraction": [1.0, 0.7],
                "directive": [
                    EstimatorDirective(),
                    EstimatorDirective(skip=True),
                    EstimatorDirective(inflation=10.0),
                ],
                "true_jacobian": [np.full(p * q, np.nan), J[0], J[1]],
                "dr": [[0.3, 0.1], [-0.2, 0.4]],
            },
            steps=3,
        )
    scenario.estimator.kind = "ukf"
    chain = _chain_points(scenario)
    _assert_cache_consistent(
        TrueJacobian.from_scenario(scenario, every=2),
        {"true_centerline": [chain.reshape(-1), (chain + [0.0, 0.002]).reshape(-1)]},
        steps=3,
    )
    scenario.gain.criterion = "ise"
    _assert_cache_consistent(
        ServoSystems.from_scenario(scenario).adapter,
        {"jacobian": J, "error": [x - s[0] for x in s[1:]], "active": [1.0, 0.0, 1.0]},
    )
    _assert_cache_consistent(
        ServoSystems.from_scenario(scenario).controller,
        {
            "jacobian": J,
            "error": [10 * (x - s[0]) for x in s[1:]],
            "gain": [2.8, 0.5],
            "motion": [
                MotionRequest(SERVO),
                MotionRequest(SCRIPTED, (0.2, 0.1)),
                MotionRequest(HOLD),
            ],
        },
    )
    _assert_cache_consistent(
        ServoSystems.from_scenario(scenario).supervisor,
        {
            "features": s,
            "valid": [1.0, 0.0, 1.0],
            "target": [s[0], s[1]],
            "jacobian": J,
            "command": [params.r0, params.r0 + 0.01],
        },
        steps=4,
    )
    _assert_cache_consistent(
        ServoSystems.from_scenario(scenario).end_rules,
        {
            "progress": [
                ServoProgress(3.0, True),
                ServoProgress(2.0, False, probing=True),
                ServoProgress(1.0, True, babbling=True),
            ],
            "command_clipped": [0.0, 1.0],
        },
        steps=4,
    )


# --- TrueJacobian and the oracle estimator -----------------------------------------------


def _chain_points(scenario, grip=None):
    """The rod's static chain points (fixed end first) at a grip pose (default: the start)."""
    import math

    from drake_rodservo.config.build import rod_geometry
    from drake_rodservo.core.rod_statics import chain_points, static_equilibrium

    geo = rod_geometry(scenario.rod)
    base = np.array(scenario.rod.clamp_position)
    angle = math.radians(scenario.rod.clamp_angle_deg)
    x, y, yaw = scenario.robot.start if grip is None else grip
    theta = static_equilibrium(geo, base, angle, np.array([x, y]), math.radians(yaw))
    return chain_points(geo, theta, base, angle)


def test_true_jacobian_system_evaluates_every_k_frames_and_feeds_the_oracle(scenario):
    from drake_rodservo.config.build import oracle_params
    from drake_rodservo.core.oracle import true_jacobian

    oracle = TrueJacobian.from_scenario(scenario, every=3)
    assert oracle.get_name() == "true_jacobian"
    context = oracle.CreateDefaultContext()
    port = oracle.GetOutputPort("true_jacobian")
    assert np.all(np.isnan(port.Eval(context)))  # before the first evaluation
    chain = _chain_points(scenario)
    _fix(oracle, context, true_centerline=chain.reshape(-1))
    pr = oracle_params(scenario, 3)
    expected = true_jacobian(pr.geometry, chain, pr.project, pr.basis, pr.num_points,
                             pr.motion_units, pr.step)  # fmt: skip
    _step(oracle, context)  # frame 0: evaluated
    np.testing.assert_array_equal(port.Eval(context), expected.reshape(-1))
    moved = _chain_points(scenario, [0.47, 0.02, 90.0])
    _fix(oracle, context, true_centerline=moved.reshape(-1))
    _step(oracle, context)  # frames 1, 2: held
    _step(oracle, context)
    np.testing.assert_array_equal(port.Eval(context), expected.reshape(-1))
    _step(oracle, context)  # frame 3: evaluated at the new shape
    assert not np.allclose(port.Eval(context), expected.reshape(-1))
    assert oracle.failures(context) == 0
    # the oracle estimator takes it as J; the UKF ignores it
    for kind, takes in (("oracle", True), ("ukf", False)):
        scenario.estimator.kind = kind
        estimator = ServoSystems.from_scenario(scenario).estimator
        c = estimator.CreateDefaultContext()
        _fix(estimator, c, features=np.zeros(expected.shape[0]), valid=1.0,
             true_jacobian=expected.reshape(-1), dr=np.zeros(expected.shape[1]))  # fmt: skip
        J = estimator.GetOutputPort("jacobian").Eval(c)
        assert np.array_equal(J, expected.reshape(-1)) == takes


def test_a_required_input_left_open_is_named_at_build_time(scenario):
    from pydrake.systems.framework import DiagramBuilder

    from drake_rodservo.servo.loop import connect_servo
    from drake_rodservo.servo.systems import WiringError, check_wiring, required_inputs

    assert required_inputs(ServoSystems.from_scenario(scenario).estimator) == [
        "features", "valid", "dr"]  # fmt: skip
    builder = DiagramBuilder()
    systems = ServoSystems.from_scenario(scenario)
    for system in systems.all():
        builder.AddSystem(system)
    connect_servo(builder, systems)  # the five to each other, nothing from outside
    with pytest.raises(WiringError, match=r"nothing: feature_extractor\.color_image, "
                       r"servo_supervisor\.target \("):  # fmt: skip
        check_wiring(builder, systems.all())
    builder.ExportInput(systems.extractor.image_port, "color_image")
    builder.ExportInput(systems.supervisor.GetInputPort("target"), "target")
    check_wiring(builder, systems.all())  # now nothing required is open


def test_each_systems_docstring_marks_as_optional_exactly_the_inputs_not_declared_required(
    scenario,
):
    """Required inputs are declared with the port (not read from the docstring); the
    docstring's ``(optional)`` marks say the same."""
    from drake_rodservo.servo.systems import required_inputs

    for system in ServoSystems.from_scenario(scenario).all():
        block = type(system).__doc__.split("input_ports:")[1].split("output_ports:")[0]
        names = [line.strip()[2:] for line in block.splitlines() if line.strip()[:2] == "- "]
        documented = [n for n in names if not n.endswith("(optional)")]
        assert documented == required_inputs(system), system.get_name()
        inputs = [system.get_input_port(i).get_name() for i in range(system.num_input_ports())]
        assert [n.removesuffix(" (optional)") for n in names] == inputs, system.get_name()


# --- Parameters and named state ----------------------------------------------------------


def test_a_systems_numbers_are_parameters_a_context_changes_without_a_rebuild(params, rng):
    core = gains.GainAdapter(criterion="ise", lambda0=2.0, d=0.5)
    adapter = GainAdapter(core, params.p, params.q, params.period)
    default, changed = adapter.CreateDefaultContext(), adapter.CreateDefaultContext()
    assert adapter.settings.of(default) is core  # the default Context: the object itself
    J, e = rng.normal(0, 2, (params.p, params.q)), rng.normal(0, 5, params.p)
    for context in (default, changed):
        _fix(adapter, context, jacobian=J.reshape(-1), error=e, active=1.0)
    adapter.settings.set(changed, d=0.1)
    grad = gains.ise_gradient(J, e, 2.0)
    assert adapter.GetOutputPort("gain").Eval(default)[0] == max(core.eps, 2.0 - 0.5 * grad)
    assert adapter.GetOutputPort("gain").Eval(changed)[0] == max(core.eps, 2.0 - 0.1 * grad)
    with pytest.raises(gains.GainError, match="w1"):  # the core's own check, at once
        adapter.settings.set(changed, w1=2.0)
    with pytest.raises(KeyError, match="not a numeric setting: criterion"):
        adapter.settings.set(changed, criterion="iae")
    # a vector setting: the controller's bound, per coordinate
    controller = ShapeController(dataclasses.replace(params.control(), law="clip"), params.p)
    context = controller.CreateDefaultContext()
    _fix(controller, context, jacobian=J.reshape(-1), error=10 * e, gain=2.8)
    assert controller.settings.labels() == ["bound[0]", "bound[1]"]
    controller.settings.set(context, bound=0.5 * params.bound)
    dr = controller.GetOutputPort("dr").Eval(context)
    assert np.all(np.abs(dr) <= 0.5 * params.bound + 1e-15) and np.any(
        np.abs(np.abs(dr) - 0.5 * params.bound) < 1e-15)  # fmt: skip
    # the estimator's noises: another W, another estimate from the same frame
    estimator = JacobianEstimator(params.estimator, params.J0, params.period)
    assert "W" in estimator.settings.names and "U" in estimator.settings.names
    a, b = estimator.CreateDefaultContext(), estimator.CreateDefaultContext()
    for c in (a, b):
        estimator.set_state(c, estimator.estimator.initial_state(J), rng.normal(0, 1, params.p)
                            if c is a else None, np.ones(params.q))  # fmt: skip
    s_prev = estimator.get_state(a)[1]
    for c in (a, b):
        estimator.set_state(c, estimator.estimator.initial_state(J), s_prev, np.ones(params.q))
        _fix(estimator, c, features=s_prev + J @ np.ones(params.q) + rng.normal(0, 1, params.p),
             valid=1.0, dr=np.zeros(params.q))  # fmt: skip
    estimator.settings.set(b, W=100.0)
    ja = estimator.GetOutputPort("jacobian").Eval(a)
    jb = estimator.GetOutputPort("jacobian").Eval(b)
    assert not np.allclose(ja, jb)


def test_the_supervisors_and_end_rules_state_is_named_and_thresholds_are_parameters(
    params, scenario
):
    system = ServoSupervisor(params.supervisor(), params.r0)
    context = system.CreateDefaultContext()
    for name in ("kind", "best_px", "best_command", "s_ref"):
        system.state_index(name)
    best = context.get_discrete_state(system.state_index("best_command")).get_value()
    np.testing.assert_array_equal(best, params.r0)
    with pytest.raises(KeyError, match="no state 'best'; it has: kind, pos"):
        system.state_index("best")
    end = EndRuleMonitor(end_rule_params(scenario.controller), params.period)
    end_context = end.CreateDefaultContext()
    for name in ("end_code", "end_recent", "frames_done", "last_pixel_error"):
        end.state_index(name)
    assert end_context.get_discrete_state(end.state_index("end_code")).get_value()[0] == -1
    assert len(end_context.get_discrete_state(end.state_index("end_recent")).get_value()) == (
        scenario.controller.stall_window)  # fmt: skip
    with pytest.raises(KeyError, match="end_rules has no state 'kind'"):
        end.state_index("kind")
    end.settings.set(end_context, tolerance_px=7.5)
    assert end._rules(end_context).k.tolerance_px == 7.5
    with pytest.raises(TypeError, match="EndRuleParams"):
        EndRuleMonitor(scenario.controller)


def test_camera_noise_writes_the_noisy_frame_into_its_output_and_leaves_the_input():
    """CameraNoise adds the noise into its output image in place: the frame noisy_frame
    gives alone, and the rendered image it reads is left as it was."""
    from drake_rodservo.sim.camera_noise import noisy_frame

    image = _rgba(draw_rod(thickness=5)[0])
    before = np.array(image.data)
    system = CameraNoise(8.0, 3)
    context = system.CreateDefaultContext()
    context.SetTime(0.4)
    system.get_input_port(0).FixValue(context, image)
    out = np.array(system.get_output_port(0).Eval(context).data)
    np.testing.assert_array_equal(out, noisy_frame(before, 8.0, 3, 0.4))
    assert np.any(out != before)
    np.testing.assert_array_equal(np.asarray(image.data), before)
