"""Every command the docs show, from their own text (tests/doc_commands.py): the cheap ones
run as written and do what the docs say; every flag a synopsis names exists."""

import subprocess
import sys

import pytest
from doc_commands import concrete, documented, prepare, run

CHEAP = concrete(expensive=False)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    folder = tmp_path_factory.mktemp("docs")
    return folder, prepare(folder)


def _help(subcommand: str | None) -> str:
    args = [subcommand, "--help"] if subcommand else ["--help"]
    return subprocess.run([sys.executable, "-m", "drake_rodservo.app.cli", *args],
                          capture_output=True, text=True, check=True).stdout  # fmt: skip


def test_the_docs_show_commands_and_each_kind_is_found():
    commands = documented()
    assert len(commands) >= 30
    assert {c.text for c in CHEAP} >= {".venv/bin/rodservo run my.yaml --out out/mine",
                                       ".venv/bin/rodservo --help"}  # fmt: skip
    assert any(c.synopsis for c in commands) and any(c.expensive for c in commands)


def test_every_documented_subcommand_and_flag_exists():
    helps, missing = {}, []
    for c in documented():
        if not c.rodservo or c.error_example:
            continue
        sub = c.subcommand
        if sub not in helps:
            try:
                helps[sub] = _help(sub)
            except subprocess.CalledProcessError:
                missing.append(f"{c.where}: no subcommand {sub!r}")
                continue
        flags = {w.split("=")[0].strip("[]") for w in c.words if w.lstrip("[").startswith("--")}
        missing += [f"{c.where}: {sub} has no {flag}" for flag in sorted(flags)
                    if flag not in helps[sub]]  # fmt: skip
    assert not missing, "\n".join(missing)


@pytest.mark.slow
@pytest.mark.parametrize("command", CHEAP, ids=[c.where for c in CHEAP])
def test_a_cheap_documented_command_runs_as_written(work, command):
    folder, words = work
    code, seconds, tail = run(command, folder, words, timeout=180)
    assert code == 0, f"{command.where}: {command.text}\n{tail}"
    assert seconds < 120, f"{command.where}: documented as cheap, took {seconds:.0f} s"
    w = command.words
    if command.subcommand == "run" and "--out" in w:  # what the README says it writes
        out = folder / w[w.index("--out") + 1]
        assert (out / "metrics.json").is_file() and (out / "history.npz").is_file()
        if "--save-video" in w:
            assert (out / "camera.mkv").is_file()
    if command.subcommand == "colors":
        assert "rod_hsv_lower" in tail
    if command.subcommand == "extract":
        assert (folder / w[w.index("--out") + 1]).stat().st_size > 0
