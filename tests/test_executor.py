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


def thread_settings(task: dict) -> dict:
    import os

    return {name: os.environ.get(name) for name in ("LP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}


def test_workers_that_fill_the_cores_compute_on_one_thread_each(monkeypatch):
    import os

    from drake_rodservo.app.executor import default_workers

    monkeypatch.delenv("LP_NUM_THREADS", raising=False)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")  # the user's setting wins
    (full,) = map_tasks(thread_settings, [{}], workers=default_workers())
    assert full == {"LP_NUM_THREADS": "0", "OPENBLAS_NUM_THREADS": "3"}
    assert "LP_NUM_THREADS" not in os.environ  # this process's environment is left as it was
    if default_workers() > 1:  # fewer workers than cores: the renderer may use the rest
        (fewer,) = map_tasks(thread_settings, [{}], workers=default_workers() - 1)
        assert fewer["LP_NUM_THREADS"] is None


def test_a_corrupt_cache_entry_is_named_set_aside_and_recomputed(tmp_path, capsys):
    from drake_rodservo.app.executor import cache_file

    tasks = [{"x": x} for x in range(4)]
    map_tasks(square, tasks, workers=1, cache=tmp_path)
    spoilt = {0: "", 1: '{"x": 1, "squ', 2: "[1, 2]"}
    for x, text in spoilt.items():
        cache_file(tmp_path, tasks[x]).write_text(text)
    cache_file(tmp_path, tasks[3]).with_suffix(".seconds").write_text("garbage")
    results = map_tasks(square, tasks, workers=1, cache=tmp_path)
    assert [r["square"] for r in results] == [0, 1, 4, 9]
    err = capsys.readouterr().err
    for x in (0, 1, 2, 3):
        assert str(cache_file(tmp_path, tasks[x])) in err
        assert cache_file(tmp_path, tasks[x]).with_name(
            cache_file(tmp_path, tasks[x]).name + ".corrupt").exists()  # fmt: skip
    assert map_tasks(square, tasks, workers=1, cache=tmp_path) == results  # healed


def test_a_cache_key_holds_the_code_version(monkeypatch):
    from drake_rodservo.app import executor

    key = executor.task_key({"x": 1})
    monkeypatch.setattr(executor, "CODE_VERSION", executor.CODE_VERSION + "-changed")
    assert executor.task_key({"x": 1}) != key
    assert executor.CODE_VERSION.startswith("0.")


def stamped(task: dict) -> dict:
    import time

    return {"x": task["x"], "at": time.perf_counter_ns()}


def test_the_costliest_tasks_start_first():
    tasks = [{"x": x} for x in (3, 9, 1, 7)]
    results = map_tasks(stamped, tasks, workers=1, cost=lambda t: t["x"])
    started = [r["x"] for r in sorted(results, key=lambda r: r["at"])]
    assert started == [9, 7, 3, 1] and [r["x"] for r in results] == [3, 9, 1, 7]
