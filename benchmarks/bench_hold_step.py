"""Wall time of a strain step at the paper's size: hold and ramp steps of the paper's protocol.

The structure is the paper's mixture at ``--fraction`` (500 particles, 2D, seed ``--seed``,
400 nm cutoff).  ``--start FILE.traj`` holds its frame 0 (equilibrated to a verified minimum);
it is written there when missing.  Ramp steps 1–20 are timed from that start, then hold steps
26–85 after five untimed ones.  Prints a Markdown table, ms per step.

``--baseline REF`` runs this script on the commit REF's code beside this tree's, concurrently,
and merges the tables (``baselines.py``; each side on its own core, both under the same load).

    python benchmarks/bench_hold_step.py --start /tmp/start30.traj
    python benchmarks/bench_hold_step.py --start /tmp/start30.traj --baseline HEAD~3
"""
import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import baselines  # noqa: E402

CUTOFF = 4000.0  # Å (400 nm)


def start_frame(path, fraction, seed):
    """Frame 0 of the run in ``path`` (made when missing)."""
    from ase_vdwcomposite import units
    from ase_vdwcomposite.build import composite
    from ase_vdwcomposite.protocols import Protocol, run_strain

    if not path.exists():
        atoms = composite([[25, 15], [25, 5]], radius=units.PAPER_RADIUS, fraction=fraction,
                          dim=2, seed=seed)
        run_strain(atoms, path, Protocol.paper(), calculator={"cutoff": CUTOFF},
                   start_gtol=1e-5, stop_after=0, progress=False)


def timed(path, stop):
    """ms per step of resuming the run in ``path`` up to step ``stop``."""
    from ase_vdwcomposite.frames import readable_frames
    from ase_vdwcomposite.protocols import resume_strain

    first = readable_frames(path)
    t0 = time.perf_counter()
    resume_strain(path, stop_after=stop, progress=False)
    return 1e3 * (time.perf_counter() - t0) / (stop - first + 1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--start", metavar="FILE.traj", required=True)
    ap.add_argument("--fraction", type=float, default=0.30)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each, median reported")
    ap.add_argument("--baseline", metavar="REF")
    argv = sys.argv[1:] if argv is None else list(argv)
    a = ap.parse_args(argv)
    start = Path(a.start)
    if a.baseline:
        start_frame(start, a.fraction, a.seed)  # (one start for both sides)
        args = baselines.without(argv, "--baseline")
        base, new = baselines.run_pair(__file__, args, a.baseline, json_option=None,
                                       same_script=True)
        print(f"\nside by side, concurrently (base wall {base.wall:.0f} s, new {new.wall:.0f} s)")
        print(baselines.merged_tables(base.stdout, new.stdout))
        return
    start_frame(start, a.fraction, a.seed)
    ramp, hold = [], []
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run.traj"
        for _ in range(a.repeat):
            shutil.copy(start, run)
            ramp.append(timed(run, 20))
            resume_strain_to(run, 25)
            hold.append(timed(run, 85))
    print("| steps | ms / step (median) | runs |")
    print("|---|---|---|")
    print(f"| ramp 1–20 | {statistics.median(ramp):.2f} | {len(ramp)} |")
    print(f"| hold 26–85 | {statistics.median(hold):.2f} | {len(hold)} |")


def resume_strain_to(path, stop):
    from ase_vdwcomposite.protocols import resume_strain
    resume_strain(path, stop_after=stop, progress=False)


if __name__ == "__main__":
    main()
