"""One solve with a dense Cholesky factor: LAPACK's potrs against two BLAS trsv calls.

The Newton method's subproblem and landings (``rigid/newton/subproblem.py``, ``landing.py``)
and the dense contact projection (``rigid/newton/contacts.py``) solve one right-hand side at
a time with the factor of H + μI or J Jᵀ, thousands of times per minimisation.  ``potrs``
goes through ``trsm`` (level 3) even for one column; ``rigid.linalg.cholesky_solve`` uses
``trsv`` (level 2) for a vector.  Prints ms per solve, one thread, for the sizes the scenes
have (150 / 300: System 1 in 2D / 3D, 1 200: the 3D 200 × 50 scene), both precisions, and k
right-hand sides at once.

    python benchmarks/bench_cholesky_solve.py
"""
import os
import sys
import time

import numpy as np
import scipy.linalg.lapack
from threadpoolctl import threadpool_limits

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from ase_vdwcomposite.rigid.linalg import cholesky_solve  # noqa: E402


def per_call(f, n):
    f()
    reps = max(20, int(2e7 / n**2))
    t0 = time.perf_counter()
    for _ in range(reps):
        f()
    return (time.perf_counter() - t0) / reps * 1e3


def main():
    rng = np.random.default_rng(0)
    print("| precision | n | k | potrs ms | cholesky_solve ms | ratio | max rel. difference |")
    print("|---|---|---|---|---|---|---|")
    with threadpool_limits(1):
        for dtype, potrf, potrs in ((np.float32, scipy.linalg.lapack.spotrf,
                                     scipy.linalg.lapack.spotrs),
                                    (np.float64, scipy.linalg.lapack.dpotrf,
                                     scipy.linalg.lapack.dpotrs)):
            for n in (150, 300, 1200, 3000):
                a = rng.standard_normal((n, n))
                a = np.asfortranarray((a @ a.T + n * np.eye(n)).astype(dtype))
                c, info = potrf(a, lower=1, clean=0)
                assert info == 0
                for k in (1, 4):
                    b = rng.standard_normal(n if k == 1 else (n, k)).astype(dtype)
                    b = np.asfortranarray(b)
                    ref = potrs(c, b, lower=1)[0]
                    new = cholesky_solve(c, b)
                    diff = float(np.abs(new - ref).max() / np.abs(ref).max())
                    t_ref = per_call(lambda: potrs(c, b, lower=1), n)
                    t_new = per_call(lambda: cholesky_solve(c, b), n)
                    print(f"| {np.dtype(dtype).name} | {n} | {k} | {t_ref:.3f} | {t_new:.3f} | "
                          f"{t_ref / t_new:.2f} | {diff:.1e} |", flush=True)


if __name__ == "__main__":
    main()
