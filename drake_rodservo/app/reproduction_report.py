"""REPRODUCTION.md from a reproduction's results: every claim of Section IV with a status.

A claim that one configuration beats another is tested on the paired runs (same task,
same perturbation): ``equivalent`` when the paired differences' quartiles (25, 50 and 75 %)
all lie within a margin of 2 % of the other side's median (differences too small to matter,
however significant); else with the Wilcoxon signed-rank test: ``reproduced`` when the
claimed order holds with p < 0.05, ``refuted`` when the opposite order does, ``not
distinguishable`` otherwise (at this sample size). ``not applicable``: the regime does not
test the paper's claim (the row says why). A run that did not converge counts with
one step more than the longest run as its settling step. Claims about one configuration use its
distribution (success rates with 95 % Wilson intervals).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon

from drake_rodservo.app.benchmark import wilson_interval

REPRODUCED, REFUTED, UNCLEAR = "reproduced", "refuted", "not distinguishable"
EQUIVALENT, NOT_APPLICABLE = "equivalent", "not applicable"
ALPHA = 0.05
EQUIVALENCE_MARGIN = 0.02  # relative to the other side's median: below it, "equivalent"
EQ = 2  # _order's verdict for "equivalent"


def _group(data: dict) -> dict:
    """results by experiment: {exp: {key tuple: [result, ...]}} (ordered by rep)."""
    groups = defaultdict(lambda: defaultdict(list))
    units = sorted(
        zip(data["units"], data["results"], strict=True),
        key=lambda ur: (ur[0].get("task", ""), ur[0].get("rep", 0)),
    )
    for unit, result in units:
        exp = unit["exp"]
        if exp == "features":
            groups[exp]["all"] = result
        elif exp == "circle":
            for row in result["estimators"]:
                groups[exp][(unit["regime"], row["estimator"])].append(row)
        else:  # tasks, faults, gains: one run per configuration
            for config, metrics in result["runs"].items():
                groups[exp][(unit["regime"], config)].append(metrics)
            if result.get("shapes"):
                groups["shapes"][(unit["regime"], unit["task"])] = result["shapes"]
    return groups


def _settling(runs, cap: int | None = None) -> np.ndarray:
    cap = cap or 1 + max((r["servo_steps"] for r in runs), default=0)
    return np.array(
        [
            r["settling_step"]
            if r["end_reason"] == "converged" and r["settling_step"] is not None
            else cap
            for r in runs
        ],
        float,
    )


def _order(a: np.ndarray, b: np.ndarray) -> tuple[int, float]:
    """EQ if the paired differences' quartiles lie within EQUIVALENCE_MARGIN of b's median;
    else +1 if a < b (paired, p < ALPHA), -1 if a > b, 0 if not distinguishable; and p."""
    diff = np.asarray(a, float) - np.asarray(b, float)
    if len(diff) < 2:
        return 0, 1.0
    margin = EQUIVALENCE_MARGIN * abs(float(np.median(np.asarray(b, float))))
    if np.all(np.abs(np.percentile(diff, [25, 50, 75])) <= margin):
        return EQ, 1.0
    if np.allclose(diff, 0):
        return 0, 1.0
    p = float(wilcoxon(diff, zero_method="zsplit").pvalue)
    if p >= ALPHA:
        return 0, p
    return (1 if np.median(diff) < 0 or np.mean(diff) < 0 else -1), p


def _best(values: dict, name: str, others) -> tuple[str, str]:
    """Is `name` lower than each of `others`? (paired series in values)"""
    verdicts, parts = [], []
    for other in others:
        v, p = _order(values[name], values[other])
        verdicts.append(v)
        parts.append(f"vs {other}: " + ("equivalent" if v == EQ else f"p = {p:.2g}"))
    if all(v == 1 for v in verdicts):
        return REPRODUCED, "; ".join(parts)
    if any(v == -1 for v in verdicts):
        return REFUTED, "; ".join(parts)
    if all(v == EQ for v in verdicts):
        return EQUIVALENT, "; ".join(parts)
    return UNCLEAR, "; ".join(parts)


VERDICT = {1: REPRODUCED, -1: REFUTED, 0: UNCLEAR, EQ: EQUIVALENT}
MIN_CONVERGED = 3  # a ranking by settling step needs at least this many converged runs


def _settle_rank(values: dict, name: str, others, runs: dict) -> tuple[str, str]:
    """_best on settling steps, unless fewer than MIN_CONVERGED of the compared runs
    converged: then the steps are the non-converged cap, a tie by construction."""
    ok = sum(r["end_reason"] == "converged" for k in (name, *others) for r in runs[k])
    if ok < MIN_CONVERGED:
        return UNCLEAR, (f"only {ok} of the compared runs converged: the settling steps are "
                         "the cap of runs that never settled, nothing to rank")  # fmt: skip
    return _best(values, name, others)


def _med(x) -> str:
    x = np.asarray([v for v in x if v is not None], float)
    if len(x) == 0:
        return "-"
    q1, m, q3 = np.percentile(x, [25, 50, 75])
    return f"{m:.3g} [{q1:.3g}, {q3:.3g}]"


def _px(x) -> str:
    return "singular" if x is None else f"{x:.3g}"


def _rate(runs) -> tuple[float, str]:
    ok = sum(r["end_reason"] == "converged" for r in runs)
    lo, hi = wilson_interval(ok, len(runs))
    return ok / max(len(runs), 1), f"{ok}/{len(runs)} ({lo:.2f}-{hi:.2f})"


def claims(data: dict) -> list[dict]:
    """Every claim of Section IV, per regime where it applies, with status and evidence."""
    g, out = _group(data), []
    steps = [m["servo_steps"] for r in data["results"] for m in r.get("runs", {}).values()]
    cap = 1 + max(steps, default=0)

    def add(section, claim, regime, status, evidence, why=""):
        out.append(
            {
                "section": section,
                "claim": claim,
                "regime": regime,
                "status": status,
                "evidence": evidence,
                "why": why,
            }
        )

    if "features" in g:
        rows = g["features"]["all"]["rows"]
        by = {(r["basis"], r["order"]): r for r in rows}
        bases = sorted({r["basis"] for r in rows})
        mono = all(by[(b, 12)]["mean_error_px"] < by[(b, 4)]["mean_error_px"] for b in bases)
        add(
            "IV-B",
            "the reconstruction error falls as the order n grows",
            "-",
            REPRODUCED if mono else REFUTED,
            ", ".join(
                f"{b}: {by[(b, 4)]['mean_error_px']:.3g} -> {by[(b, 12)]['mean_error_px']:.3g} px"
                for b in bases
            )
            + " (n = 4 -> 12)",
        )
        at8 = {b: by[(b, 8)]["mean_error_px"] for b in bases}
        best8 = min(at8, key=at8.get)
        same = abs(at8["nurbs"] - at8["polynomial"]) < 1e-6 * at8["nurbs"]
        add(
            "IV-B",
            "at the same n, NURBS reconstructs best",
            "-",
            REPRODUCED if best8 == "nurbs" else REFUTED,
            "n = 8: "
            + ", ".join(f"{b} {v:.4g} px" for b, v in sorted(at8.items(), key=lambda kv: kv[1])),
            "the paper's NURBS (m = n, equal weights) spans the polynomial and Bezier space: "
            "identical reconstruction"
            if same
            else "",
        )
        rel = abs(at8["sinusoidal"] - at8["bezier"]) / at8["bezier"]
        add(
            "IV-B",
            "sinusoidal and Bezier perform alike",
            "-",
            REPRODUCED if rel < 0.1 else REFUTED,
            f"n = 8: sinusoidal {at8['sinusoidal']:.4g} px, Bezier {at8['bezier']:.4g} px "
            f"({100 * rel:.1f} % apart)",
        )
        held = [by[("polynomial", n)]["held_out_error_px"] for n in range(8, 13)]
        over = held[-1] > min(held) * 1.02
        add(
            "IV-B",
            "polynomial features overfit at high n",
            "-",
            REPRODUCED if over else REFUTED,
            "held-out error (fit on even points, measured at odd) n = 8..12: "
            + ", ".join(f"{h:.3g}" for h in held)
            + " px",
            "polynomial, Bezier and the paper's NURBS have identical held-out errors (one "
            "space): overfitting, if any, is the space's, not the polynomial's",
        )
        t8 = {b: by[(b, 8)]["fit_time_us"] for b in bases}
        slowest = max(t8, key=t8.get)
        add(
            "IV-B",
            "NURBS is the slowest to fit",
            "-",
            REPRODUCED if slowest == "nurbs" else REFUTED,
            "n = 8, per centerline in a batch: "
            + ", ".join(f"{b} {v:.1f} us" for b, v in sorted(t8.items(), key=lambda kv: -kv[1])),
        )
        add(
            "IV-B",
            "NURBS (n = 8) adequately approximates the centerline (mean error below 1 px)",
            "-",
            REPRODUCED if at8["nurbs"] < 1.0 else REFUTED,
            f"NURBS n = 8: {at8['nurbs']:.3g} px over {g['features']['all']['frames']} "
            "centerlines of the paper's perception",
        )
        lit = {b: (by[(b, 12)].get("literal_eq7_error_px"), by[(b, 12)]["mean_error_px"])
               for b in bases}  # fmt: skip
        if "literal_eq7_error_px" in by[(bases[0], 12)]:
            worst = max(lit, key=lambda b: (lit[b][0] or np.inf) / lit[b][1])
            lw, qr = lit[worst]
            add(
                "IV-B",
                "eq. (7) as printed, (B^T B)^-1 B^T c, fits as well as a QR solve",
                "-",
                EQUIVALENT if lw is not None and lw <= qr * (1 + EQUIVALENCE_MARGIN) else REFUTED,
                "n = 12, literal against QR: "
                + ", ".join(f"{b} {_px(v[0])} / {v[1]:.3g} px" for b, v in lit.items()),
                "the explicit inverse squares B's condition number: the Bernstein-type and "
                "sinusoidal bases lose digits at high n (the report's 'overfitting' of the "
                "paper reproduces as this ill-conditioning; every basis and n: the table "
                "below)",
            )
        add(
            "IV-B",
            "NURBS still fits far faster than the 30 Hz loop needs",
            "-",
            REPRODUCED if t8["nurbs"] < 33e3 else REFUTED,
            f"{t8['nurbs']:.1f} us per fit",
        )

    for regime in data.get("meta", {}).get("regimes", ("paper", "default")):
        c = {e: g["circle"].get((regime, e), []) for e in ("UKF", "LKF", "RLS")}
        if all(c.values()):
            for metric, label in (
                ("T1_mean_second_half_px", "T1"),
                ("T2_prior_mean_second_half_px", "T2 (a priori)"),
                ("T2_posterior_mean_second_half_px", "T2 (a posteriori)"),
            ):
                vals = {e: np.array([r[metric] for r in rows]) for e, rows in c.items()}
                for other in ("LKF", "RLS"):
                    status, tests = _best(vals, "UKF", [other])
                    why = ""
                    if other == "LKF" and status != REPRODUCED:
                        why = ("the paper's UKF equals a linear KF with process noise U + dU "
                               "(tested): equivalent by construction, a difference comes from "
                               "the noise settings only")  # fmt: skip
                    add(
                        "IV-C",
                        f"UKF estimates J more accurately than {other} ({label})",
                        regime,
                        status,
                        f"UKF {_med(vals['UKF'])}, {other} {_med(vals[other])} px; {tests}",
                        why,
                    )
            if "T2_prior_settle_step" in c["UKF"][0]:
                steps = c["UKF"][0]["steps"]
                settle = {e: np.array([r["T2_prior_settle_step"] for r in rows], float)
                          for e, rows in c.items()}  # fmt: skip
                t1s = {e: np.array([r["T1_settle_step"] for r in rows], float)
                       for e, rows in c.items()}  # fmt: skip
                fast = all(np.median(v) <= 0.1 * steps for v in settle.values())
                add(
                    "IV-C",
                    "T1 and T2 converge rapidly along the circle",
                    regime,
                    REPRODUCED if fast and np.median(t1s["UKF"]) <= 0.1 * steps else REFUTED,
                    f"step (of {steps}) from which the running mean stays within 1.2x its "
                    "second-half level: T2 "
                    + ", ".join(f"{e} {_med(v)}" for e, v in settle.items())
                    + "; T1 "
                    + ", ".join(f"{e} {_med(v)}" for e, v in t1s.items()),
                    "rapidly = within the first tenth of the circle (the paper gives no number)",
                )
            vals = {
                e: np.array([r["T2_prior_std_second_half_px"] for r in rows])
                for e, rows in c.items()
            }
            status, tests = _best(vals, "UKF", ["LKF", "RLS"])
            add(
                "IV-C",
                "UKF's errors fluctuate least",
                regime,
                status,
                "std of a priori T2: "
                + ", ".join(f"{e} {_med(v)}" for e, v in vals.items())
                + f" px; {tests}",
            )
        t = {e: g["tasks"].get((regime, e), []) for e in ("ukf", "lkf", "rls")}
        if all(t.values()):
            allruns = [r for runs in t.values() for r in runs]
            rate, text = _rate(allruns)
            add(
                "IV-D",
                "the servo drives the rod to each target shape",
                regime,
                REPRODUCED if rate >= 0.9 else REFUTED,
                "converged: "
                + ", ".join(f"{e.upper()} {_rate(runs)[1]}" for e, runs in t.items())
                + f"; all {text}",
            )
            if "reached_tolerance" in allruns[0]:
                reached = {e: [r for r in runs if r.get("reached_tolerance")]
                           for e, runs in t.items()}  # fmt: skip
                n_reached = sum(len(v) for v in reached.values())
                lo, hi = wilson_interval(n_reached, len(allruns))
                add(
                    "IV-D",
                    "the servo reaches each target shape (below 2 px for 15 steps, not held)",
                    regime,
                    REPRODUCED if n_reached >= 0.9 * len(allruns) else REFUTED,
                    "reached: "
                    + ", ".join(f"{e.upper()} {len(v)}/{len(t[e])}" for e, v in reached.items())
                    + f"; all {n_reached}/{len(allruns)} ({lo:.2f}-{hi:.2f})",  # fmt: skip
                    "the paper's own rule (it reports reaching, not holding)",
                )
            vals = {e: _settling(runs, cap) for e, runs in t.items()}
            status, tests = _settle_rank(vals, "ukf", ["lkf", "rls"], t)
            add(
                "IV-D",
                "UKF performs best (settles fastest)",
                regime,
                status,
                "settling step: "
                + ", ".join(f"{e.upper()} {_med(v)}" for e, v in vals.items())
                + f"; {tests}",
            )
            status, tests = _settle_rank(
                {"rls": -vals["rls"], "ukf": -vals["ukf"], "lkf": -vals["lkf"]},
                "rls",
                ["lkf", "ukf"],
                t,
            )
            add("IV-D", "RLS performs worst (settles slowest)", regime, status, tests)
            inside = [(r["final_error_features"], r["theorem1_radius"]) for r in allruns
                      if r.get("theorem1_radius") is not None]  # fmt: skip
            if inside:
                held = [r for r in allruns if r.get("theorem1_radius") is not None
                        and r["end_reason"] == "converged"]  # fmt: skip
                n_in = sum(e <= w for e, w in inside)
                outside_held = sum(r["final_error_features"] > r["theorem1_radius"]
                                   for r in held)  # fmt: skip
                add(
                    "IV-D",
                    "Theorem 1: ||e_k|| ends in the bounded set Omega of eq. (39)",
                    regime,
                    REPRODUCED if n_in >= 0.95 * len(inside) else REFUTED,
                    f"{n_in} of {len(inside)} runs end with ||e|| <= Omega's radius "
                    f"(eps_J = 0: the largest Omega); radius {_med([w for _, w in inside])}"
                    f", final ||e|| {_med([e for e, _ in inside])} px; converged runs: "
                    f"{sum(r['final_error_features'] <= r['theorem1_radius'] for r in held)}"
                    f" of {len(held)}",
                    f"of the {len(inside) - n_in} runs outside Omega, {outside_held} "
                    "converged and held (their features' frame-to-frame noise, which the "
                    "theorem leaves out, exceeds the radius) and the others did not converge "
                    "(stalled, drifted or ran out of steps)"
                    if n_in < 0.95 * len(inside)
                    else "",
                )
            stretched = sum(r["end_reason"] == "workspace" for r in allruns)
            add(
                "IV-D",
                "no run over-stretches or crushes the rod",
                regime,
                REPRODUCED if stretched == 0 else REFUTED,
                f"{stretched} of {len(allruns)} runs stopped by the workspace guard",
            )
        f = {k: g["faults"].get((regime, k), []) for k in ("fault1", "fault1_uncertain", "fault2")}
        if all(f.values()):
            fails = [r["end_reason"] != "converged" for r in f["fault1"]]
            recovers = regime_recovers(data, regime)
            add(
                "IV-D",
                "fault 1: without babbling a wrong J0 drives the rod the wrong way",
                regime,
                NOT_APPLICABLE if recovers else REPRODUCED if np.mean(fails) >= 0.5 else REFUTED,
                "confident random J0: "
                + _ends(f["fault1"])
                + "; uncertain random J0: "
                + _ends(f["fault1_uncertain"]),
                "this regime recovers from divergence by babbling again (recovery."
                "max_attempts > 0): it tests this project's recovery, not the paper's method"
                if recovers
                else "an uncertain J0 is corrected by the servo's own motions",
            )
            ok = [r["end_reason"] == "converged" for r in f["fault2"]]
            add(
                "IV-D",
                "fault 2: an infeasible target is not reached (a local minimum)",
                regime,
                REPRODUCED if not any(ok) else REFUTED,
                _ends(f["fault2"]),
            )
        gg = {k[1]: v for k, v in g["gains"].items() if k[0] == regime}
        if len(gg) == 6:
            vals = {k: _settling(v, cap) for k, v in gg.items()}
            others = [k for k in gg if k != "ISE"]
            status, tests = _settle_rank(vals, "ISE", others, gg)
            add(
                "IV-E",
                "ISE converges fastest",
                regime,
                status,
                "settling step: "
                + ", ".join(f"{k} {_med(v)}" for k, v in vals.items())
                + f"; {tests}",
            )
            status, tests = _settle_rank(vals, "JEU-3", [k for k in others if k != "JEU-3"], gg)
            add("IV-E", "JEU-3 is second fastest (faster than all but ISE)", regime, status, tests)
            neg = {k: -v for k, v in vals.items()}
            status, tests = _settle_rank(neg, "JEU-2", [k for k in gg if k != "JEU-2"], gg)
            add("IV-E", "JEU-2 converges slowest", regime, status, tests)
            smooth = {k: np.array([r["smoothness_m"] for r in v]) for k, v in gg.items()}
            status, tests = _best({k: -v for k, v in smooth.items()}, "ISE", others)
            add(
                "IV-E",
                "ISE's motions fluctuate most",
                regime,
                status,
                "mean |dr_k - dr_k-1| (mm): "
                + ", ".join(f"{k} {_med(v * 1e3)}" for k, v in smooth.items())
                + f"; {tests}",
            )
            v, p = _order(smooth["JEU-2"], smooth["JEU-3"])
            add(
                "IV-E",
                "JEU-2's motions are smoother than JEU-3's",
                regime,
                VERDICT[v],
                f"p = {p:.2g}",
            )
            approach = {
                k: np.array([r.get("approach_saturated_fraction", np.nan) for r in v], float)
                for k, v in gg.items()
            }
            if np.isfinite(approach["FIX"]).any():
                fix_clipped = float(np.nanmedian(approach["FIX"]))
                add(
                    "IV-E",
                    "lambda0 prevents control saturation (at most 20 % of FIX's approach "
                    "steps clipped)",
                    regime,
                    REPRODUCED if fix_clipped <= 0.2 else REFUTED,
                    "approach steps (before the tolerance) the bound clipped: "
                    + ", ".join(f"{k} {_med(x)}" for k, x in approach.items()),
                    "lambda0 is the paper's number in millimetre units; the bound needs "
                    "lambda of order ||J^T e|| / (v_max T)"
                    if fix_clipped > 0.2
                    else "",
                )
                moved = {}
                for k in ("ISE", "IAE"):
                    pairs = [(r.get("approach_gain_first"), r.get("approach_gain_last"))
                             for r in gg[k]]  # fmt: skip
                    pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
                    moved[k] = (sum(b < a for a, b in pairs), len(pairs),
                                _med([b / a for a, b in pairs]))  # fmt: skip
                add(
                    "IV-E",
                    "ISE and IAE lower lambda while the error falls (eq. 40, 43 are >= 0)",
                    regime,
                    REPRODUCED if all(n and lo == n for lo, n, _ in moved.values()) else REFUTED,
                    "; ".join(
                        f"{k}: lower in {lo} of {n} runs, lambda_last / lambda_first {ratio}"
                        for k, (lo, n, ratio) in moved.items()
                    ),  # fmt: skip
                )
            small = {k: [r.get("gain_rate_small_error") for r in gg[k]] for k in ("IAE", "ISE")}
            pairs = [(a, b) for a, b in zip(small["IAE"], small["ISE"], strict=True)
                     if a is not None and b is not None]  # fmt: skip
            if pairs:
                v, p = _order(-np.array([a for a, _ in pairs]), -np.array([b for _, b in pairs]))
                status, text = VERDICT[v], f"p = {p:.2g}"
            else:
                status, text = UNCLEAR, "no run came below ||e|| = 1 (px)"
            add(
                "IV-E",
                "below ||e|| = 1, IAE adapts lambda faster than ISE",
                regime,
                status,
                f"mean |lambda_k - lambda_k-1| while ||e|| <= 1: IAE "
                f"{_med([a for a, _ in pairs])}, ISE {_med([b for _, b in pairs])} "
                f"({len(pairs)} pairs); {text}",
            )
            v, p = _order(vals["JEU-1"], vals["IAE"])
            if sum(r["end_reason"] == "converged" for k in ("JEU-1", "IAE")
                   for r in gg[k]) < MIN_CONVERGED:  # fmt: skip
                v, p = 0, 1.0  # nothing settled: no comparison by settling
            final = {k: [r["final_gain"] for r in gg[k]] for k in ("JEU-1", "IAE")}
            add(
                "IV-E",
                "JEU-1 is similar to IAE",
                regime,
                REPRODUCED if v == EQ else REFUTED if v in (1, -1) else UNCLEAR,
                f"settling step JEU-1 {_med(vals['JEU-1'])}, IAE {_med(vals['IAE'])} "
                f"({'equivalent' if v == EQ else f'p = {p:.2g}'}); final lambda JEU-1 "
                f"{_med(final['JEU-1'])}, IAE {_med(final['IAE'])}",
                "similar = settling steps equivalent within the 2 % margin",
            )
            sat = {k: np.array([r["saturated_fraction"] for r in v]) for k, v in gg.items()}
            v, p = _order(-sat["JEU-3"], -sat["JEU-2"])
            add(
                "IV-E",
                "JEU-3's motions are larger, close to saturation",
                regime,
                VERDICT[v],
                "fraction of steps at the bound: "
                + ", ".join(f"{k} {_med(x)}" for k, x in sat.items())
                + f"; JEU-3 vs JEU-2 p = {p:.2g}",
            )
    return out


def regime_recovers(data: dict, regime: str) -> bool:
    """Whether the regime's servo recovers from divergence (recovery.max_attempts > 0): as
    the results' meta records it, else as the regime's scenario is now."""
    recorded = data.get("meta", {}).get("recovery_attempts", {})
    if regime in recorded:
        return recorded[regime] > 0
    from drake_rodservo.app.regimes import regime_scenario

    return regime_scenario(regime).recovery.max_attempts > 0


def _ends(runs) -> str:
    counts = defaultdict(int)
    for r in runs:
        counts[r["end_reason"]] += 1
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) + f" of {len(runs)}"


def _failed_units(data: dict) -> list[str]:
    """The header's note on units that could not run (none: no lines)."""
    failed = [(u, r["error"]) for u, r in zip(data["units"], data["results"], strict=True)
              if isinstance(r, dict) and r.get("error")]  # fmt: skip
    if not failed:
        return []
    lines = [f"{len(failed)} of {len(data['units'])} units could not run (their runs are "
             "missing from the claims below):"]  # fmt: skip
    lines += [f"- {u['exp']} {u.get('regime', '')} {u.get('task', '')} rep {u.get('rep', '-')}: "
              f"{err}" for u, err in failed[:20]]  # fmt: skip
    return [*lines, ""]


def _resumed(m: dict) -> list[str]:
    """The header's note on runs that came from the cache (none: no lines)."""
    if not m.get("cached_runs"):
        return []
    return [
        f"Resumed: {m['cached_runs']} of the {m['runs']} runs came from the cache, computed "
        "by an earlier call: the wall time above is this call's alone; the runs' own times "
        "include those runs' (measured when they were computed).",
        "",
    ]


def _regimes_text(m: dict) -> str:
    names = {"paper": "`paper` (models/paper.scenarios.yaml, literal)",
             "fair": "`fair` (the paper's with its open choices set in its favour, "
                     "models/paper_fair.scenarios.yaml)",
             "default": "`default`"}  # fmt: skip
    return ", ".join(names.get(r, f"`{r}`") for r in m.get("regimes", ("paper", "default")))


def _fig18_table(data: dict) -> list[str]:
    """Fig. 18 as a table: the gain comparison's metrics per regime and criterion."""
    g = _group(data)
    if "gains" not in g:
        return []
    lines = ["", "## Fig. 18: the gain comparison (IV-E), per criterion", "",
             "Median [quartiles] over the repetitions. Approach: the servo steps before the "
             "error first fell below the tolerance.", "",
             "| regime | criterion | converged | settling step | approach clipped | "
             "lambda first -> last of the approach | final lambda | mean abs(dr_k - dr_k-1) "
             "mm |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for (regime, label), runs in g["gains"].items():
        ok = sum(r["end_reason"] == "converged" for r in runs)
        first = _med([r.get("approach_gain_first") for r in runs])
        last = _med([r.get("approach_gain_last") for r in runs])
        lines.append(
            f"| {regime} | {label} | {ok}/{len(runs)} | "
            f"{_med([r['settling_step'] for r in runs])} | "
            f"{_med([r.get('approach_saturated_fraction') for r in runs])} | {first} -> {last} | "
            f"{_med([r['final_gain'] for r in runs])} | "
            f"{_med([r['smoothness_m'] * 1e3 for r in runs])} |"
        )
    return lines


def _eq7_table(data: dict) -> list[str]:
    """Eq. (7) literal against the QR fit, every basis and order (mean error, px)."""
    g = _group(data)
    if "features" not in g or "literal_eq7_error_px" not in g["features"]["all"]["rows"][0]:
        return []
    rows = g["features"]["all"]["rows"]
    orders = sorted({r["order"] for r in rows})
    lines = ["", "## Eq. (7) as printed against a QR solve", "",
             "Mean reconstruction error (px), literal (B^T B)^-1 B^T c / QR, per basis and "
             "order n, on the IV-B centerlines:", "",
             "| basis | " + " | ".join(f"n = {n}" for n in orders) + " |",
             "|---|" + "---|" * len(orders)]  # fmt: skip
    for basis in dict.fromkeys(r["basis"] for r in rows):
        cells = {r["order"]: r for r in rows if r["basis"] == basis}
        lines.append(f"| {basis} | " + " | ".join(
            f"{_px(cells[n]['literal_eq7_error_px'])} / {cells[n]['mean_error_px']:.3g}"
            for n in orders) + " |")  # fmt: skip
    return lines


def _peers_section(peers: dict | None) -> list[str]:
    """The paper's estimators beside the field's (Broyden, a window) and the ceiling (the
    true Jacobian): the table of ``rodservo benchmark --estimator ...`` (comparison.json),
    given to ``rodservo reproduce --peers``."""
    if not peers:
        return []
    from drake_rodservo.app.benchmark import comparison_table

    return ["", "## The estimators beside their peers and the ceiling", "",
            "Not in the paper: the default scenario's servo with each estimator on the same "
            "seeded benchmark tasks (`rodservo benchmark --estimator ...`, docs/PEERS.md); "
            "oracle is the simulated rod's true Jacobian.", "",
            comparison_table(peers).rstrip()]  # fmt: skip


def write_report(data: dict, out: Path) -> Path:
    """REPRODUCTION.md (and its figures) in out/."""
    from drake_rodservo.app import plots

    m, rows = data["meta"], claims(data)
    figures = plots.plot_reproduction(_group(data), out / "figures")
    lines = [
        "# Reproduction of Section IV",
        "",
        f"Written by `{m['command']}` on {m['date']}; machine: {m['machine']}; workers: "
        f"{m['workers']}; {m['runs']} runs in {m['wall_time_s'] / 60:.1f} min (the runs' own "
        f"times sum to {m.get('unit_time_s', float('nan')) / 60:.1f} min). Plan "
        f"`{m['plan']}`. Regimes: {_regimes_text(m)}. "
        "Every number below is computed from `reproduction_results.json` beside this file.",
        "",
        *_resumed(m),
        *([f"Note: {m['circle_rerun']}.", ""] if m.get("circle_rerun") else []),
        *_failed_units(data),
        __doc__.split("\n\n", 1)[1].strip(),
        "",
        "| section | claim | regime | status | evidence | why it differs |",
        "|---|---|---|---|---|---|",
    ]
    for c in rows:
        lines.append(
            f"| {c['section']} | {c['claim']} | {c['regime']} | **{c['status']}** | "
            f"{c['evidence']} | {c['why']} |"
        )
    lines += _eq7_table(data)
    lines += _fig18_table(data)
    lines += _peers_section(data.get("peers"))
    lines += ["", "## Figures", ""]
    lines += [f"![{name}](figures/{path.name})" for name, path in figures.items()]
    text = "\n".join(lines) + "\n"
    (out / "REPRODUCTION.md").write_text(text)
    return out / "REPRODUCTION.md"
