"""Build a small periodic 2D composite, compute energy, forces, stress and Hessian, time them,
and draw the configuration with the force on every particle.

    python examples/small_periodic.py [--out small_periodic.png]
"""
import argparse
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PatchCollection  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from ase_vdwcomposite import CompositeCalculator, units  # noqa: E402
from ase_vdwcomposite.build import random_composite  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="small_periodic.png", help="figure file (PNG)")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)

    # the paper's System 1: 25 aggregates of 15 particles + 25 of 5, 26 % area fraction
    t0 = time.perf_counter()
    atoms = random_composite([15] * 25 + [5] * 25, radius=units.PAPER_RADIUS,
                             area_fraction=0.26, seed=a.seed)
    t_build = time.perf_counter() - t0
    atoms.calc = CompositeCalculator()  # paper parameters, 800 nm cutoff, smooth truncation
    t0 = time.perf_counter()
    e = atoms.get_potential_energy()
    f = atoms.get_forces()
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    n = 20
    for _ in range(n):
        atoms.positions[0, 0] += 1e-3  # defeat the cache: a real re-evaluation each time
        atoms.get_forces()
    t_ef = (time.perf_counter() - t0) / n
    atoms.calc.get_property("hessian", atoms)  # first call: loads the kernels, builds the pattern
    atoms.positions[0, 0] += 1e-3
    t0 = time.perf_counter()
    hess = atoms.calc.get_property("hessian", atoms)
    t_h = time.perf_counter() - t0
    stress = atoms.get_stress()
    lx, ly = atoms.cell.lengths()[:2]
    print(f"{len(atoms)} particles in {len(set(atoms.get_tags()))} aggregates, "
          f"cell {lx / 10:.0f} nm x {ly / 10:.0f} nm (built in {t_build:.2f} s)")
    print(f"energy          {e:.6f} eV")
    print(f"max |force|     {np.linalg.norm(f, axis=1).max():.4e} eV/Å")
    print(f"stress xx yy xy {stress[0]:.4e} {stress[1]:.4e} {stress[5]:.4e} eV/Å³ "
          f"(V = area × {atoms.cell[2, 2]:.0f} Å)")
    print(f"Hessian         {hess.shape[0]}x{hess.shape[1]} BSR, {hess.nnz} stored entries")
    print(f"timing          first call {t_first:.3f} s (numba loads its cache, or compiles "
          "on the very first run), "
          f"energy+forces {1e3 * t_ef:.2f} ms, Hessian {1e3 * t_h:.2f} ms")

    fig, ax = plt.subplots(figsize=(6, 6))
    tags = atoms.get_tags()
    R = units.PAPER_RADIUS
    for shift in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1])).reshape(2, -1).T:
        off = shift @ atoms.cell[:2, :2]
        pos = atoms.positions[:, :2] % [lx, ly] + off
        keep = np.all((pos > -R) & (pos < [lx + R, ly + R]), axis=1)
        pc = PatchCollection([Circle(p, R) for p in pos[keep]], cmap="tab20",
                             edgecolor="k", linewidth=0.2)
        pc.set_array(tags[keep] % 20)
        pc.set_clim(0, 19)  # the same colour for an aggregate in every periodic copy
        ax.add_collection(pc)
    fmag = np.linalg.norm(f[:, :2], axis=1)
    pos = atoms.positions[:, :2] % [lx, ly]
    # forces span decades: arrow length ∝ (|F|/max|F|)^(1/4), direction of F
    length = (fmag / fmag.max()) ** 0.25 / np.maximum(fmag, 1e-300)
    ax.quiver(pos[:, 0], pos[:, 1], f[:, 0] * length, f[:, 1] * length, color="k",
              scale=25, width=0.002)
    ax.set_xlim(0, lx)
    ax.set_ylim(0, ly)
    ax.set_aspect("equal")
    ax.set_title(f"System 1 start: E = {e:.3f} eV\narrows: van der Waals force, length ∝ |F|^(1/4)")
    ax.set_xlabel("x / Å")
    ax.set_ylabel("y / Å")
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"figure          {a.out}")


if __name__ == "__main__":
    main()
