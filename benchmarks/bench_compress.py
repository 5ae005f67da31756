"""Dense packings: what random sequential adsorption places, what compression reaches, how long
each takes, and the reduced Hessian of the 3D target scene (200 × 50 at 10 %).

Builds (one process, kernels compiled before the timings; R = 50 nm, min_gap 5 Å):
- 200 DLA aggregates of 50 particles in 3D: RSA at 10 % (it jams), compression to 10 %, 15 %
  and 20 % (the last jams and is refused);
- the paper's mixture (25 × 15 + 25 × 5) in 3D with ``placement="auto"`` at 15/20/25 %;
- the same mixture in 2D, compressed to 52 % and 60 % (refused).

``--hessian``: at the target scene (200 × 50 at 10 % in 3D, compressed), the reduced Hessian's
size and non-zeros, and one factorisation of H + μI dense (LAPACK Cholesky) against sparse
(SuperLU's symmetric-mode LDLᵀ, the sparse test's factorisation) — why the dense Newton step is
kept at this size.

    python benchmarks/bench_compress.py [--hessian] [--only-hessian]
"""
import argparse
import time

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

from ase_vdwcomposite import units
from ase_vdwcomposite.build import PlacementError, composite

PAPER = [(25, 15), (25, 5)]
CASES = [
    ("200 × 50, 3D", [(200, 50)], 3, 0.10, "rsa"),
    ("200 × 50, 3D", [(200, 50)], 3, 0.10, "compress"),
    ("200 × 50, 3D", [(200, 50)], 3, 0.15, "compress"),
    ("200 × 50, 3D", [(200, 50)], 3, 0.20, "compress"),
    ("paper mixture, 3D", PAPER, 3, 0.15, "auto"),
    ("paper mixture, 3D", PAPER, 3, 0.20, "auto"),
    ("paper mixture, 3D", PAPER, 3, 0.25, "auto"),
    ("paper mixture, 2D", PAPER, 2, 0.52, "compress"),
    ("paper mixture, 2D", PAPER, 2, 0.60, "compress"),
]


def build(mixture, dim, fraction, placement, seed=1):
    t0 = time.perf_counter()
    try:
        atoms = composite(mixture, radius=units.PAPER_RADIUS, fraction=fraction, dim=dim,
                          seed=seed, placement=placement, rigid=False)
        out = f"{atoms.info['builder']['placement']}, fraction {atoms.info['fraction']:.4f}"
    except PlacementError as err:
        atoms, text = None, str(err)
        out = "refused: " + text[text.rfind("compression reached"):][:60] \
            if "compression reached" in text else "refused: " + text[:60]
    return atoms, out, time.perf_counter() - t0


def builds():
    build([(4, 10)], 3, 0.25, "compress")  # numba compilation outside the timings
    build([(4, 10)], 2, 0.5, "compress")
    print("| scene | fraction | placement | result | wall s |\n|---|---|---|---|---|")
    for label, mixture, dim, fraction, placement in CASES:
        _, out, wall = build(mixture, dim, fraction, placement)
        print(f"| {label} | {fraction:.2f} | {placement} | {out} | {wall:.1f} |", flush=True)


def hessian():
    from ase_vdwcomposite import CompositeCalculator, RigidAggregates
    from ase_vdwcomposite.rigid.system import RigidSystem
    atoms, out, wall = build([(200, 50)], 3, 0.10, "compress")
    RigidAggregates.attach(atoms)
    atoms.calc = CompositeCalculator(cutoff=4000.0, skin=2.0)
    s = RigidSystem(atoms)
    _, f, hess = s.evaluate(hessian=True)
    h = s.hessian(hess, f, s.arms(), dense=False)
    keep = s.pinned()
    a = h.tocsr()[keep][:, keep].tocsc()
    n = a.shape[0]
    mu = 1.0 + max(0.0, -float(np.linalg.eigvalsh(a.toarray())[0]))  # definite: both factorise
    b = (a + mu * scipy.sparse.identity(n, format="csc")).tocsc()
    dense = b.toarray()

    def best(fn, k=5):
        times = []
        for _ in range(k):
            t0 = time.perf_counter()
            res = fn()
            times.append(time.perf_counter() - t0)
        return min(times), res

    t_dense, _ = best(lambda: scipy.linalg.cho_factor(dense, check_finite=False))
    t_lu, lu = best(lambda: scipy.sparse.linalg.splu(
        b, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}))
    print(f"\ntarget scene ({out}): {n} coordinates (one aggregate's translation pinned), "
          f"{a.nnz} non-zeros ({100 * a.nnz / n**2:.1f} % of dense)\n")
    print("| factorisation of H + μI | ms | stored entries |\n|---|---|---|")
    print(f"| dense Cholesky (LAPACK) | {1e3 * t_dense:.1f} | {n * (n + 1) // 2} |")
    print(f"| SuperLU LDLᵀ (symmetric mode, MMD) | {1e3 * t_lu:.1f} | "
          f"{lu.L.nnz + lu.U.nnz} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hessian", action="store_true", help="also the target scene's Hessian")
    ap.add_argument("--only-hessian", action="store_true", help="the Hessian table only")
    a = ap.parse_args(argv)
    if not a.only_hessian:
        builds()
    if a.hessian or a.only_hessian:
        hessian()


if __name__ == "__main__":
    main()
