"""The commands the docs show, taken from their own text (issue 35: the docs as tests).

``documented()`` reads every fenced block of README.md and docs/*.md and keeps the lines
that are commands (``rodservo ...``, ``.venv/bin/rodservo ...``, ``python examples/...``,
``make ...``), without their trailing comments. A command is a **synopsis** when it holds
placeholders (``[...]``, ``|``, ``...``, an upper-case word such as IMAGE), else
**concrete**. Concrete commands run as written in a work folder where the docs' own inputs
exist (``prepare``): ``my.yaml`` is the README's ``# my.yaml`` block, ``frame.png`` a
rendered camera frame, ``U V`` a pixel on its rod, ``video.mp4`` a short video of it.

A concrete command is **expensive** (over a minute here) when it runs a sweep, an
exploration, an atlas or the rig (EXPENSIVE, EXPENSIVE_FLAGS) or is a ``make`` target:
those run under ``make docs-check`` (``python tests/doc_commands.py``), the rest in the
test suite (tests/test_docs_commands.py).
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PREFIXES = (".venv/bin/rodservo ", "rodservo ", ".venv/bin/python examples/",
            "python examples/", "make ")  # fmt: skip
EXPENSIVE = ("benchmark", "reproduce", "explore", "experiment")  # rodservo subcommands
EXPENSIVE_FLAGS = ("--atlas", "--hardware")
PLACEHOLDER = re.compile(r"\[|\||\.\.\.|\b[A-Z][A-Z_]{2,}\b|\bN\b|\bX Y\b|\bDEG\b")
RIG_FILES = ("rig.yaml", "RIG.yaml", "my_rig.yaml")  # a UR arm's: run by hand, on a rig


@dataclass(frozen=True)
class DocCommand:
    file: Path
    line: int
    text: str  # the command, its comment removed

    @property
    def where(self) -> str:
        return f"{self.file.relative_to(ROOT)}:{self.line}"

    @property
    def words(self) -> list[str]:
        return shlex.split(self.text)

    @property
    def rodservo(self) -> bool:
        return self.words[0].endswith("rodservo")

    @property
    def subcommand(self) -> str | None:
        w = self.words
        return w[1] if self.rodservo and len(w) > 1 and not w[1].startswith("-") else None

    @property
    def synopsis(self) -> bool:
        return bool(PLACEHOLDER.search(self.text.replace("U V", "")))

    @property
    def error_example(self) -> bool:
        """A line that shows an error message (``rodservo run: bad scenario: ...``)."""
        return self.rodservo and len(self.words) > 1 and self.words[1].endswith(":")

    @property
    def expensive(self) -> bool:
        w = self.words
        return (w[0] == "make" or self.subcommand in EXPENSIVE
                or any(f in w for f in EXPENSIVE_FLAGS)
                or any(r in w for r in RIG_FILES))  # fmt: skip


def documented() -> list[DocCommand]:
    """Every command line of the docs' fenced blocks, in document order."""
    found = []
    for path in DOCS:
        inside = False
        for number, raw in enumerate(path.read_text().splitlines(), start=1):
            if raw.lstrip().startswith("```"):
                inside = not inside
                continue
            line = raw.strip()
            if inside and line.startswith(PREFIXES):
                text = re.split(r"\s+#\s", line, maxsplit=1)[0].strip()
                found.append(DocCommand(path, number, text))
    return found


def concrete(expensive: bool) -> list[DocCommand]:
    return [c for c in documented()
            if not c.synopsis and not c.error_example and c.expensive == expensive]  # fmt: skip


def readme_scenario() -> str:
    """The README's ``# my.yaml`` block."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"```yaml\n# my.yaml\n(.*?)```", text, re.S)
    if block is None:
        raise AssertionError("README.md: no ```yaml block that starts with '# my.yaml'")
    return block.group(1)


def prepare(work: Path) -> dict[str, str]:
    """The docs' inputs in `work`; the words that stand for them (U V: a pixel on the rod)."""
    import numpy as np

    from drake_rodservo.app.video import VideoSink
    from drake_rodservo.config.build import load_scenario, perception_params
    from drake_rodservo.core.perception import held_end_seed, rgb_frame
    from drake_rodservo.io.outputs import write_image
    from drake_rodservo.sim.motion import SceneRun
    from drake_rodservo.sim.scene import build_scene

    (work / "my.yaml").write_text(readme_scenario())
    s = load_scenario()
    rgb = np.asarray(rgb_frame(SceneRun.start(build_scene(s)).output("color_image")))[..., :3]
    write_image(work / "frame.png", rgb)
    video = VideoSink(work / "video.mp4", 30.0)
    for k in range(10):
        video(k, rgb)
    video.close()
    u, v = held_end_seed(rgb, perception_params(s.perception))
    return {"U": str(int(round(u))), "V": str(int(round(v)))}


def argv(command: DocCommand, words: dict[str, str]) -> list[str]:
    """The command as a process runs it: rodservo and python from this interpreter's
    environment, examples/ from the repository, U and V the prepared pixel."""
    out = []
    for w in command.words:
        w = words.get(w, w)
        if w in (".venv/bin/rodservo", "rodservo"):
            out += [sys.executable, "-m", "drake_rodservo.app.cli"]
        elif w in (".venv/bin/python", "python"):
            out.append(sys.executable)
        elif w.startswith("examples/"):
            out.append(str(ROOT / w))
        else:
            out.append(w)
    return out


def run(command: DocCommand, work: Path, words: dict[str, str], timeout: float):
    """(exit code, seconds, the output's tail)."""
    t0 = time.perf_counter()
    env = {**os.environ, "MPLBACKEND": "Agg"}
    if command.words[0] == "make":
        proc = subprocess.run(command.words, cwd=ROOT, capture_output=True, text=True,
                              timeout=timeout, env=env)  # fmt: skip
    else:
        proc = subprocess.run(argv(command, words), cwd=work, capture_output=True, text=True,
                              timeout=timeout, env=env)  # fmt: skip
    tail = (proc.stdout + proc.stderr)[-1500:]
    return proc.returncode, time.perf_counter() - t0, tail


def main() -> int:
    """``make docs-check``: every expensive documented command, in document order, in a
    fresh folder (the rig's are listed, not run: they need a UR arm)."""
    import tempfile

    work = Path(tempfile.mkdtemp(prefix="docs-check-"))
    words = prepare(work)
    failed = 0
    for c in concrete(expensive=True):
        if any(r in c.words for r in RIG_FILES) or c.words[0] == "make":
            print(f"SKIP {c.where}: {c.text} (a rig's, or the set-up itself)", flush=True)
            continue
        code, seconds, tail = run(c, work, words, timeout=3600)
        print(f"{'ok  ' if code == 0 else 'FAIL'} {c.where}: {c.text} ({seconds:.0f} s)",
              flush=True)  # fmt: skip
        if code != 0:
            failed += 1
            print(tail)
    print(f"{failed} failed; work folder {work}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
