"""Where the minimiser's time goes: the time per iteration of the Newton method's pieces and a
cProfile of one System 1 equilibration (to a verified minimum), the cost of the plain-numpy
baseline's evaluations, eigh of the reduced Hessian with and without the BLAS thread limit,
and (given a strain-run trajectory) the re-minimisation of hold steps.

    python benchmarks/profile_minimise.py [--seed 1] [--method newton] [--strain run.traj]
"""
import argparse
import cProfile
import os
import pstats
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from ase_vdwcomposite import CompositeCalculator, minimise, units  # noqa: E402
from ase_vdwcomposite.build import composite  # noqa: E402
from ase_vdwcomposite.rigid.minimise import blas_single_thread  # noqa: E402
from plain_methods import PlainRigid2D  # noqa: E402


def per_call(fn, n=10):
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def pieces(atoms, method):
    """Wall time per iteration of the pieces of one minimisation (nested: a piece's time
    includes the pieces it calls), by wrapping them for the run."""
    import collections

    from ase_vdwcomposite.rigid import contacts, minimise as _  # noqa: F401
    from ase_vdwcomposite.rigid.system import RigidSystem
    mod = sys.modules["ase_vdwcomposite.rigid.minimise"]
    total, calls = collections.defaultdict(float), collections.Counter()
    targets = [(mod, "trust_region_step_cholesky", "subproblem (Cholesky)"),
               (mod, "_lowest_eigenpair", "  of which eigenpairs"),
               (mod.NewtonTrustRegion, "_project", "curved end point + its bound"),
               (mod.NewtonTrustRegion, "_take", "new state: gradient, Hessian, contacts"),
               (RigidSystem, "hessian", "  reduced Hessian"),
               (contacts.Contacts, "forces", "  contact forces"),
               (contacts.Contacts, "curvature", "  contact curvature term"),
               (RigidSystem, "evaluate", "energy, forces, pair values"),
               (RigidSystem, "step_bound", "step bounds")]
    saved = []
    for owner, name, label in targets:
        fn = getattr(owner, name)
        saved.append((owner, name, fn))

        def timed(*args, _fn=fn, _label=label, **kw):
            t0 = time.perf_counter()
            try:
                return _fn(*args, **kw)
            finally:
                total[_label] += time.perf_counter() - t0
                calls[_label] += 1
        setattr(owner, name, timed)
    try:
        atoms.calc = CompositeCalculator()
        res = minimise(atoms, method=method)
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)
    print(f"{res}\n\n| piece | ms per iteration | calls |\n|---|---|---|")
    print(f"| all | {1e3 * res.wall_time / res.nit:.2f} | {res.nit} iterations |")
    for _, _, label in targets:
        print(f"| {label} | {1e3 * total[label] / res.nit:.3f} | {calls[label]} |")
    print()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--method", default="newton")
    ap.add_argument("--strain", help="a trajectory of `vdwcomposite strain` (hold steps timed)")
    ap.add_argument("--frames", default="100,200,250", help="frames whose next step is timed")
    a = ap.parse_args()

    warm = composite([(2, 3)], cell=[9000.0, 9000.0], seed=1)
    warm.calc = CompositeCalculator()
    minimise(warm, gtol=1.0, method=a.method, maxiter=2)
    atoms = composite([(25, 15), (25, 5)], cell=[39000.0, 39000.0], seed=a.seed)
    start = atoms.copy()
    pieces(start.copy(), a.method)
    atoms.calc = CompositeCalculator()
    prof = cProfile.Profile()
    prof.enable()
    res = minimise(atoms, method=a.method)
    prof.disable()
    print(res)
    print(f"per iteration: {1e3 * res.wall_time / max(res.nit, 1):.2f} ms")
    pstats.Stats(prof).sort_stats("tottime").print_stats(12)

    plain = PlainRigid2D(start, units.PAPER_RADIUS, units.PAPER_SIGMA, units.PAPER_HAMAKER,
                         8000.0)
    x = np.zeros(3 * plain.na)
    print(f"plain baseline: E {1e3 * per_call(lambda: plain.fun(x)):.1f} ms, G "
          f"{1e3 * per_call(lambda: plain.jac(x)):.1f} ms, H "
          f"{1e3 * per_call(lambda: plain.hess(x), 5):.1f} ms")

    h = plain.hess(x)
    h = h + np.eye(len(h)) * np.abs(h).max()
    t_free = per_call(lambda: np.linalg.eigh(h), 20)
    with blas_single_thread():
        t_one = per_call(lambda: np.linalg.eigh(h), 20)
    print(f"eigh {len(h)}×{len(h)}: {1e3 * t_free:.2f} ms with BLAS threads, "
          f"{1e3 * t_one:.2f} ms with one (ratio {t_free / t_one:.1f})")

    if a.strain:
        from ase.io import read

        from ase_vdwcomposite.protocols import step_frame
        frames = read(a.strain, index=":")
        step_frame(frames[1])
        print("| frame | step wall ms | minimise ms | iterations |")
        print("|---|---|---|---|")
        for k in (int(s) for s in a.frames.split(",")):
            if k >= len(frames):
                continue
            t0 = time.perf_counter()
            new = step_frame(frames[k])
            dt = time.perf_counter() - t0
            print(f"| {k} | {1e3 * dt:.1f} | {1e3 * new.info['minimise_time']:.1f} | "
                  f"{new.info['nit']} |")


if __name__ == "__main__":
    main()
