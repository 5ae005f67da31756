"""How the members of a paper strain study ended: finished or failed (at which step, with which
error), the necks that yielded, and the largest neck loads at the steps' minima.

    vdwcomposite paper strain -o OUT [--peak-strain 0.8] [--neck-strength inf] ...
    python benchmarks/strain_failures.py OUT [OUT ...]
    python benchmarks/strain_failures.py OUT --against OTHER    # the same members, two codes

One Markdown table per output folder, a row per case (area fraction): members, finished,
failed, members in which a neck yielded and how many, and the largest neck load (eV/Å) at the
verified minima of the ramp and release steps (frames 0–24 and 139–164 of the paper's
protocol: where the loads peak): the median over members of each member's largest, and the
largest.  Below it, every failed member with the step where it stopped and its error.  A frame
without ``info['particle_forces']`` stores the particle forces as its ``forces``.

``--against OTHER``: for every member in both folders (cases matched by area fraction, members
by seed), whether every frame has bit-identical positions and tags, and where they first
differ.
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


def compare(out, other):
    """Members of ``out`` and ``other`` with bit-identical frames, and those that differ."""
    print(f"\n### {out} against {other}\n")
    for case in sorted((Path(out) / "runs").glob("f*-*")):
        fraction = case.name.split("-")[0]
        twin = next((Path(other) / "runs").glob(f"{fraction}-*"), None)
        if twin is None:
            continue
        same, differ = 0, []
        for traj in sorted(case.glob("seed*.traj")):
            if not (twin / traj.name).exists():
                continue
            a, b = read(traj, ":"), read(twin / traj.name, ":")
            first = next((k for k in range(min(len(a), len(b)))
                          if not (np.array_equal(a[k].positions, b[k].positions)
                                  and np.array_equal(a[k].get_tags(), b[k].get_tags()))), None)
            if first is None and len(a) == len(b):
                same += 1
            else:
                differ.append(f"{traj.stem} ({len(a)} and {len(b)} frames"
                              + ("" if first is None else f", first different frame {first}")
                              + ")")
        print(f"- {fraction}: {same} members bit-identical, {len(differ)} differ"
              + (": " + "; ".join(differ) if differ else ""))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", nargs="+", help="output folders of vdwcomposite paper strain")
    ap.add_argument("--against", metavar="OTHER",
                    help="compare the frames of the same members with this folder")
    args = ap.parse_args(argv)
    for out in args.out:
        if args.against:
            compare(out, args.against)
        else:
            table(out)


if __name__ == "__main__":
    main()
