"""SIGINT, SIGTERM and SIGHUP handled alike by every command.

The first of them raises ``Interrupted`` (a KeyboardInterrupt, so every place that keeps
what was finished on Ctrl-C does so for all three) and the command exits with 128 + the
signal's number (130, 143, 129); a second one ends the process at once, with one line and
no traceback. Worker processes of a sweep ignore the terminal's signals (their parent
decides) and die with their parent, whatever kills it (``worker_init``).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from contextlib import contextmanager

HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_DEFERRED = {"depth": 0, "pending": None}  # within deferred(): the signal waits for check()


class Interrupted(KeyboardInterrupt):
    """A command was asked to stop by a signal."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def describe(error: BaseException) -> str:
    """'SIGTERM', or 'Ctrl-C' for SIGINT and a plain KeyboardInterrupt."""
    if isinstance(error, Interrupted) and error.signum != signal.SIGINT:
        return error.name
    return "Ctrl-C"


def exit_code(error: BaseException) -> int:
    return error.exit_code if isinstance(error, Interrupted) else 128 + signal.SIGINT


@contextmanager
def handled_signals(prefix: str = "rodservo"):
    """Within: the first handled signal raises Interrupted, a second exits at once."""

    def second(signum, frame):
        os.write(2, f"{prefix}: {signal.Signals(signum).name} again: stopped at once\n".encode())
        os._exit(128 + signum)

    def first(signum, frame):
        for s in HANDLED:
            signal.signal(s, second)
        if _DEFERRED["depth"]:
            _DEFERRED["pending"] = signum
            return
        raise Interrupted(signum)

    try:  # a signal ignored at start (a background job's SIGINT) stays ignored
        previous = {s: signal.signal(s, first) for s in HANDLED
                    if signal.getsignal(s) is not signal.SIG_IGN}  # fmt: skip
    except ValueError:  # not the main thread: leave the signals alone
        yield
        return
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextmanager
def deferred():
    """Within: a first signal is only noted, and raised as Interrupted by ``check()`` (or
    at the block's end). A loop over Drake calls checks between its steps: raised inside
    a pybind11 call (its argument conversion runs Python), the interrupt came out as a
    TypeError ("incompatible function arguments") and the run lost its results."""
    _DEFERRED["depth"] += 1
    try:
        yield check
    finally:
        _DEFERRED["depth"] -= 1
    check()


def check() -> None:
    """Raise Interrupted for a signal noted within ``deferred()``."""
    signum, _DEFERRED["pending"] = _DEFERRED["pending"], None
    if signum is not None:
        raise Interrupted(signum)


@contextmanager
def spawning():
    """Start worker processes inside this block: SIGINT and SIGHUP are blocked in the
    calling thread meanwhile, and a child inherits that mask through fork and exec, so a
    Ctrl-C that reaches the process group while a worker is still starting (before
    worker_init ignores it) no longer raises KeyboardInterrupt in its bootstrap (a
    traceback on stderr, measured under load). The parent gets a signal that arrived
    meanwhile when the block ends: none is lost."""
    which = {signal.SIGINT, signal.SIGHUP}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, which)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def worker_init() -> None:
    """For a worker process of a pool: leave SIGINT and SIGHUP to the parent (a terminal
    sends them to the whole process group) and die when the parent dies (Linux)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() == 1:  # the parent died before prctl took effect
            os._exit(1)
