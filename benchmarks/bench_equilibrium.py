"""Equilibrium benchmark: verified minima of System 1 starts, speed against error, and the
paper's method in the same run.

System 1 mixture (25 aggregates of 15 + 25 of 5 particles, DLA + RSA), 2D, R = 50 nm, the
paper's 800 nm cutoff (the calculator's default), area fractions 22/26/30/38 %.

1. **Verified minima** (``--seeds``, default 20 per density = 80 starts): ``minimise`` with its
   defaults (Newton, gtol 1e-5 eV/Å, the curvature test), one start per process on one core
   (BLAS limited to one thread).  Per density: verified / starts, wall time and iterations
   (median, worst), energy, k̄ and ρ̄ (3 nm threshold).
2. **Speed against error** (``--error-seeds``, default seed 1 of each density): the truth is the
   verified minimum the default reaches from the same start.  For every method and gtol 1 …
   1e-5 eV/Å:
   * *first crossing* — the state where ‖g‖ first falls below gtol on the way (what a gradient
     stop returns, the paper's criterion), recorded along one run of the method;
   * *verified* — ``minimise(method=m, gtol=g)``, a run of its own that stops only at a verified
     minimum (the gradient methods hand over to Newton for the test);
   with wall time, iterations and the errors of E, k̄ and log10 ρ̄ against the truth.  The
   paper's method — scipy ``trust-exact`` on (x, y, R·θ) with numpy energies over all pairs and
   an analytic Hessian (``plain_methods.PlainRigid2D``) — runs in the same invocation with a time
   limit, first crossings only.
3. **Against the paper's method** (the target): our time to the verified minima of the four
   seed-1 starts, over the paper method's time to gtol 0.01 on the 30 % one.

``--option NAME=VALUE`` (repeatable) runs the minimiser with a ``NewtonOptions`` field changed
(``settings.py``).  ``--baseline REF`` measures table 1 for the commit REF and for this tree
at once, one process per core, and prints them side by side: per density the verified minima,
the summed and median wall time per start with the ratio new / base, the iterations, and how
many minima are bit-identical (``baselines.py``; REF's own ``bench_equilibrium.py`` runs with
REF's code; it must write ``--json``, else its table is merged cell by cell).  With
``--same-script`` REF's code runs this script instead (table 1 calls only ``minimise(atoms)``,
which every commit has) and both sides also time each start's CPU: on a loaded machine wall
times vary by ±25 % while CPU times agree to a few %, so that is the release comparison.

    python benchmarks/bench_equilibrium.py                    # all of it, ~1 h on 2 cores
    python benchmarks/bench_equilibrium.py --quick            # 1 seed, 2 methods, ~5 min
    python benchmarks/bench_equilibrium.py --only minima --seeds 20 --json minima.json
    python benchmarks/bench_equilibrium.py --baseline 7d92777            # 80 starts, both
    python benchmarks/bench_equilibrium.py --baseline 7d92777 --same-script   # + CPU times
    python benchmarks/bench_equilibrium.py --baseline 7d92777 --seeds 2  # 8 starts, quick

Tables are Markdown on stdout; ``--json`` keeps the raw rows, ``--figure`` draws k̄ and ρ̄
against gtol down to the minimum (first crossing and verified).
"""
import argparse
import json
import multiprocessing as mp
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.environ.get("VDW_CODE") or os.path.join(HERE, ".."))  # (baselines.py)

import baselines  # noqa: E402
import settings  # noqa: E402

FRACTIONS = (0.22, 0.26, 0.30, 0.38)
GTOLS = (1.0, 0.1, 0.01, 1e-3, 1e-4, 1e-5)
METHODS = ("newton", "lbfgs", "trust-exact", "trust-krylov", "trust-ncg")
MAXITER = {"newton": 30000, "lbfgs": 20000, "trust-exact": 5000, "trust-krylov": 5000,
           "trust-ncg": 5000}
R = 500.0


def start(fraction, seed):
    from ase_vdwcomposite.build import composite
    return composite([(25, 15), (25, 5)], radius=R, fraction=fraction, seed=seed)


def measures(atoms):
    from ase_vdwcomposite.analysis import Threshold, network_measures
    m = network_measures(atoms, conduction=Threshold(30.0), radius=R)
    return float(m["kbar"]), float(m["rhobar"])


def state(atoms, positions=None):
    """E (eV), k̄, ρ̄ (1/Å: the 3 nm threshold, g = 1) of ``atoms`` (or of it at ``positions``)."""
    from ase_vdwcomposite import CompositeCalculator, RigidAggregates
    a = atoms.copy()
    if positions is not None:
        a.positions[:] = positions
    RigidAggregates.attach(a)
    a.calc = CompositeCalculator()
    k, rho = measures(a)
    return float(a.get_potential_energy()), k, rho


def warm():
    """Numba compilation outside every timing (each worker process once)."""
    from ase_vdwcomposite import CompositeCalculator, minimise
    w = start(0.30, 1000)
    for method, gtol, maxiter in [("newton", 1e-2, 50)] + [(m, 10.0, 3) for m in METHODS[1:]]:
        a = w.copy()
        a.calc = CompositeCalculator()
        minimise(a, gtol=gtol, method=method, maxiter=maxiter)


def task(job):
    """One unit of work, in a worker process (one core: BLAS limited to one thread)."""
    from threadpoolctl import threadpool_limits
    with threadpool_limits(1):
        kind = job["kind"]
        if kind == "minimum":
            return minimum(job)
        if kind == "crossings":
            return crossings(job)
        if kind == "verified":
            return verified(job)
        if kind == "paper":
            return paper(job)
    raise ValueError(kind)


_WARM = []


def keywords(job):
    """The minimiser's ``options=`` of a job's ``--option`` settings ({}: its defaults)."""
    import settings
    return settings.keywords(job.get("option", ()))


def _warm_once():
    if not _WARM:
        warm()
        _WARM.append(True)


def minimum(job):
    """The default minimisation of one start: the truth of the other tables."""
    from ase_vdwcomposite import CompositeCalculator, minimise
    _warm_once()
    atoms = start(job["fraction"], job["seed"])
    atoms.calc = CompositeCalculator()
    cpu = time.process_time()
    res = minimise(atoms, **keywords(job))
    cpu = time.process_time() - cpu
    e, k, rho = state(atoms)
    return dict(job, verified=bool(res.verified), nit=int(res.nit), time=float(res.wall_time),
                cpu=cpu,
                energy=e, kbar=k, rhobar=rho, min_eigenvalue=float(res.min_eigenvalue),
                escapes=int(res.escapes), gradient_norm=float(res.gradient_norm),
                positions=atoms.positions.tolist())


def crossings(job):
    """One run of ``method`` to the tightest gtol; the state at the first crossing of each."""
    from ase_vdwcomposite import CompositeCalculator, minimise
    _warm_once()
    atoms = start(job["fraction"], job["seed"])
    atoms.calc = CompositeCalculator()
    gtols = job["gtols"]
    todo = sorted(gtols, reverse=True)
    snaps = {}
    t0 = time.perf_counter()

    def keep(system, res):
        g = res.history[-1][1]
        while todo and g <= todo[0]:
            snaps[todo.pop(0)] = (system.positions().copy(), time.perf_counter() - t0, res.nit)

    res = minimise(atoms, gtol=min(gtols), method=job["method"],
                   maxiter=MAXITER[job["method"]], callback=keep, **keywords(job))
    return dict(job, rows=snapshot_rows(atoms, snaps, gtols), final_status=res.status,
                final_nit=int(res.nit))


def snapshot_rows(atoms, snaps, gtols):
    """Rows of the states kept at each gtol (``snaps[g]`` = (x, y positions, time, iterations))."""
    rows = []
    for g in gtols:
        if g not in snaps:
            rows.append(dict(gtol=g, reached=False))
            continue
        pos, t, nit = snaps[g]
        full = atoms.positions.copy()
        full[:, :2] = pos
        e, k, rho = state(atoms, full)
        rows.append(dict(gtol=g, reached=True, time=t, nit=nit, energy=e, kbar=k, rhobar=rho))
    return rows


def verified(job):
    """``minimise(method, gtol)``: a run that stops only at a verified minimum."""
    from ase_vdwcomposite import CompositeCalculator, minimise
    _warm_once()
    atoms = start(job["fraction"], job["seed"])
    atoms.calc = CompositeCalculator()
    res = minimise(atoms, gtol=job["gtol"], method=job["method"],
                   maxiter=MAXITER[job["method"]], **keywords(job))
    e, k, rho = state(atoms)
    return dict(job, verified=bool(res.verified), nit=int(res.nit), time=float(res.wall_time),
                energy=e, kbar=k, rhobar=rho, status=res.status)


def paper(job):
    """The paper's method (scipy trust-exact, numpy energies), first crossings, time-limited."""
    from plain_methods import PlainRigid2D

    from ase_vdwcomposite import units
    atoms = start(job["fraction"], job["seed"])
    plain = PlainRigid2D(atoms, R, units.PAPER_SIGMA, units.PAPER_HAMAKER, 8000.0)
    gtols = job["gtols"]
    todo = sorted(gtols, reverse=True)
    snaps = {}
    t0 = time.perf_counter()
    count = [0]

    def stop(intermediate_result):
        count[0] += 1
        g = float(np.linalg.norm(plain.jac(intermediate_result.x)))
        while todo and g <= todo[0]:
            snaps[todo.pop(0)] = (intermediate_result.x.copy(), time.perf_counter() - t0,
                                  count[0])
        if not todo or time.perf_counter() - t0 > job["time_limit"]:
            raise StopIteration

    import scipy.optimize
    with np.errstate(invalid="ignore", divide="ignore"):
        scipy.optimize.minimize(plain.fun, np.zeros(3 * plain.na), jac=plain.jac,
                                hess=plain.hess, method="trust-exact", callback=stop,
                                options={"gtol": min(gtols), "maxiter": 10 ** 6})
    snaps = {g: (plain.positions(x), t, nit) for g, (x, t, nit) in snaps.items()}
    return dict(job, rows=snapshot_rows(atoms, snaps, gtols), elapsed=time.perf_counter() - t0)


def run(jobs, workers):
    if workers == 1:
        return [task(j) for j in jobs]
    with mp.get_context("spawn").Pool(workers) as pool:
        return pool.map(task, jobs, chunksize=1)


def log10(x):
    return float(np.log10(x)) if np.isfinite(x) and x > 0 else float("nan")


def minima_table(rows):
    print("\n## 1. Verified minima (default `minimise`: Newton, gtol 1e-5 eV/Å, curvature "
          "test; one core per start)\n")
    print("| area fraction | starts | verified | wall s median (worst) | iterations median "
          "(worst) | E eV median | k̄ median | log10 ρ̄ median | λ_min eV/Å² smallest |")
    print("|---|---|---|---|---|---|---|---|---|")
    for f in sorted({r["fraction"] for r in rows}) + ["all"]:
        sel = [r for r in rows if f == "all" or r["fraction"] == f]
        t = np.array([r["time"] for r in sel])
        it = np.array([r["nit"] for r in sel])
        label = f"{f:.2f}" if f != "all" else "**all**"
        print(f"| {label} | {len(sel)} | {sum(r['verified'] for r in sel)} | "
              f"{np.median(t):.2f} ({t.max():.2f}) | {np.median(it):.0f} ({it.max()}) | "
              f"{np.median([r['energy'] for r in sel]):.1f} | "
              f"{np.median([r['kbar'] for r in sel]):.2f} | "
              f"{np.median([log10(r['rhobar']) for r in sel]):.2f} | "
              f"{min(r['min_eigenvalue'] for r in sel):.2g} |")


def error_cells(row, truth):
    return (f"{row['energy'] - truth['energy']:+.3g} | {row['kbar'] - truth['kbar']:+.3f} | "
            f"{log10(row['rhobar']) - log10(truth['rhobar']):+.3f}")


def error_table(truths, cross, ver, paper_rows, gtols):
    print("\n## 2. Speed against error (errors against the verified minimum of the default from "
          "the same start; worst over the starts, times and iterations their mean)\n")
    print("| method | gtol eV/Å | stop | wall s | iterations | ΔE eV (worst) | Δk̄ (worst) | "
          "Δlog10 ρ̄ (worst) | reached |")
    print("|---|---|---|---|---|---|---|---|---|")
    key = {(t["fraction"], t["seed"]): t for t in truths}

    def worst(rows, name):
        vals = [(r[name] - key[(r["fraction"], r["seed"])][name]) if name != "rhobar" else
                log10(r[name]) - log10(key[(r["fraction"], r["seed"])][name]) for r in rows]
        return max(vals, key=abs)

    def line(method, g, stop, rows, n):
        if not rows:
            print(f"| {method} | {g:g} | {stop} | — | — | — | — | — | 0/{n} |")
            return
        print(f"| {method} | {g:g} | {stop} | {np.mean([r['time'] for r in rows]):.3g} | "
              f"{np.mean([r['nit'] for r in rows]):.0f} | {worst(rows, 'energy'):+.3g} | "
              f"{worst(rows, 'kbar'):+.3f} | {worst(rows, 'rhobar'):+.3f} | "
              f"{len(rows)}/{n} |")

    methods = sorted({c["method"] for c in cross}, key=METHODS.index)
    for m in methods:
        for g in gtols:
            rows = [dict(r, fraction=c["fraction"], seed=c["seed"]) for c in cross
                    if c["method"] == m for r in c["rows"] if r["gtol"] == g and r["reached"]]
            n = len([c for c in cross if c["method"] == m])
            line(m, g, "first crossing", rows, n)
            vrows = [v for v in ver if v["method"] == m and v["gtol"] == g and v["verified"]]
            nv = len([v for v in ver if v["method"] == m and v["gtol"] == g])
            if nv:
                line(m, g, "verified", vrows, nv)
    for g in gtols:
        rows = [dict(r, fraction=c["fraction"], seed=c["seed"]) for c in paper_rows
                for r in c["rows"] if r["gtol"] == g and r["reached"]]
        line("paper: scipy trust-exact, numpy", g, "first crossing", rows, len(paper_rows))


def target_table(truths, paper_rows):
    ours = [t for t in truths if t["seed"] == min(x["seed"] for x in truths)]
    base = [p for p in paper_rows if p["fraction"] == 0.30] or paper_rows
    print("\n## 3. Against the paper's method, in the same run\n")
    if not base:
        print("(the paper's method did not run)")
        return
    b = next((r for r in base[0]["rows"] if r["gtol"] == 0.01), None)
    total = sum(t["time"] for t in ours)
    fracs = ", ".join(f"{t['fraction']:.2f}" for t in ours)
    times = ", ".join(f"{t['time']:.2f}" for t in ours)
    print(f"- ours: verified minima of {len(ours)} starts (seed {ours[0]['seed']}, {fracs}): "
          f"{total:.2f} s ({times})")
    if b is None or not b["reached"]:
        print(f"- paper's method at {base[0]['fraction']:.2f}: did not reach gtol 0.01 in "
              f"{base[0]['elapsed']:.0f} s")
        return
    print(f"- paper's method, {base[0]['fraction']:.2f}, to gtol 0.01 (not a minimum): "
          f"{b['time']:.1f} s, {b['nit']} iterations")
    print(f"- ratio ours / paper's = **{total / b['time']:.3f}** (target ≤ 0.6)")


def figure(truths, cross, ver, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    key = {(t["fraction"], t["seed"]): t for t in truths}
    colours = dict(zip(FRACTIONS, ("C0", "C1", "C2", "C3")))
    for c in cross:
        if c["method"] != "newton":
            continue
        rows = [r for r in c["rows"] if r["reached"]]
        t = key[(c["fraction"], c["seed"])]
        g = [r["gtol"] for r in rows]
        col = colours.get(c["fraction"], "k")
        axes[0].plot(g, [r["kbar"] for r in rows], "o-", color=col,
                     label=f"{100 * c['fraction']:.0f} %, first crossing")
        axes[1].plot(g, [r["rhobar"] for r in rows], "o-", color=col)
        axes[0].axhline(t["kbar"], color=col, ls=":", lw=1)
        axes[1].axhline(t["rhobar"], color=col, ls=":", lw=1)
        vr = sorted((v for v in ver if v["method"] == "newton" and v["fraction"] == c["fraction"]
                     and v["seed"] == c["seed"]), key=lambda v: -v["gtol"])
        if vr:
            axes[0].plot([v["gtol"] for v in vr], [v["kbar"] for v in vr], "s", mfc="none",
                         color=col)
            axes[1].plot([v["gtol"] for v in vr], [v["rhobar"] for v in vr], "s", mfc="none",
                         color=col)
    for ax, lab in zip(axes, ("k̄ (mean weighted degree, 3 nm)",
                              "ρ̄ = 1/σ̄ (1/Å, 3 nm)")):
        ax.set_xscale("log")
        ax.invert_xaxis()
        ax.set_xlabel("gtol (eV/Å): ‖g‖ at the stop")
        ax.set_ylabel(lab)
    axes[1].set_yscale("log")
    axes[0].set_title("circles: first crossing (gradient stop); squares: verified;\n"
                      "dotted: the verified minimum", fontsize=9)
    axes[0].legend(fontsize=8)
    fig.savefig(path, dpi=120)
    print(f"\nfigure: {path}")


def _start_rows(side):
    """{(fraction, seed): row} of a side's ``--json`` minima."""
    return {(round(r["fraction"], 6), r["seed"]): r for r in side.json["minima"]}


def side_by_side(base, new, ref):
    """Table 1 of both sides, per density, with ratios new / base."""
    b, n = _start_rows(base), _start_rows(new)
    keys = sorted(set(b) & set(n))
    cpu = all("cpu" in r for r in list(b.values()) + list(n.values()))
    key = "cpu" if cpu else "time"
    print(f"\n## Verified minima, base {ref} against this tree (one core per start, the two "
          "sides run concurrently; ratios new / base)\n")
    print("| area fraction | starts | verified base / new | Σ wall s base / new (ratio) | "
          + ("Σ CPU s base / new (ratio) | " if cpu else "") +
          f"per-start {'CPU' if cpu else 'wall'} ratio median (range) | iterations median "
          "base / new | same iterations | bit-identical minima | E eV median base / new |")
    print("|---|---|---|---|" + ("---|" if cpu else "") + "---|---|---|---|---|")
    sums = {}
    for f in sorted({k[0] for k in keys}) + ["all"]:
        sel = [k for k in keys if f == "all" or k[0] == f]
        col = {m: (np.array([b[k][m] for k in sel]), np.array([n[k][m] for k in sel]))
               for m in (("time", "cpu") if cpu else ("time",))}
        per = col[key][1] / col[key][0]
        same = sum(b[k]["nit"] == n[k]["nit"] for k in sel)
        ident = sum(b[k].get("positions") is not None and
                    b[k].get("positions") == n[k].get("positions") for k in sel)
        label = f"{f:.2f}" if f != "all" else "**all**"
        cells = [label, str(len(sel)), f"{sum(b[k]['verified'] for k in sel)} / "
                 f"{sum(n[k]['verified'] for k in sel)}"]
        for tb, tn in col.values():
            cells.append(f"{tb.sum():.1f} / {tn.sum():.1f} ({baselines.ratio(tb.sum(), tn.sum())})")
        cells += [f"{np.median(per):.3f} ({per.min():.2f}–{per.max():.2f})",
                  f"{np.median([b[k]['nit'] for k in sel]):.0f} / "
                  f"{np.median([n[k]['nit'] for k in sel]):.0f}", f"{same}/{len(sel)}",
                  f"{ident}/{len(sel)}", f"{np.median([b[k]['energy'] for k in sel]):.1f} / "
                  f"{np.median([n[k]['energy'] for k in sel]):.1f}"]
        print("| " + " | ".join(cells) + " |")
        sums = {m: (tb.sum(), tn.sum()) for m, (tb, tn) in col.items()}
    only = sorted(set(b) ^ set(n))
    if only:
        print(f"\n({len(only)} starts ran on one side only, left out: {only[:4]} …)")
    for m, what in (("time", "wall"), ("cpu", "CPU")):
        if m in sums:
            x, y = sums[m]
            print(f"\n{len(keys)}-start time (sum of the minimisations' {what} times): "
                  f"base {ref} **{x:.1f} s**, new **{y:.1f} s**, new / base **{y / x:.3f}** "
                  f"({100 * (y / x - 1):+.1f} %)")
    print(f"\n(process wall: base {base.wall:.0f} s, new {new.wall:.0f} s; release target: new "
          f"within 5 % of base{', in CPU time' if cpu else ''})")


def against_baseline(a, argv):
    """``--baseline REF``: REF's own script and this one, concurrently, half the cores each."""
    args = baselines.without(argv, "--baseline", "--json", "--workers", "--option", "--figure",
                             flags=("--same-script",))
    if a.only is None:
        args += ["--only", "minima"]
        print("(--baseline: table 1 only; add --only errors for the error tables)")
    args += ["--workers", str(a.workers or max(1, baselines.cores() // 2))]
    new_args = [x for o in a.option for x in ("--option", o)]
    base, new = baselines.run_pair(__file__, args, a.baseline, new_args=new_args,
                                   same_script=a.same_script,
                                   warm="import bench_equilibrium as b; b.warm()")
    if base.json is None or new.json is None:
        print(f"\n(base {a.baseline} writes no --json: its tables merged with this tree's)")
        print(baselines.merged_tables(base.stdout, new.stdout))
    else:
        side_by_side(base, new, a.baseline)
        if a.only == "errors":  # the other tables, cell by cell
            print(baselines.merged_tables(base.stdout, new.stdout))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(dict(base=base.json, new=new.json, ref=a.baseline), fh, indent=1,
                      default=float)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds per density for table 1")
    ap.add_argument("--error-seeds", default="1", help="seeds of the error table, e.g. 1,2")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--gtols", default=",".join(f"{g:g}" for g in GTOLS))
    ap.add_argument("--paper-time-limit", type=float, default=900.0,
                    help="s per start for the paper's method")
    ap.add_argument("--paper-fractions", default="0.30",
                    help="densities the paper's method runs at (one start each)")
    ap.add_argument("--workers", type=int, help="processes (default: one per core; with "
                    "--baseline, per side: half the cores)")
    ap.add_argument("--only", choices=("minima", "errors"))
    ap.add_argument("--quick", action="store_true", help="1 seed, newton and lbfgs, 120 s "
                    "for the paper's method")
    ap.add_argument("--json", help="write the raw rows here")
    ap.add_argument("--figure", help="write the k̄, ρ̄ against gtol figure here (PNG)")
    ap.add_argument("--replot", metavar="JSON", help="tables and figure from a --json file of "
                    "an earlier run, without running anything")
    ap.add_argument("--baseline", metavar="REF", help="table 1 for the commit REF and this tree "
                    "side by side, run concurrently (implies --only minima unless --only "
                    "errors is given; --workers per side, default half the cores)")
    ap.add_argument("--same-script", action="store_true", help="with --baseline: REF's code "
                    "runs this script (table 1 calls only minimise(atoms), which both have), "
                    "so both sides also time the CPU each start takes; without it REF's own "
                    "script runs")
    settings.add_argument(ap)
    a = ap.parse_args(argv)
    if a.baseline:
        return against_baseline(a, sys.argv[1:] if argv is None else argv)
    if a.replot:
        with open(a.replot) as fh:
            old = json.load(fh)
        gtols = tuple(sorted({r["gtol"] for c in old["crossings"] for r in c["rows"]},
                             reverse=True))
        err_seeds = {c["seed"] for c in old["crossings"]}
        minima_table([t for t in old["minima"]])
        err = [t for t in old["minima"] if t["seed"] in err_seeds]
        error_table(err, old["crossings"], old["verified"], old["paper"], gtols)
        target_table(err, old["paper"])
        if a.figure:
            figure(err, old["crossings"], old["verified"], a.figure)
        return
    a.workers = a.workers or baselines.cores()
    gtols = tuple(float(g) for g in a.gtols.split(","))
    methods = a.methods.split(",")
    if a.quick:
        a.seeds, methods, a.paper_time_limit = 1, ["newton", "lbfgs"], 120.0
    error_seeds = [int(s) for s in a.error_seeds.split(",")]
    seeds = list(range(1, a.seeds + 1))
    t0 = time.perf_counter()
    truth_seeds = sorted(set(seeds) | (set(error_seeds) if a.only != "minima" else set()))
    jobs = [dict(kind="minimum", fraction=f, seed=s, option=a.option) for s in truth_seeds
            for f in FRACTIONS]
    truths = run(jobs, a.workers)
    print(f"(minima: {time.perf_counter() - t0:.0f} s wall on {a.workers} workers)", flush=True)
    minima_table([t for t in truths if t["seed"] in seeds])
    out = dict(minima=truths)
    if a.only != "minima":
        err = [t for t in truths if t["seed"] in error_seeds]
        jobs = [dict(kind="paper", fraction=float(f), seed=error_seeds[0], gtols=gtols,
                     time_limit=a.paper_time_limit) for f in a.paper_fractions.split(",")]
        jobs += [dict(kind="crossings", fraction=t["fraction"], seed=t["seed"], method=m,
                      gtols=gtols, option=a.option) for m in methods for t in err]
        jobs += [dict(kind="verified", fraction=t["fraction"], seed=t["seed"], method=m,
                      gtol=g, option=a.option) for m in methods for g in gtols for t in err]
        done = run(jobs, a.workers)
        paper_rows = [d for d in done if d["kind"] == "paper"]
        cross = [d for d in done if d["kind"] == "crossings"]
        ver = [d for d in done if d["kind"] == "verified"]
        error_table(err, cross, ver, paper_rows, gtols)
        target_table(err, paper_rows)
        out.update(crossings=cross, verified=ver, paper=paper_rows)
        if a.figure:
            figure(err, cross, ver, a.figure)
    print(f"\n(total {time.perf_counter() - t0:.0f} s wall)")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1, default=float)


if __name__ == "__main__":
    main()
