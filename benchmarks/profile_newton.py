"""Where the Newton iterations go, by cause and by phase, on System 1 starts.

Every trial step of the Newton method is classified by what limited it:

* rejected — the energy did not fall enough (ρ ≤ 1e-4) or the curved step was unsafe;
* step bound, contact — cut by the no-overlap bound at a pair in the well (gap below the
  contact gap, 1.5 × the well's), approach — at a pair farther out, reach — by the largest move;
* landed — a step that landed approaching pairs on the well, or settled contacts of its outer
  part onto its minimum (``rigid/newton/landing.py``);
* trust radius — on the trust-region boundary;
* interior — a full Newton step;
* escape — a step along negative curvature from a state with ‖g‖ ≤ gtol;

and whether the model had negative curvature (the fields of ``TrialStep``, ``last_step``).
Phases follow the contacts formed (pairs in the well) against their number at the end:
approach (< 25 %), first contacts (25–75 %), zipping (75 % up to the final count), settling
(the final count reached: rolling and settling into the minimum).

``curved`` is the default method; ``unlanded`` the same with ``landings=0`` (the step stops
where the first approaching pair lands); ``--option NAME=VALUE`` changes a NewtonOptions field
of both (``settings.py``).  Compare with an older commit's profile by running that commit's
copy of this script (``python benchmarks/baselines.py REF`` prints its worktree).

    python benchmarks/profile_newton.py                       # 30 %, seed 1, both methods
    python benchmarks/profile_newton.py --fractions 0.22,0.30 --seeds 1,2
    python benchmarks/profile_newton.py --dim 3 --fractions 0.10 --cutoff 4000 --only curved
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from ase_vdwcomposite import CompositeCalculator, units  # noqa: E402
from ase_vdwcomposite.build import composite  # noqa: E402
from ase_vdwcomposite.rigid.minimise import blas_single_thread  # noqa: E402
from ase_vdwcomposite.rigid.newton import NewtonTrustRegion  # noqa: E402
from ase_vdwcomposite.rigid.system import RigidSystem  # noqa: E402
import settings  # noqa: E402

CAUSES = ("rejected", "bound: contact", "bound: approach", "bound: reach", "landed",
          "trust radius", "interior", "escape")
PHASES = ("approach", "first contacts", "zipping", "settling")
METHODS = ("unlanded", "curved")


def start(fraction, seed, dim=2, cutoff=None):
    atoms = composite([(25, 15), (25, 5)], radius=units.PAPER_RADIUS, fraction=fraction,
                      seed=seed, dim=dim)
    atoms.calc = CompositeCalculator() if cutoff is None else CompositeCalculator(cutoff=cutoff)
    return atoms


def classify(opt):
    """Cause of the last trial step and the contacts of the state it started from."""
    last = opt.last_step
    s = opt.system
    if last.escape:
        cause = "escape"
    elif not last.accepted:
        cause = "rejected"
    elif last.landed:
        cause = "landed"
    elif last.alpha < 1.0:
        if last.limit == -2:
            cause = "bound: reach"
        else:
            cause = "bound: contact" if last.limit_gap < s.contact_gap else "bound: approach"
    elif last.trust:
        cause = "trust radius"
    else:
        cause = "interior"
    return cause, bool(last.indefinite)


def profile(fraction, seed, method, gtol, maxiter, dim=2, cutoff=None, changes=None):
    atoms = start(fraction, seed, dim, cutoff)
    system = RigidSystem(atoms)
    rows = []

    def contacts_now():
        return len(system.close_pairs(system.contact_gap))

    with blas_single_thread():
        extra = {"unlanded": dict(landings=0), "curved": {}}[method]
        opt = NewtonTrustRegion(system, settings.options(dict(changes or {}, **extra)))
        ncont = [contacts_now()]

        def trial(o):
            cause, neg = classify(o)
            rows.append((cause, neg, ncont[-1]))
            ncont.append(contacts_now())

        t0 = time.perf_counter()
        res = opt.run(gtol, maxiter, trial_callback=trial)
        wall = time.perf_counter() - t0
    final = ncont[-1]
    return res, wall, rows, final


def phase(n, final):
    if n >= final:
        return "settling"
    if n < 0.25 * final:
        return "approach"
    return "first contacts" if n < 0.75 * final else "zipping"


def table(label, results):
    counts = {p: {c: 0 for c in CAUSES} for p in PHASES}
    neg = {p: 0 for p in PHASES}
    total = 0
    for _, _, rows, final in results:
        for cause, indefinite, n in rows:
            ph = phase(n, final)
            counts[ph][cause] += 1
            neg[ph] += indefinite
            total += 1
    print(f"\n### {label}: {total} trial steps over {len(results)} starts\n")
    print("| phase | steps | " + " | ".join(CAUSES) + " | negative curvature |")
    print("|---|---|" + "---|" * (len(CAUSES) + 1))
    for ph in PHASES + ("all",):
        sel = PHASES if ph == "all" else (ph,)
        n = sum(sum(counts[p].values()) for p in sel)
        cells = [sum(counts[p][c] for p in sel) for c in CAUSES]
        ng = sum(neg[p] for p in sel)
        def pct(k, n=n):
            return f"{k} ({100 * k / n:.0f} %)" if n else "0"
        print(f"| {ph} | {n} | " + " | ".join(pct(k) for k in cells) + f" | {pct(ng)} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fractions", default="0.30")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--gtol", type=float, default=1e-5, help="eV/Å")
    ap.add_argument("--maxiter", type=int, default=30000)
    ap.add_argument("--only", choices=METHODS, help="profile one method only")
    ap.add_argument("--dim", type=int, choices=(2, 3), default=2,
                    help="3: the paper's mixture in a cube (the 3D strain study's starts)")
    ap.add_argument("--cutoff", type=float, help="vdW cutoff, Å (default the calculator's)")
    settings.add_argument(ap)
    a = ap.parse_args()
    changes = settings.parse(a.option)
    starts = [(float(f), int(s)) for f in a.fractions.split(",") for s in a.seeds.split(",")]
    warm = start(0.30, 1000)
    NewtonTrustRegion(RigidSystem(warm)).run(1.0, 3)  # numba compilation outside the timings
    methods = [m for m in METHODS if a.only in (None, m)]
    for method in methods:
        results = []
        for f, s in starts:
            res, wall, rows, final = profile(f, s, method, a.gtol, a.maxiter,
                                             a.dim, a.cutoff, changes)
            results.append((res, wall, rows, final))
            print(f"{method} {f:.2f} seed {s}: {res.status}, {res.nit} iterations, {wall:.1f} s,"
                  f" {final} contacts, E = {res.energy:.2f} eV, λ_min = "
                  f"{res.min_eigenvalue:.3g} eV/Å²", flush=True)
        table(f"{method} steps", results)


if __name__ == "__main__":
    main()
