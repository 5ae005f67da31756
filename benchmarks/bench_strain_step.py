"""Two levers of a strain step, measured: the van der Waals cutoff and the trust-region solver.

1. The first STEPS steps of the paper's protocol at 30 % (seed 1, newton) with the paper's
   800 nm cutoff and with the strain presets' 400 nm: wall time and Newton iterations.
2. The trust-region subproblems met by the Newton method on the 30 % start at 400 nm (its
   first RECORD trial steps), solved again by the eigendecomposition (``trust_region_step``)
   and by Cholesky factorisations (``trust_region_step_cholesky``): time per call and the
   largest relative difference of the predicted model decrease.  BLAS limited to one thread,
   as in the minimiser.

``--baseline REF`` runs the commit REF's copy of this script beside this one, concurrently,
and merges their tables (``baselines.py``).

    python benchmarks/bench_strain_step.py [--steps 30] [--record 100]
    python benchmarks/bench_strain_step.py --steps 5 --baseline REF
"""
import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import baselines  # noqa: E402
from ase_vdwcomposite import CompositeCalculator, minimise, units  # noqa: E402
from ase_vdwcomposite.build import composite  # noqa: E402
from ase_vdwcomposite.frames import read_frame  # noqa: E402
from ase_vdwcomposite.protocols import Protocol, run_strain  # noqa: E402
from ase_vdwcomposite.rigid.equilibrium import lifted  # noqa: E402
from ase_vdwcomposite.rigid.minimise import blas_single_thread  # noqa: E402
from ase_vdwcomposite.rigid.newton.subproblem import (trust_region_step,  # noqa: E402
                                                      trust_region_step_cholesky)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--record", type=int, default=100,
                    help="trial steps whose subproblems to time")
    ap.add_argument("--baseline", metavar="REF", help="the commit REF's copy of this script "
                    "beside this one, concurrently, tables merged")
    argv = sys.argv[1:] if argv is None else list(argv)
    a = ap.parse_args(argv)
    if a.baseline:
        baselines.compare_outputs(__file__, argv, a.baseline, drop=("--record",))
        return
    atoms = composite([(25, 15), (25, 5)], radius=units.PAPER_RADIUS, fraction=0.30, seed=1)
    tmp = Path(tempfile.mkdtemp())
    print("| cutoff | wall s | minimisation s | Newton iterations |\n|---|---|---|---|")
    times = {}
    for cutoff in (8000.0, 4000.0):
        path = tmp / f"c{cutoff:g}.traj"
        t0 = time.perf_counter()
        run_strain(atoms, path, Protocol.paper(), calculator={"cutoff": cutoff},
                   method="newton", stop_after=a.steps, progress=False)
        wall = time.perf_counter() - t0
        frames = [read_frame(path, k, rigid=False, state=True) for k in range(a.steps + 1)]
        mt = sum(f.info["minimise_time"] for f in frames)
        nit = sum(f.info["nit"] for f in frames)
        times[cutoff] = wall
        print(f"| {cutoff / 10:g} nm | {wall:.1f} | {mt:.1f} | {nit} |")
    print(f"\n800 nm / 400 nm wall time: {times[8000.0] / times[4000.0]:.2f}\n")

    recorded = []

    def record(newton):  # the subproblem the next trial step solves
        if len(recorded) < a.record:
            recorded.append((lifted(newton.model, newton.zero), newton.g.copy(),
                             newton.radius))

    start = atoms.copy()
    start.calc = CompositeCalculator(cutoff=4000.0)
    minimise(start, method="newton", maxiter=a.record, trial_callback=record)
    with blas_single_thread():
        rows = {}
        for name, fn in (("eigh", lambda h, g, r: trust_region_step(*np.linalg.eigh(h), g, r)),
                         ("cholesky", trust_region_step_cholesky)):
            fn(*recorded[0])
            t0 = time.perf_counter()
            rows[name] = [fn(h, g, r).predicted for h, g, r in recorded]
            rows[name + " ms"] = 1e3 * (time.perf_counter() - t0) / len(recorded)
    diff = np.max(np.abs(np.subtract(rows["eigh"], rows["cholesky"]))
                  / np.abs(rows["eigh"]))
    print(f"{len(recorded)} subproblems of the start's minimisation ({recorded[0][0].shape[0]} "
          f"coordinates): eigh {rows['eigh ms']:.2f} ms, cholesky {rows['cholesky ms']:.2f} ms "
          f"per call (ratio {rows['eigh ms'] / rows['cholesky ms']:.2f}); largest relative "
          f"difference of the predicted decrease {diff:.1e}")


if __name__ == "__main__":
    main()
