"""Shared fixtures: scenarios and one simulated scene run reused across tests."""

import numpy as np
import pytest

from drake_rodservo.config.build import validate
from drake_rodservo.config.scenario import Scenario


@pytest.fixture
def scenario() -> Scenario:
    return validate(Scenario())


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
