"""Cold and warm start: numba compiles the kernels once and caches them beside the sources.

Runs, in fresh subprocesses, "import, build a 500-particle 2D and a 3D scene, energy + forces +
stress + Hessian" twice: first with an empty numba cache directory (cold: everything is
compiled), then again with the cache that run left (warm).  Prints both wall times.

    python benchmarks/bench_startup.py
"""
import os
import subprocess
import sys
import tempfile
import time

JOB = """
from ase_vdwcomposite import CompositeCalculator
from ase_vdwcomposite.build import random_composite
for dim in (2, 3):
    atoms = random_composite([5] * 100, area_fraction=0.2 if dim == 2 else 0.1, dim=dim, seed=1)
    atoms.calc = CompositeCalculator()
    atoms.get_forces(); atoms.get_stress(); atoms.calc.get_property("hessian", atoms)
"""


def run_once(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", JOB], env=env, check=True)
    return time.perf_counter() - t0


def main():
    with tempfile.TemporaryDirectory() as cache:
        cold = run_once(cache)
        warm = run_once(cache)
        baseline = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import ase_vdwcomposite, numba"], check=True)
        imports = time.perf_counter() - baseline
    print(f"{'start':>8} {'wall/s':>8}")
    print(f"{'cold':>8} {cold:8.2f}   (numba compiles every kernel used: 2D and 3D)")
    print(f"{'warm':>8} {warm:8.2f}   (kernels loaded from the cache)")
    print(f"{'import':>8} {imports:8.2f}   (python + numpy + numba + ase imports alone)")
    print(f"cold/warm = {cold / warm:.1f}")


if __name__ == "__main__":
    main()
