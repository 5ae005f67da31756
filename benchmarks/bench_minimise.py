"""Cutoff and method study of the rigid-body minimisers on the paper's System 1, by
continuation: every state where ‖g‖ first falls below a gtol is continued with ``newton`` to
gtol/10, and its energy is compared under the paper's 800 nm cutoff and the run's own.

For the equilibrium itself — verified minima of 80 starts, speed against the error of stopping
early *against the verified minimum*, the paper's method in the same run — use
``bench_equilibrium.py``; for where the Newton iterations go, ``profile_newton.py``.  What this
script adds: E(800) − E(cut), the truncation error of the potential at 400 and 200 nm (the
strain presets' 400 nm cutoff rests on it), and one strain step re-minimised.

System 1: 25 aggregates of 15 + 25 of 5 particles (DLA, RSA start, min gap 5 Å), 2D, square
periodic cell of side 3900 nm, Everaers vdW (R = 50 nm, σ = 0.34 nm, A = 1e-19 J).  Plain methods
in the same run, same seeds, gtol 0.01 (800 nm): a plain scipy ``trust-exact`` on (x, y, L·θ)
with numpy energies over all pairs (``plain_methods.PlainRigid2D``), and ASE's FIRE with
RigidAggregates on Cartesian coordinates (time-limited).

    python benchmarks/bench_minimise.py                  # 3 seeds, all methods, ~30 min
    python benchmarks/bench_minimise.py --quick          # 1 seed, newton only, 3 gtols
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from ase_vdwcomposite import CompositeCalculator, RigidAggregates, minimise, units  # noqa: E402
from ase_vdwcomposite.analysis import Threshold, network_measures  # noqa: E402
from ase_vdwcomposite.build import composite  # noqa: E402
from plain_methods import PlainRigid2D, fire_rigid  # noqa: E402

R = units.PAPER_RADIUS
SIDE = 39000.0  # Å


def system1(seed):
    return composite([(25, 15), (25, 5)], radius=R, cell=[SIDE, SIDE], seed=seed)


def calc(cutoff_nm):
    return CompositeCalculator(cutoff=cutoff_nm * units.nm)


def measures(atoms):
    m = network_measures(atoms, conduction=Threshold(30.0), radius=R)
    return m["kbar"], m["rhobar"]


def gnorm(atoms):
    con = next(c for c in atoms.constraints if isinstance(c, RigidAggregates))
    f = atoms.get_forces(apply_constraint=False)[:, :2]
    force, torque = con.bodies.generalised_forces(f, con.arms(atoms))
    return float(np.sqrt((force**2).sum() + (torque**2).sum() / R**2))


def run_to_gtols(atoms, method, gtols, maxiter):
    """One run to min(gtols); snapshots (positions, time, nit, nfev) at each first crossing."""
    snaps = {}
    t0 = time.perf_counter()
    todo = sorted(gtols, reverse=True)

    def keep(system, res):
        g = res.history[-1][1]
        while todo and g <= todo[0]:
            system.write(atoms)
            snaps[todo.pop(0)] = (atoms.positions.copy(), time.perf_counter() - t0, res.nit,
                                  system.nevaluations)

    g0 = gnorm(atoms)
    for g in list(todo):
        if g0 <= g:
            snaps[todo.pop(0)] = (atoms.positions.copy(), 0.0, 0, 1)
    res = minimise(atoms, gtol=min(gtols), method=method, maxiter=maxiter, callback=keep)
    return snaps, res


def continued(atoms, cutoff_nm, positions, gtol, maxiter):
    a = atoms.copy()
    a.positions[:] = positions
    RigidAggregates.attach(a)
    a.calc = calc(cutoff_nm)
    res = minimise(a, gtol=gtol, method="newton", maxiter=maxiter)
    return a, res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--methods", default="newton,lbfgs,trust-exact,trust-krylov")
    ap.add_argument("--gtols", default="1,0.1,0.01,0.001")
    ap.add_argument("--seed0", type=int, default=0, help="first seed")
    ap.add_argument("--cutoffs", default="800,400,200", help="nm")
    ap.add_argument("--plain-seeds", type=int, default=None,
                    help="seeds for the two plain methods (default: all)")
    ap.add_argument("--plain-time-limit", type=float, default=900.0, help="s per run")
    ap.add_argument("--fire-time-limit", type=float, default=300.0, help="s per run")
    ap.add_argument("--maxiter", type=int, default=20000)
    ap.add_argument("--continue-iter", type=int, default=2000,
                    help="iteration cap of the continuation to gtol/10")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--plain-only", action="store_true",
                    help="skip the method × cutoff × gtol table")
    args = ap.parse_args()
    if args.quick:
        args.seeds, args.methods, args.gtols, args.cutoffs = 1, "newton", "0.1,0.01", "800,400"
        args.continue_iter = 200
        args.plain_seeds, args.plain_time_limit, args.fire_time_limit = 1, 300.0, 60.0
    methods = args.methods.split(",")
    gtols = [float(g) for g in args.gtols.split(",")]
    cutoffs = [float(c) for c in args.cutoffs.split(",")]
    nbase = args.seeds if args.plain_seeds is None else args.plain_seeds

    # warm the numba caches outside the timings
    w = system1(1000)
    w.calc = calc(cutoffs[0])
    for m in methods:
        minimise(w, gtol=10.0, method=m, maxiter=2)

    rows = []
    for seed in range(args.seed0, args.seed0 + (0 if args.plain_only else args.seeds)):
        start = system1(seed)
        for cut in cutoffs:
            for method in methods:
                atoms = start.copy()
                RigidAggregates.attach(atoms)
                atoms.calc = calc(cut)
                snaps, res = run_to_gtols(atoms, method, gtols, args.maxiter)
                for g in gtols:
                    if g not in snaps:
                        rows.append(dict(seed=seed, cut=cut, method=method, gtol=g,
                                         status=res.status, time=np.nan))
                        continue
                    pos, t, nit, nfev = snaps[g]
                    state = start.copy()
                    state.positions[:] = pos
                    RigidAggregates.attach(state)
                    state.calc = calc(cut)
                    e = state.get_potential_energy()
                    k, rho = measures(state)
                    tight, tres = continued(start, cut, pos, g / 10, args.continue_iter)
                    kt, rhot = measures(tight)
                    e800 = state.copy()
                    e800.calc = calc(800.0)
                    rows.append(dict(
                        seed=seed, cut=cut, method=method, gtol=g, status="ok", time=t,
                        nit=nit, nfev=nfev, energy=e, dE=tight.get_potential_energy() - e,
                        dk=kt - k, drho=(rhot - rho) / rho if np.isfinite(rho) else np.nan,
                        kbar=k, rhobar=rho, reached=tres.converged,
                        e800=e800.get_potential_energy() - e))
                print(f"seed {seed} cutoff {cut:g} nm {method}: {res}", flush=True)

    if not rows:
        print("(method table skipped)")
    print("\n## Speed against error (System 1, means over seeds)\n")
    print("| method | cutoff nm | gtol | wall s | iterations | evaluations | E eV | "
          "ΔE to gtol/10 eV | Δk̄ | Δρ̄/ρ̄ | E(800)−E(cut) eV |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for method in methods:
        for cut in cutoffs:
            for g in gtols:
                sel = [r for r in rows if r["method"] == method and r["cut"] == cut
                       and r["gtol"] == g and r["status"] == "ok"]
                if not sel:
                    print(f"| {method} | {cut:g} | {g:g} | not reached | | | | | | | |")
                    continue

                def mean(k):
                    return np.mean([r[k] for r in sel])

                def amax(k):
                    return np.max([abs(r[k]) for r in sel])
                capped = "" if all(r["reached"] for r in sel) else " (cap)"
                print(f"| {method} | {cut:g} | {g:g} | {mean('time'):.3g} | {mean('nit'):.0f} | "
                      f"{mean('nfev'):.0f} | {mean('energy'):.1f} | {amax('dE'):.3g}{capped} | "
                      f"{amax('dk'):.2g} | {amax('drho'):.2g} | {amax('e800'):.2g} |")

    print("\n## Plain methods (800 nm, gtol 0.01), same seeds, measured back to back\n")
    print("| seed | auto s (it) | newton s (it) | plain scipy trust-exact s (it) | plain / auto | "
          "FIRE s (steps) | FIRE / auto | k̄ auto / newton / plain | "
          "ρ̄ auto / newton / plain (1/Å) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for seed in range(args.seed0, args.seed0 + nbase):
        start = system1(seed)
        ours = {}
        for m in ("auto", "newton"):
            a = start.copy()
            RigidAggregates.attach(a)
            a.calc = calc(800.0)
            res = minimise(a, gtol=0.01, method=m, maxiter=args.maxiter)
            ours[m] = (res, measures(a))
        plain = PlainRigid2D(start, R, units.PAPER_SIGMA, units.PAPER_HAMAKER, 8000.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            x, out, tp = plain.minimise(0.01, time_limit=args.plain_time_limit)
        pa = start.copy()
        pa.positions[:, :2] = plain.positions(x)
        RigidAggregates.attach(pa)
        kp, rp = measures(pa)
        fa = start.copy()
        RigidAggregates.attach(fa)
        fa.calc = calc(800.0)
        steps, tf, okf = fire_rigid(fa, 0.01, gnorm, time_limit=args.fire_time_limit)
        (ra, (ka, rha)), (rn, (kn, rhn)) = ours["auto"], ours["newton"]
        done = "" if out.success else ", not converged"
        print(f"| {seed} | {ra.wall_time:.3g} ({ra.nit}) | {rn.wall_time:.3g} ({rn.nit}) | "
              f"{tp:.3g} ({out.nit}{done}) | {tp / ra.wall_time:.0f}× | {tf:.3g} ({steps}"
              f"{'' if okf else ', not converged'}) | {tf / ra.wall_time:.0f}× | "
              f"{ka:.3g} / {kn:.3g} / {kp:.3g} | {rha:.3g} / {rhn:.3g} / {rp:.3g} |", flush=True)

    strain_steps(args)


def strain_steps(args):
    """One ramp step of the paper's protocol (Δλ = 0.025, isochoric) from an equilibrium,
    re-minimised to 0.01 and timed; ``deform`` moves the centres with the cell and separates
    the contacts the affine move would overlap (see protocols/deformation.py)."""
    from ase_vdwcomposite.protocols.deformation import deform, deformed_cell, isochoric_uniaxial
    print("\n## One strain step re-minimised (800 nm, gtol 0.01)\n")
    print("| seed | λ | method | minimise ms | iterations |")
    print("|---|---|---|---|---|")
    for seed in range(args.seed0, args.seed0 + min(args.seeds, 3)):
        atoms = system1(seed)
        atoms.calc = calc(800.0)
        minimise(atoms, gtol=0.01, method="newton")
        ref = atoms.cell.array.copy()
        for method in ("auto", "newton"):
            a = atoms.copy()
            RigidAggregates.attach(a)
            a.calc = calc(800.0)
            for lam in (1.025, 1.05, 1.075):
                deform(a, deformed_cell(ref, isochoric_uniaxial(lam, 2)), floor=1.9304,
                       relax=lambda b: minimise(b, gtol=0.1, method=method))
                res = minimise(a, gtol=0.01, method=method)
                print(f"| {seed} | {lam} | {method} | {1e3 * res.wall_time:.1f} | {res.nit} |",
                      flush=True)


if __name__ == "__main__":
    main()
