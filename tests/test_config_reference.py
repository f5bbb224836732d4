"""docs/CONFIG.md is the scenario's dataclasses as they are: every key documented."""

import dataclasses
from pathlib import Path

from drake_rodservo.config import scenario as module
from drake_rodservo.config.reference import field_docs, markdown
from drake_rodservo.config.scenario import Scenario

DOC = Path(__file__).parents[1] / "docs" / "CONFIG.md"


def test_config_md_is_current():
    assert DOC.read_text() == markdown(), (
        "docs/CONFIG.md is stale: python -m drake_rodservo.config.reference > docs/CONFIG.md"
    )


def test_every_key_has_a_meaning():
    for top in dataclasses.fields(Scenario):
        cls = getattr(module, top.type, None) if isinstance(top.type, str) else top.type
        if cls is None or not dataclasses.is_dataclass(cls):
            cls = module.OccluderConfig
        if cls is module.EstimatorConfig:  # the common keys; each kind's: its own test
            cls = module.EstimatorCommon  # (test_scenario, the kinds' own settings)
        docs = field_docs(cls)
        missing = [f.name for f in dataclasses.fields(cls) if not docs.get(f.name)]
        assert missing == [], f"{top.name}: keys without a docstring: {missing}"
