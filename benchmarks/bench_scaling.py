"""Scaling of the calculator and the minimiser with N, in 2D and 3D, against LAMMPS E+F.

For N ≈ 10³, 10⁴, 10⁵ particles, scenes of the present builders are timed:
- 2D: System 1's mixture (15- and 5-particle DLA aggregates) at 26 % area fraction;
- 3D: 50-particle DLA aggregates at 5 % volume fraction. Random sequential adsorption jams
  near 7 %.

Both use the strain presets' 400 nm cutoff (smooth) and R = 50 nm. Each case runs in a fresh
process, for its peak memory (ru_maxrss) and a warm numba cache. The columns:
- **E+F**: energy and forces, the kernel (``VdWTerm.compute``) and ``atoms.get_forces()``;
- **LAMMPS**: LAMMPS ``pair_style colloid`` E+F, plain cutoff, same skin, in the same process;
- **Hessian**: E+F+Hessian (BSR);
- **iteration**: wall time per iteration of ``minimise(method="auto")``: Newton up to
  ``NewtonOptions.dense_limit`` coordinates, L-BFGS beyond; with the calculator's default
  skin (0.05 × cutoff), while the E+F columns use LAMMPS's 2 Å;
- **to gtol 1e-3**: accepted steps until ‖g‖ first fell below 1e-3 eV/Å; **to a verified
  minimum**: the iterations (and wall time) of the whole run. Both are within a wall-time
  budget per case (``--budget``, s); ``>n`` means not reached within the budget, after n
  iterations.

    python benchmarks/bench_scaling.py [--sizes 1000 10000 100000] [--dims 2 3] [--budget 120]
    python benchmarks/bench_scaling.py --sizes 10000 --dims 3 --fraction3d 0.10  # 3D target

(10⁵ particles take minutes per case; ``--sizes 1000 10000`` is the quick table.)
"""
import argparse
import json
import os
import subprocess
import sys

CASE = r'''
import json, os, resource, sys, time
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
import numpy as np
from ase_vdwcomposite import CompositeCalculator, RigidAggregates, minimise, units
from ase_vdwcomposite.build import composite
from ase_vdwcomposite.geometry import Scene

n, dim, budget = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
fraction3d = float(sys.argv[4])
cutoff = 4000.0
t0 = time.perf_counter()
if dim == 2:
    na = max(2, n // 10)
    atoms = composite([(na // 2, 15), (na - na // 2, 5)], radius=units.PAPER_RADIUS,
                      fraction=0.26, seed=1)
else:
    atoms = composite([(max(2, n // 50), 50)], radius=units.PAPER_RADIUS, fraction=fraction3d,
                      dim=3, seed=1, placement="compress" if fraction3d > 0.06 else "rsa")
t_build = time.perf_counter() - t0
RigidAggregates.attach(atoms)
atoms.calc = CompositeCalculator(cutoff=cutoff, skin=2.0)
atoms.get_forces()
term = atoms.calc.terms_for(atoms)[0]
scene = Scene.from_atoms(atoms)

def best(fn, k=3):
    ts = []
    for _ in range(k):
        t = time.perf_counter(); fn(); ts.append(time.perf_counter() - t)
    return min(ts)

t_ef = best(lambda: term.compute(scene, forces=True))
sign = [1.0]
def get_forces():
    sign[0] = -sign[0]
    p = atoms.get_positions(); p[0, 0] += sign[0] * 1e-3; atoms.set_positions(p)
    t = time.perf_counter(); atoms.get_forces(); return time.perf_counter() - t
t_ase = min(get_forces() for _ in range(3))
t_h = best(lambda: term.compute(scene, forces=True, hessian=True), 2)
t_lmp = float("nan")
try:
    from ase_vdwcomposite.testing.lammps import LammpsColloid
    lmp = LammpsColloid(atoms, units.PAPER_RADIUS, atoms.calc.parameters["sigma"],
                        atoms.calc.parameters["hamaker"], cutoff, skin=2.0)
    t_lmp = min(lmp.time_per_evaluation(5) for _ in range(3))
    lmp.close()
except Exception as err:  # no LAMMPS installed: the column stays empty
    print(f"LAMMPS: {err}", file=sys.stderr)

# the minimiser, with the calculator's default skin (what a user gets; 2 Å, LAMMPS's, would
# rebuild the neighbour list at nearly every step): a short run for the cost per iteration,
# then the budget
start = atoms.copy()
start.calc = CompositeCalculator(cutoff=cutoff)
RigidAggregates.attach(start)
probe = minimise(start, gtol=1e-3, maxiter=3)
t_it = probe.wall_time / max(probe.nit, 1)
work = atoms.copy()
work.calc = CompositeCalculator(cutoff=cutoff)
RigidAggregates.attach(work)
maxiter = int(max(10, budget / max(t_it, 1e-6)))
res = minimise(work, gtol=1e-3, maxiter=maxiter)
# accepted steps until ‖g‖ first fell below 1e-3 (history: one entry per accepted step)
first_gtol = next((k + 1 for k, h in enumerate(res.history) if h[1] <= 1e-3), None)
out = dict(n=len(atoms), dim=dim, aggregates=int(atoms.get_tags().max() + 1), build=t_build, ef=t_ef, ase=t_ase, lmp=t_lmp, hessian=t_h,
           iteration=res.wall_time / max(res.nit, 1), method=res.method, nit=res.nit,
           gtol_at=first_gtol, verified=bool(res.converged), status=res.status,
           maxiter=maxiter, wall=res.wall_time,
           rss=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
print(json.dumps(out))
'''


def run_case(n, dim, budget, fraction3d=0.05):
    proc = subprocess.run([sys.executable, "-c", CASE, str(n), str(dim), str(budget),
                           str(fraction3d)],
                          capture_output=True, text=True, env=dict(os.environ))
    if proc.returncode != 0:
        return dict(n=n, dim=dim, error=proc.stderr.strip().splitlines()[-1][:120])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def row(r):
    if "error" in r:
        return f"| {r['dim']}D | ~{r['n']} | – | failed: {r['error']} | | | | | | | |"
    ms = lambda t: f"{1e3 * t:.3g}"  # noqa: E731
    to_gtol = str(r["gtol_at"]) if r["gtol_at"] is not None else f">{r['nit']}"
    verified = (f"{r['nit']} ({r['wall']:.0f} s)" if r["verified"]
                else f">{r['nit']} ({r['status']}, {r['wall']:.0f} s)")
    ratio = r["ef"] / r["lmp"] if r["lmp"] == r["lmp"] else float("nan")
    return (f"| {r['dim']}D | {r['n']} ({r['aggregates']} agg.) | {r['build']:.1f} | "
            f"{ms(r['ef'])} ({ratio:.2f}×) | {ms(r['ase'])} | {ms(r['lmp'])} | "
            f"{ms(r['hessian'])} | {ms(r['iteration'])} ({r['method']}) | {to_gtol} | "
            f"{verified} | {r['rss']:.0f} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--budget", type=float, default=120.0,
                    help="wall-time budget of the minimisation per case, s (default 120)")
    ap.add_argument("--fraction3d", type=float, default=0.05,
                    help="volume fraction of the 3D scenes (default 0.05; above 0.06 they are "
                         "compressed: the 3D target scene is --fraction3d 0.10)")
    a = ap.parse_args(argv)
    print(f"one thread; cutoff 400 nm; minimisation budget {a.budget:g} s per case\n")
    print("| dim | N | build s | E+F ms (/ LAMMPS) | get_forces ms | LAMMPS E+F ms | "
          "E+F+H ms | ms / iteration | it. to gtol 1e-3 | it. to a verified minimum | "
          "peak MB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for dim in a.dims:
        for n in a.sizes:
            print(row(run_case(n, dim, a.budget, a.fraction3d)), flush=True)


if __name__ == "__main__":
    main()
