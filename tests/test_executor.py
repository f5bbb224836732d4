"""The executor of benchmark and reproduce: order kept, costliest first, cache resumes."""

from drake_rodservo.app.executor import map_tasks


def square(task: dict) -> dict:
    return {"x": task["x"], "square": task["x"] ** 2}


def test_results_keep_the_task_order_and_a_cached_sweep_resumes(tmp_path):
    tasks = [{"x": x} for x in range(6)]
    seconds: list = []
    results = map_tasks(square, tasks, workers=2, cache=tmp_path, cost=lambda t: t["x"],
                        seconds=seconds)  # fmt: skip
    assert [r["square"] for r in results] == [x * x for x in range(6)]
    assert len(seconds) == 6 and all(s is not None and s >= 0 for s in seconds)
    assert len(list(tmp_path.glob("*.json"))) == 6
    # A second sweep with one more task computes only that one; the rest come from the cache.
    again: list = []
    results = map_tasks(square, [*tasks, {"x": 7}], workers=1, cache=tmp_path, seconds=again)
    assert results[-1] == {"x": 7, "square": 49}
    assert again[:6] == [float(f"{s:.3f}") for s in seconds]
