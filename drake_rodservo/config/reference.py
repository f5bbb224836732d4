"""docs/CONFIG.md from the scenario's dataclasses: every key, its type, default and meaning.

The meaning is each field's docstring in ``config/scenario.py`` (the string after it), the
range or choices that ``config.build.validate`` enforces are added, so the page says what
the program checks. ``python -m drake_rodservo.config.reference > docs/CONFIG.md``
rewrites it; a test checks that it is current.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import sys

from drake_rodservo.config import scenario as module
from drake_rodservo.config.build import CHOICES, LISTS, RANGES
from drake_rodservo.config.scenario import Scenario


def field_docs(cls) -> dict[str, str]:
    """{field: the docstring after it} of a dataclass, from its source."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    docs = {}
    for node, after in zip(body, body[1:], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(after, ast.Expr) and isinstance(
            getattr(after, "value", None), ast.Constant
        ) and isinstance(after.value.value, str):  # fmt: skip
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def _default(f) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "(required)"
    return f"`{value!r}`" if not isinstance(value, str) else f'`"{value}"`'


def _checked(key: str) -> str:
    if key in RANGES:
        low, high = RANGES[key]
        return f" Checked: in [{low:g}, {high:g}]."
    if key in CHOICES:
        return " Checked: one of " + ", ".join(f"`{c}`" for c in CHOICES[key]) + "."
    if key in LISTS:
        length, bounds = LISTS[key]
        within = f", each in [{bounds[0]:g}, {bounds[1]:g}]" if bounds else ""
        return f" Checked: {length} numbers{within}."
    return ""


def markdown() -> str:
    lines = [
        "# The scenario: every key",
        "",
        "Written by `python -m drake_rodservo.config.reference > docs/CONFIG.md` from the",
        "dataclasses of `drake_rodservo/config/scenario.py` (a test checks it is current). A",
        "scenario YAML may leave out any key; the defaults are these (and",
        "`models/default.scenarios.yaml`). An unknown key or a value outside what is checked",
        "is refused with the key's name. Numbers are read as YAML 1.2 reads them.",
        "",
    ]
    for top in dataclasses.fields(Scenario):
        cls = module.__dict__.get(top.type) if isinstance(top.type, str) else top.type
        lines += [f"## `{top.name}`", ""]
        if cls is None or not dataclasses.is_dataclass(cls):  # a list of sections
            item = module.OccluderConfig
            lines += [f"A list of {item.__name__} entries, each with these keys:", ""]
            cls = item
        doc = inspect.getdoc(cls) or ""
        lines += [doc.split("\n\n")[0].replace("\n", " "), ""]
        sections = []
        if cls is module.EstimatorConfig:  # the common keys, then a section per kind
            sections = list(module.KIND_SECTIONS.items())
            cls = module.EstimatorCommon
        lines += _table(top.name, cls, field_docs(cls))
        for kind, section in sections:
            estimator = section.estimator_class
            lines += [f"### `{top.name}.{kind}`", "",
                      f"The {kind} estimator's own settings (`core.estimators."
                      f"{estimator.__name__}`: {_first_line(estimator)}).", ""]  # fmt: skip
            lines += _table(f"{top.name}.{kind}", section, field_docs(estimator))
    lines += ["## Migration", "",
              "Keys of older scenarios, refused with their new name:", "",
              "| old key | now |", "|---|---|"]  # fmt: skip
    lines += [f"| `{old}` | `{new}` |" for old, new in module.MOVED_KEYS.items()]
    lines.append("")
    return "\n".join(lines)


def _first_line(cls) -> str:
    return (inspect.getdoc(cls) or "").split("\n\n")[0].replace("\n", " ").rstrip(".")


def _table(prefix: str, cls, docs: dict) -> list[str]:
    lines = ["| key | type | default | meaning |", "|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        meaning = docs.get(f.name, "").replace("|", "\\|") + _checked(f"{prefix}.{f.name}")
        kind = str(f.type).replace("|", "or")
        lines.append(f"| `{f.name}` | {kind} | {_default(f)} | {meaning} |")
    return lines + [""]


if __name__ == "__main__":
    sys.stdout.write(markdown())
