"""The reproduction's regimes and its seeded perturbation of a run (below the experiments).

``regime_scenario`` gives the scenario of the ``paper``, ``fair`` and ``default`` regimes;
``perturbed`` jitters a configuration's start, lambda0 and camera noise for one repetition
(app.reproduce's docstring says how much, and why).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math

import numpy as np
import yaml

from drake_rodservo.config.build import load_scenario, validate
from drake_rodservo.config.scenario import MODELS_DIR, Scenario

REGIMES = ("paper", "fair", "default")
TINY = """
camera: {width: 320, height: 240}
perception: {opening_kernel: 1, num_points: 40}
babbling: {steps: 2}
controller: {max_steps: 3, hold_steps: 0, settle_steps: 1}
"""
START_JITTER_M = 0.003
GAIN_JITTER = 0.01
NOISE_STD = 1.0
MAX_STEPS = 900  # servo steps (30 s): converging runs take 100-500; a run still going is not


def regime_scenario(regime: str, tiny: bool = False) -> Scenario:
    """The scenario of a regime (with the tiny plan's short-run settings on top)."""
    if regime in ("paper", "fair"):
        data = yaml.safe_load((MODELS_DIR / "paper.scenarios.yaml").read_text())
        if regime == "fair":  # the open choices set by the sensitivity sweep
            fair = yaml.safe_load((MODELS_DIR / "paper_fair.scenarios.yaml").read_text())
            for section, values in fair.items():
                data.setdefault(section, {}).update(values)
    elif regime == "default":
        data = {"camera": {"render_robot": False}}  # the paper's un-occluded view
    else:
        raise ValueError(f"regime: unknown {regime!r}; choose one of {REGIMES}")
    for section, values in (yaml.safe_load(TINY) if tiny else {}).items():
        data.setdefault(section, {}).update(values)
    return load_scenario(text=yaml.safe_dump(data))


def _seed(*parts) -> int:
    return int(hashlib.sha256(json.dumps(parts).encode()).hexdigest()[:8], 16)


def perturbed(s: Scenario, key: tuple, rep: int) -> Scenario:
    """s with the start jittered, lambda0 scaled and the camera noise seeded for (key, rep);
    the same for every estimator and criterion of that configuration."""
    rng = np.random.default_rng(_seed(*key, rep))
    s = copy.deepcopy(s)
    angle, radius = rng.uniform(0, 2 * math.pi), START_JITTER_M * math.sqrt(rng.uniform())
    s.robot.start = [
        s.robot.start[0] + radius * math.cos(angle),
        s.robot.start[1] + radius * math.sin(angle),
        s.robot.start[2],
    ]
    s.gain.lambda0 *= 1 + rng.uniform(-GAIN_JITTER, GAIN_JITTER)
    s.camera.noise_std = NOISE_STD
    s.camera.noise_seed = int(rng.integers(2**31))
    s.controller.max_steps = min(s.controller.max_steps, MAX_STEPS)
    return validate(s)
