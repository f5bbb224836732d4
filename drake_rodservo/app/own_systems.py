"""A servo of one's own, named so that a worker process (or a Dask worker) can make it.

A sweep (``benchmark``, ``compare``) runs each task in another process, so a user's
systems travel as a reference, ``"module:function"``, to a function ``f(s) ->
servo.loop.ServoSystems`` (for example ``lambda``-free: ``ServoSystems.from_scenario(s,
estimator=...)``), and the task's cache key holds the reference and a digest of the
module's source, so an edited estimator is not taken for the old one.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import sys
from pathlib import Path

from drake_rodservo.app.executor import file_digest


class OwnSystemsError(ValueError):
    """A servo of one's own that a worker cannot make; the message says why."""


def systems_ref(systems) -> str:
    """The reference ("module:function") of `systems`, a function or such a string."""
    if isinstance(systems, str):
        resolve_systems(systems)  # refused here, before any task, if it cannot be made
        return systems
    module, name = getattr(systems, "__module__", None), getattr(systems, "__qualname__", "")
    if module is None or "<" in name:
        raise OwnSystemsError(f"systems {systems!r}: a worker can make only a module-level "
                              "function (not a lambda or a nested function)")  # fmt: skip
    if module == "__main__":  # a script: its file's name, importable from its folder
        path = getattr(sys.modules["__main__"], "__file__", None)
        if path is None or str(Path(path).resolve().parent) not in {
                str(Path(p or ".").resolve()) for p in sys.path}:  # fmt: skip
            raise OwnSystemsError(f"systems {name}: defined in __main__ with no importable "
                                  "file; define it in a module")  # fmt: skip
        module = Path(path).stem
    ref = f"{module}:{name}"
    resolve_systems(ref)
    return ref


def resolve_systems(ref: str | None):
    """The function a reference names (None: None, the scenario's own systems)."""
    if ref is None:
        return None
    module, _, name = ref.partition(":")
    try:
        target = importlib.import_module(module)
        for part in name.split("."):
            target = getattr(target, part)
    except (ImportError, AttributeError, ValueError) as e:
        raise OwnSystemsError(f"systems {ref!r}: cannot be made here ({e}); a reference is "
                              "'module:function', the module importable") from e  # fmt: skip
    if not callable(target):
        raise OwnSystemsError(f"systems {ref!r}: not a function of a scenario")
    return target


def systems_digest(ref: str) -> str:
    """SHA-256 of the source file of the module a reference names (executor.file_digest;
    of the reference itself where the module has no source file)."""
    module = importlib.import_module(ref.partition(":")[0])
    try:
        return file_digest(Path(inspect.getsourcefile(module)))
    except (TypeError, OSError):
        return hashlib.sha256(ref.encode()).hexdigest()
