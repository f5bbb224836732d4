"""Signals to a sweep: it ends promptly, once or twice asked, and leaves no process behind."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

SMALL = "camera: {width: 320, height: 240}\nperception: {opening_kernel: 1}\n"


def _session(sid: int) -> list[int]:
    """The live processes of a session."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
                if os.getsid(int(entry.name)) == sid and state != "Z":
                    pids.append(int(entry.name))
            except (OSError, ProcessLookupError, IndexError):
                pass
    return pids


@pytest.fixture
def sessions():
    """Sessions the test started; whatever is left of them is killed at its end."""
    started = []
    yield started
    for sid in started:
        for pid in _session(sid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _start_benchmark(tmp_path, sessions, computing: float = 2.0):
    tmp_path.mkdir(parents=True, exist_ok=True)
    scenario = tmp_path / "s.yaml"
    scenario.write_text(SMALL)
    proc = subprocess.Popen(
        [sys.executable, "-m", "drake_rodservo.app.cli", "benchmark", "--scenario",
         str(scenario), "--class", "small", "--tasks", "2", "--workers", "2", "--out",
         str(tmp_path / "out")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    sessions.append(proc.pid)
    deadline = time.time() + 60
    while len(_session(proc.pid)) < 3 and time.time() < deadline:  # parent and 2 workers
        time.sleep(0.2)
    time.sleep(computing)  # the workers are computing (0: still starting)
    return proc


def test_ctrl_c_while_the_workers_start_gives_no_traceback(tmp_path, sessions):
    """A Ctrl-C as soon as the workers exist, before they import anything: 2 of 4 such
    runs printed a worker's KeyboardInterrupt traceback (io.signals.spawning fixed it)."""
    for trial in range(3):
        proc = _start_benchmark(tmp_path / str(trial), sessions, computing=0.0)
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 130 and "Traceback" not in stderr, stderr[-2000:]


def _gone(sid: int, seconds: float = 10.0) -> bool:
    deadline = time.time() + seconds
    while _session(sid) and time.time() < deadline:
        time.sleep(0.2)
    return not _session(sid)


@pytest.mark.parametrize("times", [1, 2])
def test_ctrl_c_ends_a_benchmark_at_once_without_a_traceback(tmp_path, times, sessions):
    proc = _start_benchmark(tmp_path, sessions)
    t0 = time.time()
    for _ in range(times):
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the whole group
        time.sleep(1.0)
    _, stderr = proc.communicate(timeout=30)
    assert time.time() - t0 < 10
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert _gone(proc.pid, seconds=3)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL])
def test_killing_the_parent_ends_its_workers(tmp_path, signum, sessions):
    proc = _start_benchmark(tmp_path, sessions)
    workers = [pid for pid in _session(proc.pid) if pid != proc.pid]
    assert len(workers) >= 2
    os.kill(proc.pid, signum)  # the parent alone
    proc.communicate(timeout=30)
    assert _gone(proc.pid, seconds=3), f"left behind: {_session(proc.pid)}"


def test_ctrl_c_ends_a_dask_sweep_leaving_no_process_and_a_resumable_cache(tmp_path, sessions):
    """--dask local: Ctrl-C (SIGINT to the whole group) after some tasks finished: exit
    130 within seconds, no traceback, no process left, and the finished results cached so
    that the same call resumes from them."""
    script = tmp_path / "sweep.py"
    script.write_text(
        "import sys, time\n"
        "from drake_rodservo.app.executor import map_tasks\n"
        "from drake_rodservo.io import signals\n"
        "def slow(task):\n"
        "    time.sleep(task['s'])\n"
        "    return {'i': task['i']}\n"
        "if __name__ == '__main__':\n"
        "    tasks = [{'i': i, 's': 1 if i < 2 else 60} for i in range(4)]\n"
        "    try:\n"
        "        with signals.handled_signals('sweep'):\n"
        "            map_tasks(slow, tasks, workers=2, dask='local', cache=__import__("
        "'pathlib').Path(sys.argv[1]))\n"
        "    except KeyboardInterrupt as e:\n"
        "        print('interrupted', file=sys.stderr)\n"
        "        sys.exit(signals.exit_code(e))\n"
    )
    cache = tmp_path / "cache"
    proc = subprocess.Popen(
        [sys.executable, str(script), str(cache)], stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    sessions.append(proc.pid)
    deadline = time.time() + 90
    while len(list(cache.glob("*.json"))) < 2 and time.time() < deadline:
        time.sleep(0.3)  # the two short tasks finish; the long ones run
    assert len(list(cache.glob("*.json"))) == 2
    os.killpg(proc.pid, signal.SIGINT)
    t0 = time.time()
    _, stderr = proc.communicate(timeout=60)
    assert time.time() - t0 < 15
    assert proc.returncode == 130, stderr[-2000:]
    assert "Traceback" not in stderr and "interrupted" in stderr
    assert _gone(proc.pid, seconds=5), f"left behind: {_session(proc.pid)}"
    assert len(list(cache.glob("*.json"))) == 2  # what finished is kept for the resume
