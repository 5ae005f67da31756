"""The Newton method's options side by side, in one process: iterations, wall time, energy,
dense factorisations per iteration of ``minimise`` to a verified minimum, and the minimum's
network measures k̄ and ρ̄ (``network_measures``, the paper's 3 nm threshold).

Variants (module settings of ``rigid/minimise.py``, ``contacts.NAME`` of ``rigid/contacts.py``,
restored after each run):

* ``default``;
* ``no-settle``: ``SETTLE_CONTACTS = False`` (contacts in the well's outer part cut the step);
* ``no-landing``: ``LANDINGS = 0`` (the step stops where the first approaching pair lands);
* ``growth``: ``LANDING_GROWTH = 0.25`` (long landing steps may grow the trust radius);
* ``stop21-subproblem``: ``SUBPROBLEM_RTOL = 1e-3``, ``MU_LADDER = 1, 4, 16``;
* large scenes (from ``LARGE_SCENE`` = 600 coordinates; stop 23): ``no-resolve``
  (``LANDING_RESOLVES = 0``: a landed step keeps the subproblem's μ), ``resolve8``,
  ``no-memory`` (``RADIUS_MEMORY = inf``: the radius doubles past a rejected length),
  ``double`` (no single-precision factorisations), ``single-only`` (single precision without
  the other two), ``no-chord`` (``contacts.CHORD_RATE = 0``: the projection refactorises a
  sparse J Jᵀ at every iterate), ``stop22`` (all of these off: stop 22's method), and
  ``large-everywhere`` (``LARGE_SCENE = 0``: the large-scene settings on a small scene too);
  stop 24: ``stop23`` (``LANDED_ROUNDING = 0``, ``LANDED_BACKUP = False``: a landed pair
  that limits the step ends the landing; ``contacts.CHORD_RATE = 0.1`` and
  ``CHORD_ITERATIONS = 8``: stop 23's rules), ``stop24-landing`` (the landing change alone),
  ``no-backup`` and ``chord-0.3-cap8`` (the chord iteration within the 8-iteration cap:
  ~5e-7 Å short of the projection's tolerance); stop 25: ``stop24`` (``CONVEX_APPROACH = 0``:
  the model keeps the negative curvature of approaching pairs) and ``scaled``
  (``SCALED_TRUST = 10``: the trust region scaled per aggregate, an option) and ``scaled3``
  (its clip narrowed to [1/9, 9]); stop 26: ``stop25`` (``MODEL_CURVATURE = 0``: the approach
  model keeps the far field's pairs) and ``model-1e-6`` (it leaves out pairs up to 1e-6 eV/Å²);
  stop 27: ``chord`` (``contacts.PROJECT_KRYLOV = 0``: a sparse projection's corrections by
  chord steps and refactorisations, stop 26's, instead of conjugate gradients); stop 29:
  ``no-budget`` (``BUDGET_CONTACTS = False``: a contact in the well's inner part that
  limits a step cuts it, stop 28's rule); stop 30: ``rtol-0.3``, ``rtol-0.5``
  (``SUBPROBLEM_RTOL``: ‖p‖ within 30 or 50 % of the trust radius instead of 10 %).

``--first N`` adds a third table: over the first N trial steps of each run, the median ‖q‖/Δ
and μ, the pairs landed, the ratio's 10th percentile and the median radius (stop 25's trace of
the collapse: ``--scene 3d --seeds 1 --variants default,stop24 --first 100``).

A second table counts the trial steps that landed pairs, the median fraction of the trust
radius they used, and why their landing ended (``last_step["landing_end"]``: ``on the
radius``; ``resolves spent`` — μ still to lower, :data:`LANDING_RESOLVES` used, or 0 in a
small scene; ``landed pair`` — a pair already landed limits the step; ``contact`` — a
contact in the well limits it; ``free`` — no approaching pair landed, contacts settled;
``not definite``, ``singular``, ``landings``, ``reach``).  Stop 24 found that way that three
landing steps in five ended at ``landed pair``, a hair short of α = 1 (``LANDED_ROUNDING``).

Scenes: System 1 starts (``--fractions``, ``--seeds``; 800 nm cutoff, gtol 1e-5 eV/Å, as
``bench_equilibrium.py``) or ``--scene 3d``: issue 15's 200 × 50 at 10 % in 3D (``--seeds``;
400 nm, gtol 1e-3 eV/Å, several minutes a variant and seed).  One thread.  A path through the
collapse of 200 aggregates is chaotic: a change in the last digit of one step moves the
iteration count by ±30 %, so compare variants over several seeds.

    python benchmarks/bench_newton_variants.py --fractions 0.22,0.26,0.30,0.38 --seeds 1,2
    python benchmarks/bench_newton_variants.py --scene 3d --variants default,growth
    python benchmarks/bench_newton_variants.py --scene 3d --seeds 1,2,3,4 --variants default,stop22
"""
import argparse
import importlib
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, ".."))

M = importlib.import_module("ase_vdwcomposite.rigid.minimise")
network_measures = importlib.import_module("ase_vdwcomposite.analysis").network_measures
MODULES = {"": M, "contacts": importlib.import_module("ase_vdwcomposite.rigid.contacts")}


def _where(key):
    """(module, name) of a setting: ``NAME`` in rigid/minimise.py, ``contacts.NAME`` in
    rigid/contacts.py."""
    mod, _, name = key.rpartition(".")
    return MODULES[mod], name


VARIANTS = {
    "default": {},
    "no-settle": {"SETTLE_CONTACTS": False},
    "no-landing": {"LANDINGS": 0},
    "no-resolve": {"LANDING_RESOLVES": 0},
    "resolve8": {"LANDING_RESOLVES": 8},
    "no-memory": {"RADIUS_MEMORY": np.inf},
    "double": {"SINGLE_PRECISION": False},
    "single-only": {"LANDING_RESOLVES": 0, "RADIUS_MEMORY": np.inf},
    "no-chord": {"contacts.CHORD_RATE": 0.0},
    "chord-0.3-cap8": {"contacts.CHORD_ITERATIONS": 8},
    "stop22": {"LARGE_SCENE": 10**9, "contacts.CHORD_RATE": 0.0},
    "stop23": {"LANDED_ROUNDING": 0.0, "LANDED_BACKUP": False, "contacts.CHORD_RATE": 0.1,
               "contacts.CHORD_ITERATIONS": 8},
    "stop24-landing": {"contacts.CHORD_RATE": 0.1, "contacts.CHORD_ITERATIONS": 8},
    "no-backup": {"LANDED_BACKUP": False},
    "scaled": {"SCALED_TRUST": 10.0},
    "scaled3": {"SCALED_TRUST": 3.0},
    "stop24": {"CONVEX_APPROACH": 0.0},
    "model-1e-6": {"MODEL_CURVATURE": 1e-6},
    "stop25": {"MODEL_CURVATURE": 0.0},
    "chord": {"contacts.PROJECT_KRYLOV": 0.0},
    "no-budget": {"BUDGET_CONTACTS": False},
    "rtol-0.3": {"SUBPROBLEM_RTOL": 0.3},
    "rtol-0.5": {"SUBPROBLEM_RTOL": 0.5},
    "large-everywhere": {"LARGE_SCENE": 0},
    "growth": {"LANDING_GROWTH": 0.25},
    "stop21-subproblem": {"SUBPROBLEM_RTOL": 1e-3, "MU_LADDER": np.array([1.0, 4.0, 16.0])},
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


def run(atoms, calc, gtol, settings, first=0):
    saved = {k: getattr(*_where(k)) for k in settings}
    calls = [0]
    landed = []  # (‖q‖ / Δ, why the landing ended) of every trial step that landed pairs
    steps = []  # (‖q‖ / Δ, μ, pairs landed, ρ, Δ) of the first ``first`` trial steps

    def trial(opt):
        last = opt.last_step
        if last["landed"]:
            landed.append((last["norm"] / last["radius"], last["landing_end"]))
        if len(steps) < first:
            steps.append((last["norm"] / last["radius"], opt.mu or 0.0, last["landed"],
                          last["rho"], last["radius"]))
    potrf, spotrf = M._POTRF, M._SPOTRF

    def counting(f):
        def counted(*args, **kw):
            calls[0] += 1
            return f(*args, **kw)
        return counted

    try:
        for k, v in settings.items():
            setattr(*_where(k), v)
        M._POTRF, M._SPOTRF = counting(potrf), counting(spotrf)
        work = atoms.copy()
        work.calc = calc()
        t0 = time.perf_counter()
        res = M.minimise(work, gtol=gtol, maxiter=30000, trial_callback=trial)
        wall = time.perf_counter() - t0
        return res, wall, calls[0], landed, steps, network_measures(work)
    finally:
        M._POTRF, M._SPOTRF = potrf, spotrf
        for k, v in saved.items():
            setattr(*_where(k), v)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", choices=("system1", "3d"), default="system1")
    ap.add_argument("--fractions", default="0.30")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--first", type=int, default=0, metavar="N",
                    help="a third table: the first N trial steps of each run")
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help=f"comma-separated, of {', '.join(VARIANTS)}")
    a = ap.parse_args()
    names = a.variants.split(",")
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant(s) {', '.join(unknown)}; known: {', '.join(VARIANTS)}")
    from threadpoolctl import threadpool_limits
    totals = {n: [0, 0.0] for n in names}
    landings, firsts = [], []
    with threadpool_limits(1):
        import bench_equilibrium as be
        be.warm()  # numba compilation outside the timings
        # (k̄ and ρ̄ of the minimum reached, Threshold(3 nm) as in the paper: the variants
        # reach other minima from the same start, so their accuracy is compared in mean)
        print("| scene | variant | verified | iterations | wall s | E eV | dense factorisations "
              "/ iteration | k̄ | ρ̄ |\n|---|---|---|---|---|---|---|---|---|")
        for label, atoms, calc, gtol in scenes(a):
            for n in names:
                res, wall, nf, landed, steps, net = run(atoms, calc, gtol, VARIANTS[n], a.first)
                landings.append((label, n, landed))
                firsts.append((label, n, np.array(steps).reshape(-1, 5)))
                totals[n][0] += res.nit
                totals[n][1] += wall
                print(f"| {label} | {n} | {res.converged} | {res.nit} | {wall:.2f} | "
                      f"{res.energy:.2f} | {nf / max(res.nit, 1):.2f} | {net['kbar']:.3f} | "
                      f"{net['rhobar']:.4g} |", flush=True)
    print("\n| variant | iterations in all | wall s in all |\n|---|---|---|")
    for n in names:
        print(f"| {n} | {totals[n][0]} | {totals[n][1]:.1f} |")
    # why landing steps ended (NewtonTrustRegion._land: last_step["landing_end"]), and how
    # much of the trust radius they used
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

    if a.first:
        # the start of each run (stop 25 found this way that the collapse's first steps used a
        # fifth of the trust radius: μ set by approaching pairs' negative curvature)
        print(f"\n| scene | variant | first {a.first} steps: median ‖q‖ / Δ | median μ eV/Å² | "
              "pairs landed | ρ 10th percentile | median Δ Å |\n|---|---|---|---|---|---|---|")
        for label, n, st in firsts:
            print(f"| {label} | {n} | {np.median(st[:, 0]):.2f} | {np.median(st[:, 1]):.2f} | "
                  f"{int(st[:, 2].sum())} | {np.percentile(st[:, 3], 10):.2f} | "
                  f"{np.median(st[:, 4]):.1f} |")


if __name__ == "__main__":
    main()
