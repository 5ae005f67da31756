"""The Newton method's options side by side, in one process: iterations, wall time and energy
of ``minimise`` to a verified minimum, and the minimum's network measures k̄ and ρ̄
(``network_measures``, the paper's 3 nm threshold).

Each variant is a ``NewtonOptions`` (``settings.py``) passed as ``minimise(..., options=)``:

* ``default``: ``NewtonOptions()``;
* ``no-landing``: ``landings=0`` (the step stops where the first approaching pair lands);
* ``rtol-1e-3``, ``rtol-0.3``, ``rtol-0.5``: ``subproblem_rtol`` (‖p‖ within 0.1, 30 or
  50 % of the trust radius instead of 10 %);
* ``no-convex-approach``: ``convex_approach=0`` (the model keeps the negative curvature of
  approaching pairs); ``full-model``: ``model_curvature=0`` (the approach model keeps the far
  field's pairs); ``model-1e-6``: it leaves out pairs up to 1e-6 eV/Å²;
* large-scene settings (from ``large_scene`` = 600 coordinates): ``no-resolve``
  (``landing_resolves=0``: a landed step keeps the subproblem's μ), ``resolve8``,
  ``no-memory`` (``radius_memory=inf``: the radius doubles past a rejected length),
  ``double`` (``single_precision=False``), ``single-only`` (single precision without the
  other two), ``large-nowhere`` (``large_scene`` above every scene) and ``large-everywhere``
  (``large_scene=0``: the large-scene settings on a small scene too);
* ``--option NAME=VALUE`` (repeatable): one more variant, ``option``, with those fields.

A second table counts the trial steps that landed pairs, the median fraction of the trust
radius they used, and why their landing ended (``TrialStep.landing_end``: ``on the radius``;
``resolves spent`` — μ still to lower, ``landing_resolves`` used, or 0 in a small scene;
``landed pair`` — a pair already landed limits the step; ``contact`` — a contact in the well
limits it; ``free`` — no approaching pair landed, contacts settled; ``not definite``,
``singular``, ``landings``, ``reach``).  ``--first N`` adds a third: over the first N trial
steps of each run, the median ‖q‖/Δ and μ, the pairs landed, the ratio's 10th percentile and
the median radius (how much of the trust radius the first steps of a collapse use).

Scenes: System 1 starts (``--fractions``, ``--seeds``; 800 nm cutoff, gtol 1e-5 eV/Å, as
``bench_equilibrium.py``) or ``--scene 3d``: 200 aggregates of 50 particles at 10 % in 3D
(``--seeds``; 400 nm, gtol 1e-3 eV/Å, several minutes a variant and seed).  One thread.  A
path through the collapse of 200 aggregates is chaotic: a change in the last digit of one step
moves the iteration count by ±30 %, so compare variants over several seeds.

``--baseline REF`` runs the commit REF's own copy of this script and this one concurrently
with the same arguments (``--variants default`` unless given: a variant must be known to both)
and prints their tables merged, cells ``base → new (×ratio)`` (``baselines.py``).

    python benchmarks/bench_newton_variants.py --fractions 0.22,0.26,0.30,0.38 --seeds 1,2
    python benchmarks/bench_newton_variants.py --scene 3d --variants default,no-landing
    python benchmarks/bench_newton_variants.py --variants default --option landing_resolves=2
    python benchmarks/bench_newton_variants.py --fractions 0.30 --seeds 1,2 --baseline 7d92777
"""
import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.environ.get("VDW_CODE") or os.path.join(HERE, ".."))

import baselines  # noqa: E402
import settings  # noqa: E402

VARIANTS = {
    "default": {},
    "no-landing": {"landings": 0},
    "no-resolve": {"landing_resolves": 0},
    "resolve8": {"landing_resolves": 8},
    "no-memory": {"radius_memory": np.inf},
    "double": {"single_precision": False},
    "single-only": {"landing_resolves": 0, "radius_memory": np.inf},
    "large-nowhere": {"large_scene": 10**9},
    "large-everywhere": {"large_scene": 0},
    "no-convex-approach": {"convex_approach": 0.0},
    "model-1e-6": {"model_curvature": 1e-6},
    "full-model": {"model_curvature": 0.0},
    "rtol-1e-3": {"subproblem_rtol": 1e-3},
    "rtol-0.3": {"subproblem_rtol": 0.3},
    "rtol-0.5": {"subproblem_rtol": 0.5},
}


def scenes(a):
    from ase_vdwcomposite import CompositeCalculator, RigidAggregates, units
    from ase_vdwcomposite.build import composite
    if a.scene == "3d":
        for s in a.seeds.split(","):
            atoms = composite([(200, 50)], radius=units.PAPER_RADIUS, fraction=0.10, dim=3,
                              seed=int(s), placement="compress")
            RigidAggregates.attach(atoms)
            yield (f"3D 200 x 50, 10 %, seed {s}", atoms,
                   (lambda: CompositeCalculator(cutoff=4000.0)), 1e-3)
        return
    import bench_equilibrium as be
    for f in a.fractions.split(","):
        for s in a.seeds.split(","):
            yield f"System 1 {float(f):.2f} seed {s}", be.start(float(f), int(s)), \
                CompositeCalculator, 1e-5


def run(atoms, calc, gtol, options, first=0):
    """``minimise`` of a copy of ``atoms`` with ``options`` (a NewtonOptions, None: the
    defaults); (result, wall s, landing steps, first steps, network measures)."""
    from ase_vdwcomposite import minimise
    from ase_vdwcomposite.analysis import network_measures
    landed = []  # (‖q‖ / Δ, why the landing ended) of every trial step that landed pairs
    steps = []  # (‖q‖ / Δ, μ, pairs landed, ρ, Δ) of the first ``first`` trial steps

    def trial(opt):
        last = opt.last_step
        if last.landed:
            landed.append((last.norm / last.radius, last.landing_end))
        if len(steps) < first:
            steps.append((last.norm / last.radius, getattr(opt, "mu", None) or 0.0,
                          last.landed, last.rho, last.radius))

    work = atoms.copy()
    work.calc = calc()
    kw = {} if options is None else {"options": options}
    t0 = time.perf_counter()
    res = minimise(work, gtol=gtol, maxiter=30000, trial_callback=trial, **kw)
    wall = time.perf_counter() - t0
    return res, wall, landed, steps, network_measures(work)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", choices=("system1", "3d"), default="system1")
    ap.add_argument("--fractions", default="0.30")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--first", type=int, default=0, metavar="N",
                    help="a third table: the first N trial steps of each run")
    ap.add_argument("--variants", help=f"comma-separated, of {', '.join(VARIANTS)} (default: "
                    "all; with --baseline: default)")
    ap.add_argument("--baseline", metavar="REF", help="the commit REF's copy of this script "
                    "beside this one, concurrently, tables merged")
    settings.add_argument(ap)
    argv = sys.argv[1:] if argv is None else list(argv)
    a = ap.parse_args(argv)
    if a.baseline:
        extra = [] if a.variants else ["--variants", "default"]
        new_args = [x for o in a.option for x in ("--option", o)]
        baselines.compare_outputs(__file__, argv + extra, a.baseline, new_args=new_args,
                                  drop=("--option",))
        return
    variants = {n: VARIANTS[n] for n in (a.variants.split(",") if a.variants else VARIANTS)
                if n in VARIANTS}
    unknown = [n for n in (a.variants or "").split(",") if n and n not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant(s) {', '.join(unknown)}; known: {', '.join(VARIANTS)}")
    if a.option:
        variants["option"] = settings.parse(a.option)
    options = {n: settings.options(v) if v else None for n, v in variants.items()}
    names = list(variants)
    from threadpoolctl import threadpool_limits
    totals = {n: [0, 0.0] for n in names}
    landings, firsts = [], []
    with threadpool_limits(1):
        import bench_equilibrium as be
        be.warm()  # numba compilation outside the timings
        # (k̄ and ρ̄ of the minimum reached, Threshold(3 nm) as in the paper: the variants
        # reach other minima from the same start, so their accuracy is compared in mean)
        print("| scene | variant | verified | iterations | wall s | E eV | k̄ | ρ̄ |\n"
              "|---|---|---|---|---|---|---|---|")
        for label, atoms, calc, gtol in scenes(a):
            for n in names:
                res, wall, landed, steps, net = run(atoms, calc, gtol, options[n], a.first)
                landings.append((label, n, landed))
                firsts.append((label, n, np.array(steps).reshape(-1, 5)))
                totals[n][0] += res.nit
                totals[n][1] += wall
                print(f"| {label} | {n} | {res.converged} | {res.nit} | {wall:.2f} | "
                      f"{res.energy:.2f} | {net['kbar']:.3f} | {net['rhobar']:.4g} |",
                      flush=True)
    print("\n| variant | iterations in all | wall s in all |\n|---|---|---|")
    for n in names:
        print(f"| {n} | {totals[n][0]} | {totals[n][1]:.1f} |")
    # why landing steps ended (TrialStep.landing_end), and how much of the trust radius they
    # used
    ends = sorted({e for _, _, landed in landings for _, e in landed})
    print("\n| scene | variant | landing steps | median ‖q‖ / Δ | " + " | ".join(ends) + " |")
    print("|---|---|---|---|" + "---|" * len(ends))
    for label, n, landed in landings:
        count = {e: 0 for e in ends}
        for _, e in landed:
            count[e] += 1
        med = np.median([r for r, _ in landed]) if landed else np.nan
        print(f"| {label} | {n} | {len(landed)} | {med:.2f} | " +
              " | ".join(str(count[e]) for e in ends) + " |")

    if a.first:  # the start of each run: how much of the trust radius its steps use
        print(f"\n| scene | variant | first {a.first} steps: median ‖q‖ / Δ | median μ eV/Å² | "
              "pairs landed | ρ 10th percentile | median Δ Å |\n|---|---|---|---|---|---|---|")
        for label, n, st in firsts:
            print(f"| {label} | {n} | {np.median(st[:, 0]):.2f} | {np.median(st[:, 1]):.2f} | "
                  f"{int(st[:, 2].sum())} | {np.percentile(st[:, 3], 10):.2f} | "
                  f"{np.median(st[:, 4]):.1f} |")


if __name__ == "__main__":
    main()
