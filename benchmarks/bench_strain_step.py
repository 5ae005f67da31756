"""Two levers of a strain step, measured: the van der Waals cutoff and the trust-region solver.

1. The first STEPS steps of the paper's protocol at 30 % (seed 1, newton) with the paper's
   800 nm cutoff and with the strain presets' 400 nm: wall time and Newton iterations.
2. The trust-region subproblems of one ramp step (recorded from the 400 nm run), solved again by
   the eigendecomposition (``trust_region_step``) and by Cholesky factorisations
   (``trust_region_step_cholesky``): time per call and the largest relative difference of the
   predicted model decrease.  BLAS limited to one thread, as in the minimiser.

    python benchmarks/bench_strain_step.py [--steps 30] [--record 15]
"""
import argparse
import importlib
import tempfile
import time
from pathlib import Path

import numpy as np

from ase_vdwcomposite import units
from ase_vdwcomposite.build import composite
from ase_vdwcomposite.frames import read_frame
from ase_vdwcomposite.protocols import Protocol, run_strain, step_frame
from ase_vdwcomposite.rigid.minimise import blas_single_thread

M = importlib.import_module("ase_vdwcomposite.rigid.minimise")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--record", type=int, default=15, help="ramp step whose subproblems to time")
    a = ap.parse_args(argv)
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
    solver = M.trust_region_step_cholesky

    def recording(h, g, r):
        recorded.append((h.copy(), g.copy(), r))
        return solver(h, g, r)

    M.trust_region_step_cholesky = recording
    try:
        step_frame(read_frame(tmp / "c4000.traj", a.record - 1, rigid=False, state=True), a.record)
    finally:
        M.trust_region_step_cholesky = solver
    with blas_single_thread():
        rows = {}
        for name, fn in (("eigh", lambda h, g, r: M.trust_region_step(*np.linalg.eigh(h), g, r)),
                         ("cholesky", solver)):
            fn(*recorded[0])
            t0 = time.perf_counter()
            rows[name] = [fn(h, g, r)[1] for h, g, r in recorded]
            rows[name + " ms"] = 1e3 * (time.perf_counter() - t0) / len(recorded)
    diff = np.max(np.abs(np.subtract(rows["eigh"], rows["cholesky"]))
                  / np.abs(rows["eigh"]))
    print(f"{len(recorded)} subproblems of step {a.record} ({recorded[0][0].shape[0]} "
          f"coordinates): eigh {rows['eigh ms']:.2f} ms, cholesky {rows['cholesky ms']:.2f} ms "
          f"per call (ratio {rows['eigh ms'] / rows['cholesky ms']:.2f}); largest relative "
          f"difference of the predicted decrease {diff:.1e}")


if __name__ == "__main__":
    main()
