"""Example figures of the network analysis (written next to this script, PNG and PDF).

The trajectories are *not* simulations: the paper's strain protocol (20 s ramp to 50 %, 120 s
hold, 20 s release, 120 s hold; isochoric diag(λ, 1/λ)) is applied affinely to the aggregate
centres of random System-1 structures (orientations kept, no re-minimisation, so holds are flat
and compressed aggregates may overlap, which the Threshold models count as contacts).  They
show what the analysis and plots produce, not the paper's physics.

    python docs/figures/make_analysis_figures.py [--seeds 4] [--outdir docs/figures]
"""
import argparse
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent / "benchmarks"))

from bench_analysis import affine_trajectory  # noqa: E402

from ase_vdwcomposite.analysis import Threshold, analyze_ensemble  # noqa: E402
from ase_vdwcomposite.plotting import (measure_figure, save_figure,  # noqa: E402
                                       structure_figure)
from ase_vdwcomposite.build import random_composite  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--outdir", type=Path, default=HERE)
    a = ap.parse_args(argv)
    models = [Threshold(30.0), Threshold(100.0), Threshold(1000.0)]
    with tempfile.TemporaryDirectory() as tmp:
        paths = [Path(tmp) / f"seed{s}.traj" for s in range(1, a.seeds + 1)]
        for s, p in enumerate(paths, start=1):
            affine_trajectory(p, seed=s)
        ens, _ = analyze_ensemble(paths, models)
    title = (f"System 1, the paper's strain protocol applied affinely (no re-minimisation), "
             f"{a.seeds} seeds: mean ± standard error; loading and unloading shaded")
    for measure, unit in (("inverse_kbar", None), ("rhobar", "1/Å")):
        fig = measure_figure(ens, measure, unit=unit, title=title,
                             titles=[f"Threshold {m.threshold / 10:g} nm" for m in models])
        for p in save_figure(fig, a.outdir / f"analysis_{measure}"):
            print(p)
    atoms = random_composite([15] * 25 + [5] * 25, area_fraction=0.26, seed=1)
    for p in save_figure(structure_figure(atoms, Threshold(1000.0)),
                         a.outdir / "analysis_structure"):
        print(p)


if __name__ == "__main__":
    main()
