"""Hostile probes of the newer surfaces, run as a user would run the commands.

    python tests/hostile/probe.py [--out probes.md]

Each probe runs ``rodservo`` in a subprocess (60 s timeout) on a hostile input made here
with other values than the unit tests use (tests/test_hostile_surfaces.py), and is judged:

- clean: exit 2 and one line on stderr that names the culprit (the file, flag or key), the
  inputs unchanged; or, where the input is legitimate, exit 0 and the expected result;
- ugly: exit 2 but the message does not name the culprit;
- traceback, hang (the timeout), loss (an input or an unrelated file changed), wrong
  (exit 0 where a refusal was due).

Prints a table of the probes and a count per verdict; exits 1 unless every probe is clean.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # tests/: the synthetic rod and the fake atlas
from synthetic import draw_rod  # noqa: E402
from test_atlas import _atlas  # noqa: E402

TIMEOUT_S = 60.0


def rodservo(*argv: str) -> tuple[int | None, str, float]:
    """(exit code or None on a hang, stderr, seconds) of one command."""
    t0 = time.perf_counter()
    try:
        done = subprocess.run([sys.executable, "-m", "drake_rodservo.app.cli", *argv],
                              capture_output=True, text=True, timeout=TIMEOUT_S,
                              stdin=subprocess.DEVNULL)  # fmt: skip
    except subprocess.TimeoutExpired:
        return None, "", time.perf_counter() - t0
    return done.returncode, done.stderr, time.perf_counter() - t0


def judge(code, err, names: str, kept: list[tuple[Path, bytes]], want_ok=False) -> str:
    if code is None:
        return "hang"
    if "Traceback" in err:
        return "traceback"
    if any(not p.exists() or p.read_bytes() != b for p, b in kept):
        return "loss"
    if want_ok:
        return "clean" if code == 0 else "wrong"
    if code == 0:
        return "wrong"
    lines = [x for x in err.strip().splitlines() if x.strip()]
    return "clean" if code == 2 and len(lines) == 1 and names in err else "ugly"


def atlas_file(folder: Path, name: str, rng, **change) -> Path:
    atlas, _ = _atlas(spacing=0.025)
    atlas.header["hashes"] = {"rod": "x"}
    good = folder / "good.npz"
    atlas.save(good)
    with np.load(good) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    header = json.loads(str(arrays["header"]))
    for k, v in change.pop("header_changes", {}).items():
        if v is None:
            header.pop(k, None)
        else:
            header[k] = v
    arrays["header"] = change.pop("header", json.dumps(header))
    arrays.update(change)
    path = folder / name
    np.savez(path, **arrays)
    return path


def probes(folder: Path, rng) -> list[tuple[str, str]]:
    rows = []

    def probe(label, argv, names, kept=(), want_ok=False):
        kept = [(p, p.read_bytes()) for p in kept]
        code, err, seconds = rodservo(*argv)
        verdict = judge(code, err, names, kept, want_ok)
        first = (err.strip().splitlines() or [""])[-1][:110]
        rows.append((label, verdict, f"{code}", f"{seconds:.1f}", first))

    a, _ = _atlas(spacing=0.025)
    k = len(a.poses)
    atlases = {
        "pose width 4": dict(poses=np.c_[a.poses, np.zeros(k)]),
        "no yaw_spacing": dict(header_changes={"yaw_spacing": None}),
        "header a string": dict(header=json.dumps("atlas")),
        "header null": dict(header="null"),
        "spacing true": dict(header_changes={"spacing": True}),
        "hashes a list": dict(header_changes={"hashes": ["a"]}),
        "format 2": dict(header_changes={"format": "drake_rodservo atlas 2"}),
        "segments longer": dict(segments=np.r_[a.segments, [0, 0]]),
        "segments negative": dict(segments=a.segments - 5),
        "curves 3 rows": dict(curves=a.curves[:3]),
        "curves NaN": dict(curves=np.full_like(a.curves, np.nan)),
        "features 3-D": dict(features=a.features[:, :, None]),
        "motion_units 4": dict(motion_units=np.ones(4)),
        "poses NaN": dict(poses=np.where(rng.random(a.poses.shape) < 0.1, np.nan, a.poses)),
    }
    for label, change in atlases.items():
        path = atlas_file(folder, f"bad_{len(rows)}.npz", rng, **change)
        out = str(folder / f"run_{len(rows)}")
        probe(f"run --atlas: {label}", ["run", "--atlas", str(path), "--out", out], str(path),
              [path])  # fmt: skip
    bench = atlas_file(folder, "bench.npz", rng, segments=a.segments[:-1])
    probe("benchmark --atlas: segments short", ["benchmark", "--atlas", str(bench), "--tasks",
          "1", "--class", "small", "--out", str(folder / "bm")], str(bench), [bench])  # fmt: skip

    yaml_cases = (("controller", "{max_steps: 2:05}", "controller.max_steps"),
                  ("controller", "{stop_on_clip: Yes}", "controller.stop_on_clip"),
                  ("camera", "{render_robot: ON}", "camera.render_robot"),
                  ("controller", "{hold_steps: 1_0}", "controller.hold_steps"),
                  ("estimator", "{window: {size: 1:00:00}}", "estimator.window.size"))  # fmt: skip
    for key, value, names in yaml_cases:
        yaml_path = folder / f"s_{len(rows)}.yaml"
        yaml_path.write_text(f"{key}: {value}\n")
        out = str(folder / f"y_{len(rows)}")
        probe(f"YAML 1.1: {key}: {value}", ["run", str(yaml_path), "--out", out], names,
              [yaml_path])  # fmt: skip

    rgb = draw_rod(thickness=4)[0]
    image = folder / "frame.png"
    cv2.imwrite(str(image), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    for suffix in (".avi", ".mkv"):
        fifo = folder / f"pipe{suffix}"
        os.mkfifo(fifo)
        probe(f"a FIFO as a video ({suffix})", ["extract", str(fifo), "--out",
                                                str(folder / "p.jsonl")], str(fifo))  # fmt: skip
    mine = folder / "mine.json"
    mine.write_text(json.dumps({"notes": [1, 2, 3]}))
    probe("extract --out onto an unrelated JSON", ["extract", str(image), "--out", str(mine)],
          str(mine), [mine, image])  # fmt: skip
    pic = folder / "holiday.png"
    cv2.imwrite(str(pic), np.zeros((20, 30, 3), np.uint8))
    probe("extract --overlay onto an unrelated PNG", ["extract", str(image), "--out",
          str(folder / "ok.json"), "--overlay", str(pic)], str(pic), [pic, image])  # fmt: skip
    rodservo("extract", str(image), "--out", str(folder / "ok.json"))  # its earlier output
    probe("extract --out its own earlier output", ["extract", str(image), "--out",
          str(folder / "ok.json")], "", [image], want_ok=True)  # fmt: skip
    frames = folder / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "a.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    for label, source in (("an image", image), ("a video", frames)):
        probe(f"extract {label} --prior missing", ["extract", str(source), "--prior",
              str(folder / "gone.json"), "--out", str(folder / "x.jsonl")], "--prior")  # fmt: skip
    cv2.imwrite(str(frames / "b.png"), cv2.cvtColor(rgb[:200, :300], cv2.COLOR_RGB2BGR))
    overlay = folder / "old.avi"
    overlay.write_bytes(b"an overlay of yesterday")
    probe("extract a failing video over an overlay (--force)", ["extract", str(frames), "--out",
          str(folder / "v.jsonl"), "--overlay", str(overlay), "--force"], str(frames),
          [overlay])  # fmt: skip
    wall = folder / "wall"
    wall.write_text("x")
    probe("explore --out under a file", ["explore", "--out", str(wall / "a.npz")], str(wall))
    rows += issue_48_probes(folder, rng)
    return rows


def issue_48_probes(folder: Path, rng) -> list[tuple[str, str, str, str, str]]:
    """Issue 48's kinds (replay, reused folders, rod profiles, the rig's checks, target
    images, standalone outputs), with other values than tests/test_replay_hostile.py."""
    rows = []

    def probe(label, argv, names, kept=(), want_ok=False, check=None):
        kept = [(p, p.read_bytes()) for p in kept]
        code, err, seconds = rodservo(*argv)
        verdict = judge(code, err, names, kept, want_ok)
        if verdict == "clean" and check is not None and not check():
            verdict = "wrong"
        first = (err.strip().splitlines() or [""])[-1][:110]
        rows.append((label, verdict, f"{code}", f"{seconds:.1f}", first))

    scenario = folder / "short.yaml"
    scenario.write_text(
        "camera: {render_robot: false}\nbabbling: {steps: 4}\n"
        "task: {target: [0.5, 0.05, 90.0]}\n"
        "controller: {max_steps: 12, hold_steps: 2, settle_steps: 2}\n"
    )
    run = folder / "rec"
    code, err, _ = rodservo("run", str(scenario), "--save-frames", "--out", str(run))
    if code != 0:
        return [("a recorded run for the replay probes", "traceback" if "Traceback" in err
                 else "wrong", f"{code}", "-", err.strip()[-110:])]  # fmt: skip
    own = [run / n for n in ("scenario.yaml", "history.npz", "metrics.json")]
    for name in ("history.npz", "metrics.json"):
        probe(f"replay --out its run's {name}", ["replay", str(run), "--out", str(run / name),
              "--force"], name, own)  # fmt: skip
    probe("replay --out a folder", ["replay", str(run), "--out", str(folder)], str(folder), own)
    for setting in ("camera.height=240", "twin.enabled=true", "estimator.kind=oracle",
                    "rod.length=0.4"):  # fmt: skip
        probe(f"replay --set {setting}", ["replay", str(run), "--set", setting],
              setting.split("=")[0], own)  # fmt: skip
    cut = folder / "cut"
    shutil.copytree(run, cut)
    frames = sorted((cut / "frames").iterdir())
    for extra in frames[len(frames) // 3 :]:
        extra.unlink()
    probe("replay a recording cut to a third", ["replay", str(cut)], "", want_ok=True)
    damaged = folder / "damaged"
    shutil.copytree(run, damaged)
    data = (damaged / "history.npz").read_bytes()
    (damaged / "history.npz").write_bytes(data[: len(data) // 3])
    probe("replay a history cut to a third", ["replay", str(damaged)], "history.npz")
    (damaged / "history.npz").write_bytes(rng.bytes(4096))
    probe("replay a history of random bytes", ["replay", str(damaged)], "history.npz")
    # a reused folder: a run with frames, then one without, into the same --out
    reused = folder / "reused"
    rodservo("run", str(scenario), "--save-frames", "--out", str(reused))
    probe("a run without frames into a folder with an earlier run's frames",
          ["run", str(scenario), "--out", str(reused)], "", want_ok=True,
          check=lambda: not (reused / "frames").exists())  # fmt: skip
    # rod profiles
    for label, text, names in (
        ("three knots at one s", "rod: {stiffness_profile: [[0.0, 1.0], [0.3, 2.0], [0.3, 9.0], "
         "[0.3, 3.0], [1.0, 1.0]]}", "stiffness_profile"),
        ("a rest shape turning 200 degrees", "rod: {rest_curvature_profile: [[0.0, 12.0], "
         "[1.0, 12.0]]}", "rest_curvature_profile"),
    ):  # fmt: skip
        path = folder / f"rod_{len(rows)}.yaml"
        path.write_text(text + "\n")
        probe(f"rod profile: {label}", ["run", str(path), "--out", str(folder / f"r{len(rows)}")],
              names, [path])  # fmt: skip
    # the rig's checks before any device (nothing listens at 127.0.48.1, no camera file)
    for label, extra, names in (
        ("the oracle on the rig", "estimator: {kind: oracle}", "oracle"),
        ("a workspace without the start", "", "workspace"),
    ):  # fmt: skip
        box = ", workspace: [0.6, 0.7, 0.2, 0.3]" if "workspace" in label else ""
        path = folder / f"rig_{len(rows)}.yaml"
        path.write_text(f"hardware: {{robot_host: 127.0.48.1, camera: {folder / 'none.mkv'}{box}}}"
                        f"\ntask: {{target_image: {image_path(folder)}}}\n{extra}\n")  # fmt: skip
        probe(f"run --hardware: {label}", ["run", str(path), "--hardware", "--yes", "--out",
              str(folder / f"h{len(rows)}")], names, [path])  # fmt: skip
    huge = folder / "huge.png"
    cv2.imwrite(str(huge), np.zeros((12000, 12000), np.uint8))  # small on disk, big decoded
    path = folder / "huge.yaml"
    path.write_text(f"task: {{target_image: {huge}}}\n")
    probe("a 12000 x 12000 target photograph", ["run", str(path), "--out", str(folder / "hg")],
          "huge.png", [huge])  # fmt: skip
    # a run into a benchmark's folder: the benchmark's files go (named), none mixed in
    bench = folder / "bench"
    rodservo("benchmark", "--tasks", "1", "--class", "small", "--workers", "1", "--out",
             str(bench))  # fmt: skip
    probe("a run into a benchmark's folder", ["run", str(scenario), "--out", str(bench)], "",
          want_ok=True, check=lambda: not (bench / "summary.json").exists()
          and (bench / "metrics.json").exists())  # fmt: skip
    # the Makefile: an empty LOCK names what to give, and nothing is installed
    make = subprocess.run(["make", "-C", str(HERE.parents[1]), "lock", "LOCK="],
                          capture_output=True, text=True, timeout=TIMEOUT_S)  # fmt: skip
    said = (make.stderr.strip().splitlines() or [""])[-1][:110]
    rows.append(("make lock LOCK=", "clean" if make.returncode != 0 and "LOCK is empty" in
                 make.stderr else "wrong", f"{make.returncode}", "-", said))  # fmt: skip
    look = folder / "lookalike.json"
    look.write_text(json.dumps({"features": [0.0] * 4, "frame": 0, "notes": "mine"}))
    probe("extract --out onto a look-alike JSON (features, frame keys)",
          ["extract", str(image_path(folder)), "--out", str(look)], str(look), [look])  # fmt: skip
    return rows


def image_path(folder: Path) -> Path:
    """The synthetic rod's frame of probes() (frame.png)."""
    return folder / "frame.png"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=None, help="also write the table here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = probes(Path(tmp), np.random.default_rng(2026))
    lines = ["| probe | verdict | exit | s | last line of stderr |", "|---|---|---|---|---|"]
    lines += [f"| {' | '.join(r)} |" for r in rows]
    counts = {v: sum(1 for r in rows if r[1] == v) for v in dict.fromkeys(r[1] for r in rows)}
    lines += ["", f"{len(rows)} probes: " + ", ".join(f"{n} {v}" for v, n in counts.items())]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out is not None:
        args.out.write_text(text)
    return 0 if set(counts) == {"clean"} else 1


if __name__ == "__main__":
    sys.exit(main())
