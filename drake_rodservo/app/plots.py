"""Plots of a run: one function per logged quantity, units on the axes (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_rodservo.io.outputs import atomic_path  # noqa: E402


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if fig.get_layout_engine() is None:  # a figure laid out its own way keeps it
        fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return path


def plot_world_shapes(shapes, path, scenario=None, labels=None, title="Rod shapes") -> Path:
    """Rod centerlines in the world plane (m); the first is black, the last red."""
    fig, ax = plt.subplots(figsize=(5, 5))
    n = len(shapes)
    for i, pts in enumerate(shapes):
        pts = np.asarray(pts).reshape(-1, 2)
        color = "k" if i == 0 else ("r" if i == n - 1 else plt.cm.viridis(i / max(n - 1, 1)))
        ax.plot(
            pts[:, 0],
            pts[:, 1],
            color=color,
            lw=2 if i in (0, n - 1) else 1,
            label=labels[i] if labels else None,
        )
    if scenario is not None:
        ax.plot(*scenario.rod.clamp_position, "s", color="0.3", ms=9, label="clamp")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_title(title)
    if labels or scenario is not None:
        ax.legend(fontsize=8)
    return _save(fig, path)


def _servo_span(ax, history):
    """Shade the babbling phase."""
    babbling = history.babbling > 0.5
    if babbling.any():
        ax.axvspan(0, int(np.nonzero(babbling)[0][-1]) + 1, color="0.9", label="babbling")


def plot_error(history, path, tolerance_px=None, title="Shape error") -> Path:
    """||e_k|| (feature units, pixels) and the RMS pixel error of B s against B s*."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    steps = np.arange(len(history.pixel_error))
    for ax in (ax1, ax2):
        _servo_span(ax, history)
        ax.grid(alpha=0.3)
    ax1.plot(steps, np.linalg.norm(history.error, axis=1), "b")
    ax1.set_ylabel("||e_k|| [px, feature units]")
    ax1.set_title(title)
    ax2.semilogy(steps, np.maximum(history.pixel_error, 1e-3), "k")
    if tolerance_px is not None:
        ax2.axhline(tolerance_px, color="r", ls="--", label=f"tolerance {tolerance_px} px")
    ax2.set_ylabel("RMS |B(s - s*)| [px]")
    ax2.set_xlabel("step k")
    ax2.legend(fontsize=8)
    return _save(fig, path)


def plot_motion(history, path, motion_units, bound_m=None, title=None, why=None) -> Path:
    """The motion command dr_k per coordinate (mm, mrad for yaw); motion_units: metres
    (radians) per controller unit of each coordinate. The bound |dr| <= v_max T is drawn
    and named, with the share of servo steps it clipped; `why`: what sets the step's size
    (the gain's rule), said under the title, so that steps on the bound's line are read
    right (at the bound by design, or clipped)."""
    import textwrap

    fig, ax = plt.subplots(figsize=(6, 3.8))
    _servo_span(ax, history)
    dr_mm = history.dr * np.asarray(motion_units) * 1e3
    for i, name in enumerate(["dx", "dy", "dyaw [mrad]"][: dr_mm.shape[1]]):
        ax.plot(dr_mm[:, i], label=name)
    if bound_m is not None:
        for sign in (-1, 1):
            ax.axhline(
                sign * bound_m * 1e3,
                color="r",
                ls="--",
                lw=0.8,
                label=f"bound +-{bound_m * 1e3:.2f} mm (v_max T)" if sign > 0 else None,
            )
    servo = history.babbling < 0.5
    clipped = int(np.count_nonzero(history.saturated[servo]))
    heading = f"{clipped} of {int(servo.sum())} servo steps clipped by the bound"
    lines = [title, heading, *textwrap.wrap(why or "", 100)]
    ax.set_title("\n".join(x for x in lines if x), fontsize=7)
    ax.set_xlabel("step k")
    ax.set_ylabel("dr_k [mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=4)
    return _save(fig, path)


def plot_gain(history, path, title=None) -> Path:
    """The gain lambda_k of eq. (30) per step."""
    fig, ax = plt.subplots(figsize=(6, 3))
    _servo_span(ax, history)
    ax.semilogy(np.maximum(history.gain, 1e-12), "m")
    ax.set_xlabel("step k")
    ax.set_ylabel("lambda_k (eq. 30)")
    if title:
        ax.set_title(title, fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_summary(history, metrics: dict, path, title: str, tolerance_px: float,
                 bound_m: float, motion_unit: float) -> Path:  # fmt: skip
    """One run at a glance: the error against the tolerance, lambda, each step's size
    against the bound (clipped steps marked), and the end reason with its message."""
    import textwrap

    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(6.4, 6.4), sharex=True)
    steps = np.arange(len(history.pixel_error))
    for ax in (a1, a2, a3):
        _servo_span(ax, history)
        ax.grid(alpha=0.3)
    a1.semilogy(steps, np.maximum(history.pixel_error, 1e-3), "k", lw=1)
    a1.axhline(tolerance_px, color="r", ls="--", lw=0.8, label=f"tolerance {tolerance_px} px")
    a1.set_ylabel("shape error [px]")
    a1.legend(fontsize=7)
    a2.semilogy(steps, np.maximum(history.gain, 1e-12), "m", lw=1)
    a2.set_ylabel("lambda_k")
    size = np.abs(history.dr[:, :2] * motion_unit).max(axis=1) * 1e3
    a3.plot(steps, size, "b", lw=1, label="largest |dr_i|")
    a3.axhline(bound_m * 1e3, color="r", ls="--", lw=0.8, label=f"bound {bound_m * 1e3:.2f} mm")
    hit = np.flatnonzero(history.saturated & (history.babbling < 0.5))
    if len(hit):
        a3.plot(hit, size[hit], "rx", ms=4, label=f"clipped ({len(hit)})")
    a3.set_ylabel("step [mm]")
    a3.set_xlabel("step k")
    a3.legend(fontsize=7, ncol=3)
    end = f"{metrics['end_reason']}: {metrics.get('message', '')}"
    fig.suptitle(title + "\n" + "\n".join(textwrap.wrap(end, 90)[:3]), fontsize=8)
    return _save(fig, path)


def plot_jacobian_error(errors: np.ndarray, history, path, title: str) -> Path:
    """The estimate's relative error against the true Jacobian, ||J_k - J*||_F / ||J*||_F,
    at the frames where the oracle evaluated J* (sim.oracle), on a log scale."""
    fig, ax = plt.subplots(figsize=(6, 3))
    _servo_span(ax, history)
    k = np.nonzero(np.isfinite(errors))[0]
    ax.semilogy(k, np.maximum(errors[k], 1e-4), "o-", ms=2.5, lw=0.8, color="C3")
    ax.set_xlabel("step k")
    ax.set_ylabel("||J_k - J*||_F / ||J*||_F")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def plot_image_shapes(history, target_centerline, path, transitions: int = 6, title=None) -> Path:
    """Initial (black), transition (green) and target (red) centerlines in the image (px)."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    c = history.centerline
    pts = c.reshape(len(c), -1, 2)
    for k in np.linspace(0, len(pts) - 1, transitions + 2).astype(int)[1:-1]:
        ax.plot(pts[k, :, 0], pts[k, :, 1], color="g", lw=1, alpha=0.7)
    ax.plot(pts[0, :, 0], pts[0, :, 1], "k", lw=2, label="initial")
    ax.plot(pts[-1, :, 0], pts[-1, :, 1], "b--", lw=1.5, label="final")
    t = np.asarray(target_centerline)
    ax.plot(t[:, 0], t[:, 1], "r", lw=2, label="target")
    ax.plot(*pts[0, 0], "ko", ms=4)
    ax.invert_yaxis()
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return _save(fig, path)


def plot_estimator_metrics(curves: dict, path, title="Jacobian estimation") -> Path:
    """T1 and the a priori T2 of eq. (24) per step, one line per estimator: {name: (T1, T2)}.

    T2 here is the prediction error ||ds_k - J_k-1 dr|| (the estimate before the update)."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    for name, (t1, t2) in curves.items():
        ax1.plot(t1, label=name)
        ax2.plot(t2, label=name)
    ax1.set_ylabel("T1 = ||B s^ - c|| [px]")
    ax2.set_ylabel("T2 a priori, ||ds - J_k-1 dr|| [px]")
    ax2.set_xlabel("step k")
    ax1.set_title(title)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def plot_feature_comparison(curves: dict, path, count: int) -> Path:
    """Mean reconstruction error and fit time against the order n, one line per basis."""
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for label, (orders, errors, times) in curves.items():
        ax1.semilogy(orders, errors, "o-", ms=3, label=label)
        ax2.plot(orders, np.array(times) * 1e6, "o-", ms=3, label=label)
    ax1.set_xlabel("fitting order n")
    ax1.set_ylabel("mean ||c - B s|| [px]")
    ax1.set_title(f"Reconstruction error, {count} centerlines")
    ax2.set_xlabel("fitting order n")
    ax2.set_ylabel("fit time per centerline [us] (batch)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, path)


def plot_task_grid(histories: dict, path) -> Path:
    """Fig. 16: image-space shapes per task (columns) and estimator (rows)."""
    tasks = sorted({t for t, _ in histories})
    kinds = sorted({k for _, k in histories}, key=["RLS", "LKF", "UKF"].index)
    fig, axes = plt.subplots(len(kinds), len(tasks), figsize=(2.6 * len(tasks), 2.3 * len(kinds)),
                             squeeze=False)  # fmt: skip
    for i, kind in enumerate(kinds):
        for j, task in enumerate(tasks):
            ax = axes[i, j]
            history, target = histories[(task, kind)]
            pts = history.centerline.reshape(len(history.centerline), -1, 2)
            for k in np.linspace(0, len(pts) - 1, 6).astype(int)[1:-1]:
                ax.plot(pts[k, :, 0], pts[k, :, 1], "g", lw=0.8, alpha=0.7)
            ax.plot(pts[0, :, 0], pts[0, :, 1], "k", lw=1.5)
            ax.plot(np.asarray(target)[:, 0], np.asarray(target)[:, 1], "r", lw=1.5)
            ax.plot(pts[-1, :, 0], pts[-1, :, 1], "b--", lw=1)
            ax.invert_yaxis()
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{task}-{kind}", fontsize=8)
    fig.suptitle("initial (black), transitions (green), final (blue dashed), target (red)")
    return _save(fig, path)


def plot_task_profiles(histories: dict, path, motion_unit: float) -> Path:
    """Fig. 17: pixel error and |dr| per step for each task, one line per estimator."""
    tasks = sorted({t for t, _ in histories})
    fig, axes = plt.subplots(2, len(tasks), figsize=(2.8 * len(tasks), 5), squeeze=False)
    for j, task in enumerate(tasks):
        for (t, kind), (history, _) in histories.items():
            if t != task:
                continue
            axes[0, j].semilogy(np.maximum(history.pixel_error, 1e-2), label=kind)
            dr = np.linalg.norm(history.dr, axis=1) * motion_unit * 1e3
            axes[1, j].plot(dr, label=kind, lw=0.8)
        axes[0, j].set_title(task, fontsize=9)
        axes[1, j].set_xlabel("step k")
    axes[0, 0].set_ylabel("RMS |B(s - s*)| [px]")
    axes[1, 0].set_ylabel("||dr_k|| [mm]")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    return _save(fig, path)


def plot_gain_comparison(histories: dict, path, motion_unit: float) -> Path:
    """Fig. 19: pixel error, ||dr_k|| and lambda_k per step for each gain criterion."""
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for label, history in histories.items():
        ax1.semilogy(np.maximum(history.pixel_error, 1e-2), label=label)
        ax2.plot(np.linalg.norm(history.dr, axis=1) * motion_unit * 1e3, lw=0.8,
                 label=label)  # fmt: skip
        ax3.plot(history.gain, label=label)
    ax1.set_ylabel("RMS |B(s - s*)| [px]")
    ax2.set_ylabel("||dr_k|| [mm]")
    ax3.set_ylabel("lambda_k")
    ax3.set_xlabel("step k")
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
    ax1.legend(fontsize=8, ncol=3)
    return _save(fig, path)


def plot_model_shapes(shapes: dict, path) -> Path:
    """Fig. 14: per estimator, the measured centerline (green dashed) and the shape of the
    estimated model B(rho_k) s^_k (red dashed, s^ integrated with J from the circle's
    start, as T1) at steps along the circle."""
    fig, axes = plt.subplots(1, len(shapes), figsize=(4.2 * len(shapes), 3.4), squeeze=False)
    for ax, (name, pairs) in zip(axes[0], shapes.items(), strict=True):
        for measured, model in pairs:
            ax.plot(*np.asarray(measured).T, "g--", lw=1.2)
            ax.plot(*np.asarray(model).T, "r--", lw=1.0)
        ax.invert_yaxis()
        ax.set_aspect("equal")
        ax.set_title(f"{name}: measured (green), model (red)", fontsize=9)
        ax.set_xlabel("u [px]")
    axes[0][0].set_ylabel("v [px]")
    fig.suptitle("Fig. 14: the measured shape and the estimated model's along the circle")
    return _save(fig, path)


def plot_gain_map(rows: list[dict], path) -> Path:
    """The gain map: per criterion, settling step over lambda0 / lambda_b (rows) x d /
    (rho / b^2) (columns); each cell names the share of approach steps the bound clipped,
    x marks a run that did not converge; FIX's settling step in each row's label."""
    criteria = [c for c in dict.fromkeys(r["criterion"] for r in rows) if c != "FIX"]
    lam0 = sorted({r["lambda0_factor"] for r in rows})
    ds = sorted({r["d_factor"] for r in rows if r["criterion"] != "FIX"})
    fix = {r["lambda0_factor"]: r["settling_step"] for r in rows if r["criterion"] == "FIX"}
    steps = [r["settling_step"] for r in rows if r["settling_step"] is not None]
    vmax = max(steps, default=1)
    # constrained: tight_layout cannot place a colour bar shared by the axes
    fig, axes = plt.subplots(1, len(criteria), figsize=(3.6 * len(criteria), 3.4), squeeze=False,
                             layout="constrained")  # fmt: skip
    for ax, c in zip(axes[0], criteria, strict=True):
        grid = np.full((len(lam0), len(ds)), np.nan)
        for r in rows:
            if r["criterion"] == c:
                i, j = lam0.index(r["lambda0_factor"]), ds.index(r["d_factor"])
                grid[i, j] = r["settling_step"] if r["settling_step"] is not None else np.nan
                label = f"{100 * r['approach_saturated_fraction']:.0f}%"
                if r["end_reason"] != "converged":
                    label = "x " + r["end_reason"][:8]
                ax.text(j, i, label, ha="center", va="center", fontsize=7)
        im = ax.imshow(grid, origin="lower", cmap="viridis_r", vmin=0, vmax=vmax, aspect="auto")
        ax.set_xticks(range(len(ds)), [f"{d:g}" for d in ds])
        ax.set_yticks(range(len(lam0)), [f"{f:g} (FIX {fix.get(f)})" for f in lam0])
        ax.set_xlabel("d / (rho / b^2)")
        ax.set_title(c)
    axes[0][0].set_ylabel("lambda0 / lambda_b")
    fig.colorbar(im, ax=axes[0].tolist(), label="settling step (x: not converged)")
    return _save(fig, path)


def plot_benchmark(results: list[dict], summary: dict, path) -> Path:
    """Success rate (95 % interval) per class, and the spread of steps, final pixel error
    and true shape error over the tasks of each class."""
    classes = list(summary["classes"])
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.6))
    rate = [summary["classes"][c]["success_rate"] for c in classes]
    lo = [rate[i] - summary["classes"][c]["success_rate_ci95"][0] for i, c in enumerate(classes)]
    hi = [summary["classes"][c]["success_rate_ci95"][1] - rate[i] for i, c in enumerate(classes)]
    axes[0].bar(classes, rate, yerr=[lo, hi], capsize=5, color="tab:green")
    axes[0].set_ylim(0, 1.05)
    axes[0].set_ylabel("converged and held (95 % CI)")
    for ax, key, label, log in (
        (axes[1], "servo_steps", "servo steps (converged runs)", False),
        (axes[2], "final_error_px", "final error [px]", True),
        (axes[3], "true_shape_error_mm", "true shape error [mm]", True),
    ):
        data = []
        for c in classes:
            rows = [r for r in results if r["class"] == c and r.get(key) is not None]
            if key == "servo_steps":
                rows = [r for r in rows if r["converged"]]
            data.append([max(r[key], 1e-3) for r in rows] or [np.nan])
        ax.boxplot(data, tick_labels=classes)
        if log:
            ax.set_yscale("log")
        ax.set_ylabel(label)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(
        f"{summary['estimator'].upper()}, {summary['features']} features, law {summary['law']}"
    )
    return _save(fig, path)


def _boxes(ax, groups: dict, ylabel: str, log: bool = False):
    """One box per named sample (dict name -> values), medians and quartiles."""
    names = list(groups)
    data = [[v for v in groups[n] if v is not None and np.isfinite(v)] or [np.nan] for n in names]
    ax.boxplot(data, tick_labels=names)
    if log:
        ax.set_yscale("log")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.tick_params(axis="x", labelrotation=30, labelsize=7)


def plot_reproduction(groups: dict, folder) -> dict:
    """The reproduction's figures, named like the paper's; returns {caption: path}."""
    folder = Path(folder)
    figures = {}
    if "features" in groups:
        rows = groups["features"]["all"]["rows"]
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
        for basis in dict.fromkeys(r["basis"] for r in rows):
            rs = [r for r in rows if r["basis"] == basis]
            ax1.semilogy(
                [r["order"] for r in rs], [r["mean_error_px"] for r in rs], "o-", ms=3, label=basis
            )
            ax2.semilogy(
                [r["order"] for r in rs],
                [r["held_out_error_px"] for r in rs],
                "o-",
                ms=3,
                label=basis,
            )
        ax1.set_ylabel("mean ||c - B s|| [px]")
        ax2.set_ylabel("held-out error [px]")
        for ax in (ax1, ax2):
            ax.set_xlabel("fitting order n")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle(
            f"Fig. 30: regression features over {groups['features']['all']['frames']} centerlines"
        )
        figures["Fig. 30, IV-B"] = _save(fig, folder / "fig30_features.png")
    for exp, metrics, name in (
        (
            "circle",
            [
                ("T1_mean_second_half_px", "T1 [px]", True),
                ("T2_prior_mean_second_half_px", "T2 a priori [px]", True),
            ],
            "fig15_jacobian",
        ),
        (
            "tasks",
            [
                ("settling_step", "settling step", False),
                ("true_shape_error_mm", "true shape error [mm]", True),
            ],
            "fig17_tasks",
        ),
        ("faults", [("final_error_px", "final error [px]", True)], "fig22_faults"),
        (
            "gains",
            [
                ("settling_step", "settling step", False),
                ("smoothness_m", "mean |dr_k - dr_k-1| [m]", True),
            ],
            "fig19_gains",
        ),
    ):
        if exp not in groups:
            continue
        regimes = list(dict.fromkeys(k[0] for k in groups[exp]))
        fig, axes = plt.subplots(len(metrics), len(regimes),
                                 figsize=(5 * len(regimes), 3.2 * len(metrics)),
                                 squeeze=False)  # fmt: skip
        for j, regime in enumerate(regimes):
            for i, (metric, label, log) in enumerate(metrics):
                samples = {
                    k[1].upper() if exp != "gains" else k[1]: [r.get(metric) for r in v]
                    for k, v in groups[exp].items()
                    if k[0] == regime
                }
                _boxes(axes[i, j], samples, label, log)
                axes[0, j].set_title(f"{regime} regime")
        caption = {
            "fig15_jacobian": "Fig. 15, IV-C",
            "fig17_tasks": "Fig. 17, IV-D",
            "fig22_faults": "Fig. 22, IV-D faults",
            "fig19_gains": "Fig. 19, IV-E",
        }[name]
        fig.suptitle(caption)
        figures[caption] = _save(fig, folder / f"{name}.png")
    if groups.get("shapes"):
        figures["Fig. 16, IV-D shapes"] = plot_task_shapes(groups["shapes"],
                                                          folder / "fig16_shapes.png")  # fmt: skip
    return figures


def plot_task_shapes(shapes: dict, path) -> Path:
    """Fig. 16: per regime (rows) and IV-D task (columns), the initial (black), transition
    (green), final (blue dashed) and target (red) centerlines of each estimator's rep-0 run,
    in image pixels; estimators overlaid (one line style each)."""
    regimes = list(dict.fromkeys(r for r, _ in shapes))
    tasks = list(dict.fromkeys(t for _, t in shapes))
    fig, axes = plt.subplots(len(regimes), len(tasks), figsize=(2.6 * len(tasks),
                             2.4 * len(regimes)), squeeze=False)  # fmt: skip
    styles = {"ukf": "-", "lkf": "--", "rls": ":"}
    for i, regime in enumerate(regimes):
        for j, task in enumerate(tasks):
            ax = axes[i, j]
            for est, sh in shapes.get((regime, task), {}).items():
                if not sh:
                    continue
                ls = styles.get(est, "-")
                ax.plot(*np.array(sh["initial"]).T, "k", ls=ls, lw=0.8)
                for line in sh["transitions"]:
                    ax.plot(*np.array(line).T, "g", ls=ls, lw=0.6)
                ax.plot(*np.array(sh["final"]).T, "b", ls=ls, lw=0.8)
                ax.plot(*np.array(sh["target"]).T, "r", lw=1.4, alpha=0.6)
            ax.invert_yaxis()
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{regime}: {task}", fontsize=7)
    fig.suptitle("Fig. 16: initial (black), transitions (green), final (blue), target (red); "
                 "UKF solid, LKF dashed, RLS dotted", fontsize=8)  # fmt: skip
    return _save(fig, path)


def plot_partial_view(target_image, target_centerline, history, path) -> Path:
    """A partially hidden run: the target frame with s*'s completed curve (red), the last
    frame's completed curve (blue dashed), and the visible fraction over the run."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [3, 2]})
    ax.imshow(target_image)
    ax.plot(*np.asarray(target_centerline).T, "r-", lw=1.5, label="target s* (completed)")
    last = history.centerline[-1].reshape(-1, 2)
    ax.plot(*last.T, "b--", lw=1.0, label="last frame (completed)")
    ax.set_axis_off()
    ax.legend(loc="lower left", fontsize=8)
    bx.plot(history.time, history.visible_fraction, "k-")
    bx.set_xlabel("time (s)")
    bx.set_ylabel("visible fraction of the rod")
    bx.set_ylim(0, 1.05)
    bx.grid(alpha=0.3)
    return _save(fig, path)


def plot_estimator_comparison(data: dict, path) -> Path:
    """Estimators on the same tasks: success (converged, held 1 s) and the steps to the
    tolerance (median with its interquartile range) per class."""
    summaries = data["summaries"]
    kinds = list(summaries)
    classes = list(next(iter(summaries.values()))["classes"])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    width = 0.8 / len(kinds)
    for i, kind in enumerate(kinds):
        cs = [summaries[kind]["classes"][c] for c in classes]
        x = np.arange(len(classes)) + (i - (len(kinds) - 1) / 2) * width
        ax1.bar(x, [c["converged"] / max(c["tasks"], 1) for c in cs], width, label=kind)
        med = np.array([np.nan if c["median_approach_steps"] is None
                        else c["median_approach_steps"] for c in cs])  # fmt: skip
        iqr = np.array([c["approach_steps_iqr"] or [np.nan, np.nan] for c in cs], dtype=float)
        ax2.errorbar(x, med, yerr=[med - iqr[:, 0], iqr[:, 1] - med], fmt="o", capsize=3,
                     label=kind)  # fmt: skip
    for ax in (ax1, ax2):
        ax.set_xticks(range(len(classes)), classes)
        ax.grid(alpha=0.3, axis="y")
    ax1.set_ylabel("converged share")
    ax1.set_ylim(0, 1.05)
    ax2.set_ylabel("servo steps to the tolerance")
    ax1.set_title(f"seed {data['seed']}, {data['tasks']} tasks per class", fontsize=9)
    ax2.set_title("median and IQR (tasks that reached it)", fontsize=9)
    ax1.legend(fontsize=8, ncol=min(len(kinds), 3))
    return _save(fig, path)


def plot_speed_sweep(data: dict, path) -> Path:
    """Success (held 1 s) and the time to the tolerance over its kinematic floor, against
    the velocity bound, one line per estimator (the classes pooled)."""
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for kind in data["estimators"]:
        cells = [c for c in data["cells"] if c["estimator"] == kind]
        speeds = data["speeds"]
        share = [
            sum(c["held_1s"] for c in cells if c["v_max"] == v)
            / max(sum(c["tasks"] for c in cells if c["v_max"] == v), 1)
            for v in speeds
        ]
        ratio = [np.nanmedian([np.nan if c["median_floor_ratio"] is None
                               else c["median_floor_ratio"] for c in cells if c["v_max"] == v])
                 for v in speeds]  # fmt: skip
        ax1.plot(speeds, share, "o-", label=kind)
        ax2.plot(speeds, ratio, "o-", label=kind)
    for ax in (ax1, ax2):
        ax.set_xscale("log")
        ax.set_xlabel("velocity bound v_max (m/s)")
        ax.grid(alpha=0.3)
    ax1.set_ylabel("held 1 s (share of tasks)")
    ax1.set_ylim(0, 1.05)
    ax2.axhline(1.0, color="k", lw=0.8, ls="--")
    ax2.set_ylabel("time to tolerance / kinematic floor")
    ax1.set_title(f"seed {data['seed']}, {data['tasks']} tasks per class", fontsize=9)
    ax2.set_title("median over classes (tasks that reached it)", fontsize=9)
    ax1.legend(fontsize=8)
    return _save(fig, path)
