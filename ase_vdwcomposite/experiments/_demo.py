"""Tiny member functions for tests and demos of :func:`~.ensemble.run_members`.

They live in the package (not in ``tests/``) so that spawned and Dask workers can import them.
"""
import builtins
import os
import time
from pathlib import Path

import numpy as np


def square(x):
    """``{"x": x, "square": x * x}``."""
    return {"x": x, "square": x * x}


def fail_until(path, n, delay=0.0):
    """Raise ``ConnectionError`` (an environmental failure, which a retry can change) on the
    first `n` calls, counted in the file `path`; then ``{"calls": count}``.

    Each call sleeps `delay` seconds after counting itself (to keep a member in flight).
    """
    path = Path(path)
    calls = int(path.read_text()) + 1 if path.exists() else 1
    path.write_text(str(calls))
    time.sleep(delay)
    if calls <= n:
        raise ConnectionError(f"planned failure {calls} of {n}")
    return {"calls": calls}


def always_fail():
    """Always raise ``ValueError("always fails")``."""
    raise ValueError("always fails")


def count_and_fail(path, error="ValueError"):
    """Count the call in the file `path`, then raise the builtin exception named `error`
    (``"MemoryError"``, ``"OSError"``, ``"ValueError"``, ...) with the message ``"planned"``."""
    path = Path(path)
    path.write_text(str(int(path.read_text()) + 1 if path.exists() else 1))
    raise getattr(builtins, error)("planned")


def die(wait_for=None):
    """Kill the worker process (``os._exit(3)``), as a segfault or the OOM killer would; first
    wait (at most 30 s) until the file `wait_for` exists, if given."""
    for _ in range(3000):
        if wait_for is None or Path(wait_for).exists():
            break
        time.sleep(0.01)
    os._exit(3)


def seeded(seed):
    """Deterministic summary of ``numpy.random.default_rng(seed)``: a few draws and their mean."""
    draws = np.random.default_rng(seed).standard_normal(5)
    return {"seed": seed, "draws": draws.tolist(), "mean": float(draws.mean())}


def touch(path):
    """Create ``path`` (a warm-up that leaves a trace), after 0.3 s."""
    time.sleep(0.3)
    Path(path).write_text(str(os.getpid()))


def exists(path):
    """``{"exists": whether path exists, "pid": this process}``."""
    return {"exists": Path(path).exists(), "pid": os.getpid()}


def numba_threads():
    """The numba thread count the member's process runs with."""
    import numba

    return {"numba_threads": int(numba.config.NUMBA_NUM_THREADS)}
