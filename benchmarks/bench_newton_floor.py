"""The least a Newton iteration can cost here, against two targets: 2 000 LAMMPS E+F
evaluations for a verified minimum of the 3D scene, and a strain step at 10⁵ particles in 60 s.

An iteration of the Newton method with curved steps (``rigid/newton/``) needs at least:
- **evaluation**: energy, forces and the pairs' U'/r, U'' at the new pose
  (``RigidSystem.evaluate(hessian=True)``);
- **model**: the reduced Hessian, in its cheapest form, the far field dropped
  (``RigidSystem.hessian(convex_gap=, drop=options.model_curvature)``; dense or sparse as the
  run);
- **contacts**: the contacts found, their weights w = (J Jᵀ)⁻¹ J g and the model's curvature
  term (``Contacts``, ``.forces``, ``.curvature``);
- **factorisation**: one factorisation of the model + μI at a definite μ (single-precision
  Cholesky of the lifted dense model, or SuperLU of the pinned sparse one).

It leaves out what an iteration spends beyond that: the subproblem's further factorisations
(~4.7 an iteration on the 3D scene), the landings, the end-point projection and the step
bound.  The floor times the iterations a run takes is what no tuning of an iteration can
beat; the target divided by the floor is how many iterations it allows.

- this script: 200 aggregates of 50 particles at 10 % in 3D (``--seeds``), minimised to a verified
  minimum at gtol 1e-3 while the floor is timed at trial steps ``--at``, with LAMMPS
  ``pair_style colloid`` E+F timed in the same process (target: 2 000 of them);
- The strain step at 10⁵ particles: ``bench_large_strain_step.py --floor`` (same parts).

    python benchmarks/bench_newton_floor.py [--seeds 1,2] [--at 1,150,300]
    python benchmarks/bench_newton_floor.py --option single_precision=false
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import settings  # noqa: E402

PARTS = ("evaluation", "model", "contacts", "factorisation")


def _best(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def floor_parts(opt, repeat=3):
    """The floor's parts (s each, best of ``repeat``) at the current state of the
    :class:`~ase_vdwcomposite.rigid.newton.NewtonTrustRegion` ``opt``."""
    import scipy.sparse
    from scipy.linalg import lapack

    from ase_vdwcomposite.rigid.equilibrium import lifted, sparse_definite_factor
    from ase_vdwcomposite.rigid.newton.contacts import Contacts
    s = opt.system
    _, forces, hess = s.evaluate(hessian=True)
    arms = s.arms()
    out = {"evaluation": _best(lambda: s.evaluate(hessian=True), repeat)}
    dense = not opt.sparse
    out["model"] = _best(lambda: s.hessian(hess, forces, arms, dense=dense,
                                           convex_gap=s.contact_gap,
                                           drop=opt.options.model_curvature), repeat)

    def contacts():
        c = Contacts(s, s.centres, s.rotations, s.contact_gap, options=opt.options)
        w = c.forces(opt.g)
        c.curvature(-w, out=opt.state.h.copy() if dense else None)
    out["contacts"] = _best(contacts, repeat)
    # a μ above every Gershgorin bound: definite, so the factorisation runs to its end
    if dense:
        a = np.asfortranarray(lifted(opt.model, opt.zero), dtype=np.float32)
        a[np.diag_indices_from(a)] += np.abs(a).sum(axis=1).max()

        def factorise():
            c, info = lapack.spotrf(a.copy(order="F"), lower=1, clean=0, overwrite_a=1)
            assert info == 0
    else:
        keep = opt.keep
        m = opt.model.tocsr()[keep][:, keep]
        m = (m + abs(m).sum(axis=1).max() * scipy.sparse.identity(m.shape[0])).tocsc()

        def factorise():
            assert sparse_definite_factor(m) is not None
    out["factorisation"] = _best(factorise, repeat)
    return out


def floor_total(parts):
    """The floor, s: the sum of its parts."""
    return sum(parts[k] for k in PARTS)


def floor_row(label, parts, extra=()):
    """A markdown row: label, the parts and their sum, ms, then ``extra`` cells."""
    cells = [label] + [f"{1e3 * parts[k]:.1f}" for k in PARTS] + \
        [f"**{1e3 * floor_total(parts):.1f}**"]
    return "| " + " | ".join(cells + [str(e) for e in extra]) + " |"


def run_3d(seed, at, repeat, options=None):
    from ase_vdwcomposite import CompositeCalculator, RigidAggregates, units
    from ase_vdwcomposite.build import composite
    atoms = composite([(200, 50)], radius=units.PAPER_RADIUS, fraction=0.10, dim=3, seed=seed,
                      placement="compress")
    RigidAggregates.attach(atoms)
    atoms.calc = CompositeCalculator(cutoff=4000.0)
    lmp_ms = float("nan")
    try:
        from ase_vdwcomposite.testing.lammps import LammpsColloid
        p = atoms.calc.parameters
        lmp = LammpsColloid(atoms, units.PAPER_RADIUS, p["sigma"], p["hamaker"], 4000.0,
                            skin=2.0)
        lmp_ms = 1e3 * min(lmp.time_per_evaluation(5) for _ in range(3))
        lmp.close()
    except Exception as err:  # no LAMMPS installed: the target stays unknown
        print(f"LAMMPS: {err}", file=sys.stderr)
    samples, trials, spent = [], [0], [0.0]

    def trial(opt):
        trials[0] += 1
        if trials[0] in at:
            t = time.perf_counter()
            samples.append(floor_parts(opt, repeat))
            spent[0] += time.perf_counter() - t
    from ase_vdwcomposite import minimise
    res = minimise(atoms, gtol=1e-3, maxiter=30000, trial_callback=trial,
                   **({} if options is None else {"options": options}))
    parts = {k: float(np.mean([p[k] for p in samples])) for k in PARTS} if samples else None
    return res, res.wall_time - spent[0], lmp_ms, parts


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--at", default="1,150,300",
                    help="trial steps at which the floor is timed (their mean is reported)")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many timings")
    settings.add_argument(ap)
    a = ap.parse_args(argv)
    options = settings.options(a.option) if a.option else None
    at = {int(x) for x in a.at.split(",")}
    print("3D 200 × 50 at 10 %, cutoff 400 nm, one thread; the floor's parts in ms an "
          "iteration (mean over the trial steps timed, each the best of "
          f"{a.repeat}); the run's wall time leaves out the timing\n")
    print("| seed | evaluation | model | contacts | factorisation | floor ms | LAMMPS E+F ms "
          "| verified | iterations | run s | ms / iteration | floor × iterations s "
          "| target 2 000 × LAMMPS s | iterations the target allows at the floor |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    from threadpoolctl import threadpool_limits
    with threadpool_limits(1):
        for seed in a.seeds.split(","):
            res, wall, lmp_ms, parts = run_3d(int(seed), at, a.repeat, options)
            if parts is None:
                print(f"| {seed} | (the run took fewer trial steps than --at) |")
                continue
            floor = floor_total(parts)
            target = 2.0 * lmp_ms  # 2 000 × ms, s
            print(floor_row(seed, parts, (
                f"{lmp_ms:.2f}", res.converged, res.nit, f"{wall:.1f}",
                f"{1e3 * wall / max(res.nit, 1):.0f}", f"{floor * res.nit:.1f}",
                f"{target:.1f}", f"{target / floor:.0f}")), flush=True)


if __name__ == "__main__":
    main()
