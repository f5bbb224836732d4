"""Partial views: the rod completed across what an occluder or the arm hides."""

import cv2
import numpy as np
import pytest
from synthetic import BACKGROUND, draw_rod, wave

from drake_rodservo.config.build import feature_basis, load_scenario, perception_params
from drake_rodservo.config.scenario import FeatureConfig, PerceptionConfig, ScenarioError
from drake_rodservo.core.estimators import make_estimator
from drake_rodservo.core.features import reconstruct
from drake_rodservo.core.servo import observe

PARAMS = perception_params(PerceptionConfig())
BASIS = feature_basis(FeatureConfig())


def previous(t):
    """The previous frame's rod: the test curve turned by 0.6 degrees and moved by 2 px (a
    rod does not stretch: the same length)."""
    c, s = np.cos(0.01), np.sin(0.01)
    p = wave(t) - [320.0, 240.0]
    return np.c_[c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1]] + [322.0, 239.0]


def _by_arc_length(curve, n=4000):
    pts = curve(np.linspace(0, 1, n))
    arc = np.r_[0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    return pts, arc / arc[-1]


def _banded(fraction, where):
    """The test rod with a band of background hiding `fraction` of its length."""
    img, _, _ = draw_rod()
    pts, rho = _by_arc_length(wave)
    a = {"start": 0.0, "middle": 0.5 - fraction / 2, "end": 1.0 - fraction}[where]
    band = pts[(rho >= a) & (rho <= a + fraction)]
    cv2.polylines(img, [np.round(band * 16).astype(np.int32)], False, BACKGROUND, 13,
                  cv2.LINE_8, 4)  # fmt: skip
    return img, (a, a + fraction)


def _errors(obs, hidden):
    """RMS distance (px) of the completed curve to the true one at the same arc length,
    where visible and where hidden."""
    pts, rho_true = _by_arc_length(wave)
    r = np.linspace(0, 1, 201)
    truth = np.c_[np.interp(r, rho_true, pts[:, 0]), np.interp(r, rho_true, pts[:, 1])]
    d = np.linalg.norm(reconstruct(obs.features, r, BASIS) - truth, axis=1)
    inside = (r >= hidden[0]) & (r <= hidden[1])
    return np.sqrt(np.mean(d[~inside] ** 2)), np.sqrt(np.mean(d[inside] ** 2))


@pytest.fixture(scope="module")
def prior():
    img, _, _ = draw_rod(curve=previous)
    return observe(img, PARAMS, BASIS).features


@pytest.mark.parametrize("where", ["start", "middle", "end"])
@pytest.mark.parametrize("fraction", [0.1, 0.2, 0.3])
def test_a_hidden_band_is_completed_from_the_previous_frame(prior, fraction, where):
    img, hidden = _banded(fraction, where)
    obs = observe(img, PARAMS, BASIS, prior)
    assert obs.valid and obs.guided, obs.message
    visible, occluded = _errors(obs, hidden)
    assert visible < 2.0 and occluded < 4.0, (visible, occluded)
    # The visible fraction is measured (the band's edges hide a little more than the band).
    assert 1 - fraction - 0.06 < obs.visible_fraction < 1 - fraction + 0.02
    assert obs.seen is not None and len(obs.seen) < PARAMS.num_points


def test_a_fully_visible_rod_ignores_the_prior(prior):
    img, _, _ = draw_rod()
    with_prior, without = observe(img, PARAMS, BASIS, prior), observe(img, PARAMS, BASIS)
    np.testing.assert_array_equal(with_prior.features, without.features)
    assert with_prior.visible_fraction == 1.0 and with_prior.message == ""


def test_without_a_prior_a_gap_is_bridged_and_flagged():
    img, hidden = _banded(0.2, "middle")
    obs = observe(img, PARAMS, BASIS)
    assert obs.valid and not obs.guided
    assert "no previous shape" in obs.message
    visible, occluded = _errors(obs, hidden)  # ordered from the marker end: no wrong order
    assert visible < 3.0 and occluded < 3.0


def test_without_a_prior_a_hidden_held_end_is_refused():
    img, _ = _banded(0.1, "start")
    obs = observe(img, PARAMS, BASIS)
    assert not obs.valid and "held end looks hidden" in obs.message


@pytest.mark.parametrize("fraction", [0.01, 0.02])
def test_a_held_end_hidden_by_less_than_the_full_view_margin_is_still_partial(prior, fraction):
    """Issue 34.1: one piece FULL_VIEW long that starts short of the held end (the arm
    over it) is a partial view placed along the prior, not the whole rod stretched (which
    it was: visible error 7.6 and 10.4 px for these bands, against 0.8 now)."""
    img, hidden = _banded(fraction, "start")
    obs = observe(img, PARAMS, BASIS, prior)
    assert obs.valid and obs.guided and obs.visible_fraction < 1.0, obs.message
    visible, occluded = _errors(obs, hidden)  # the hidden tip: from a prior 2 px off
    assert visible < 2.0 and occluded < 6.0, (visible, occluded)


@pytest.mark.parametrize("fraction", [0.05, 0.1, 0.2])
def test_a_first_view_with_its_held_end_hidden_is_completed_from_the_grip_pose(fraction):
    """Issue 34.1: no prior, the held end's pixel and direction known (the grip pose): the
    hidden stretch is completed by a smooth curve from there; within a few px of the truth."""
    from drake_rodservo.core.servo import observe_held

    img, hidden = _banded(fraction, "start")
    pts, _ = _by_arc_length(wave)
    held, into = pts[0], pts[40] - pts[0]
    obs = observe_held(img, PARAMS, BASIS, held, into)
    assert obs.valid and "completed from the grip pose" in obs.message, obs.message
    visible, occluded = _errors(obs, hidden)
    assert visible < 2.0 and occluded < 5.0, (visible, occluded)
    assert 1 - fraction - 0.06 < obs.visible_fraction < 1 - fraction + 0.02
    whole, _, _ = draw_rod()  # seen to the held end: observe's own, from that end
    np.testing.assert_array_equal(observe_held(whole, PARAMS, BASIS, held, into).features,
                                  observe(whole, PARAMS, BASIS, start=held).features)  # fmt: skip
    img, _ = _banded(0.45, "start")  # more hidden than max_gap_fraction: refused by name
    obs = observe_held(img, PARAMS, BASIS, held, into)
    assert not obs.valid and "held end is hidden over" in obs.message
    assert "max_gap_fraction" in obs.message


def test_too_wide_a_gap_and_too_little_rod_are_no_usable_rod(prior):
    img, _ = _banded(0.45, "middle")
    obs = observe(img, PARAMS, BASIS, prior)
    assert not obs.valid and "max_gap_fraction" in obs.message
    img, _ = _banded(0.6, "end")
    obs = observe(img, PARAMS, BASIS, prior)
    assert not obs.valid and "max_gap_fraction" in obs.message


def test_a_piece_far_from_the_prior_is_not_taken_for_the_rod(prior):
    img, _ = _banded(0.2, "middle")
    cv2.line(img, (100, 440), (400, 460), (25, 75, 240), 5)  # another blue object
    obs = observe(img, PARAMS, BASIS, prior)
    assert not obs.valid and "several rod-coloured blobs" in obs.message


def test_estimator_weight_scales_the_information_of_an_update():
    kinds = (
        ("ukf", dict(a=1.0, U=1e-4, dU=1e-4, W=0.03)),
        ("lkf", dict(Q=1e-4, R=0.03)),
        ("rls", dict(forgetting=0.95)),
    )
    for kind, settings in kinds:
        est = make_estimator(kind, 4, 2, initial_covariance=1.0, min_motion=0.0, deadzone=0.0,
                             **settings)  # fmt: skip
        x0 = est.initial_state(np.zeros((4, 2)))
        ds, dr = np.array([1.0, -2.0, 0.5, 3.0]), np.array([0.3, -0.1])
        full, _ = est.update(x0, ds, dr, 1.0)
        half, _ = est.update(x0, ds, dr, 0.5)
        moved_full = np.linalg.norm(est.jacobian(full) @ dr)
        moved_half = np.linalg.norm(est.jacobian(half) @ dr)
        assert 0 < moved_half < moved_full, kind
        with pytest.raises(ValueError, match="weight"):
            est.update(x0, ds, dr, 0.0)


@pytest.mark.parametrize(
    "occluder, message",
    [
        ("{center: [0.45, -0.1, 0.05], size: [0.05, 0.05, 0.02]}", "clear the rod"),
        ("{center: [0.45, -0.1, 0.1], size: [0.05, 0.0, 0.02]}", "size"),
        ("{center: [0.45, -0.1, 0.1], color: [0.1, 0.3, 0.95, 1.0]}", "inside the rod's HSV"),
        ("{center: [0.45, -0.1, 0.1], colour: [0.5, 0.5, 0.5, 1.0]}", "colour"),
    ],
    ids=["touching", "flat", "rod_colour", "typo"],
)
def test_a_bad_occluder_is_refused_by_name(occluder, message):
    with pytest.raises(ScenarioError, match=message) as e:
        load_scenario(text=f"occluders: [{occluder}]")
    assert "occluders[0]" in str(e.value)


def _rgba_image(rgb):
    from pydrake.systems.sensors import ImageRgba8U

    image = ImageRgba8U(rgb.shape[1], rgb.shape[0])
    image.mutable_data[:, :, :3] = rgb
    image.mutable_data[:, :, 3] = 255
    return image


def test_the_extractor_completes_a_partial_view_with_the_prior_port(prior):
    from drake_rodservo.servo.systems import FeatureExtractor

    extractor = FeatureExtractor(PARAMS, BASIS)
    context = extractor.CreateDefaultContext()
    img, _ = _banded(0.2, "middle")
    extractor.image_port.FixValue(context, _rgba_image(img))
    unguided = extractor.observation_port.Eval(context)
    assert unguided.valid and not unguided.guided
    extractor.prior_port.FixValue(context, prior)
    guided = extractor.observation_port.Eval(context)
    assert guided.valid and guided.guided
    extractor.prior_port.FixValue(context, np.full(BASIS.size, np.nan))  # no prior yet
    assert not extractor.observation_port.Eval(context).guided


@pytest.mark.slow
def test_the_servo_reaches_its_target_with_the_arm_and_an_occluder_mid_span():
    from drake_rodservo.app.experiments import TASKS, for_task, occluder_over
    from drake_rodservo.config.build import validate
    from drake_rodservo.run.servo import run_servo
    from drake_rodservo.run.target import record_target

    s = for_task(load_scenario(), TASKS[0])
    assert s.camera.render_robot  # the default
    s.occluders = [occluder_over(s, 0.2)]
    s = validate(s)
    m = run_servo(s, record_target(s)).metrics
    assert m["end_reason"] == "converged", m["message"]
    assert m["true_shape_error_m"] < 2e-3
    # The occluder did hide part of the rod all along, and no frame was lost.
    assert m["partial_view_fraction"] > 0.9 and m["min_visible_fraction"] < 0.85
    assert m["lost_frames"] == 0


def test_with_the_marker_hidden_the_prior_tells_the_held_end(prior):
    img, _, _ = draw_rod(marker=False)
    guided = observe(img, PARAMS, BASIS, prior)
    assert guided.valid
    assert np.linalg.norm(guided.centerline[0] - wave(np.zeros(1))[0]) < 5  # the held end
    blind = observe(img, PARAMS, BASIS)
    assert not blind.valid and "which end of the rod is held is unknown" in blind.message


@pytest.mark.slow
def test_a_target_whose_held_end_the_wrist_hides_is_recorded_and_reached():
    """Issue 34.1, the benchmark's small 27 of seed 11: in the target image the arm covers
    the held end (refused before: "the rod's held end looks hidden"). Its features now come
    from what is seen, the held end placed by the grip pose; the servo reaches it."""
    from drake_rodservo.run.servo import run_servo
    from drake_rodservo.run.target import record_target

    pair = ("robot: {start: [0.594752385851097, 0.009154157894259163, 90.0]}\n"
            "task: {target: [0.6372328968004976, 0.020511893693372276, 90.0]}\n")  # fmt: skip
    s = load_scenario(text=pair)
    target = record_target(s)
    truth = record_target(load_scenario(text=pair + "camera: {render_robot: false}\n"))
    r = np.linspace(0, 1, 101)
    d = np.linalg.norm(reconstruct(target.features, r, BASIS)
                       - reconstruct(truth.features, r, BASIS), axis=1)  # fmt: skip
    assert np.sqrt(np.mean(d**2)) < 2.5  # px from the same shape seen without the arm
    result = run_servo(s, target)
    assert result.end_reason == "converged", result.message
    assert result.metrics["true_shape_error_m"] < 2e-3
