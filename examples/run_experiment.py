"""Run one experiment of Section IV (or all) and print its table.

    .venv/bin/python examples/run_experiment.py features  [--frames 2000]
    .venv/bin/python examples/run_experiment.py circle    [--steps 600]
    .venv/bin/python examples/run_experiment.py tasks
    .venv/bin/python examples/run_experiment.py faults
    .venv/bin/python examples/run_experiment.py gains
    .venv/bin/python examples/run_experiment.py all

Results (figures, Markdown and JSON tables, one folder per run) go to out/experiments/.
"""

import argparse
import time
from pathlib import Path

from drake_rodservo import experiments
from drake_rodservo.scenario import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("name", choices=["features", "circle", "tasks", "faults", "gains", "all"])
    parser.add_argument("--scenario", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=Path("out/experiments"))
    parser.add_argument("--frames", type=int, default=2000, help="centerlines for 'features'")
    parser.add_argument("--steps", type=int, default=600, help="circle steps for 'circle'")
    args = parser.parse_args()
    s = load_scenario(args.scenario)
    runs = {
        "features": lambda: experiments.feature_comparison(s, args.out / "features", args.frames),
        "circle": lambda: experiments.jacobian_circle(s, args.out / "circle", args.steps),
        "tasks": lambda: experiments.servo_tasks(s, args.out / "tasks"),
        "faults": lambda: experiments.fault_cases(s, args.out / "faults"),
        "gains": lambda: experiments.gain_comparison(s, args.out / "gains"),
    }
    for name in runs if args.name == "all" else [args.name]:
        t0 = time.perf_counter()
        print(runs[name]())
        print(f"({name}: {time.perf_counter() - t0:.0f} s)\n", flush=True)


if __name__ == "__main__":
    main()
