"""One strain step at large N, from an equilibrated start made by tiling (issue 15's 10⁵ target).

No 10⁵-particle start can be brought to a verified minimum today, so the start is a verified
1 000-particle minimum (System 1's mixture at 30 %, 400 nm cutoff) tiled k × k. By symmetry
the tiling is a stationary point of the large system; the minimiser does not know it is
periodic. Each tiling then takes the paper protocol's first ramp step (strain 0.025, bonds
within 3000 Å, per-step gtol 1e-3 eV/Å, default method). The 1 × 1 row is the baseline,
measured in the same run. Columns: particles, coordinates, Newton iterations of the step,
wall time of the step, s, and the time per iteration, ms; then the trial steps, how many were
rejected, and how many a contact in the well cut short (``last_step["landing_end"] ==
"contact"``, with their median α: stop 28's rule, ``--set BUDGET_CONTACTS=False``).

    python benchmarks/bench_large_strain_step.py [--tiles 1 2 5] [--timeout 1200]
    python benchmarks/bench_large_strain_step.py --set LARGE_SCENE=10**9 \
        --set contacts.CHORD_RATE=0    # stop 22's Newton method

The base tile's minimum depends on the code that minimises it, so two code versions compare
on the same problem only with ``--start FILE.npy`` (written by the first run, read by the
next).  ``--set NAME=VALUE`` (repeatable) sets a module constant of ``rigid/minimise.py`` (or, as
``contacts.NAME``, of ``rigid/contacts.py``) in each case's process first (VALUE a Python
expression), for side-by-side runs of the Newton method's options.

(k = 10 is 10⁵ particles; one step there takes far longer than the 60 s target, see the
README's Speed section.)  ``--floor`` times, instead of the step, the least one of its
iterations costs, at the step's start (``bench_newton_floor.py``), and prints how many
iterations the 60 s target allows at that cost:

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
import importlib
for kv in sys.argv[6:]:
    key, value = kv.split("=", 1)
    mod, _, name = key.rpartition(".")
    M = importlib.import_module("ase_vdwcomposite.rigid." + (mod or "minimise"))
    if not hasattr(M, name):
        raise SystemExit(f"rigid/{mod or 'minimise'}.py has no setting {name!r}")
    setattr(M, name, eval(value, {"np": np}))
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
N = importlib.import_module("ase_vdwcomposite.rigid.minimise").NewtonTrustRegion
trials, step = [], N.step


def counted(self, direction=None):  # what ended each trial step (last_step)
    if floor:  # the least an iteration costs, at the step's start (bench_newton_floor.py)
        import json
        from bench_newton_floor import floor_parts
        parts = floor_parts(self)
        print(len(big), self.system.ndof, json.dumps(parts))
        sys.stdout.flush()
        os._exit(0)
    accepted = step(self, direction)
    trials.append((accepted, self.last_step["landing_end"], self.last_step["alpha"]))
    return accepted


N.step = counted
t0 = time.perf_counter()
run_strain(big, out, "paper", calculator={"cutoff": 4000.0}, equilibrate=False, stop_after=1,
           progress=False)
wall = time.perf_counter() - t0
f = read_frame(out, 1, rigid=False, state=True)
cut = [a for _, end, a in trials if end == "contact"]
print(len(big), 3 * (nt * k * k), f.info["nit"], f"{wall:.1f}", f"{1e3 * wall / f.info['nit']:.0f}",
      len(trials), sum(not acc for acc, _, _ in trials), len(cut),
      f"{np.median(cut):.2f}" if cut else "–")
'''


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tiles", type=int, nargs="+", default=[1, 2, 5])
    ap.add_argument("--timeout", type=float, default=1200.0, help="per case, s")
    ap.add_argument("--start", metavar="FILE.npy",
                    help="the base tile's verified minimum: read from FILE if it exists, else "
                         "minimised and written there (the same start for other code versions)")
    ap.add_argument("--floor", action="store_true",
                    help="instead of the step, the least an iteration of it costs, timed at "
                         "its start (bench_newton_floor.py), and the iterations the 60 s "
                         "target allows at that cost")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a rigid/minimise.py (contacts.NAME: rigid/contacts.py) constant "
                         "for every case (repeatable)")
    a = ap.parse_args(argv)
    for kv in a.set:
        if "=" not in kv:
            ap.error(f"--set takes NAME=VALUE, got {kv!r}")
    if a.floor:
        from bench_newton_floor import floor_row, floor_total
        print("| tiles | evaluation | model | contacts | factorisation | floor ms | particles "
              "| coordinates | iterations the 60 s target allows at the floor |")
        print("|---|---|---|---|---|---|---|---|---|")
    else:
        print("| tiles | particles | coordinates | iterations | step s | ms / iteration | "
              "trial steps | rejected | cut by a contact (median α) |")
        print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for k in a.tiles:
            out = os.path.join(tmp, f"t{k}.traj")
            try:
                p = subprocess.run([sys.executable, "-c", CASE, str(k), out, a.start or "",
                                    "floor" if a.floor else "", HERE, *a.set], text=True,
                                   capture_output=True, timeout=a.timeout)
            except subprocess.TimeoutExpired:
                print(f"| {k} × {k} | {1000 * k * k} | {300 * k * k} | – | > {a.timeout:.0f} "
                      "(timed out) | – | – | – | – |", flush=True)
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
            n, ndof, nit, wall, per, ntrial, nrej, ncut, alpha = p.stdout.split()
            print(f"| {k} × {k} | {n} | {ndof} | {nit} | {wall} | {per} | {ntrial} | {nrej} | "
                  f"{ncut} ({alpha}) |", flush=True)


if __name__ == "__main__":
    main()
