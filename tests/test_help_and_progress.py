"""What a newcomer sees: defaults in every --help, progress off a terminal."""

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
            while time.time() < deadline and "stops of the lattice," not in log.read_text():
                time.sleep(0.5)
        finally:
            proc.kill()
            proc.wait()
    assert "stops of the lattice," in log.read_text()
