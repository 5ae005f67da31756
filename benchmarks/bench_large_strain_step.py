"""One strain step at large N, from an equilibrated start made by tiling.

No 10⁵-particle start can be brought to a verified minimum directly, so the start is a verified
1 000-particle minimum (System 1's mixture at 30 %, 400 nm cutoff) tiled k × k. By symmetry
the tiling is a stationary point of the large system; the minimiser does not know it is
periodic. Each tiling then takes the paper protocol's first ramp step (strain 0.025, bonds
within 3000 Å, per-step gtol 1e-3 eV/Å, default method), each case in a fresh process. The
1 × 1 row is the reference, measured in the same run. Columns: particles, coordinates, Newton
iterations of the step, wall time of the step, s, and the time per iteration, ms.

    python benchmarks/bench_large_strain_step.py [--tiles 1 2 5] [--timeout 1200]

The base tile's minimum depends on the code that minimises it, so two code versions compare
on the same problem only with ``--start FILE.npy`` (written by the first run, read by the
next).  ``--baseline REF`` runs the commit REF's copy of this script beside this one,
concurrently, with the same arguments, and merges their tables (``baselines.py``); give it a
``--start`` file that exists:

    python benchmarks/bench_large_strain_step.py --tiles 1 --start /tmp/tile.npy
    python benchmarks/bench_large_strain_step.py --tiles 1 2 --start /tmp/tile.npy --baseline REF

(k = 10 is 10⁵ particles; one step there takes far longer than 60 s.)  ``--floor`` times,
instead of the step, the least an iteration costs at the tiled start
(``bench_newton_floor.py``), and prints how many iterations 60 s allow at that cost:

    python benchmarks/bench_large_strain_step.py --floor --tiles 2 5 10 --start FILE.npy
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import baselines  # noqa: E402

CASE = r'''
import os, sys, time
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
import numpy as np
from ase_vdwcomposite import CompositeCalculator, RigidAggregates, minimise, units
from ase_vdwcomposite.build import composite
from ase_vdwcomposite.geometry import Scene
from ase_vdwcomposite.neighbours import aggregate_images
from ase_vdwcomposite.protocols.runner import run_strain
from ase_vdwcomposite.frames import read_frame
k, out, start, floor = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4] == "floor"
sys.path.insert(0, sys.argv[5])  # (benchmarks/, for --floor)
base = composite([(50, 15), (50, 5)], radius=units.PAPER_RADIUS, fraction=0.30, seed=1)
if start and os.path.exists(start):  # the base tile's minimum, as an earlier run wrote it
    pos = np.load(start)
    if pos.shape != base.positions.shape:
        raise SystemExit(f"{start}: {pos.shape} positions, the base tile has "
                         f"{base.positions.shape}")
    base.positions = pos
    RigidAggregates.attach(base)
else:
    RigidAggregates.attach(base)
    base.calc = CompositeCalculator(cutoff=4000.0)
    assert minimise(base).converged
    if start:
        with open(start, "wb") as f:
            np.save(f, base.positions)
base.set_constraint()
base.calc = None
sc = Scene.from_atoms(base)
img = aggregate_images(sc.positions, sc.cell, sc.pbc, sc.tags, 2 * base.info["radius"])
base.positions[:, :2] += img @ sc.cell  # every aggregate in one piece before tiling
big = base.repeat((k, k, 1))
nt = int(base.get_tags().max()) + 1
big.set_tags(np.tile(base.get_tags(), k * k) + nt * np.repeat(np.arange(k * k), len(base)))
big.info = dict(base.info)
if floor:  # the least an iteration costs, at the tiled start (bench_newton_floor.py)
    import json
    from bench_newton_floor import floor_parts
    from ase_vdwcomposite.rigid.minimise import blas_single_thread
    from ase_vdwcomposite.rigid.newton import NewtonTrustRegion
    from ase_vdwcomposite.rigid.system import RigidSystem
    RigidAggregates.attach(big)
    big.calc = CompositeCalculator(cutoff=4000.0)
    with blas_single_thread():  # one thread, as the minimiser
        newton = NewtonTrustRegion(RigidSystem(big))
        print(len(big), newton.system.ndof, json.dumps(floor_parts(newton)))
    raise SystemExit(0)
t0 = time.perf_counter()
run_strain(big, out, "paper", calculator={"cutoff": 4000.0}, equilibrate=False, stop_after=1,
           progress=False)
wall = time.perf_counter() - t0
f = read_frame(out, 1, rigid=False, state=True)
print(len(big), 3 * (nt * k * k), f.info["nit"], f"{wall:.1f}",
      f"{1e3 * wall / f.info['nit']:.0f}")
'''


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tiles", type=int, nargs="+", default=[1, 2, 5])
    ap.add_argument("--timeout", type=float, default=1200.0, help="per case, s")
    ap.add_argument("--start", metavar="FILE.npy",
                    help="the base tile's verified minimum: read from FILE if it exists, else "
                         "minimised and written there (the same start for other code versions)")
    ap.add_argument("--floor", action="store_true",
                    help="instead of the step, the least an iteration costs, timed at the "
                         "tiled start (bench_newton_floor.py), and the iterations 60 s allow "
                         "at that cost")
    ap.add_argument("--baseline", metavar="REF", help="the commit REF's copy of this script "
                    "beside this one, concurrently, tables merged (needs an existing --start)")
    argv = sys.argv[1:] if argv is None else list(argv)
    a = ap.parse_args(argv)
    if a.baseline:
        if not (a.start and os.path.exists(a.start)):
            ap.error("--baseline needs --start FILE.npy written by an earlier run (both sides "
                     "then step from the same minimum)")
        baselines.compare_outputs(__file__, argv, a.baseline)
        return
    if a.floor:
        from bench_newton_floor import floor_row, floor_total
        print("| tiles | evaluation | model | contacts | factorisation | floor ms | particles "
              "| coordinates | iterations 60 s allow at the floor |")
        print("|---|---|---|---|---|---|---|---|---|")
    else:
        print("| tiles | particles | coordinates | iterations | step s | ms / iteration |")
        print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for k in a.tiles:
            out = os.path.join(tmp, f"t{k}.traj")
            try:
                p = subprocess.run([sys.executable, "-c", CASE, str(k), out, a.start or "",
                                    "floor" if a.floor else "", HERE], text=True,
                                   capture_output=True, timeout=a.timeout)
            except subprocess.TimeoutExpired:
                print(f"| {k} × {k} | {1000 * k * k} | {300 * k * k} | – | > {a.timeout:.0f} "
                      "(timed out) | – |", flush=True)
                continue
            if p.returncode:
                print(f"| {k} × {k} | failed: {p.stderr.strip().splitlines()[-1][:100]} |")
                continue
            if a.floor:
                n, ndof, parts = p.stdout.strip().splitlines()[-1].split(" ", 2)
                parts = json.loads(parts)
                allowed = 60.0 / floor_total(parts)
                print(floor_row(f"{k} × {k}", parts, (n, ndof, f"{allowed:.0f}")), flush=True)
                continue
            n, ndof, nit, wall, per = p.stdout.split()[-5:]
            print(f"| {k} × {k} | {n} | {ndof} | {nit} | {wall} | {per} |", flush=True)


if __name__ == "__main__":
    main()
