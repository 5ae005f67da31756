"""Where the minimiser's time goes: the time per iteration of one System 1 equilibration (to a
verified minimum), then the same run under cProfile, by the Newton method's pieces and by
function, the cost of the plain-numpy method's evaluations (``plain_methods.py``), eigh of
the reduced Hessian with and without the BLAS thread limit, and (given a strain-run
trajectory) the re-minimisation of hold steps.

    python benchmarks/profile_minimise.py [--seed 1] [--method newton] [--strain run.traj]
    python benchmarks/profile_minimise.py --option landings=0      # a NewtonOptions field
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
import settings  # noqa: E402


def per_call(fn, n=10):
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


PIECES = (("newton/subproblem.py", "trust_region_step_cholesky", "subproblem (dense Cholesky)"),
          ("newton/subproblem.py", "trust_region_step_sparse", "subproblem (sparse)"),
          ("newton/subproblem.py", "_lowest_eigenpair", "  of which eigenpairs"),
          ("newton/landing.py", "run", "landings"),
          ("newton/trust_region.py", "_project", "curved end point + its bound"),
          ("newton/trust_region.py", "_take", "new state: gradient, Hessian, contacts"),
          ("rigid/system.py", "hessian", "  reduced Hessian"),
          ("newton/contacts.py", "forces", "  contact forces"),
          ("newton/contacts.py", "curvature", "  contact curvature term"),
          ("rigid/system.py", "evaluate", "energy, forces, pair values"),
          ("rigid/system.py", "step_bound", "step bounds"))


def pieces(stats, res):
    """Time per iteration of the minimiser's pieces (nested: a piece's time includes the
    pieces it calls), from the cumulative times of a cProfile run."""
    total, calls = {}, {}
    for (file, _, func), (_, ncalls, _, cumtime, _) in stats.stats.items():
        for suffix, name, label in PIECES:
            if func == name and file.replace("\\", "/").endswith(suffix):
                total[label] = total.get(label, 0.0) + cumtime
                calls[label] = calls.get(label, 0) + ncalls
    print("| piece | ms per iteration (under cProfile) | calls |\n|---|---|---|")
    print(f"| all | {1e3 * res.wall_time / max(res.nit, 1):.2f} | {res.nit} iterations |")
    for _, _, label in PIECES:
        if label in total:
            print(f"| {label} | {1e3 * total[label] / max(res.nit, 1):.3f} | {calls[label]} |")
    print()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--method", default="newton")
    ap.add_argument("--strain", help="a trajectory of `vdwcomposite strain` (hold steps timed)")
    ap.add_argument("--frames", default="100,200,250", help="frames whose next step is timed")
    settings.add_argument(ap)
    a = ap.parse_args()

    warm = composite([(2, 3)], cell=[9000.0, 9000.0], seed=1)
    warm.calc = CompositeCalculator()
    minimise(warm, gtol=1.0, method=a.method, maxiter=2)
    atoms = composite([(25, 15), (25, 5)], cell=[39000.0, 39000.0], seed=a.seed)
    start = atoms.copy()
    timed = start.copy()
    timed.calc = CompositeCalculator()
    res = minimise(timed, method=a.method, **settings.keywords(a.option))
    print(f"{res}\nper iteration: {1e3 * res.wall_time / max(res.nit, 1):.2f} ms\n")
    atoms.calc = CompositeCalculator()
    prof = cProfile.Profile()
    prof.enable()
    res = minimise(atoms, method=a.method, **settings.keywords(a.option))
    prof.disable()
    stats = pstats.Stats(prof)
    pieces(stats, res)
    stats.sort_stats("tottime").print_stats(12)

    plain = PlainRigid2D(start, units.PAPER_RADIUS, units.PAPER_SIGMA, units.PAPER_HAMAKER,
                         8000.0)
    x = np.zeros(3 * plain.na)
    print(f"plain method (plain_methods.py): E {1e3 * per_call(lambda: plain.fun(x)):.1f} ms, G "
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
