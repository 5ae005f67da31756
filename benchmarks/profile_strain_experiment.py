"""Where the time of a strain experiment goes, from its run files (no recomputation).

For every case folder under OUT/runs: runs, wall time per run (from the members' done markers),
and its split into the equilibration, the minimisations of the ramp steps and of the hold steps
(from the frames' ``minimise_time``; "ramp" counts every step that changes the strain, the
release too) and the rest (reading and writing frames, rebuilding the calculator, deforming,
advancing the bonds — and a ``start_gtol`` pre-equilibration, which no frame times), with
Newton iterations per step.  A resumed run's marker times only its last invocation.

    python benchmarks/profile_strain_experiment.py [OUT]     (default paper-results)
"""
import json
import sys
from pathlib import Path

import numpy as np
from ase.io import Trajectory


def profile_run(traj):
    with Trajectory(str(traj)) as t:
        info = [t[k].info for k in range(len(t))]
    strain = np.array([i["strain"] for i in info])
    mt = np.array([i["minimise_time"] for i in info])
    nit = np.array([i["nit"] for i in info])
    ramp = np.flatnonzero(np.abs(np.diff(strain)) > 1e-12) + 1
    hold = np.setdiff1d(np.arange(1, len(info)), ramp)
    return dict(eq=mt[0], ramp=mt[ramp].sum(), hold=mt[hold].sum(), nit_ramp=nit[ramp].mean(),
                nit_hold=nit[hold].mean(), ms_per_it=1e3 * mt[1:].sum() / max(nit[1:].sum(), 1),
                steps=len(info) - 1)


def main(argv=None):
    out = Path((argv or sys.argv[1:] or ["paper-results"])[0])
    print("| case | runs | wall s/run (mean, max) | equilibration | ramp minimisation | "
          "hold minimisation | rest | Newton it./ramp step | it./hold step | "
          "ms/iteration |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    total = 0.0
    for case in sorted((out / "runs").iterdir()):
        rows, walls = [], []
        for traj in sorted(case.glob("seed*.traj")):
            marker = traj.with_suffix(".done.json")
            if not marker.exists():
                continue
            walls.append(json.loads(marker.read_text())["wall_time"])
            rows.append(profile_run(traj))
        if not rows:
            continue
        total += sum(walls)
        w = np.mean(walls)
        m = {k: np.mean([r[k] for r in rows]) for k in rows[0]}
        rest = w - m["eq"] - m["ramp"] - m["hold"]
        print(f"| {case.name} | {len(rows)} | {w:.1f}, {max(walls):.1f} | {m['eq']:.1f} s "
              f"({m['eq'] / w:.0%}) | {m['ramp']:.1f} s ({m['ramp'] / w:.0%}) | {m['hold']:.1f} s "
              f"({m['hold'] / w:.0%}) | {rest:.1f} s ({rest / w:.0%}) | {m['nit_ramp']:.0f} | "
              f"{m['nit_hold']:.1f} | {m['ms_per_it']:.2f} |")
    print(f"\nsum of member wall times: {total:.0f} s ({total / 60:.1f} min of one core)")


if __name__ == "__main__":
    main()
