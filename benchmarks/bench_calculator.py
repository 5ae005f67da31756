"""Energy+forces and energy+forces+Hessian cost of CompositeCalculator against LAMMPS.

For 2D scenes at the paper's density (26 % area fraction, 15- and 5-particle aggregates) of
500, 5 000 and 50 000 particles, at the paper's cutoff (8000 Å) and a short one, times on one
thread (min over repeats, neighbour list built once beforehand):

* ours: energy+forces (E+F), and E+F+Hessian (as a ratio to E+F);
* LAMMPS ``pair_style colloid`` (plain cutoff) on the same configuration, in the same run;
* the neighbour-list build (cell lists, aggregate unwrapping and validation);
* what a user sees: ``atoms.get_forces()`` after ``atoms.set_positions`` (one particle moved by
  1e-3 Å, so the calculator recomputes), bare (``ASE``) and with
  :class:`~ase_vdwcomposite.RigidAggregates` attached (``rigid``: the rigid fit, the force
  projection and the copies ASE makes), as ratios to LAMMPS.

Both codes use the same neighbour skin (``--skin``, default LAMMPS's 2 Å).

"per pair" divides by the number of pairs within the cutoff.  Run:

    python benchmarks/bench_calculator.py [--sizes 500 5000 50000] [--repeat 5]
"""
import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from ase_vdwcomposite import CompositeCalculator, RigidAggregates  # noqa: E402
from ase_vdwcomposite.build import random_composite  # noqa: E402
from ase_vdwcomposite.geometry import Scene  # noqa: E402


def best_time(fn, repeat, min_time=0.2):
    """Smallest mean wall time of ``fn()`` over ``repeat`` batches of ≥ min_time seconds."""
    fn()
    best = np.inf
    for _ in range(repeat):
        k, t0 = 0, time.perf_counter()
        while True:
            fn()
            k += 1
            t = time.perf_counter() - t0
            if t >= min_time:
                break
        best = min(best, t / k)
    return best


def pairs_within(nl, positions, cell, rc):
    d = positions[nl.j_p] + nl.offset_pc - positions[nl.i_p]
    return int(np.count_nonzero(np.einsum("ij,ij->i", d, d) < rc * rc))


def run(sizes, cutoffs, repeat, lammps=True, skin=2.0):
    rows = []
    for n in sizes:
        nagg = max(2, n // 10)
        atoms = random_composite([15] * (nagg // 2) + [5] * (nagg - nagg // 2),
                                 area_fraction=0.26, seed=1)
        for rc in cutoffs:
            calc = CompositeCalculator(cutoff=rc, cutoff_mode="truncate", skin=skin)
            atoms.calc = calc
            atoms.get_forces()
            term = calc.terms[0]
            scene = Scene.from_atoms(atoms)
            nl = term.neighbours
            npair = pairs_within(nl, scene.positions, scene.cell, rc)
            lmp = None
            if lammps:
                from ase_vdwcomposite.testing.lammps import LammpsColloid
                lmp = LammpsColloid(atoms, calc.radius_for(atoms), calc.parameters["sigma"],
                                    calc.parameters["hamaker"], rc, skin=skin)
                steps = max(2, int(2e6 / max(npair, 1)))
            # interleave ours and LAMMPS so that both see the same machine load; keep minima
            t_ef = t_efh = t_lmp = np.inf
            for _ in range(repeat):
                t_ef = min(t_ef, best_time(lambda: term.compute(scene, forces=True), 1))
                if lmp is not None:
                    t_lmp = min(t_lmp, lmp.time_per_evaluation(steps))
                t_efh = min(t_efh, best_time(
                    lambda: term.compute(scene, forces=True, hessian=True), 1))
            if lmp is not None:
                lmp.close()
            else:
                t_lmp = np.nan

            def rebuild():
                nl._state = None
                nl.update(scene.positions, scene.cell, scene.pbc, scene.tags)

            t_nl = best_time(rebuild, max(1, repeat // 2))
            t_ase = ase_path(atoms, rc, skin, rigid=False, repeat=repeat)
            t_rig = ase_path(atoms, rc, skin, rigid=True, repeat=repeat)
            rows.append(dict(n=len(atoms), rc=rc, pairs=npair, ef=t_ef, efh=t_efh, nl=t_nl,
                             lmp=t_lmp, ase=t_ase, rigid=t_rig))
            r = rows[-1]
            print(f"{r['n']:>6d} {rc:>7.0f} {npair:>9d} {1e3 * t_ef:>9.3f} "
                  f"{1e9 * t_ef / npair:>7.1f} {1e9 * t_lmp / npair:>7.1f} "
                  f"{t_ef / t_lmp:>6.2f} {1e3 * t_efh:>9.3f} {t_efh / t_ef:>6.2f} "
                  f"{1e3 * t_nl:>8.2f} {t_ase / t_lmp:>6.2f} {t_rig / t_lmp:>6.2f}", flush=True)
    return rows


def ase_path(atoms, rc, skin, rigid, repeat):
    """Best time of ``atoms.get_forces()`` after a move through ``set_positions``, s."""
    a = atoms.copy()
    if rigid:
        RigidAggregates.attach(a)
    a.calc = CompositeCalculator(cutoff=rc, cutoff_mode="truncate", skin=skin)
    a.get_forces()
    sign = [1.0]

    def move():
        sign[0] = -sign[0]
        p = a.get_positions()
        p[0, 0] += sign[0] * 1e-3
        a.set_positions(p)

    best = np.inf
    for _ in range(max(repeat, 1) * 4):
        move()
        t0 = time.perf_counter()
        a.get_forces()
        best = min(best, time.perf_counter() - t0)
    return best


HEADER = (f"{'N':>6} {'rc/Å':>7} {'pairs':>9} {'EF/ms':>9} {'ns/pr':>7} {'LMP':>7} "
          f"{'EF/LMP':>6} {'EFH/ms':>9} {'EFH/EF':>6} {'NL/ms':>8} {'ASE/L':>6} {'rig/L':>6}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 5000, 50000])
    ap.add_argument("--cutoffs", type=float, nargs="+", default=[8000.0, 3000.0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--skin", type=float, default=2.0,
                    help="neighbour skin of both codes, Å (default 2, LAMMPS metal default; "
                         "the calculator's own default is 5 %% of the cutoff)")
    ap.add_argument("--no-lammps", action="store_true")
    a = ap.parse_args(argv)
    print(f"one thread; 2D, 26 % area fraction; skin {a.skin:g} Å for both codes; ns/pr and "
          "LMP: ns per pair within the cutoff")
    print(HEADER)
    run(a.sizes, a.cutoffs, a.repeat, lammps=not a.no_lammps, skin=a.skin)


if __name__ == "__main__":
    main()
