"""One full paper-protocol strain run at 30 % area fraction, and its figure.

System 1 (25 × 15 + 25 × 5 DLA aggregates of R = 50 nm, cutoff 800 nm) built at 30 % area
fraction (seed 1), van der Waals equilibrated (newton, gtol 0.01 eV/Å), bonds created (horizon
300 nm, a_b = 5.23e5 Å², G∞ = 1 MPa, G₁ = 10 MPa, τ₁ = 1 s), then the paper's protocol: 50 %
isochoric uniaxial strain in 20 steps of 1 s, hold 120, release in 20, hold 120.

    python examples/strain_paper.py [run.traj] [--seed 1] [--fraction 0.30]

The run resumes if the trajectory exists (kill it and start again at will).  At the end it
prints the timing and writes ``docs/figures/strain_paper_30.png``: the total viscoelastic stress
Σ|σ_b| against time, with the applied strain.
"""
import argparse
import time
from pathlib import Path

import numpy as np

from ase_vdwcomposite import units
from ase_vdwcomposite.frames import read_frames
from ase_vdwcomposite.build import composite
from ase_vdwcomposite.protocols import Protocol, run_strain

ROOT = Path(__file__).resolve().parents[1]


def figure(path, png):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    info = [f.info for f in read_frames(path, rigid=False)]
    t = np.array([i["time"] for i in info])
    s = np.array([i["bond_stress_sum"] for i in info]) / units.MPa
    e = np.array([i["strain"] for i in info])
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    ax.plot(t, s, color="C0", lw=1.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("total bond stress Σ|σ_b| (MPa)", color="C0")
    ax2 = ax.twinx()
    ax2.plot(t, e, color="C1", lw=1.0, ls="--")
    ax2.set_ylabel("applied strain", color="C1")
    ax.set_title(f"paper protocol, 30 % area fraction, {info[0]['nbonds']} bonds", fontsize=10)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    return png


def summary(path):
    info = [f.info for f in read_frames(path, rigid=False)]
    steps = info[1:]
    tm = np.array([i["minimise_time"] for i in steps])
    nit = np.array([i["nit"] for i in steps])
    pushed = np.array([i["separation_pairs"] for i in steps])
    conv = sum(bool(i["converged"]) for i in steps)
    return (f"{len(info)} frames; minimisation per step: mean {tm.mean():.3f} s, median "
            f"{np.median(tm):.3f} s, max {tm.max():.3f} s, total {tm.sum():.1f} s; iterations "
            f"mean {nit.mean():.1f}, max {nit.max()}; {conv}/{len(steps)} converged; pairs "
            f"separated by the deformation: {pushed.sum()} in {np.count_nonzero(pushed)} steps; "
            f"file {Path(path).stat().st_size / 1e6:.1f} MB")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("output", nargs="?", default="strain_paper_30.traj")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--fraction", type=float, default=0.30)
    p.add_argument("--png", default=str(ROOT / "docs" / "figures" / "strain_paper_30.png"))
    args = p.parse_args()
    t0 = time.perf_counter()
    atoms = composite([(25, 15), (25, 5)], fraction=args.fraction, seed=args.seed)
    t_build = time.perf_counter() - t0
    res = run_strain(atoms, args.output, Protocol.paper(), resume=True)
    print(f"build {t_build:.1f} s; run {res.wall_time:.1f} s in this invocation; {res}")
    print(summary(args.output))
    print("figure:", figure(args.output, args.png))


if __name__ == "__main__":
    main()
