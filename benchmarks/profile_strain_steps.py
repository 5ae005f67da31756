"""Where a strain step's time goes, by cause, and what the README's main job spends compiling.

1. ``--compile``: the stages of one strain member in a fresh process with an empty numba cache
   (cold) and again with the cache it left (warm): build, the first minimisation, a short
   strain run, its analysis.  Cold minus warm is compilation.
2. The trial steps of the 20 ramp steps of the paper's protocol at 30 % (seed 1, the strain
   presets' settings) by what limited them: a pair at a gap (Å) below the well (≤ 1.93), in
   its outer part (1.93–2.9, a contact) or beyond (an approaching pair), the reach rule, the
   trust radius, or nothing (the full Newton step).
3. The hold steps that follow: 40 timed, 40 more by piece with cProfile (the minimisation,
   the frame's record, reading the last frame back and writing the new one).
4. ``--slacks 0.2,0.5,0.8,0.95``: the same 20 ramp steps with other values of the predictor's
   slack (``deformation.PREDICTED_SLACK``: pairs end at ≥ slack × min(gap before, well gap)
   after the predicted move): iterations, and the gradient after each step's first trial (a
   bounded trial barely changes it: a measure of how deep in the wall a step starts).

    python benchmarks/profile_strain_steps.py [--compile] [--slacks S,S,...]
"""
import argparse
import collections
import cProfile
import importlib
import os
import pstats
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
from ase_vdwcomposite.experiments.runs import STRAIN_CUTOFF
from ase_vdwcomposite.protocols import Protocol, run_strain
t.append(time.perf_counter())
atoms = composite([(25, 15), (25, 5)], radius=units.PAPER_RADIUS, fraction=0.30, seed=1)
t.append(time.perf_counter())
a = atoms.copy(); a.calc = CompositeCalculator(cutoff=STRAIN_CUTOFF); minimise(a, maxiter=3)
t.append(time.perf_counter())
p = pathlib.Path(tempfile.mkdtemp()) / "x.traj"
run_strain(atoms, p, Protocol.paper(steps=(2, 2, 2, 2)), calculator={"cutoff": STRAIN_CUTOFF},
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


def slack_table(strain, path, slacks):
    """The 20 ramp steps from frame 0 of ``path`` at each predictor slack."""
    import numpy as np

    from ase_vdwcomposite.protocols import deformation
    from ase_vdwcomposite.frames import read_frame

    first = []
    plain = strain.minimise

    def first_gradient(newton):  # ‖g‖ after the step's first trial
        if not first or first[-1] is None:
            first[-1:] = [newton.gradient_norm]

    keep = deformation.PREDICTED_SLACK
    print("\n### the 20 ramp steps at other predictor slacks\n")
    print("| slack | iterations (sum) | median | max | ‖g‖ after a step's first trial (median, "
          "eV/Å) |\n|---|---|---|---|---|")
    try:
        for slack in slacks:
            deformation.PREDICTED_SLACK = slack
            strain.minimise = lambda at, **kw: plain(at, trial_callback=first_gradient, **kw)
            frame, nit, g0 = read_frame(path, 0, rigid=False, state=True), [], []
            for k in range(1, 21):
                first.append(None)
                frame = strain.step_frame(frame, k)
                nit.append(frame.info["nit"])
                g0.append(first[-1] if first[-1] is not None else np.nan)
            print(f"| {slack:g} | {sum(nit)} | {np.median(nit):.0f} | {max(nit)} | "
                  f"{np.nanmedian(g0):.2g} |")
    finally:
        deformation.PREDICTED_SLACK = keep
        strain.minimise = plain


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--compile", action="store_true", help="also the cold/warm stage table")
    ap.add_argument("--slacks", default="", help="also the ramp at these predictor slacks")
    a = ap.parse_args(argv)
    if a.compile:
        compile_table()
    from ase_vdwcomposite import units
    from ase_vdwcomposite.build import composite
    from ase_vdwcomposite.experiments.runs import STRAIN_CUTOFF
    from ase_vdwcomposite.frames import read_frame
    from ase_vdwcomposite.protocols import Protocol, resume_strain, run_strain
    strain = importlib.import_module("ase_vdwcomposite.protocols.runner")

    atoms = composite([(25, 15), (25, 5)], radius=units.PAPER_RADIUS, fraction=0.30, seed=1)
    path = Path(tempfile.mkdtemp()) / "run.traj"
    run_strain(atoms, path, Protocol.paper(), calculator={"cutoff": STRAIN_CUTOFF},
               stop_after=0, progress=False)
    counts = collections.Counter()

    def classify(newton):
        s = newton.last_step
        if s["alpha"] >= 1.0:
            counts["trust radius" if s["trust"] else "full Newton step"] += 1
        elif s["limit"] == -2:
            counts["reach"] += 1
        else:
            g = s["limit_gap"]
            counts["pair ≤ 1.93 Å" if g <= 1.93 else "contact 1.93–2.9 Å" if g < 2.9
                   else "approaching pair > 2.9 Å"] += 1

    plain = strain.minimise
    strain.minimise = lambda at, **kw: plain(at, trial_callback=classify, **kw)
    try:
        with strain.Trajectory(str(path), "a") as traj:  # the ramp, for the holds to follow
            frame = read_frame(path, 0, rigid=False, state=True)
            for k in range(1, 21):
                frame = strain.step_frame(frame, k)
                strain.frames.write(traj, frame)
    finally:
        strain.minimise = plain
    total = sum(counts.values())
    print(f"### 20 ramp steps at 30 %: {total} trial steps, limited by\n")
    print("| limit | trial steps | share |\n|---|---|---|")
    for name, n in counts.most_common():
        print(f"| {name} | {n} | {100 * n / total:.0f} % |")

    if a.slacks:
        slack_table(strain, path, [float(x) for x in a.slacks.split(",")])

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
