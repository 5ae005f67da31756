"""How the phenomena depend on the model's free scale: the bond cross-section a_b and horizon.

Runs the paper's strain protocol at one density for a few multiples of the default a_b (and
optionally other horizons) with the same seeds, measures the phenomena of each ensemble and
prints a Markdown table (also written to OUT/calibration.md).  Runs are shared with
``vdwcomposite paper`` when OUT is the same folder (the default a_b at 30 % *is* the strain
experiment's case).

    python examples/calibration.py [--out paper-results] [--seeds 4] [--factors 0.1,1,10]
                                   [--horizons 3000] [--fraction 0.30] [--steps 20,120,20,120]
"""
import argparse
import sys
from pathlib import Path

from ase_vdwcomposite import units
from ase_vdwcomposite.calculators.bonds import DEFAULT_BOND_AREA, DEFAULT_HORIZON
from ase_vdwcomposite.experiments.paper import DEFAULT_MODEL, Experiment, ensure_runs, ensure_tables
from ase_vdwcomposite.experiments.phenomena import Phases, phenomena
from ase_vdwcomposite.potentials.everaers import Everaers
from ase_vdwcomposite.potentials.prony import Prony


def _floats(text):
    return tuple(float(x) for x in text.split(","))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("paper-results"))
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--factors", type=_floats, default=(0.1, 1.0, 10.0),
                    help="multiples of the default bond cross-section")
    ap.add_argument("--horizons", type=_floats, default=(DEFAULT_HORIZON,), help="Å")
    ap.add_argument("--start-gtols", type=_floats, default=(),
                    help="also run the default bonds from starts equilibrated to these ‖g‖, eV/Å")
    ap.add_argument("--fraction", type=float, default=0.30)
    ap.add_argument("--steps", type=lambda s: tuple(int(x) for x in s.split(",")),
                    default=(20, 120, 20, 120))
    ap.add_argument("--workers", type=int)
    a = ap.parse_args(argv)

    pot = Everaers(units.PAPER_RADIUS, units.PAPER_SIGMA, units.PAPER_HAMAKER)
    r = pot.minimum()[0]
    f_vdw = max(abs(pot.first_derivative(r + x)) for x in [i * 0.01 for i in range(1, 300)])
    prony = Prony.from_mpa(1.0, [10.0], [1.0])  # the paper's G∞ = 1 MPa, G₁ = 10 MPa, τ₁ = 1 s
    g_inf, g0 = prony.g_inf, prony.g_inf + sum(prony.g_k)
    phases = Phases.from_steps(a.steps)
    label = DEFAULT_MODEL.label
    rows = ["| a_b (Å²) | × default | horizon (Å) | start gtol (eV/Å) | relaxed bond force at "
            "50 % / max vdW | instantaneous / max vdW | seeds | k̄ at start | rise of ρ̄ (peak "
            "in the ramp) | ρ̄(ramp end)/ρ̄(0) | decay in hold 1 | τ ρ̄ (s) | τ stress (s) | "
            "secondary peak |", "|---" * 14 + "|"]
    cases = [(f, h, None) for h in a.horizons for f in a.factors]
    cases += [(1.0, DEFAULT_HORIZON, g) for g in a.start_gtols]
    for factor, horizon, start in cases:
        area = factor * DEFAULT_BOND_AREA
        extra = {} if start is None else {"start_gtol": start}
        exp = Experiment("strain", out=a.out, fractions=(a.fraction,),
                         seeds=tuple(range(1, a.seeds + 1)), steps=a.steps,
                         workers=a.workers, case=dict(area=area, horizon=horizon, **extra))
        runs, failed = ensure_runs(exp)
        tables, failed_analysis = ensure_tables(exp, runs, {label: DEFAULT_MODEL}, label)
        for key, msg in (failed | failed_analysis).items():
            print(f"FAILED {key}: {msg.splitlines()[0]}", file=sys.stderr)
        if not tables:
            rows.append(f"| {area:.3g} | {factor:g} | {horizon:g} | {start or '–'} | every run "
                        "failed |" + " |" * 10)
            continue
        p = phenomena(list(tables.values()), f"{label}:rhobar", phases)
        k0 = [t[f"{label}:kbar"][0] for t in tables.values()]
        rows.append(
            f"| {area:.3g} | {factor:g} | {horizon:g} | {start or '–'} | "
            f"{0.5 * g_inf * area / f_vdw:.3g} | {0.5 * g0 * area / f_vdw:.3g} | {p.runs} | "
            f"{sum(k0) / len(k0):.2f} | {p.rise.value:.3g} (×10^±{p.rise.error:.2g}) | "
            f"{p.ramp_end.value:.3g} (×10^±{p.ramp_end.error:.2g}) | {p.decay} | {p.tau} | "
            f"{p.tau_stress} | {p.peak} |")
    text = "\n".join(rows)
    print(text)
    (a.out / "calibration.md").write_text(
        f"Bond calibration at area fraction {a.fraction:.2f}, steps {a.steps}, threshold 3 nm; "
        f"largest vdW attraction {f_vdw:.4g} eV/Å.\n\n{text}\n")


if __name__ == "__main__":
    main()
