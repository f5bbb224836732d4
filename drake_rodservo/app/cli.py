"""The ``rodservo`` command line: demo, run, shape, extract, benchmark, noise, experiment.

Exit codes: 0 a finished command (a run, whatever its end reason); 2 bad input (a scenario
error, an unreachable or missed grip pose, an image without a rod, an output path that
cannot or must not be written, a failed simulation); 130 interrupted by Ctrl-C (a run
keeps what it computed). Every error is one line that names the culprit.
"""

from __future__ import annotations

import argparse
import sys

from drake_rodservo.app.commands import perception, servo, sweeps
from drake_rodservo.app.commands.common import EXIT_BAD_INPUT
from drake_rodservo.config.scenario import ScenarioError
from drake_rodservo.io.outputs import OutputError, finish_run_folders


class _Defaults(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's default in --help, but where there is none to tell (None, a flag off)
    or its help already names it."""

    def _get_help_string(self, action):
        text = action.help or ""
        nothing = action.default is None or action.default is False  # (0 is a default)
        if nothing or action.default == argparse.SUPPRESS or "default" in text:
            return text
        return super()._get_help_string(action)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rodservo",
        description="Vision-based adaptive shape servoing of an elastic rod, simulated in Drake.",
        epilog="Exit codes: 0 done, 2 bad input, 130, 143, 129 interrupted (SIGINT, TERM, HUP).",
    )
    sub = p.add_subparsers(dest="command", required=True)
    for commands in (servo, perception, sweeps):
        commands.register(sub)
    for command in sub.choices.values():
        command.formatter_class = _Defaults
    return p


def _bad_input_errors() -> tuple[type[Exception], ...]:
    from drake_rodservo.app.executor import ExecutorError
    from drake_rodservo.core.atlas import AtlasError
    from drake_rodservo.core.features import FeatureError
    from drake_rodservo.core.perception import PerceptionError
    from drake_rodservo.core.rig import RigError
    from drake_rodservo.run.atlas import UnreachableTargetError
    from drake_rodservo.run.replay import ReplayError
    from drake_rodservo.run.target import GripNotReachedError
    from drake_rodservo.sim.motion import SimulationError, UnreachableGripError

    return (ScenarioError, OutputError, PerceptionError, FeatureError, UnreachableGripError,
            GripNotReachedError, SimulationError, ExecutorError, AtlasError,
            UnreachableTargetError, RigError, ReplayError)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    from drake_rodservo.io import signals

    args = build_parser().parse_args(argv)
    prefix = f"rodservo {args.command}"
    interrupted = False
    try:
        with signals.handled_signals(prefix):
            return args.func(args)
    except KeyboardInterrupt as e:
        interrupted = True
        print(f"{prefix}: interrupted ({signals.describe(e)})", file=sys.stderr)
        return signals.exit_code(e)
    except _bad_input_errors() as e:
        kind = {"ScenarioError": "bad scenario: ", "UnreachableGripError": "unreachable: "}
        print(f"{prefix}: {kind.get(type(e).__name__, '')}{e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:  # each results folder's manifest: the files its run wrote, whether it ended
        finish_run_folders(interrupted)


if __name__ == "__main__":
    sys.exit(main())
