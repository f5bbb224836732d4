"""Independent runs spread over workers: one executor for ``benchmark`` and ``reproduce``.

``map_tasks(fn, tasks, workers=..., dask=...)`` runs ``fn(task)`` for every task on a
process pool (default: one worker per core) or on a Dask cluster (``dask="local"`` for a
LocalCluster on 127.0.0.1, or a scheduler address such as ``tcp://host:8786``), through
the same ``concurrent.futures`` interface, with a progress bar on a terminal and a line
per finished task otherwise. With ``cache``, each result is stored as JSON under a key
derived from the task and the code (``CODE_VERSION``), so an interrupted sweep resumes
where it stopped and results of other code are never mixed in; entries are written
atomically, and a corrupt one is set aside (named) and recomputed. A task's result depends
only on the task (its seed), never on the executor or the order. On a signal the pool's
workers are ended at once (what finished is cached); they ignore the terminal's signals
and die with their parent (``io.signals.worker_init``).
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import multiprocessing
import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from pathlib import Path

from drake_rodservo import __version__
from drake_rodservo.io.outputs import write_text
from drake_rodservo.io.progress import Progress
from drake_rodservo.io.signals import spawning, worker_init


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


def _code_version() -> str:
    """The package version and a digest of its source and model files."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256(__version__.encode())
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + path.read_bytes())
    from drake_rodservo.config.scenario import MODELS_DIR

    for path in sorted(Path(MODELS_DIR).rglob("*")):
        if path.is_file() and path.suffix in (".yaml", ".sdf", ".xml"):
            digest.update(path.name.encode() + path.read_bytes())
    return f"{__version__}+{digest.hexdigest()[:12]}"


CODE_VERSION = _code_version()


def file_digest(path: Path) -> str:
    """SHA-256 of a file's content (hex): what a cache key holds of an input file, so that
    a file replaced under the same name is not taken for the old one."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def task_key(task) -> str:
    """A stable name for a task (a JSON-able mapping) run by this code: 16 hex digits of
    the SHA-256 of the task and CODE_VERSION."""
    text = json.dumps({"task": task, "code": CODE_VERSION}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def read_cached(path: Path) -> tuple[dict | None, float | None]:
    """A cached result and its run time, or (None, None) if there is none; a corrupt
    entry is renamed to *.corrupt, named on stderr, and counts as none."""
    if not path.is_file():
        return None, None
    timing = path.with_suffix(".seconds")
    try:
        result = json.loads(path.read_text())
        if not isinstance(result, dict):
            raise ValueError(f"a {type(result).__name__}, not a result")
        seconds = float(timing.read_text()) if timing.is_file() else None
        return result, seconds
    except (ValueError, OSError, UnicodeDecodeError) as e:
        for f in (path, timing):
            if f.is_file():
                os.replace(f, f.with_name(f.name + ".corrupt"))
        print(f"rodservo: cache entry {path} is corrupt ({str(e)[:80]}): set aside as "
              f"{path.name}.corrupt, recomputing", file=sys.stderr)  # fmt: skip
        return None, None


def cache_file(cache: Path, task) -> Path:
    """Where map_tasks keeps a task's result in the folder `cache`."""
    return cache / f"{task_key(task)}.json"


# A worker computes on one thread when the workers fill the cores: extra threads of Mesa's
# llvmpipe rasteriser or of OpenBLAS would only compete with the other workers (a 384 x 192
# render: 5.2 ms of CPU time on the calling thread alone, 5.6-5.7 ms with two threads).
# Set for the processes this machine starts, unless the environment already says otherwise.
WORKER_THREADS = {"LP_NUM_THREADS": "0", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


@contextmanager
def _worker_environment(one_thread: bool):
    """WORKER_THREADS in os.environ meanwhile (if one_thread), where not set already."""
    added = [k for k in WORKER_THREADS if k not in os.environ] if one_thread else []
    os.environ.update({name: WORKER_THREADS[name] for name in added})
    try:
        yield
    finally:
        for name in added:
            os.environ.pop(name, None)


@contextmanager
def executor(workers: int | None = None, dask: str | None = None):
    """A concurrent.futures executor: processes on this machine, or a Dask cluster."""
    workers = workers or default_workers()
    local = dask in (None, "local")  # workers this machine starts
    with _worker_environment(local and workers >= default_workers()):
        if dask is None:
            context = multiprocessing.get_context("spawn")  # no forked renderer state
            pool = cf.ProcessPoolExecutor(workers, mp_context=context, initializer=worker_init)
            try:
                yield pool
            except BaseException:
                _end_at_once(pool)
                raise
            pool.shutdown(wait=True)
            return
        from distributed import Client, LocalCluster

        if dask != "local":
            with _connect(dask) as client:
                yield client.get_executor(pure=False)  # its workers are not ours to stop
            return
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            host="127.0.0.1",
            dashboard_address=None,
            processes=True,
        )
        with cluster, Client(cluster) as client:
            try:
                yield client.get_executor(pure=False)
            except BaseException:  # Ctrl-C: the cluster is closed (its workers killed)
                _quiet_dask()  # without the nannies' tracebacks of the tasks cut short
                raise


def _quiet_dask() -> None:
    """Silence distributed's loggers: a cluster closed on an interrupt logs every cancelled
    task and killed worker as an error, which is no error of the user's."""
    import logging

    for name in ("distributed", "tornado"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


DASK_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx)://[^\s:/]+(:[0-9]{1,5})?$")


class ExecutorError(ValueError):
    """A sweep's executor cannot be had (a bad or unreachable Dask address)."""


def check_dask(dask: str | None) -> None:
    """Refuse a --dask value that is neither 'local' nor a scheduler address."""
    if dask is not None and dask != "local" and not DASK_ADDRESS.match(dask):
        raise ExecutorError(f"--dask {dask[:80]}: not 'local' nor a scheduler address such as "
                            "tcp://host:8786")  # fmt: skip


def _connect(dask: str, timeout: float = 10.0):
    from distributed import Client

    check_dask(dask)
    try:
        return Client(dask, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as e:
        raise ExecutorError(f"--dask {dask}: no scheduler answered within {timeout:.0f} s "
                            f"({str(e)[:120]})") from e  # fmt: skip


def _end_at_once(pool: cf.ProcessPoolExecutor) -> None:
    """Stop a process pool now: cancel what has not started, end the running workers."""
    processes = list(getattr(pool, "_processes", {}).values())  # no public handle (3.11)
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.kill()
    for process in processes:
        process.join(timeout=5)


def _timed(fn: Callable[[dict], dict], task: dict) -> tuple[dict, float]:
    t0 = time.perf_counter()
    result = fn(task)
    return result, time.perf_counter() - t0


def map_tasks(
    fn: Callable[[dict], dict],
    tasks: Sequence[dict],
    workers: int | None = None,
    dask: str | None = None,
    cache: Path | None = None,
    desc: str = "runs",
    cost: Callable[[dict], float] | None = None,
    seconds: list | None = None,
    stats: dict | None = None,
) -> list[dict]:
    """fn(task) for every task, in the order of tasks (see the module docstring). With
    cost (an estimate of a task's run time), the costliest tasks are submitted first, so
    that no long task is left to run alone at the end (the results keep the task order).
    With seconds (a list), it receives each task's run time in its worker (None for a task
    whose result came from the cache without one): their sum is the one-worker time. With
    stats (a dict), stats["cached"] is how many results came from the cache."""
    results: list[dict | None] = [None] * len(tasks)
    times: list[float | None] = [None] * len(tasks)
    todo = []
    for i, task in enumerate(tasks):
        path = None if cache is None else cache_file(cache, task)
        if path is not None:
            results[i], times[i] = read_cached(path)
        if results[i] is None:
            todo.append((i, path))
    if stats is not None:
        stats["cached"] = len(tasks) - len(todo)
    if cost is not None:
        todo.sort(key=lambda item: -cost(tasks[item[0]]))
    bar = Progress(len(tasks), desc, "run", initial=len(tasks) - len(todo))
    if todo:
        if cache is not None:
            cache.mkdir(parents=True, exist_ok=True)
        with executor(workers, dask) as pool:
            with spawning():  # a Ctrl-C while the workers start: to the parent alone
                futures = {pool.submit(_timed, fn, tasks[i]): (i, path) for i, path in todo}
            for future in cf.as_completed(futures):
                i, path = futures[future]
                results[i], times[i] = future.result()
                if path is not None:
                    write_text(path.with_suffix(".seconds"), f"{times[i]:.3f}")
                    write_text(path, json.dumps(results[i]))
                bar.update(1)
    bar.close()
    if seconds is not None:
        seconds[:] = times
    return results  # type: ignore[return-value]
