"""Shared fixtures: scenarios and one simulated scene run reused across tests."""

import numpy as np
import pytest
from hypothesis import settings

from drake_rodservo.config.build import validate
from drake_rodservo.config.scenario import Scenario

# Property tests draw the same examples on every run: the suite is deterministic.
settings.register_profile("deterministic", derandomize=True, deadline=None)
settings.load_profile("deterministic")


@pytest.fixture
def scenario() -> Scenario:
    return validate(Scenario())


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
