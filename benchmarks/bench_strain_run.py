"""Whole strain runs of the paper's protocol with and without the ramp-step predictor, side by
side (two processes, one core each): Newton iterations per ramp step, jammed steps, minimisation
time of ramps and holds, and the wall time of the run.

System 1's mixture at each area fraction (seed 1), the "auto" cutoff, per-step gtol 0.01 eV/Å, the
start a verified minimum at 1e-5 eV/Å — the settings of ``vdwcomposite paper strain``.

``--baseline REF`` runs the commit REF's copy of this script beside this one, concurrently,
and merges their tables (``baselines.py``; four processes: use one fraction on two cores).

    python benchmarks/bench_strain_run.py [--fractions 0.22,0.30,0.38] [--seed 1]
    python benchmarks/bench_strain_run.py --fractions 0.30 --baseline REF
"""
import argparse
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from ase.io import Trajectory

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import baselines  # noqa: E402
from ase_vdwcomposite import units  # noqa: E402
from ase_vdwcomposite.build import composite  # noqa: E402
from ase_vdwcomposite.experiments.runs import PAPER_MIXTURE  # noqa: E402
from ase_vdwcomposite.protocols import Protocol, run_strain  # noqa: E402


def one(fraction, seed, predictor, folder):
    atoms = composite([list(m) for m in PAPER_MIXTURE], radius=units.PAPER_RADIUS,
                      fraction=fraction, seed=seed)
    path = Path(folder) / f"f{fraction:g}-s{seed}-p{int(predictor)}.traj"
    t0 = time.perf_counter()
    run_strain(atoms, path, Protocol.paper(), progress=False, predictor=predictor)
    wall = time.perf_counter() - t0
    with Trajectory(str(path)) as traj:
        info = [traj[k].info for k in range(len(traj))]
    nit = np.array([i["nit"] for i in info])
    mt = np.array([i["minimise_time"] for i in info])
    inc = np.array([i["deform_increments"] for i in info])
    ramp = np.r_[1:21, 141:161]
    hold = np.r_[21:141, 161:281]
    return dict(fraction=fraction, predictor=predictor, wall=wall, median=np.median(nit[ramp]),
                max=int(nit[ramp].max()), sum=int(nit[ramp].sum()),
                jammed=int((inc[ramp] > 1).sum()), most=int(inc[ramp].max()),
                ramp_s=mt[ramp].sum(), hold_s=mt[hold].sum(),
                hold_nit=np.median(nit[hold]), converged=sum(i["converged"] for i in info[1:]),
                energy=float(info[20]["energy_vdw"]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fractions", default="0.22,0.30,0.38")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--baseline", metavar="REF", help="the commit REF's copy of this script "
                    "beside this one, concurrently, tables merged")
    argv = sys.argv[1:] if argv is None else list(argv)
    a = ap.parse_args(argv)
    if a.baseline:
        baselines.compare_outputs(__file__, argv, a.baseline)
        return
    fractions = [float(f) for f in a.fractions.split(",")]
    folder = tempfile.mkdtemp()
    print("| area fraction | ramp start | ramp iterations median (max, sum of 40) | jammed ramp "
          "steps (most increments) | hold iterations median | minimisation s ramp / hold | "
          "run wall s | verified steps |\n|---|---|---|---|---|---|---|---|")
    with ProcessPoolExecutor(2) as pool:
        for f in fractions:
            jobs = [pool.submit(one, f, a.seed, p, folder) for p in (False, True)]
            rows = [j.result() for j in jobs]
            for r in rows:
                label = "affine + linear response" if r["predictor"] else "affine + pushes"
                print(f"| {f:.2f} | {label} | {r['median']:.0f} ({r['max']}, {r['sum']}) | "
                      f"{r['jammed']} ({r['most']}) | {r['hold_nit']:.0f} | "
                      f"{r['ramp_s']:.1f} / {r['hold_s']:.1f} | {r['wall']:.1f} | "
                      f"{r['converged']}/280 |", flush=True)
            print(f"| {f:.2f} | ratio | sum {rows[1]['sum'] / rows[0]['sum']:.2f} | | | "
                  f"ramp {rows[1]['ramp_s'] / rows[0]['ramp_s']:.2f} | "
                  f"{rows[1]['wall'] / rows[0]['wall']:.2f} | |", flush=True)


if __name__ == "__main__":
    main()
