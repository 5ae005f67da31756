"""System 1 equilibrated from 20 RSA starts (seeds 0–19) to ‖g‖ ≤ 0.01 eV/Å with the default
minimiser: wall time, iterations, energy and network measures per seed, and their spread.

    python benchmarks/bench_system1_seeds.py [--seeds 20] [--method newton] [--cutoff 800]
"""
import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from ase_vdwcomposite import CompositeCalculator, minimise, units  # noqa: E402
from ase_vdwcomposite.analysis import Threshold, network_measures  # noqa: E402
from ase_vdwcomposite.build import composite  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--method", default="auto")
    ap.add_argument("--gtol", type=float, default=0.01)
    ap.add_argument("--cutoff", type=float, default=800.0, help="nm")
    a = ap.parse_args()
    warm = composite([(2, 3)], cell=[9000.0, 9000.0], seed=1)
    warm.calc = CompositeCalculator(cutoff=a.cutoff * units.nm)
    minimise(warm, gtol=1.0, method=a.method, maxiter=2)
    print("| seed | status | iterations | wall s | E eV | k̄ | ρ̄ (Å⁻¹) |")
    print("|---|---|---|---|---|---|---|")
    rows = []
    for seed in range(a.seeds):
        atoms = composite([(25, 15), (25, 5)], cell=[39000.0, 39000.0], seed=seed)
        atoms.calc = CompositeCalculator(cutoff=a.cutoff * units.nm)
        res = minimise(atoms, gtol=a.gtol, method=a.method, maxiter=20000)
        m = network_measures(atoms, Threshold(30.0))
        rows.append((res.converged, res.nit, res.wall_time, res.energy, m["kbar"], m["rhobar"]))
        print(f"| {seed} | {res.status} | {res.nit} | {res.wall_time:.2f} | {res.energy:.1f} | "
              f"{m['kbar']:.3f} | {m['rhobar']:.3g} |", flush=True)
    r = np.array(rows, dtype=float)
    sem = r.std(axis=0, ddof=1) / np.sqrt(len(r))
    print(f"\nconverged {int(r[:, 0].sum())}/{len(r)}; iterations median {np.median(r[:, 1]):.0f} "
          f"(min {r[:, 1].min():.0f}, max {r[:, 1].max():.0f}); wall s mean {r[:, 2].mean():.2f} "
          f"± {sem[2]:.2f}, median {np.median(r[:, 2]):.2f}, total {r[:, 2].sum():.1f}; "
          f"k̄ {r[:, 4].mean():.3f} ± {sem[4]:.3f}; ρ̄ {r[:, 5].mean():.3g} ± {sem[5]:.2g}")


if __name__ == "__main__":
    main()
