"""The per-step tolerance of the strain study, judged by its error against the tightest setting.

The paper's protocol at two densities (20 seeds each, starts verified minima at 1e-5 eV/Å),
with every step a verified minimum at per-step gtol 1e-2, 1e-3, 1e-4 and 1e-5 eV/Å (the
tightest, the reference).  Printed per density and setting:

- the largest deviation over time of the ensemble means of k̄, log10 ρ̄ and the bond stress
  Σ|σ_b| (MPa) from the reference, absolute and in units of the reference's SEM at that time;
- the phenomena (rise, ramp end, decay, secondary peak, τ of ρ̄ and of the stress) with their
  errors, and each one's deviation from the reference in units of the combined error;
- the members' wall time (strain runs, one core each) and the mean per-step iterations.

Runs go to ``--out/runs`` keyed by their settings, so a rerun reuses them (and a
``vdwcomposite paper strain --out`` folder with the same settings supplies the gtol 0.01 runs).

    python benchmarks/bench_step_tolerance.py [--out /work/full-study/out] [--fractions 0.30,0.38]
        [--gtols 1e-2,1e-3,1e-4,1e-5] [--seeds 20]
"""
import argparse
import json
from pathlib import Path

import numpy as np

from ase_vdwcomposite.experiments.paper import (DEFAULT_MODEL, Experiment, ensure_runs,
                                                ensure_tables, summary_table)
from ase_vdwcomposite.experiments.phenomena import Phases, phenomena, stress_time_constant

CURVES = (("kbar", "k̄"), ("log10_rhobar", "log10 ρ̄"), ("stress", r"Σ\|σ_b\| MPa"))
PHEN = (("rise", "rise"), ("ramp_end", "ramp end"), ("decay", "decay"), ("peak", "peak"))


def setting(out, fractions, gtol, seeds):
    exp = Experiment("strain", out=Path(out), fractions=tuple(fractions),
                     seeds=tuple(range(1, seeds + 1)), case=dict(gtol=gtol), progress=False)
    runs, failed = ensure_runs(exp)
    if failed:
        raise RuntimeError(f"gtol {gtol:g}: failed members {sorted(failed)}")
    label = DEFAULT_MODEL.label
    tables, failed = ensure_tables(exp, runs, {label: DEFAULT_MODEL}, label)
    if failed:
        raise RuntimeError(f"gtol {gtol:g}: failed analyses {sorted(failed)}")
    phases = Phases.from_steps(exp.steps)
    out = {}
    for case in exp.cases():
        per = [tables[case, s] for s in exp.seeds]
        wall = sum(float(json.loads(runs[case, s].with_suffix(".done.json").read_text())
                         ["wall_time"]) for s in exp.seeds)
        tau_s = stress_time_constant(per, phases)
        out[case.fraction] = dict(summary=summary_table(per, label),
                                  phen=phenomena(per, f"{label}:rhobar", phases,
                                                 tau_stress=tau_s),
                                  wall=wall, nit=float(np.mean([np.mean(t["nit"][1:])
                                                                for t in per])))
    return out


def _dev(value, err, ref, ref_err):
    comb = np.hypot(err, ref_err)
    return (value - ref) / comb if comb > 0 else np.nan


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="tolerance-results")
    ap.add_argument("--fractions", default="0.30,0.38")
    ap.add_argument("--gtols", default="1e-2,1e-3,1e-4,1e-5")
    ap.add_argument("--seeds", type=int, default=20)
    a = ap.parse_args(argv)
    fractions = [float(f) for f in a.fractions.split(",")]
    gtols = [float(g) for g in a.gtols.split(",")]
    results = {g: setting(a.out, fractions, g, a.seeds) for g in gtols}
    ref_g = min(gtols)
    for f in fractions:
        ref = results[ref_g][f]
        print(f"\n### area fraction {f:.2f} ({a.seeds} seeds; reference gtol {ref_g:g} eV/Å)\n")
        print("| gtol eV/Å | run time s (sum of members) | iterations per step (mean) | "
              + " | ".join(f"max Δ {n} (in SEM)" for _, n in CURVES) + " |")
        print("|---|---|---|" + "---|" * len(CURVES))
        for g in gtols:
            r = results[g][f]
            cells = []
            for key, _ in CURVES:
                d = r["summary"][key] - ref["summary"][key]
                sem = ref["summary"][f"{key}_sem"]
                with np.errstate(divide="ignore", invalid="ignore"):
                    z = np.abs(d) / sem
                ok = np.isfinite(d)
                zmax = np.nanmax(z[ok & np.isfinite(z)], initial=0.0)
                cells.append(f"{np.abs(d[ok]).max():.3g} ({zmax:.2f})" if ok.any() else "—")
            print(f"| {g:g} | {r['wall']:.0f} | {r['nit']:.1f} | " + " | ".join(cells) + " |")
        print("\n| gtol eV/Å | " + " | ".join(n for _, n in PHEN)
              + " | τ ρ̄ s | τ stress s | largest deviation (combined errors) |")
        print("|---|" + "---|" * (len(PHEN) + 3))
        p0 = ref["phen"]
        for g in gtols:
            p = results[g][f]["phen"]
            cells, devs = [], []
            for key, _ in PHEN:
                e, e0 = getattr(p, key), getattr(p0, key)
                cells.append(f"{e.value:.3g} ± {e.error:.2g}")
                if key in ("rise", "ramp_end"):  # geometric: errors in log10
                    devs.append(_dev(np.log10(e.value), e.error, np.log10(e0.value), e0.error))
                else:
                    devs.append(_dev(e.value, e.error, e0.value, e0.error))
            for tc, tc0 in ((p.tau, p0.tau), (p.tau_stress, p0.tau_stress)):
                cells.append(f"{tc.tau:.3g} ± {tc.tau_error:.2g}")
                devs.append(_dev(tc.tau, tc.tau_error, tc0.tau, tc0.tau_error))
            worst = np.nanmax(np.abs(np.array(devs, dtype=float))) if g != ref_g else 0.0
            print(f"| {g:g} | " + " | ".join(cells) + f" | {worst:.2f} |")


if __name__ == "__main__":
    main()
