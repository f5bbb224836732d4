"""A tiny reproduction: the same results on a process pool and on a Dask LocalCluster,
and a report that gives every claim of Section IV a status."""

import math

import numpy as np
import pytest

from drake_rodservo.app.reproduce import plan_units, reproduce
from drake_rodservo.app.reproduction_report import (
    EQ,
    EQUIVALENT,
    NOT_APPLICABLE,
    REFUTED,
    REPRODUCED,
    UNCLEAR,
    _order,
    claims,
)

pytestmark = pytest.mark.slow

# IV-C: T1, T2, T2 posterior, each vs LKF and vs RLS; the std; the time course. IV-D: four,
# reached (the paper's rule) and Theorem 1. Faults: two. IV-E: ten.
CLAIMS_PER_REGIME = 8 + 6 + 2 + 10
CLAIMS_IV_B = 8


def _comparable(value):
    """Results without timings (those depend on the machine, not on the seed)."""
    if isinstance(value, dict):
        return {
            k: _comparable(v) for k, v in value.items() if not k.endswith(("time_us", "time_s"))
        }
    if isinstance(value, list):
        return [_comparable(v) for v in value]
    if isinstance(value, float) and math.isfinite(value):
        return round(value, 9)
    return value


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    return reproduce(
        "tiny", ("features", "circle", "tasks", "faults", "gains"), out, workers=2
    ), out


def test_every_claim_gets_a_status_and_the_report_is_written(tiny):
    data, out = tiny
    rows = claims(data)
    assert len(rows) == CLAIMS_IV_B + 3 * CLAIMS_PER_REGIME  # paper, fair, default
    statuses = (REPRODUCED, REFUTED, UNCLEAR, EQUIVALENT, NOT_APPLICABLE)
    assert all(r["status"] in statuses and r["evidence"] for r in rows)
    fault1 = {r["regime"]: r for r in rows if r["claim"].startswith("fault 1")}
    assert fault1["default"]["status"] == NOT_APPLICABLE  # the default regime recovers
    assert fault1["paper"]["status"] != NOT_APPLICABLE
    assert "Eq. (7) as printed" in (out / "REPRODUCTION.md").read_text()
    assert "Fig. 18" in (out / "REPRODUCTION.md").read_text()
    report = (out / "REPRODUCTION.md").read_text()
    assert report.count("| **") == len(rows)
    assert "2 cores" in report or "cores" in report
    for name in (
        "fig30_features",
        "fig15_jacobian",
        "fig16_shapes",
        "fig17_tasks",
        "fig22_faults",
        "fig19_gains",
    ):
        assert (out / "figures" / f"{name}.png").stat().st_size > 1000


def test_a_process_pool_and_a_dask_cluster_give_the_same_results(tiny, tmp_path):
    data, _ = tiny
    only = ("tasks",)
    subset = [i for i, u in enumerate(data["units"]) if u["exp"] in only]
    dask = reproduce("tiny", only, tmp_path, workers=2, dask="local")
    assert dask["units"] == plan_units("tiny", only)
    assert _comparable(dask["results"]) == _comparable([data["results"][i] for i in subset])


def test_a_resumed_reproduction_says_how_many_runs_came_from_the_cache(tmp_path):
    cache = tmp_path / "cache"
    first = reproduce("tiny", ("features",), tmp_path / "a", workers=1, cache=cache)
    assert first["meta"]["cached_runs"] == 0
    assert "Resumed" not in (tmp_path / "a" / "REPRODUCTION.md").read_text()
    again = reproduce("tiny", ("features",), tmp_path / "b", workers=1, cache=cache)
    assert again["meta"]["cached_runs"] == 1 and again["results"] == first["results"]
    assert (
        "Resumed: 1 of the 1 runs came from the cache"
        in (tmp_path / "b" / "REPRODUCTION.md").read_text()
    )


def test_a_tiny_significant_difference_is_equivalent_a_large_one_is_an_order():
    rng = np.random.default_rng(0)
    b = rng.uniform(19, 21, 10)
    tiny_gap = b - 1e-4 * b  # lower in all 10 pairs (p = 0.002) by 0.01 %
    assert _order(tiny_gap, b)[0] == EQ
    assert _order(b - 0.05 * b, b) == (1, pytest.approx(0.002, abs=1e-3))
    assert _order(b + 0.05 * b, b)[0] == -1
    assert _order(b + rng.normal(0, 2, 10), b)[0] == 0  # noise: not distinguishable


def test_a_ranking_of_runs_that_never_settled_is_not_made():
    from drake_rodservo.app.reproduction_report import _settle_rank

    stalled = [{"end_reason": "stalled"}] * 10
    runs = {"ISE": stalled, "FIX": stalled}
    capped = {"ISE": np.full(10, 1500.0), "FIX": np.full(10, 1500.0)}
    status, text = _settle_rank(capped, "ISE", ["FIX"], runs)
    assert status == UNCLEAR and "nothing to rank" in text
    runs = {"ISE": [{"end_reason": "converged"}] * 10, "FIX": runs["FIX"]}
    status, _ = _settle_rank({"ISE": np.arange(100.0, 110.0), "FIX": capped["FIX"]}, "ISE",
                             ["FIX"], runs)  # fmt: skip
    assert status == REPRODUCED


def test_the_report_carries_the_peers_table_when_given():
    import json
    from pathlib import Path

    from drake_rodservo.app.reproduction_report import _peers_section

    assert _peers_section(None) == []
    peers = json.loads((Path(__file__).parents[1] / "docs" / "benchmark" / "peers_seed11"
                        / "comparison.json").read_text())  # fmt: skip
    text = "\n".join(_peers_section(peers))
    assert "## The estimators beside their peers and the ceiling" in text
    for kind in ("ukf", "broyden", "window", "oracle"):
        assert f"| small | {kind} | 30/30 |" in text


def test_a_reproduction_unit_spares_the_true_jacobian(monkeypatch):
    """No claim reads J*: a unit's servo runs without the oracle's evaluations."""
    from drake_rodservo.app.reproduce import run_unit
    from drake_rodservo.sim import oracle

    def never(*args):
        raise AssertionError("the reproduction evaluated the true Jacobian")

    monkeypatch.setattr(oracle.TrueJacobian, "_update", never)
    unit = next(u for u in plan_units("tiny") if u["exp"] == "gains")
    runs = run_unit(unit)["runs"]
    assert runs and all(m["servo_steps"] > 0 for m in runs.values())
