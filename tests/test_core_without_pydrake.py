"""The cores, the io plumbing and the config factories import and servo without pydrake."""

import subprocess
import sys
import textwrap
from pathlib import Path

SCRIPT = textwrap.dedent(
    """
    import sys

    class RefusePydrake:
        def find_spec(self, name, path=None, target=None):
            if name == "pydrake" or name.startswith("pydrake."):
                raise ImportError(f"pydrake is refused in this test: {name}")
            return None

    sys.meta_path.insert(0, RefusePydrake())
    import importlib, pkgutil
    import numpy as np
    import drake_rodservo.core as core
    import drake_rodservo.io as plumbing
    for package in (core, plumbing):
        for info in pkgutil.iter_modules(package.__path__):
            importlib.import_module(f"{package.__name__}.{info.name}")
    from drake_rodservo.config.build import load_scenario, servo_params
    from drake_rodservo.core import servo
    sys.path.insert(0, sys.argv[1])
    from fake_robot import LinearRod

    params = servo_params(load_scenario())
    rod = LinearRod(params, np.random.default_rng(3))
    target = rod.features(params.r0 + np.array([0.01, -0.008]))
    state = servo.initial_state(params)
    for _ in range(len(params.babbling) + 300):
        state, out = servo.step(params, state, rod.features(state.command), target)
    assert np.linalg.norm(out.error) < 1e-3, np.linalg.norm(out.error)
    assert "pydrake" not in sys.modules
    print("ok", np.linalg.norm(out.error))
    """
)


def test_core_imports_and_servos_without_pydrake():
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(Path(__file__).parent)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("ok")
