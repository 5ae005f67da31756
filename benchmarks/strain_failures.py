"""How the members of a paper strain study ended: finished or failed (at which step, with which
error), the necks that yielded, and the largest neck loads at the steps' minima.

    vdwcomposite paper strain -o OUT [--peak-strain 0.8] [--neck-strength inf] ...
    python benchmarks/strain_failures.py OUT [OUT ...]

One Markdown table per output folder, a row per case (area fraction): members, finished,
failed, members in which a neck yielded and how many, and the largest neck load (eV/Å) at the
verified minima of the ramp and release steps (frames 0–24 and 139–164 of the paper's
protocol: where the loads peak): the median over members of each member's largest, and the
largest.  Below it, every failed member with the step where it stopped and its error.  A frame
without ``info['particle_forces']`` stores the particle forces as its ``forces``.
"""
import argparse
from pathlib import Path

import numpy as np
from ase.io import read

from ase_vdwcomposite.frames import PARTICLE_FORCES, read_frames
from ase_vdwcomposite.geometry import particle_radius
from ase_vdwcomposite.rigid.necks import neck_loads

#: Frames read for the neck loads: the ramp and the release of the paper's protocol.
WINDOWS = ("0:25", "139:165")


def member(traj):
    """(finished, frames, necks yielded, largest neck load eV/Å or nan, failure line)."""
    done = traj.with_name(traj.stem + ".done.json").exists()
    frames = [f for w in WINDOWS for f in read_frames(traj, w, rigid=False)]
    every = read(traj, ":")
    yielded = sum(int(f.info.get("necks_yielded", 0)) for f in every)
    loads = [neck_loads(f, f.info[PARTICLE_FORCES] if PARTICLE_FORCES in f.info
                        else f.get_forces(), particle_radius(f)).max_load for f in frames]
    why = ""
    if not done:
        log = traj.with_suffix(".log")
        lines = [x for x in log.read_text().splitlines() if x.startswith("failed:")] \
            if log.exists() else []
        why = f"`{traj.parent.name}/{traj.name}` ({len(every)} frames): " + \
            (lines[-1][len("failed: "):] if lines else "no error logged (still running?)")
    return done, yielded, max(loads) if loads else float("nan"), why


def table(out):
    rows, failures = [], []
    for case in sorted((Path(out) / "runs").glob("f*-*")):
        members = [member(t) for t in sorted(case.glob("seed*.traj"))]
        loads = np.array([m[2] for m in members])
        ok = np.isfinite(loads)
        rows.append((case.name, len(members), sum(m[0] for m in members),
                     sum(not m[0] for m in members), sum(m[1] > 0 for m in members),
                     sum(m[1] for m in members),
                     f"{np.median(loads[ok]):.3g}" if ok.any() else "–",
                     f"{loads[ok].max():.4g}" if ok.any() else "–"))
        failures += [m[3] for m in members if not m[0]]
    settings = next(Path(out).glob("strain*/report.md"), None)
    print(f"\n### {out}\n")
    if settings is not None:
        line = next((x for x in settings.read_text().splitlines() if x.startswith("Settings:")),
                    "")
        print(line.split("; seeds")[0] + "\n")
    print("| case | members | finished | failed | members with yields | necks yielded | "
          "largest neck load, median over members (eV/Å) | largest (eV/Å) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(map(str, r)) + " |")
    for f in failures:
        print(f"\n- {f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", nargs="+", help="output folders of vdwcomposite paper strain")
    args = ap.parse_args(argv)
    for out in args.out:
        table(out)


if __name__ == "__main__":
    main()
