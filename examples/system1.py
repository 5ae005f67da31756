"""The paper's System 1 before and after van der Waals equilibration (its Figure 2).

Builds 25 DLA aggregates of 15 particles and 25 of 5 by random sequential adsorption in a
3900 nm periodic square, minimises the energy over rigid-body coordinates to ‖g‖ ≤ 0.01 eV/Å,
writes both frames to a trajectory, prints the network measures and draws the two structures.

    python examples/system1.py [--seed 2] [--out system1.png] [--traj system1.traj]
"""
import argparse
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from ase.io import Trajectory  # noqa: E402

from ase_vdwcomposite import CompositeCalculator, minimise, units  # noqa: E402
from ase_vdwcomposite.analysis import Threshold, network_measures  # noqa: E402
from ase_vdwcomposite.build import composite  # noqa: E402
from ase_vdwcomposite.plotting import plot_structure  # noqa: E402


def describe(label, atoms):
    m = network_measures(atoms, conduction=Threshold(3 * units.nm))
    print(f"{label:<10} E = {atoms.get_potential_energy():10.3f} eV   k̄ = {m['kbar']:.3f}   "
          f"ρ̄ = {m['rhobar']:.3e} 1/Å   components {m['n_components']}")
    return m


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--gtol", type=float, default=0.01, help="eV/Å (default 0.01)")
    ap.add_argument("--out", default="system1.png", help="figure (PNG or PDF)")
    ap.add_argument("--traj", default="system1.traj", help="trajectory of start and end")
    a = ap.parse_args(argv)

    t0 = time.perf_counter()
    atoms = composite([(25, 15), (25, 5)], radius=units.PAPER_RADIUS,
                      cell=[3900 * units.nm, 3900 * units.nm], seed=a.seed)
    print(f"built {len(atoms)} particles in 50 aggregates, area fraction "
          f"{atoms.info['fraction']:.3f}, in {time.perf_counter() - t0:.2f} s")
    atoms.calc = CompositeCalculator()  # the paper's parameters, 800 nm cutoff
    start = atoms.copy()
    start.calc = CompositeCalculator()
    describe("start", start)
    with Trajectory(a.traj, "w") as traj:
        traj.write(atoms)
        res = minimise(atoms, gtol=a.gtol)
        traj.write(atoms)
    print(res)
    describe("minimised", atoms)

    fig, axes = plt.subplots(1, 2, figsize=(11, 5.6))
    plot_structure(start, ax=axes[0], title="random sequential adsorption")
    plot_structure(atoms, ax=axes[1], title=f"after minimisation (‖g‖ ≤ {a.gtol:g} eV/Å)")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out} and {a.traj} (view: vdwcomposite view {a.traj})")


if __name__ == "__main__":
    main()
