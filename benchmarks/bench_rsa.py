"""Random sequential adsorption success rate of System 1 (25 × 15 + 25 × 5 DLA aggregates) at
the paper's densities: seeds placed out of ``--seeds`` and the time per structure.

    python benchmarks/bench_rsa.py [--seeds 20] [--fractions 0.22,0.26,0.30,0.38,0.42]
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from ase_vdwcomposite.build import PlacementError, composite  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--fractions", default="0.22,0.26,0.30,0.38,0.42")
    ap.add_argument("--orders", default="largest-first,given")
    a = ap.parse_args()
    composite([(2, 3)], fraction=0.05, seed=0, rigid=False)  # compile outside the timings
    print("| area fraction | order | placed | s per structure |")
    print("|---|---|---|---|")
    for f in [float(x) for x in a.fractions.split(",")]:
        for order in a.orders.split(","):
            ok, t0 = 0, time.perf_counter()
            for seed in range(a.seeds):
                try:
                    composite([(25, 15), (25, 5)], fraction=f, seed=seed, order=order,
                              rigid=False)
                    ok += 1
                except PlacementError:
                    pass
            dt = (time.perf_counter() - t0) / a.seeds
            print(f"| {f:.2f} | {order} | {ok}/{a.seeds} | {dt:.3f} |", flush=True)


if __name__ == "__main__":
    main()
