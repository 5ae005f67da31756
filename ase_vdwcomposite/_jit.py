"""The one numba configuration of every kernel.

* ``cache=True``: compiled code is stored beside the sources, so a second process starts fast;
* ``fastmath={"contract"}``: FMA contraction only (no reassociation, no finite-math
  assumptions: inf marks overlaps and NaN must propagate);
* ``error_model="numpy"``: division by zero gives inf/NaN instead of raising, which removes the
  checks that stop loops from vectorising (kernels test their inputs themselves).

``jit_nogil`` is the same configuration with ``nogil=True``: the compiled kernel releases the
GIL while it runs, so Python threads can run it on several cores at once (the all-pairs
resistances of ``analysis/resistance.py`` use it).  Its numerics are those of ``jit``; a
``jit_nogil`` kernel must not touch Python objects shared between threads.
"""
from functools import partial

from numba import njit

FASTMATH = {"contract"}
jit = partial(njit, cache=True, fastmath=FASTMATH, error_model="numpy")
jit_nogil = partial(jit, nogil=True)
