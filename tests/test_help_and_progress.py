"""What a newcomer sees: defaults in every --help, progress off a terminal."""

import re
import subprocess
import sys
import time

import pytest

from drake_rodservo.app.cli import build_parser


@pytest.mark.parametrize(
    ("command", "shown"),
    [
        (
            "explore",
            [
                "(default: 0.03)",
                "(default: [-30.0, -15.0, 0.0, 15.0, 30.0])",
                "(default: out/atlas.npz)",
            ],
        ),
        ("benchmark", ["(default: 30)", "(default: 0)", "(default: ['small', 'large', 'yaw'])"]),
        ("run", ["(default: out/run)"]),
    ],
)
def test_help_shows_the_defaults(command, shown, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for default in shown:
        assert default in text


LINE = r"explore: \d+/\d+ stops, \d+ s"  # io.progress's plain line


@pytest.mark.slow
def test_explore_writes_progress_to_a_log_file_within_15_s(tmp_path):
    log = tmp_path / "explore.log"
    with open(log, "w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "drake_rodservo.app.cli", "explore", "--out",
             str(tmp_path / "atlas.npz")], stdout=subprocess.DEVNULL, stderr=err,
        )  # fmt: skip
        try:
            deadline = time.time() + 15
            while time.time() < deadline and not re.search(
                r"explore: \d+/\d+ stops, \d+ s", log.read_text()
            ):
                time.sleep(0.5)
        finally:
            proc.kill()
            proc.wait()
    assert re.search(LINE, log.read_text())


def test_progress_off_a_terminal_is_a_line_at_a_steady_rate_and_one_at_the_end():
    import io

    from drake_rodservo.io.progress import Progress

    now = [0.0]
    out = io.StringIO()  # not a terminal
    bar = Progress(100, "benchmark", "run", every=5.0, stream=out, clock=lambda: now[0])
    for _ in range(99):
        now[0] += 0.5  # a run every half second: a line every 10 runs, not every run
        bar.update(1)
    bar.close()  # the last one: said at the end
    lines = out.getvalue().splitlines()
    assert lines[0] == "benchmark: 10/100 runs, 5 s" and len(lines) == 10
    assert lines[-1] == "benchmark: 99/100 runs, 50 s"
