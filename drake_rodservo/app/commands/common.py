"""What every command shares: argparse types, the output flags, saving an image."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from drake_rodservo.config.build import CHOICES
from drake_rodservo.io.outputs import OutputError, write_image

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
ESTIMATOR_KINDS = CHOICES["estimator.kind"]


def save_image(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_image(path, rgb)


def number(kind: str, low: float | None = None, high: float | None = None):
    """An argparse type: a finite float that is positive, non-negative or any, within
    [low, high] where given."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text[:80]!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text[:80]}")
        if kind == "positive" and value <= 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text[:80]}")
        if kind == "nonnegative" and value < 0:
            raise argparse.ArgumentTypeError(f"must be >= 0, got {text[:80]}")
        if (low is not None and value < low) or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"must lie in [{low:g}, {high:g}], got {text[:80]}")
        return value

    return parse


def whole(low: int = 1, high: int | None = None):
    """An argparse type: a whole number in [low, high]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a whole number: {text[:80]!r}") from None
        if value < low or (high is not None and value > high):
            bound = f"in [{low}, {high}]" if high is not None else f">= {low}"
            raise argparse.ArgumentTypeError(f"must be a whole number {bound}, got {text[:80]}")
        return value

    return parse


positive_int = whole(1)


def unique(values: list, flag: str) -> list:
    """values, refused if one repeats (each would be counted twice)."""
    repeated = sorted({v for v in values if values.count(v) > 1})
    if repeated:
        raise OutputError(f"{flag}: {', '.join(map(str, repeated))} given more than once")
    return values


def add_out(parser, default: str, help_text: str = "results folder (new, or one rodservo wrote)"):
    parser.add_argument("--out", type=Path, default=Path(default), help=help_text)
    parser.add_argument("--force", action="store_true",
                        help="write into --out even if it holds other files")  # fmt: skip


def atlas_path(args, s) -> Path | None:
    """--atlas, else the scenario's task.atlas, else none."""
    if args.atlas is not None:
        return args.atlas
    return Path(s.task.atlas) if s.task.atlas else None
