"""The model's speed against error: a ladder of model settings judged by the paper's science.

Every rung is a model setting (cutoff and its mode, bond horizon, Prony terms).  It runs the
paper's strain study at two densities from the same starts (the same seeds) as the reference,
the paper's model (800 nm cutoff, plain truncation as in LAMMPS, the calibrated bonds), and
System 1 from the same RSA starts to a verified minimum.  Per rung it prints:

* cost: member wall time (s, summed over the runs, and as a ratio to the reference measured in
  the same invocation) and inter-aggregate pairs per particle within the cutoff at the start;
* the force error of the start: the largest and the RMS difference of the rigid-body gradient
  against the reference's, eV/Å (the norm the step's gtol bounds);
* the deviation of every phenomenon of the report (rise, ramp end, decay, peak, τ of ρ̄ and of
  the bond stress, secondary peak, its growth with density) in standard errors of the
  reference, from paired per-seed differences, ± the uncertainty of that deviation;
* k̄ and log10 ρ̄ of the start, and of System 1's verified minimum, against the reference.

The deviation D = (x_rung − x_ref) / SE_ref, with SE_ref the reference's standard error over
the seeds (for ratios: of log10; for τ: the bootstrap over seeds); its uncertainty u is the
standard error of the paired difference in the same unit (for τ: the spread of the
difference under a paired bootstrap).  A rung is accurate when |D| ≤ 0.3 for every phenomenon,
and the seeds resolve that when u is well below 0.3.

    python benchmarks/bench_model_ladder.py --out /tmp/ladder            # 2D, 20 seeds
    python benchmarks/bench_model_ladder.py --out /tmp/ladder3 --dim 3   # 3D quick study
    python benchmarks/bench_model_ladder.py --out /tmp/ladder --rungs paper,smooth-400nm
Runs are cached under ``--out`` (a rerun, or one with more seeds, reuses the finished ones).
"""
import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from ase_vdwcomposite import units  # noqa: E402
from ase_vdwcomposite.experiments.ensemble import Member, run_members  # noqa: E402
from ase_vdwcomposite.experiments.paper import (DEFAULT_MODEL, Experiment,  # noqa: E402
                                                ensure_runs, ensure_tables)
from ase_vdwcomposite.experiments.phenomena import Phases, fit_holds, run_phenomena  # noqa: E402

NM = units.nm
REFERENCE = "paper"
#: 2D rungs: name → StrainCase settings.
RUNGS_2D = {
    REFERENCE: dict(cutoff=800 * NM, cutoff_mode="truncate"),
    **{f"smooth-{c}nm": dict(cutoff=c * NM, cutoff_mode="smooth")
       for c in (800, 600, 400, 300, 200, 150)},
    **{f"truncate-{c}nm": dict(cutoff=c * NM, cutoff_mode="truncate") for c in (400, 200)},
    "auto": dict(cutoff="auto", cutoff_mode="smooth"),
    "far-field-1e-6": dict(cutoff="auto", cutoff_mode="smooth", far_field_tol=1e-6),
    "horizon-2000": dict(cutoff=800 * NM, cutoff_mode="truncate", horizon=2000.0),
    "horizon-4000": dict(cutoff=800 * NM, cutoff_mode="truncate", horizon=4000.0),
}
#: 3D rungs (the quick study's steps, volume fractions 5 % and 15 %).
RUNGS_3D = {
    REFERENCE: dict(cutoff=800 * NM, cutoff_mode="truncate"),
    **{f"smooth-{c}nm": dict(cutoff=c * NM, cutoff_mode="smooth")
       for c in (800, 400, 300, 200, 150)},
    "auto": dict(cutoff="auto", cutoff_mode="smooth"),
    "far-field-1e-6": dict(cutoff="auto", cutoff_mode="smooth", far_field_tol=1e-6),
}
LABEL = DEFAULT_MODEL.label
#: Phenomena compared: (name, measure, statistic) with measure "rho" (ρ̄) or "ik" (1/k̄).
PHENOMENA = (("rise ρ̄", "rho", "rise"), ("ramp end ρ̄", "rho", "ramp_end"),
             ("decay ρ̄", "rho", "decay"), ("peak ρ̄", "rho", "peak"),
             ("τ ρ̄", "rho", "tau"), ("τ stress", "stress", "tau"),
             ("rise 1/k̄", "ik", "rise"), ("peak 1/k̄", "ik", "peak"))
LOG_STATS = ("rise", "ramp_end")  # ratios: compared in log10, as the report summarises them


def calculator_of(rung):
    """The CompositeCalculator parameters of a rung."""
    return {k: rung[k] for k in ("cutoff", "cutoff_mode", "far_field_tol") if k in rung}


# --- members ----------------------------------------------------------------------------------
def system1_minimum(out, seed, calculator):
    """System 1 of ``seed`` (the paper's mixture, 3900 nm square) minimised to a verified
    minimum with ``calculator`` parameters; k̄, log10 ρ̄ (3 nm threshold) and the cost."""
    from ase_vdwcomposite.analysis.trajectory import analyze_frames
    from ase_vdwcomposite.build import composite
    from ase_vdwcomposite.calculators import CompositeCalculator
    from ase_vdwcomposite.experiments.runs import PAPER_MIXTURE
    from ase_vdwcomposite.rigid.minimise import minimise

    atoms = composite([list(m) for m in PAPER_MIXTURE], radius=units.PAPER_RADIUS,
                      cell=[3900 * NM] * 2, seed=int(seed))
    atoms.calc = CompositeCalculator(**calculator)
    t0 = time.perf_counter()
    res = minimise(atoms)
    wall = time.perf_counter() - t0
    row = analyze_frames([atoms], conduction={LABEL: DEFAULT_MODEL})
    return dict(seed=int(seed), verified=bool(res.verified), nit=int(res.nit), wall_time=wall,
                kbar=float(row[f"{LABEL}:kbar"][0]),
                log10_rhobar=float(np.log10(row[f"{LABEL}:rhobar"][0])))


def ensure_system1(out, rung, calculator, seeds, workers):
    members = [Member(f"system1/{rung}/seed{s:02d}", system1_minimum,
                      dict(out=str(out), seed=int(s), calculator=calculator),
                      Path(out) / "system1" / rung / f"seed{s:02d}.done.json") for s in seeds]
    report = run_members(members, workers=workers, progress=False)
    return {int(m.kwargs["seed"]): _result(report.results[m.key]) for m in members
            if m.key in report.results}


def _result(r):
    return r["result"] if isinstance(r, dict) and "result" in r and "key" in r else r


# --- cost -------------------------------------------------------------------------------------
def start_cost(traj, calculator, reference):
    """(pairs per particle within the cutoff, max and RMS rigid-gradient error against the
    ``reference`` parameters, eV/Å) at the start frame of ``traj``."""
    from ase.neighborlist import neighbor_list

    from ase_vdwcomposite.calculators import CompositeCalculator
    from ase_vdwcomposite.frames import read_frame
    from ase_vdwcomposite.rigid.system import RigidSystem

    atoms = read_frame(traj, 0, rigid=True)
    i, j = neighbor_list("ij", atoms, CompositeCalculator(**calculator).cutoff_for(atoms))
    tags = atoms.get_tags()
    pairs = np.count_nonzero(tags[i] != tags[j]) / 2 / len(atoms)
    grads = []
    for params in (calculator, reference):
        a = atoms.copy()
        a.constraints = atoms.constraints
        a.calc = CompositeCalculator(**params)
        system = RigidSystem(a)
        _, forces, _ = system.evaluate()
        grads.append(system.gradient(forces, system.arms()))
    d = np.abs(grads[0] - grads[1])
    return pairs, float(d.max()), float(np.sqrt(np.mean(d**2)))


def timing(rungs, names, fraction, seeds, steps, dim):
    """{rung: mean wall time of one strain member, s}: ``seeds`` members of each rung at
    ``fraction`` rerun in this process one after another, the rungs interleaved seed by seed,
    so that every rung sees the same machine."""
    import tempfile

    from ase_vdwcomposite.experiments.runs import StrainCase, strain_member

    times = {n: [] for n in names}
    with tempfile.TemporaryDirectory() as tmp:
        for s in seeds:
            for n in names:
                case = StrainCase(fraction, steps=steps, **dict(rungs[n], dim=dim))
                t0 = time.perf_counter()
                strain_member(str(Path(tmp) / f"{n}-{s}.traj"), case.todict(), s)
                times[n].append(time.perf_counter() - t0)
    return {n: float(np.mean(t)) for n, t in times.items()}


# --- statistics -------------------------------------------------------------------------------
def seed_series(table):
    """{measure: per-frame series} of one run's analysis table."""
    rho = np.asarray(table[f"{LABEL}:rhobar"], float)
    with np.errstate(divide="ignore"):
        ik = 1.0 / np.asarray(table[f"{LABEL}:kbar"], float)
    return dict(rho=rho, ik=ik, stress=np.asarray(table["bond_stress_sum"], float),
                time=np.asarray(table["time"], float))


def seed_stats(series, phases):
    out = {}
    for m in ("rho", "ik"):
        rise, end, decay, peak = run_phenomena(series[m], phases)
        out[m] = dict(rise=rise, ramp_end=end, decay=decay, peak=peak)
    return out


def _paired(ref, rung, log):
    """(D, u) of per-seed values: deviation of the mean in reference standard errors and
    its uncertainty, over the seeds where both are finite."""
    ref, rung = np.asarray(ref, float), np.asarray(rung, float)
    if log:
        with np.errstate(divide="ignore", invalid="ignore"):
            ref, rung = np.log10(ref), np.log10(rung)
    ok = np.isfinite(ref) & np.isfinite(rung)
    if ok.sum() < 2:
        return np.nan, np.nan
    se_ref = np.std(ref[ok], ddof=1) / np.sqrt(ok.sum())
    diff = rung[ok] - ref[ok]
    se_diff = np.std(diff, ddof=1) / np.sqrt(ok.sum())
    if se_ref == 0:
        return (0.0, 0.0) if not diff.any() else (np.inf, np.inf)
    return float(diff.mean() / se_ref), float(se_diff / se_ref)


def _tau(time, rows, phases):
    f = fit_holds(time, rows.mean(axis=0), phases)
    return f.tau[0, -1] if f is not None and f.success else np.nan


def paired_tau(time, ref, rung, phases, bootstrap=100):
    """(D, u) of the τ fitted to the ensemble means: the bootstrap over seeds (jointly for both
    settings) gives SE_ref and the spread of the difference."""
    in_holds = np.r_[phases.ramp:phases.hold + 1, phases.release:phases.end + 1]
    ok = np.isfinite(ref[:, in_holds]).all(1) & np.isfinite(rung[:, in_holds]).all(1)
    ref, rung = ref[ok], rung[ok]
    if len(ref) < 2:
        return np.nan, np.nan
    t_ref, t_rung = _tau(time, ref, phases), _tau(time, rung, phases)
    rng = np.random.default_rng(0)
    boot = []
    for _ in range(bootstrap):
        k = rng.integers(0, len(ref), len(ref))
        boot.append((_tau(time, ref[k], phases), _tau(time, rung[k], phases)))
    boot = np.array(boot)
    good = np.isfinite(boot).all(1)
    if good.sum() < 10 or not np.isfinite(t_ref + t_rung):
        return np.nan, np.nan
    se_ref = np.std(boot[good, 0], ddof=1)
    return float((t_rung - t_ref) / se_ref), float(np.std(boot[good, 1] - boot[good, 0],
                                                          ddof=1) / se_ref)


def compare(ref_series, rung_series, phases):
    """{phenomenon: (D, u)} of one density, from per-seed series of the same seeds."""
    seeds = sorted(set(ref_series) & set(rung_series))
    rs = {s: seed_stats(ref_series[s], phases) for s in seeds}
    gs = {s: seed_stats(rung_series[s], phases) for s in seeds}
    out = {}
    time = ref_series[seeds[0]]["time"]
    for name, measure, stat in PHENOMENA:
        if stat == "tau":
            ref = np.array([ref_series[s][measure] for s in seeds])
            rung = np.array([rung_series[s][measure] for s in seeds])
            out[name] = paired_tau(time, ref, rung, phases)
        else:
            out[name] = _paired([rs[s][measure][stat] for s in seeds],
                                [gs[s][measure][stat] for s in seeds], stat in LOG_STATS)
    for name, measure, k in (("start k̄", "ik", 0), ("start log10 ρ̄", "rho", 0)):
        if measure == "ik":
            ref = [1.0 / ref_series[s]["ik"][k] for s in seeds]
            rung = [1.0 / rung_series[s]["ik"][k] for s in seeds]
            out[name] = _paired(ref, rung, False)
        else:
            out[name] = _paired([ref_series[s]["rho"][k] for s in seeds],
                                [rung_series[s]["rho"][k] for s in seeds], True)
    # how often the start (a verified minimum from the same build) has the reference's
    # contact network: a resolved measure of how far a setting moves the minima it finds
    same = [abs(1.0 / ref_series[s]["ik"][0] - 1.0 / rung_series[s]["ik"][0]) < 1e-9
            for s in seeds]
    out["same start"] = (float(np.mean(same)), np.nan)
    return out, len(seeds)


def growth(ref_by_f, rung_by_f, phases, fractions):
    """(D, u) of the growth of the secondary peak of ρ̄ between the two densities, per seed."""
    f0, f1 = fractions
    seeds = sorted(set(ref_by_f[f0]) & set(ref_by_f[f1]) & set(rung_by_f[f0]) &
                   set(rung_by_f[f1]))

    def slope(by_f, s):
        p0 = run_phenomena(by_f[f0][s]["rho"], phases)[3]
        p1 = run_phenomena(by_f[f1][s]["rho"], phases)[3]
        return (p1 - p0) / (f1 - f0)
    return _paired([slope(ref_by_f, s) for s in seeds], [slope(rung_by_f, s) for s in seeds],
                   False)


# --- the ladder -------------------------------------------------------------------------------
def run_rung(args, name, settings, seeds, steps, fractions):
    exp = Experiment("strain", out=args.out, fractions=fractions, seeds=seeds, steps=steps,
                     workers=args.workers, progress=False, case=dict(settings, dim=args.dim))
    t0 = time.perf_counter()
    runs, failed = ensure_runs(exp)
    tables, failed_a = ensure_tables(exp, runs, {LABEL: DEFAULT_MODEL}, LABEL)
    if failed or failed_a:
        print(f"{name}: failed members {sorted(failed | failed_a)}", file=sys.stderr)
    by_f, wall = {}, 0.0
    for (case, seed), table in tables.items():
        by_f.setdefault(case.fraction, {})[seed] = seed_series(table)
        done = json.loads(Path(str(runs[case, seed]).replace(".traj", ".done.json")).read_text())
        wall += float(_result(done)["wall_time"])
    print(f"{name}: {len(tables)} runs ready ({time.perf_counter() - t0:.0f} s)",
          file=sys.stderr, flush=True)
    return dict(by_f=by_f, wall=wall, runs=runs)


def fmt(d, u):
    if not np.isfinite(d):
        return "n/a"
    return f"{d:+.2f} ± {u:.2f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("ladder-results"))
    ap.add_argument("--dim", type=int, default=2, choices=(2, 3))
    ap.add_argument("--seeds", type=int, default=None,
                    help="seeds 1..N (2D: 20, the study's count; 3D: 6)")
    ap.add_argument("--rungs", default=None, help="comma-separated rung names (default all)")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--no-system1", action="store_true")
    ap.add_argument("--timing", type=int, default=2, metavar="N",
                    help="rerun N members of each rung at the first fraction, interleaved, for "
                         "the wall-time column (0: the runs' own times, which share the machine "
                         "with whatever ran beside them)")
    args = ap.parse_args(argv)
    rungs = RUNGS_2D if args.dim == 2 else RUNGS_3D
    names = list(rungs) if args.rungs is None else args.rungs.split(",")
    if REFERENCE not in names:
        names.insert(0, REFERENCE)
    for n in names:
        if n not in rungs:
            ap.error(f"unknown rung {n!r}; known: {', '.join(rungs)}")
    nseeds = args.seeds or (20 if args.dim == 2 else 6)
    seeds = tuple(range(1, nseeds + 1))
    fractions = (0.30, 0.38) if args.dim == 2 else (0.05, 0.15)
    steps = (20, 120, 20, 120) if args.dim == 2 else (4, 12, 4, 12)
    phases = Phases.from_steps(steps)
    data = {n: run_rung(args, n, rungs[n], seeds, steps, fractions) for n in names}
    ref = data[REFERENCE]
    ref_calc = calculator_of(rungs[REFERENCE])

    timed = timing(rungs, names, fractions[0], range(1, args.timing + 1), steps, args.dim) \
        if args.timing else None
    cost_rows, dev_rows = [], {f: [] for f in fractions}
    s1 = {}
    if args.dim == 2 and not args.no_system1:
        for n in names:
            s1[n] = ensure_system1(args.out, n, calculator_of(rungs[n]), seeds, args.workers)
    for n in names:
        d = data[n]
        costs = [start_cost(d["runs"][case, s], calculator_of(rungs[n]), ref_calc)
                 for (case, s) in list(d["runs"])[:5]]
        pairs = np.mean([c[0] for c in costs])
        gmax = max(c[1] for c in costs)
        grms = np.sqrt(np.mean([c[2]**2 for c in costs]))
        g = growth(ref["by_f"], d["by_f"], phases, fractions)
        devs = [g]
        for f in fractions:
            dev, nseed = compare(ref["by_f"][f], d["by_f"][f], phases)
            dev_rows[f].append((n, nseed, dev))
            devs += [v for k, v in dev.items() if not k.startswith("start")
                     and k != "same start"]
        devs = np.array([v for v in devs if np.isfinite(v[0]) and np.isfinite(v[1])])
        wall = timed[n] if timed else d["wall"]
        row = dict(rung=n, pairs=pairs, wall=wall,
                   ratio=wall / (timed[REFERENCE] if timed else ref["wall"]),
                   gmax=gmax, grms=grms, growth=g,
                   worst=np.abs(devs[:, 0]).max() if len(devs) else np.nan,
                   # deviations beyond 0.3 that the seeds resolve (|D| > 2u)
                   resolved=int(np.sum((np.abs(devs[:, 0]) > 0.3) &
                                       (np.abs(devs[:, 0]) > 2 * devs[:, 1]))) if len(devs)
                   else 0,
                   u=float(np.median(devs[:, 1])) if len(devs) else np.nan)
        if n in s1 and s1[n]:
            common = sorted(set(s1[n]) & set(s1[REFERENCE]))
            row["s1_kbar"] = _paired([s1[REFERENCE][s]["kbar"] for s in common],
                                     [s1[n][s]["kbar"] for s in common], False)
            row["s1_rho"] = _paired([s1[REFERENCE][s]["log10_rhobar"] for s in common],
                                    [s1[n][s]["log10_rhobar"] for s in common], False)
            row["s1_wall"] = sum(s1[n][s]["wall_time"] for s in common)
            row["s1_verified"] = sum(s1[n][s]["verified"] for s in common)
        cost_rows.append(row)

    what = "2D paper study (20/120/20/120 steps)" if args.dim == 2 else \
        "3D quick study (4/12/4/12 steps)"
    print(f"## Model ladder, {what}: {len(seeds)} seeds, fractions "
          f"{', '.join(f'{f:.2f}' for f in fractions)}; reference `{REFERENCE}` "
          f"(800 nm, truncate)\n")
    if timed:
        print(f"Member time: one strain run at {fractions[0]:.2f}, the mean of seeds "
              f"1–{args.timing} rerun in one process, the rungs interleaved.\n")
    else:
        print("Member time: the runs' own wall times summed (they shared the machine).\n")
    print("| rung | pairs/particle | member time (s) | × reference | max / RMS gradient error "
          "(eV/Å) | growth of peak (D ± u) | largest abs(D) | resolved abs(D) > 0.3 | median u "
          "| seeds for u = 0.15 |"
          + (" System 1 k̄ | System 1 log10 ρ̄ | System 1 time (s) |" if s1 else ""))
    print("|---|---|---|---|---|---|---|---|---|---|" + ("---|---|---|" if s1 else ""))
    for r in cost_rows:
        need = len(seeds) * (r["u"] / 0.15)**2 if np.isfinite(r["u"]) else np.nan
        line = (f"| {r['rung']} | {r['pairs']:.1f} | {r['wall']:.1f} | {r['ratio']:.2f} | "
                f"{r['gmax']:.1e} / {r['grms']:.1e} | {fmt(*r['growth'])} | {r['worst']:.2f} | "
                f"{r['resolved']} | {r['u']:.2f} | {need:.0f} |")
        if s1:
            line += (f" {fmt(*r.get('s1_kbar', (np.nan, np.nan)))} | "
                     f"{fmt(*r.get('s1_rho', (np.nan, np.nan)))} | "
                     f"{r.get('s1_wall', np.nan):.0f} |")
        print(line)
    for f in fractions:
        names_ = [p[0] for p in PHENOMENA] + ["start k̄", "start log10 ρ̄"]
        print(f"\n### fraction {f:.2f}: seeds whose start has the reference's contact network\n")
        print(" · ".join(f"{n} {dev['same start'][0]:.0%}" for n, _, dev in dev_rows[f]))
        print(f"\n### fraction {f:.2f}: deviation D ± u in reference standard errors\n")
        print("| rung | seeds | " + " | ".join(names_) + " |")
        print("|---|---|" + "---|" * len(names_))
        for n, nseed, dev in dev_rows[f]:
            print(f"| {n} | {nseed} | " + " | ".join(fmt(*dev[k]) for k in names_) + " |")


if __name__ == "__main__":
    main()
