"""Run one experiment of Section IV (or all) and print its table.

    .venv/bin/python examples/run_experiment.py features  [--frames 2000]
    .venv/bin/python examples/run_experiment.py circle    [--steps 600]
    .venv/bin/python examples/run_experiment.py tasks
    .venv/bin/python examples/run_experiment.py faults
    .venv/bin/python examples/run_experiment.py gains
    .venv/bin/python examples/run_experiment.py all

Results (figures, Markdown and JSON tables, one folder per run) go to out/experiments/.
"""

import sys

from drake_rodservo.app.cli import main

if __name__ == "__main__":
    sys.exit(main(["experiment", *sys.argv[1:]]))
