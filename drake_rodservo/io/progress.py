"""Progress of a long command: a tqdm bar on a terminal; off one (a log file, CI, nohup),
a plain line on stderr at a steady rate (at most every `every` seconds, and at the end)."""

from __future__ import annotations

import sys
import time

PLAIN_EVERY_S = 5.0


class Progress:
    """``update(n, note)`` after each unit of work; ``close()`` at the end (or use it as a
    context manager). `total` None: a count without a bar's end."""

    def __init__(self, total: int | None, desc: str, unit: str, initial: int = 0,
                 every: float = PLAIN_EVERY_S, stream=None, clock=time.perf_counter):  # fmt: skip
        from tqdm import tqdm

        self.stream = sys.stderr if stream is None else stream
        self.total, self.desc, self.unit, self.every = total, desc, unit, every
        self.clock, self.done = clock, initial
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.bar = tqdm(total=total, initial=initial, desc=desc, unit=unit,
                        disable=not self.tty, file=self.stream)  # fmt: skip
        self.start = self.last = clock()
        self._printed, self._closed = None, False

    def update(self, n: int = 1, note: str = "") -> None:
        self.done += n
        self.bar.update(n)
        if note:
            self.bar.set_postfix_str(note, refresh=False)
        now = self.clock()
        if not self.tty and (now - self.last >= self.every or self.done == self.total):
            self.last = now
            self._line(note)

    def _line(self, note: str) -> None:
        of = f"/{self.total}" if self.total is not None else ""
        extra = f", {note}" if note else ""
        print(f"{self.desc}: {self.done}{of} {self.unit}s, {self.clock() - self.start:.0f} s"
              f"{extra}", file=self.stream, flush=True)  # fmt: skip
        self._printed = self.done

    def close(self, summary: bool = True) -> None:
        """End the bar; off a terminal, the last count (`summary`: not when the work failed,
        whose error line says what happened). Once: a second call does nothing."""
        if self._closed:
            return
        self._closed = True
        if summary and not self.tty and self._printed != self.done and self.done:
            self._line("")
        self.bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, kind, *exc) -> None:
        self.close(summary=kind is None)
