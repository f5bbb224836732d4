"""The Section IV experiment functions on tiny sizes (the full runs live in examples/)."""

import json
import warnings

import numpy as np
import pytest

from drake_rodservo.app import experiments
from drake_rodservo.config.build import validate, workspace_guard
from drake_rodservo.config.scenario import Scenario

pytestmark = pytest.mark.slow


def test_feature_comparison_small(tmp_path):
    table = experiments.feature_comparison(validate(Scenario()), tmp_path, frames=12,
                                           orders=[3, 8])  # fmt: skip
    rows = json.loads((tmp_path / "feature_comparison.json").read_text())
    assert "| nurbs | 8 |" in table
    by = {(r["basis"], r["order"]): r["mean_error_px"] for r in rows}
    # Same space, same reconstruction (DESIGN.md); higher order fits better.
    assert np.isclose(by[("polynomial", 8)], by[("nurbs", 8)], rtol=1e-6)
    assert np.isclose(by[("bezier", 8)], by[("nurbs", 8)], rtol=1e-9)
    assert by[("nurbs", 8)] < by[("nurbs", 3)]
    assert (tmp_path / "feature_comparison.png").stat().st_size > 1000


def test_jacobian_circle_small(tmp_path):
    experiments.jacobian_circle(validate(Scenario()), tmp_path, steps=40, radius=0.01)
    rows = json.loads((tmp_path / "jacobian_circle.json").read_text())
    assert [r["estimator"] for r in rows] == ["UKF", "LKF", "RLS"]
    for r in rows:  # both forms of T2; after the update the prediction fits better
        assert np.isfinite(r["T1_mean_second_half_px"])
        assert r["T2_posterior_mean_second_half_px"] <= r["T2_prior_mean_second_half_px"]
    assert (tmp_path / "fig14_model_shapes.png").stat().st_size > 1000


def test_tasks_are_valid_scenarios():
    for task in experiments.TASKS:
        s = experiments.for_task(Scenario(), task)  # validates: start inside the rod's reach
        assert s.task.name == task.name
        assert workspace_guard(s).allows(np.array(task.target[:2]))


def test_gain_map_plot_marks_each_cell(tmp_path):
    from drake_rodservo.app.plots import plot_gain_map

    rows = [{"criterion": "FIX", "lambda0_factor": f, "d_factor": 0.0, "settling_step": 170,
             "end_reason": "converged", "approach_saturated_fraction": 0.0}
            for f in (0.5, 1.0)]  # fmt: skip
    rows += [{"criterion": c, "lambda0_factor": f, "d_factor": d, "end_reason": end,
              "settling_step": None if end != "converged" else 100,
              "approach_saturated_fraction": 0.5}
             for c in ("ISE", "JEU-1") for f in (0.5, 1.0)
             for d, end in ((0.1, "converged"), (1.0, "max_steps"))]  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no layout warning
        path = plot_gain_map(rows, tmp_path / "map.png")
    assert path.stat().st_size > 1000


def test_gain_scenario_is_the_papers_in_its_units_and_unit_free_in_the_default():
    from drake_rodservo.app.experiments import IVE_D_FACTOR, gain_scenario
    from drake_rodservo.app.regimes import regime_scenario

    paper = gain_scenario(regime_scenario("paper"), "ISE")
    assert (paper.gain.scaling, paper.gain.lambda0, paper.gain.d) == ("fixed", 7.2, 0.001)
    default = gain_scenario(regime_scenario("default"), "JEU-3")
    assert default.gain.scaling == "bound" and default.gain.d == IVE_D_FACTOR
    assert (default.gain.criterion, default.gain.w1) == ("jeu", 0.9)
    assert default.estimator.kind == paper.estimator.kind == "lkf"


def test_settle_index_finds_where_a_profile_reaches_its_level():
    from drake_rodservo.app.experiments import settle_index

    x = np.r_[np.linspace(20, 1, 40), np.ones(160)]
    k = settle_index(x)
    assert 30 <= k <= 40  # the running mean of 10 is within 1.2 of 1 from about step 38
    assert settle_index(np.ones(100)) == 0
    assert settle_index(np.ones(5)) == 5  # too short to tell


def test_theorem1_radius_matches_eq_39_by_hand():
    from drake_rodservo.run.metrics import theorem1_radius

    J = np.array([[2.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    lam, bound = 1.0, [0.5, 0.5]
    # beta(J^T J) = 4; L = J Phi^-1 J^T has eigenvalues 4/5 and 1/2: beta(L) = 0.8
    expected = np.sqrt(0.5 * 4.0 / (2 * 0.8 + 1))
    assert theorem1_radius(J, lam, bound) == pytest.approx(expected)
