"""``rodservo explore``, ``benchmark``, ``experiment`` and ``reproduce``: many runs."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from drake_rodservo.app.commands.common import (
    ESTIMATOR_KINDS,
    add_out,
    atlas_path,
    number,
    positive_int,
    unique,
    whole,
)
from drake_rodservo.config.build import load_scenario
from drake_rodservo.core.atlas import DEFAULT_YAWS_DEG
from drake_rodservo.io.outputs import (
    OutputError,
    check_output_file,
    prepare_run_folder,
)

MAX_TASKS = 1000  # benchmark tasks per class


EXPERIMENTS = ("features", "circle", "tasks", "faults", "gains")


def cmd_benchmark(args) -> int:
    """Seeded random reachable tasks per class, in parallel; summary.json, table, plots."""
    from drake_rodservo.app.benchmark import (
        benchmark,
        compare,
        comparison_table,
        speed_sweep,
        speed_table,
        table,
        twin,
    )
    from drake_rodservo.app.executor import check_dask

    check_dask(args.dask)
    s = load_scenario(args.scenario)
    unique(args.classes, "--class")
    kinds = unique(args.estimator or [s.estimator.kind], "--estimator")
    if args.compensate and not (args.twin and args.speeds):
        raise OutputError("--compensate: with --twin and --speeds (the servo's latency model "
                          "beside the twin it models)")  # fmt: skip
    out = prepare_run_folder(args.out, force=args.force, inputs=[args.scenario])
    if args.speeds:
        if args.atlas:
            raise OutputError("--speeds: without --atlas (one sweep at a time)")
        data = speed_sweep(s, kinds, unique(args.speeds, "--speeds"), args.classes,
                           args.tasks, args.seed, out, args.workers, args.dask,
                           twin=args.twin, compensate=args.compensate)  # fmt: skip
        print(speed_table(data))
        print(f"results in {out}/ (speeds.md, speeds.json, speeds.png; each cell's benchmark "
              f"in {out}/vSPEED/KIND/)")  # fmt: skip
        return 0
    if args.twin:
        if len(kinds) > 1:
            raise OutputError("--twin: one --estimator at a time (the ideal and the twin)")
        s.estimator.kind = kinds[0]
        data = twin(s, args.classes, args.tasks, args.seed, out, args.workers, args.dask,
                    atlas_path(args, s))  # fmt: skip
        print(comparison_table(data))
        print(f"results in {out}/ (comparison.md: the ideal simulation and the twin; "
              f"{out}/ideal/, {out}/twin/)")  # fmt: skip
        return 0
    if len(kinds) > 1:
        data = compare(s, kinds, args.classes, args.tasks, args.seed, out, args.workers,
                       args.dask, atlas_path(args, s))  # fmt: skip
        print(comparison_table(data))
        print(f"results in {out}/ (comparison.md, comparison.json, comparison.png; each "
              f"estimator's benchmark in {out}/KIND/)")  # fmt: skip
        return 0
    s.estimator.kind = kinds[0]
    summary = benchmark(s, args.classes, args.tasks, args.seed, out, args.workers, args.dask,
                        atlas_path(args, s))  # fmt: skip
    print(table(summary))
    if summary["cached_runs"]:
        total = len(args.classes) * args.tasks
        print(f"{summary['cached_runs']} of {total} results came from the cache of an earlier "
              f"call ({out / 'cache'}); the wall time is this call's")  # fmt: skip
    print(f"results in {out}/ (summary.json, tasks.json, benchmark.md, benchmark.png)")
    return 0


def cmd_explore(args) -> int:
    """Explore the workspace from images (run.atlas.explore_scenario); write the atlas."""
    from drake_rodservo.io.progress import Progress
    from drake_rodservo.run.atlas import explore_scenario, lattice

    if args.out.suffix != ".npz":
        raise OutputError(f"--out {args.out}: an atlas is an .npz file")
    if args.out.exists() and not args.force:
        raise OutputError(f"--out {args.out}: exists (--force replaces it)")
    check_output_file(args.out, "--out", inputs=[args.scenario], force=True)  # before the work
    unique(args.yaw, "--yaw")
    s = load_scenario(args.scenario)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    total = len(lattice(s, args.spacing, args.yaw)[0])
    bar = Progress(total, "explore", "stop")  # off a terminal: a line every 5 s

    def progress(k, n):
        bar.update(1)

    if not bar.tty:
        print(f"explore: {total} stops of the lattice to visit or skip", file=sys.stderr,
              flush=True)  # fmt: skip
    try:
        atlas = explore_scenario(s, args.out, args.spacing, args.yaw, progress=progress)
    finally:
        bar.close()
    h = atlas.header
    print(f"atlas {args.out}: {h['entries']} stops ({h['skipped']} of the lattice skipped "
          f"beyond the view), {h['valid']} with the whole rod in view, "
          f"{h['branches']} branch(es) along the path; spacing {h['spacing_px']:.1f} px; a "
          f"target within {atlas.threshold_px(2):.1f} px of the shapes it spans is reachable "
          "(x, y servo)\n"
          f"  {h['wall_time_s']:.0f} s wall for {h['simulated_time_s']:.0f} s simulated; a real "
          f"robot at the same speed: about {h['real_robot_time_s'] / 60:.1f} min")  # fmt: skip
    return 0


def cmd_reproduce(args) -> int:
    """Section IV with statistics over seeded perturbations; REPRODUCTION.md."""
    from drake_rodservo.app.executor import check_dask
    from drake_rodservo.app.reproduce import reproduce

    check_dask(args.dask)
    out = prepare_run_folder(args.out, force=args.force)
    cache = args.cache if args.cache is not None else out / ".cache"
    if cache.exists() and not cache.is_dir():
        raise OutputError(f"--cache {cache}: is a file, not a folder")
    try:
        cache.mkdir(parents=True, exist_ok=True)
        probe = cache / f".probe.{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise OutputError(f"--cache {cache}: cannot write there: {e.strerror}") from e
    peers = None
    if args.peers is not None:  # read before any work: a bad file is named at once
        what = "not the comparison.json of `rodservo benchmark --estimator A B ...`"
        try:
            peers = json.loads(args.peers.read_text())
        except (OSError, ValueError) as e:
            raise OutputError(f"--peers {args.peers}: {what} ({e})") from e
        if not isinstance(peers, dict) or not {"summaries", "paired", "reference"} <= set(peers):
            raise OutputError(f"--peers {args.peers}: {what}")
    plan = "quick" if args.quick else "full"
    data = reproduce(plan, args.only or EXPERIMENTS, out, args.workers, args.dask, cache,
                     peers)  # fmt: skip
    m = data["meta"]
    print(f"reproduce {plan}: {m['runs']} runs in {m['wall_time_s'] / 60:.1f} min "
          f"({m['workers']} workers; the runs' own times sum to {m['unit_time_s'] / 60:.1f} "
          f"min); report {out / 'REPRODUCTION.md'}")  # fmt: skip
    return 0


def cmd_experiment(args) -> int:
    """The Section IV experiments (app.experiments), one after the other."""
    from drake_rodservo.app import experiments

    s = load_scenario(args.scenario)
    out = prepare_run_folder(args.out, force=args.force, inputs=[args.scenario])
    runs = {
        "features": lambda: experiments.feature_comparison(s, out / "features", args.frames),
        "circle": lambda: experiments.jacobian_circle(s, out / "circle", args.steps),
        "tasks": lambda: experiments.servo_tasks(s, out / "tasks"),
        "faults": lambda: experiments.fault_cases(s, out / "faults"),
        "gains": lambda: experiments.gain_comparison(s, out / "gains"),
        "occlusion": lambda: experiments.occlusion_tasks(
            s, out / "occlusion", fraction=args.fraction
        ),
        "gain-map": lambda: experiments.gain_map(s, out / "gain_map"),
        "paper-sensitivity": lambda: experiments.paper_sensitivity(out / "paper_sensitivity")[
            "table"
        ],
    }
    for name in EXPERIMENTS if args.name == "all" else [args.name]:
        t0 = time.perf_counter()
        print(runs[name]())
        print(f"({name}: {time.perf_counter() - t0:.0f} s)\n", flush=True)
    return 0


def register(sub) -> None:
    """Add this module's commands to the `rodservo` subparsers."""
    xp = sub.add_parser("explore", help="drive the grip over the workspace and keep the "
                        "shapes seen: an atlas for --atlas")  # fmt: skip
    xp.add_argument("--scenario", type=Path, default=None, help="scenario YAML")
    xp.add_argument("--out", type=Path, default=Path("out/atlas.npz"),
                    help="atlas file (.npz); an interrupted call resumes")  # fmt: skip
    xp.add_argument("--spacing", type=number("positive", 0.005, 0.2), default=0.03,
                    help="lattice step (m), in [0.005, 0.2]")  # fmt: skip
    xp.add_argument("--yaw", type=number("any", -90.0, 90.0), nargs="+",
                    default=list(DEFAULT_YAWS_DEG),
                    help="tool yaws explored, in degrees from the start's; the layers below "
                    "cover the turns of the benchmark's yaw class, so that a target made by "
                    "a turned tool is refused for an x, y servo; each layer costs about as "
                    "much as yaw 0 alone (for the shipped scenario 69 s idle; the 5 layers "
                    "took 528 s here beside other work); `--yaw 0` is the quick, coarse "
                    "atlas")  # fmt: skip
    xp.add_argument("--force", action="store_true", help="replace an existing atlas")
    xp.set_defaults(func=cmd_explore)

    bm = sub.add_parser(
        "benchmark", help="the servo on seeded random reachable tasks (small, large, yaw)"
    )
    bm.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: default)")
    bm.add_argument("--class", dest="classes", nargs="+", default=["small", "large", "yaw"],
                    choices=["small", "large", "yaw", "far", "unreachable", "nonuniform",
                             "precurved", "plastic"],
                    help="task classes (far: 16-30 cm moves; unreachable: the tool turned "
                    "20-40 deg for the x, y servo, a success is a refusal; nonuniform, "
                    "precurved, plastic: small's moves on a rod drawn per task, "
                    "docs/RODS.md, without an atlas)")  # fmt: skip
    bm.add_argument("--atlas", type=Path, default=None,
                    help="an atlas (`rodservo explore`): judge each target before servoing, "
                    "guide the reachable ones")  # fmt: skip
    bm.add_argument("--estimator", choices=list(ESTIMATOR_KINDS), nargs="+", default=None,
                    help="estimator.kind (default: the scenario's); several: each on the same "
                    "tasks, side by side (comparison.md), paired against the first or ukf; "
                    "oracle: the simulated rod's true Jacobian, the ceiling")  # fmt: skip
    bm.add_argument("--twin", action="store_true",
                    help="also run the rig's latency twin (frames 1-3 periods old, the arm "
                    "lagging 0.1 s at 125 Hz: the twin section) on the same tasks, side by "
                    "side with the ideal simulation")  # fmt: skip
    bm.add_argument("--speeds", nargs="+", type=number("positive", 1e-4, 0.2), default=None,
                    metavar="V_MAX",
                    help="a speed sweep: the same tasks at each controller.v_max (m/s; the "
                    "yaw bound scaled with it) for each --estimator (speeds.md, speeds.png: "
                    "success and time over the kinematic floor against speed); with --twin "
                    "each also with the rig's latency twin")  # fmt: skip
    bm.add_argument("--compensate", action="store_true",
                    help="with --twin and --speeds: each estimator also with the servo's "
                    "latency model set to the twin's (controller.frame_age, arm_lag_s: the "
                    "law on the error its commands in flight leave, the estimator on the "
                    "motion the frames show)")  # fmt: skip
    bm.add_argument("--tasks", type=whole(1, MAX_TASKS), default=30,
                    help=f"tasks per class (at most {MAX_TASKS})")  # fmt: skip
    bm.add_argument(
        "--seed",
        type=whole(0, 2**32 - 1),
        default=0,
        help="seed of the tasks drawn (the same seed: the same starts and targets)",
    )
    bm.add_argument("--workers", type=whole(1, 256), default=None, help="default: one per core")
    bm.add_argument("--dask", default=None,
                    help="Dask: 'local' (LocalCluster, 127.0.0.1) or tcp://host:port")  # fmt: skip
    add_out(bm, "out/benchmark")
    bm.set_defaults(func=cmd_benchmark)

    xp = sub.add_parser("experiment", help="run a Section IV experiment (single runs)")
    xp.add_argument("name", choices=[*EXPERIMENTS, "occlusion", "gain-map", "paper-sensitivity",
                                     "all"],
                    help="all: the Section IV ones; occlusion: the six IV-D tasks with the arm "
                         "rendered and an occluder mid-span; gain-map: ISE, IAE, JEU over "
                         "lambda0 x d; paper-sensitivity: the sweep that sets the fair paper "
                         "regime (all three beyond the paper)")  # fmt: skip
    xp.add_argument("--scenario", type=Path, default=None)
    add_out(xp, "out/experiments")
    xp.add_argument("--frames", type=positive_int, default=2000,
                    help="centerlines for 'features'")  # fmt: skip
    xp.add_argument("--steps", type=positive_int, default=600, help="circle steps for 'circle'")
    xp.add_argument("--fraction", type=number("positive"), default=0.2,
                    help="of the rod's length the occluder covers, for 'occlusion'")  # fmt: skip
    xp.set_defaults(func=cmd_experiment)

    rp = sub.add_parser(
        "reproduce", help="every experiment of Section IV, repeated, with statistics"
    )
    rp.add_argument(
        "--quick",
        action="store_true",
        help="each servo configuration once and the circle twice, instead of 10 times "
        "(2026-12-20: 8.6 min on 2 cores, 31 runs; the full plan took 54 min on 2026-12-15)",
    )
    rp.add_argument("--only", nargs="+", choices=EXPERIMENTS, default=None)
    rp.add_argument("--workers", type=positive_int, default=None, help="default: one per core")
    rp.add_argument("--dask", default=None,
                    help="Dask: 'local' (LocalCluster, 127.0.0.1) or tcp://host:port")  # fmt: skip
    add_out(rp, "out/reproduce")
    rp.add_argument("--peers", type=Path, default=None,
                    help="comparison.json of `rodservo benchmark --estimator ukf lkf rls broyden "
                    "window oracle`: the report's section on the estimators' peers")  # fmt: skip
    rp.add_argument("--cache", type=Path, default=None,
                    help="finished runs, to resume (default: OUT/.cache)")  # fmt: skip
    rp.set_defaults(func=cmd_reproduce)
