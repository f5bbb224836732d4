"""Perception and feature speed: extraction on a 640x480 frame, one fit, a batch of 10000.

Goals (issue 3): extraction <= 3 ms median; one fit (N = 50, n = 8) <= 30 us;
10000 centerlines fitted in batch <= 0.2 s. The frame is rendered by the default scene
(the arm in view). Issue 11: extraction <= 3 ms with the arm in view; also measured, a
partial view (an occluder over 20 % of the rod mid-span) placed along the prior and
completed (core.servo.observe with a prior).
Run: .venv/bin/python benchmarks/bench_perception.py
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

from drake_rodservo.config.build import feature_basis, perception_params
from drake_rodservo.config.scenario import Scenario
from drake_rodservo.core.features import fit, fit_batch
from drake_rodservo.core.perception import extract_centerline
from drake_rodservo.core.servo import observe


def per_call(fn, number: int, repeat: int = 15) -> float:
    """Median over `repeat` runs of the mean time of `number` calls (seconds)."""
    return float(np.median(timeit.repeat(fn, number=number, repeat=repeat)) / number)


def rendered_frame(occluded: bool = False) -> np.ndarray:
    """A frame of the default scene (with an occluder over 20 % of the rod mid-span),
    rendered in a child process so that the renderer's threads do not share the CPU with
    the timings."""
    code = (
        "import sys, numpy as np\n"
        "from drake_rodservo.app.experiments import occluder_over\n"
        "from drake_rodservo.sim.motion import SceneRun\n"
        "from drake_rodservo.config.build import validate\n"
        "from drake_rodservo.config.scenario import Scenario\n"
        "from drake_rodservo.sim.scene import build_scene\n"
        "s = Scenario()\n"
        f"s.occluders = [occluder_over(s, 0.2)] if {occluded} else []\n"
        "run = SceneRun.start(build_scene(validate(s)))\n"
        "np.save(sys.argv[1], np.array(run.output('color_image').data))\n"
    )
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "frame.npy"
        subprocess.run([sys.executable, "-c", code, str(path)], check=True)
        return np.load(path)


def main() -> None:
    from drake_rodservo.run.threads import single_threaded

    with single_threaded():  # as the servo loop runs
        _measure()


def _measure() -> None:
    frame = rendered_frame()
    scenario = Scenario()  # the servo's own pipeline and features
    params = perception_params(scenario.perception)
    c = extract_centerline(frame, params)
    t_extract = per_call(lambda: extract_centerline(frame, params), number=20)
    basis = feature_basis(scenario.features)
    t_fit = per_call(lambda: fit(c.points, c.rho, basis), number=2000)
    rng = np.random.default_rng(0)
    points = c.points[None] + rng.normal(0, 0.5, (10000, 50, 2))
    rho = np.repeat(c.rho[None], 10000, axis=0)
    cold = time.perf_counter()
    fit_batch(points, rho, basis)  # the first call pays numpy's one-time set-up
    cold = time.perf_counter() - cold
    t_batch = float(
        np.median(timeit.repeat(lambda: fit_batch(points, rho, basis), number=1, repeat=3))
    )
    print(f"perception, {frame.shape[1]}x{frame.shape[0]} frame from the default scene")
    print(f"  centerline extraction : {t_extract * 1e3:6.2f} ms median   (goal <= 3 ms)")
    print(f"  one fit N=50 n={basis.order} {basis.name:7s}: {t_fit * 1e6:6.1f} us (goal <= 30 us)")
    print(
        f"  10000 fits in batch   : {t_batch:6.3f} s            (goal <= 0.2 s; 1st {cold:.3f} s)"
    )
    hidden = rendered_frame(occluded=True)
    prior = observe(frame, params, basis).features
    obs = observe(hidden, params, basis, prior)
    assert obs.valid and obs.guided, obs.message
    t_partial = per_call(lambda: observe(hidden, params, basis, prior), number=20)
    t_full = per_call(lambda: observe(frame, params, basis, prior), number=20)
    print(f"  observe, arm in view  : {t_full * 1e3:6.2f} ms median   (extraction + fit)")
    print(
        f"  observe, 20 % hidden  : {t_partial * 1e3:6.2f} ms median   "
        f"({100 * obs.visible_fraction:.0f} % visible, placed along the prior, completed)"
    )


if __name__ == "__main__":
    main()
