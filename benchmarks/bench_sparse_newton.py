"""Dense against sparse Newton steps on the same start, side by side in one run.

A System-1-mixture composite (2D, 26 %) or 50-particle aggregates (3D, 5 %) of N particles,
400 nm cutoff, one thread: ``NewtonTrustRegion(system, NewtonOptions(sparse=False))`` and
``(sparse=True)`` each take the same number of trial steps from the same start; the table gives
the wall time per step, the energy reached (the paths differ slightly: the sparse subproblem
pins a translation) and the reduced Hessian's fill, which ``sparse=None`` (the default) decides
by (``sparse_density``).

    python benchmarks/bench_sparse_newton.py [--n 10000] [--dim 2] [--steps 21]
"""
import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from ase_vdwcomposite import CompositeCalculator, RigidAggregates, units  # noqa: E402
from ase_vdwcomposite.build import composite  # noqa: E402
from ase_vdwcomposite.rigid.minimise import blas_single_thread  # noqa: E402
from ase_vdwcomposite.rigid.newton import NewtonOptions, NewtonTrustRegion  # noqa: E402
from ase_vdwcomposite.rigid.system import RigidSystem  # noqa: E402


def scene(n, dim):
    if dim == 2:
        mix, fraction = [[n // 20, 15], [n // 20, 5]], 0.26
    else:
        mix, fraction = [[n // 50, 50]], 0.05
    return composite(mix, radius=units.PAPER_RADIUS, fraction=fraction, dim=dim, seed=1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10000, help="particles (10000)")
    ap.add_argument("--dim", type=int, choices=(2, 3), default=2)
    ap.add_argument("--steps", type=int, default=21, help="trial steps per method (21)")
    a = ap.parse_args(argv)
    atoms = scene(a.n, a.dim)
    print(f"{a.dim}D, {len(atoms)} particles; one thread; {a.steps} trial steps each\n")
    print("| linear algebra | coordinates | reduced Hessian fill | ms per step | E after, eV |")
    print("|---|---|---|---|---|")
    with blas_single_thread():
        for sparse in (False, True):
            start = atoms.copy()
            RigidAggregates.attach(start)
            start.calc = CompositeCalculator(cutoff=4000.0)
            system = RigidSystem(start)
            opt = NewtonTrustRegion(system, NewtonOptions(sparse=sparse))
            fill = system.hessian(opt.state.hess, opt.state.forces, system.arms(),
                                  dense=False).nnz / system.ndof**2
            t0 = time.perf_counter()
            for _ in range(a.steps):
                opt.step()
            ms = 1e3 * (time.perf_counter() - t0) / a.steps
            print(f"| {'sparse' if sparse else 'dense'} | {system.ndof} | {100 * fill:.2f} % | "
                  f"{ms:.0f} | {opt.energy:.6f} |", flush=True)


if __name__ == "__main__":
    main()
