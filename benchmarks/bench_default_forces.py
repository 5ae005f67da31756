"""What a user's ``atoms.get_forces()`` costs at the default model, against LAMMPS at the paper's.

A 2D scene of 5 000 particles (the paper's mixture × 10: 250 aggregates of 15 and 250 of 5 DLA
particles, 30 % area fraction, seed 1).  In one run, interleaved so that both see the same
machine load, best of ``--repeat``:

* ``atoms.get_forces()`` after ``atoms.set_positions`` (one particle moved by 1e-3 Å, so the
  calculator recomputes), with a fresh ``CompositeCalculator()`` — the default ``"auto"``
  cutoff — and with the paper's model (800 nm, plain truncation) for comparison;
* LAMMPS ``pair_style colloid`` at 800 nm on the same configuration (its own ``run 0``
  evaluations, neighbour skin 2 Å).

The force error of the default against the paper's model is stated per particle (largest and
RMS |ΔF|, eV/Å) beside the RMS force itself.  Run:

    python benchmarks/bench_default_forces.py [--repeat 5] [--size 10]
"""
import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from ase_vdwcomposite import CompositeCalculator, units  # noqa: E402
from ase_vdwcomposite.build import composite  # noqa: E402

PAPER = dict(cutoff=units.PAPER_CUTOFF, cutoff_mode="truncate")


def user_forces(atoms, params, repeat):
    """Best time of ``atoms.get_forces()`` after a move through ``set_positions``, s, and the
    forces of the unmoved scene."""
    a = atoms.copy()
    a.calc = CompositeCalculator(**params)
    forces = a.get_forces().copy()
    sign = [1.0]
    best = np.inf
    for _ in range(repeat):
        sign[0] = -sign[0]
        p = a.get_positions()
        p[0, 0] += sign[0] * 1e-3
        a.set_positions(p)
        t0 = time.perf_counter()
        a.get_forces()
        best = min(best, time.perf_counter() - t0)
    return best, forces, a.calc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--size", type=int, default=10, help="copies of the paper's mixture (10)")
    a = ap.parse_args(argv)
    from ase_vdwcomposite.testing.lammps import LammpsColloid

    atoms = composite([(25 * a.size, 15), (25 * a.size, 5)], radius=units.PAPER_RADIUS,
                      fraction=0.30, seed=1)
    t_auto = t_paper = t_lmp = np.inf
    for _ in range(a.repeat):  # interleaved
        t, f_auto, calc = user_forces(atoms, {}, 4)
        t_auto = min(t_auto, t)
        t, f_paper, _ = user_forces(atoms, PAPER, 4)
        t_paper = min(t_paper, t)
        lmp = LammpsColloid(atoms, units.PAPER_RADIUS, units.PAPER_SIGMA, units.PAPER_HAMAKER,
                            PAPER["cutoff"], skin=2.0)
        t_lmp = min(t_lmp, lmp.time_per_evaluation(20))
        lmp.close()
    err = np.linalg.norm(f_auto - f_paper, axis=1)
    rms = float(np.sqrt(np.mean(np.sum(f_paper**2, axis=1))))
    rc = calc.cutoff_for(atoms)
    print(f"2D, {len(atoms)} particles, 30 % area fraction; one thread; best of {a.repeat}\n")
    print("| what | cutoff | ms | × LAMMPS 800 nm |\n|---|---|---|---|")
    print(f"| `atoms.get_forces()`, default `CompositeCalculator()` | {rc / units.nm:g} nm "
          f"({calc.parameters['cutoff_mode']}, auto) | {1e3 * t_auto:.2f} | "
          f"{t_auto / t_lmp:.3f} |")
    print(f"| `atoms.get_forces()`, the paper's model | 800 nm (truncate) | "
          f"{1e3 * t_paper:.2f} | {t_paper / t_lmp:.3f} |")
    print(f"| LAMMPS `pair_style colloid` | 800 nm (truncate) | {1e3 * t_lmp:.2f} | 1 |")
    print(f"\nforce error of the default against the paper's model: largest "
          f"{err.max():.2e} eV/Å, RMS {np.sqrt(np.mean(err**2)):.2e} eV/Å per particle "
          f"(RMS force {rms:.3g} eV/Å)")


if __name__ == "__main__":
    main()
