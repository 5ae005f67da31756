"""The one numba configuration of every kernel.

* ``cache=True``: compiled code is stored beside the sources, so a second process starts fast;
* ``fastmath={"contract"}``: FMA contraction only (no reassociation, no finite-math
  assumptions: inf marks overlaps and NaN must propagate);
* ``error_model="numpy"``: division by zero gives inf/NaN instead of raising, which removes the
  checks that stop loops from vectorising (kernels test their inputs themselves).
"""
from functools import partial

from numba import njit

FASTMATH = {"contract"}
jit = partial(njit, cache=True, fastmath=FASTMATH, error_model="numpy")
