"""``rodservo benchmark``: a task whose target cannot be posed is void, replaced by the
class' next task and left out of its counts; a class of void tasks ends, never loops."""

import json

from drake_rodservo.app import benchmark as bm
from drake_rodservo.app import executor
from drake_rodservo.config.build import load_scenario


def _fake(monkeypatch, void, stalled=()):
    def sample(s, cls, n, seed):  # the same first tasks for the same seed, as the real one
        return [{"class": cls, "index": i, "start": [0.5, 0.0, 90.0], "target": [0.5, 0.05, 90.0]}
                for i in range(n)]  # fmt: skip

    def run(fn, jobs, stats=None, **kw):
        stats["cached"] = 0
        rows = []
        for job in jobs:
            i = job["task"]["index"]
            if i in void:
                rows.append({**job["task"], "converged": False, "void": True,
                             "end_reason": "simulation_failed", "message": "SAP"})  # fmt: skip
            else:
                end = "stalled" if i in stalled else "converged"
                rows.append({**job["task"], "converged": end == "converged",
                             "end_reason": end, "message": end, "servo_steps": 100})  # fmt: skip
        return rows

    monkeypatch.setattr(bm, "sample_tasks", sample)
    monkeypatch.setattr(executor, "map_tasks", run)


def test_a_void_task_is_replaced_and_not_counted(tmp_path, monkeypatch):
    _fake(monkeypatch, void={1}, stalled={3})
    summary = bm.benchmark(load_scenario(), ["small"], 4, 0, tmp_path)
    c = summary["classes"]["small"]
    assert (c["tasks"], c["converged"], c["void"]) == (4, 3, 1)
    assert c["end_reasons"] == {"converged": 3, "stalled": 1}
    assert c["void_reasons"] == {"simulation_failed": 1}
    rows = json.loads((tmp_path / "tasks.json").read_text())
    assert [r["index"] for r in rows] == [0, 1, 2, 3, 4]  # the void one kept, with its reason
    assert "1 (simulation_failed 1)" in (tmp_path / "benchmark.md").read_text()


def test_a_class_of_void_tasks_ends_with_what_it_has(tmp_path, monkeypatch):
    _fake(monkeypatch, void=set(range(100)))
    summary = bm.benchmark(load_scenario(), ["small"], 5, 0, tmp_path)
    c = summary["classes"]["small"]
    assert c["tasks"] == 0 and c["void"] == 5 and c["success_rate"] == 0.0
