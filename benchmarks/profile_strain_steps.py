"""Where a strain step's time goes, and what the README's main job spends compiling.

1. ``--compile``: the stages of one strain member in a fresh process with an empty numba cache
   (cold) and again with the cache it left (warm): build, the first minimisation, a short
   strain run, its analysis.  Cold minus warm is compilation.
2. The 20 ramp steps of the paper's protocol at 30 % (seed 1, the strain presets' settings):
   wall time, and per step the Newton iterations and minimisation time.
3. The hold steps that follow: 40 timed, 40 more by piece with cProfile (the minimisation,
   the frame's record, reading the last frame back and writing the new one).

Where the trial steps of a minimisation go, by what limited them: ``profile_newton.py``.

    python benchmarks/profile_strain_steps.py [--compile]
"""
import argparse
import cProfile
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STAGES = """
import time, pathlib, tempfile
t = [time.perf_counter()]
from ase_vdwcomposite import CompositeCalculator, minimise, units
from ase_vdwcomposite.analysis import analyze_trajectory
from ase_vdwcomposite.build import composite
from ase_vdwcomposite.protocols import Protocol, run_strain
t.append(time.perf_counter())
atoms = composite([(25, 15), (25, 5)], radius=units.PAPER_RADIUS, fraction=0.30, seed=1)
t.append(time.perf_counter())
a = atoms.copy(); a.calc = CompositeCalculator(); minimise(a, maxiter=3)
t.append(time.perf_counter())
p = pathlib.Path(tempfile.mkdtemp()) / "x.traj"
run_strain(atoms, p, Protocol.paper(steps=(2, 2, 2, 2)),
           progress=False)
t.append(time.perf_counter())
analyze_trajectory(p)
t.append(time.perf_counter())
print(" ".join(f"{b - a:.2f}" for a, b in zip(t, t[1:])))
"""
NAMES = ("import", "build", "first minimisation (3 iterations)",
         "strain run (start + 8 steps)", "analysis")


def compile_table():
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        runs = [subprocess.run([sys.executable, "-c", STAGES], env=env, check=True,
                               capture_output=True, text=True).stdout.split()
                for _ in range(2)]
    print("| stage | cold s | warm s | compile s |\n|---|---|---|---|")
    for name, c, w in zip(NAMES, *runs):
        print(f"| {name} | {c} | {w} | {float(c) - float(w):.1f} |")
    print()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--compile", action="store_true", help="also the cold/warm stage table")
    a = ap.parse_args(argv)
    if a.compile:
        compile_table()
    from ase_vdwcomposite import units
    from ase_vdwcomposite.build import composite
    from ase_vdwcomposite.frames import read_frame
    from ase_vdwcomposite.protocols import Protocol, resume_strain, run_strain

    atoms = composite([(25, 15), (25, 5)], radius=units.PAPER_RADIUS, fraction=0.30, seed=1)
    path = Path(tempfile.mkdtemp()) / "run.traj"
    run_strain(atoms, path, Protocol.paper(), stop_after=0, progress=False)
    t0 = time.perf_counter()
    resume_strain(path, stop_after=20, progress=False)  # the ramp, for the holds to follow
    wall = time.perf_counter() - t0
    ramp = [read_frame(path, k, rigid=False, state=True).info for k in range(1, 21)]
    nit = [i["nit"] for i in ramp]
    mt = [i["minimise_time"] for i in ramp]
    print(f"### 20 ramp steps at 30 %: {wall:.1f} s\n")
    print("| Newton iterations sum | median | max | minimisation s sum | median ms |\n"
          "|---|---|---|---|---|")
    print(f"| {sum(nit)} | {statistics.median(nit):.0f} | {max(nit)} | {sum(mt):.2f} | "
          f"{1e3 * statistics.median(mt):.0f} |")

    t0 = time.perf_counter()
    resume_strain(path, stop_after=60, progress=False)
    wall = time.perf_counter() - t0
    prof = cProfile.Profile()
    prof.runcall(resume_strain, path, stop_after=100, progress=False)
    stats = pstats.Stats(prof).stats
    pieces = {"minimise": "minimise", "_record": "record", "read_frame": "read back",
              "write": "write"}
    print(f"\n### hold steps: {1e3 * wall / 40:.1f} ms a step (steps 21–60); by piece under "
          "cProfile (steps 61–100)\n")
    print("| piece | ms a step |\n|---|---|")
    for (file, _, func), row in stats.items():
        if func in pieces and ("runner.py" in file or "minimise.py" in file
                               or "frames.py" in file):
            print(f"| {pieces[func]} | {1e3 * row[3] / 40:.1f} |")


if __name__ == "__main__":
    main()
