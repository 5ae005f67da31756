"""Solves with a dense Cholesky factor, by the BLAS level that is fastest for the shape.

LAPACK's ``potrs`` solves through ``trsm`` (level 3) even for one right-hand side, and OpenBLAS's
``trsm`` is slow for one column: at n = 1 200 one ``spotrs`` takes 1.15–1.7 ms, two ``strsv``
calls (level 2) 0.22 ms; in double 0.92 against 0.34 ms; at n = 150–300 about 2× (one thread,
OpenBLAS 0.3.31, ``benchmarks/bench_cholesky_solve.py``).  The Newton method's subproblem and
landings make thousands of such solves per minimisation.
"""
import numpy as np
import scipy.linalg.blas
import scipy.linalg.lapack

_TRSV = {np.dtype(np.float32): scipy.linalg.blas.strsv,
         np.dtype(np.float64): scipy.linalg.blas.dtrsv}
_POTRS = {np.dtype(np.float32): scipy.linalg.lapack.spotrs,
          np.dtype(np.float64): scipy.linalg.lapack.dpotrs}


def cholesky_solve(c, b, lower=True):
    """(L Lᵀ)⁻¹ b for the Fortran-ordered Cholesky factor ``c`` (``potrf``'s output, the
    ``lower`` triangle holding L, else the upper one holding U = Lᵀ), computed in ``c``'s
    precision; ``b`` (n,) or (n, k).  Returns a new array of ``c``'s dtype."""
    if b.ndim == 1:
        trsv = _TRSV[c.dtype]
        x = np.array(b, dtype=c.dtype)
        lo = int(bool(lower))
        x = trsv(c, x, lower=lo, trans=1 - lo, overwrite_x=1)  # L y = b (or Uᵀ y = b)
        return trsv(c, x, lower=lo, trans=lo, overwrite_x=1)  # Lᵀ x = y (or U x = y)
    x, info = _POTRS[c.dtype](c, np.asarray(b, dtype=c.dtype), lower=int(bool(lower)))
    if info != 0:
        raise ValueError(f"potrs: argument {-info} is invalid")
    return x
