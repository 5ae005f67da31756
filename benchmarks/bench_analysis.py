"""Speed (and accuracy) of the network analysis.

1. A 280-frame System-1-sized trajectory (500 particles, 50 aggregates, 3900 nm cell): the
   paper's strain protocol (20 s ramp to 50 %, 120 s hold, 20 s release, 120 s hold) applied
   affinely to the aggregate centres of a random structure, orientations kept, pairs pushed
   apart where the compression would overlap them (``deform``), *without* minimisation:
   frames are written with ``ase.io``, then ``analyze_trajectory`` is timed for the paper's
   default model and for its four thresholds.  The Simmons models are timed on a second
   280-frame trajectory in which every aggregate oscillates by at most 10 Å about a
   structure with gaps of at least 25 Å.
2. Scaling with the number of aggregates: random composites of 250 … 2000 aggregates (half of
   15, half of 5 particles, 26 % area fraction) at the 3 and 100 nm thresholds, and at 200 nm —
   unphysically long, used only because random (unminimised) structures form one connected,
   percolating network of thousands of aggregates only then — with the network's largest
   component and largest biconnected block (the cost of σ̄ grows as the block size cubed).
   ``compute_measures`` is timed as configured (blocks of ≥ ``resistance.THREAD_MIN`` nodes
   on ``NUMBA_NUM_THREADS`` threads) and in one thread (the same measurement in a child
   process with ``NUMBA_NUM_THREADS=1``).
3. The worst case for σ̄: one biconnected block of m nodes (a periodic square lattice with 20 %
   of its bonds removed, conductances spanning 20 decades): all-pairs resistances cost O(m³)
   at most (in one thread and on the default threads); the periodic conductance (min-degree
   star–mesh elimination) much less.
4. Accuracy: σ̄ of random networks with conductance ratios up to 1e30 against 100-digit mpmath,
   beside a float64 Laplacian pseudo-inverse.

Times are the best of ``--repeat`` runs (default 2); the machine may be shared, so compare old
and new code side by side in one run.

    python benchmarks/bench_analysis.py [--quick] [--big]
"""
import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from ase.io import Trajectory, read

from ase_vdwcomposite.analysis import (Simmons, Threshold, analyze_trajectory,
                                       effective_resistances, network_measures,
                                       periodic_conductance, sigmabar_estimate)
from ase_vdwcomposite.analysis.measures import compute_measures
from ase_vdwcomposite.analysis.network import Contacts, electrical_network
from ase_vdwcomposite.build import random_composite

SYSTEM1 = [15] * 25 + [5] * 25
PAPER_THRESHOLDS = [Threshold(6.0), Threshold(30.0), Threshold(100.0), Threshold(1000.0)]


def protocol(n_ramp=20, n_hold=120):
    """(time s, strain) of the paper's protocol, one frame per 1 s step, 280 frames."""
    up = np.linspace(0, 0.5, n_ramp + 1)[1:]
    strain = np.concatenate([up, np.full(n_hold, 0.5), up[::-1] - up[0], np.zeros(n_hold)])
    return np.arange(1.0, strain.size + 1), strain


def rigid_frames(atoms, cells, centre_moves):
    """Frames with the given cells; aggregate a's particles all move by centre_moves[k][a]."""
    tags = atoms.get_tags()
    for cell, move in zip(cells, centre_moves):
        frame = atoms.copy()
        frame.set_cell(cell, scale_atoms=False)
        frame.positions += move[tags]
        yield frame


def affine_trajectory(path, seed=1):
    """The strain protocol (2D isochoric diag(λ, 1/λ)) applied to the aggregate centres frame
    by frame, with the strain runner's separation pushes (``deform``) so that no pair
    overlaps (the analysis refuses overlapping frames), and no minimisation."""
    from ase_vdwcomposite import RigidAggregates
    from ase_vdwcomposite.protocols.deformation import deform

    atoms = random_composite(SYSTEM1, area_fraction=0.26, seed=seed)
    RigidAggregates.attach(atoms)
    cell0 = atoms.cell.array.copy()
    t, strain = protocol()
    with Trajectory(str(path), "w") as traj:
        for k, e in enumerate(strain):
            lam = 1.0 + e
            deform(atoms, cell0 @ np.diag([lam, 1.0 / lam, 1.0]))
            frame = atoms.copy()
            frame.set_constraint()
            frame.info.update(time=float(t[k]), strain=float(e), stretch=lam)
            traj.write(frame)
    return len(t)


def jitter_trajectory(path, n_frames=280, seed=2, amplitude=10.0, min_gap=25.0):
    """Aggregates oscillating by ≤ ``amplitude`` Å about a structure with gaps ≥ ``min_gap``
    Å (> 2 · amplitude: no overlaps)."""
    atoms = random_composite(SYSTEM1, area_fraction=0.26, seed=seed, min_gap=min_gap)
    rng = np.random.default_rng(seed)
    n_a = atoms.get_tags().max() + 1
    direction = rng.normal(size=(n_a, 3)) * [1, 1, 0]
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    phase = rng.uniform(0, 2 * np.pi, n_a)
    t = np.arange(1.0, n_frames + 1)
    moves = [amplitude * np.sin(2 * np.pi * tk / 70 + phase)[:, None] * direction for tk in t]
    with Trajectory(str(path), "w") as traj:
        for k, frame in enumerate(rigid_frames(atoms, [atoms.cell] * n_frames, moves)):
            frame.info.update(time=float(t[k]))
            traj.write(frame)
    return n_frames


def timed(func, *args, repeat=1, **kw):
    """(best wall time of ``repeat`` calls, the last result)."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = func(*args, **kw)
        best = min(best, time.perf_counter() - t0)
    return best, out


def trajectory_table(tmp, repeat):
    print("## 280-frame System-1 trajectory (500 particles, 50 aggregates)\n")
    affine, jitter = tmp / "affine.traj", tmp / "jitter.traj"
    n_frames = affine_trajectory(affine)
    jitter_trajectory(jitter)
    network_measures(read(str(jitter), 0), Simmons(1.0))  # load the numba kernels once
    t_read, _ = timed(read, str(affine), ":", repeat=repeat)
    rows = [("read the frames only (ase.io.read)", t_read, None)]
    cases = [("affine", "Threshold 3 nm (paper default)", [Threshold(30.0)]),
             ("affine", "Thresholds 0.6, 3, 10, 100 nm", PAPER_THRESHOLDS),
             ("jitter", "Simmons 1 eV + 4 eV (threshold 3 nm)", [Simmons(1.0), Simmons(4.0)]),
             ("jitter", "all six models", PAPER_THRESHOLDS + [Simmons(1.0), Simmons(4.0)])]
    for which, name, models in cases:
        path = affine if which == "affine" else jitter
        dt, table = timed(analyze_trajectory, path, models, repeat=repeat)
        rows.append((f"{name} [{which}]", dt, table))
    print("| analysis | wall time (s) | per frame (ms) | mean contacts per frame |")
    print("|---|---|---|---|")
    for name, dt, table in rows:
        contacts = "" if table is None else " / ".join(
            f"{np.mean(table[f'{lab}:n_contacts']):.0f}" for lab in table.labels())
        print(f"| {name} | {dt:.2f} | {1e3 * dt / n_frames:.1f} | {contacts} |")
    print()


def one_thread(kind, *args, repeat=2):
    """The best time of a measurement (``kind`` and ``args`` of :func:`child`) in a child
    process with ``NUMBA_NUM_THREADS=1``: every block of the resistances in one thread."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    out = subprocess.run([sys.executable, os.path.abspath(__file__), "--one-thread", kind,
                          *map(str, args), "--repeat", str(repeat)], env=env,
                         capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(f"one-thread {kind} {args}: {out.stderr.strip()[-500:]}")
    return float(out.stdout.split()[-1])


def child(kind, args, repeat):
    """One measurement of :func:`scaling_table` (``scaling N_AGGREGATES THRESHOLD``) or
    :func:`block_table` (``block SIDE SIDE …``: the last side, the rng drawn as the table
    draws it); prints its best time, s."""
    warm_up()
    if kind == "scaling":
        n_a, thr = int(args[0]), float(args[1])
        atoms = random_composite([15] * (n_a // 2) + [5] * (n_a // 2), area_fraction=0.26,
                                 seed=3)
        net = electrical_network(None, Threshold(thr),
                                 contacts=Contacts.from_atoms(atoms, reach=thr))
        compute_measures(net)  # (its kernels loaded outside the timing)
        t, _ = timed(compute_measures, net, repeat=repeat)
    else:
        rng = np.random.default_rng(0)
        for side in map(int, args):
            a, b, g, _ = lattice_network(side, rng)
        t, _ = timed(effective_resistances, side * side, a, b, g, repeat=repeat)
    print(f"{t:.6f}")


def warm_up():
    """Load every kernel of the resistances (threaded path included) once."""
    a, b, g, _ = lattice_network(24, np.random.default_rng(1))
    effective_resistances(24 * 24, a, b, g)


def scaling_table(sizes, repeat=2):
    print("## Scaling with the number of aggregates (random composites, 26 %)\n")
    print("| aggregates | particles | threshold | edges | largest component | largest block "
          "| percolates x | contacts (s) | measures (s) | measures, one thread (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    import networkx as nx

    warm_up()
    for n_a in sizes:
        atoms = random_composite([15] * (n_a // 2) + [5] * (n_a // 2), area_fraction=0.26,
                                 seed=3)
        for thr in (30.0, 1000.0, 2000.0):
            t_c, contacts = timed(Contacts.from_atoms, atoms, reach=thr, repeat=repeat)
            net = electrical_network(None, Threshold(thr), contacts=contacts)
            t_m, m = timed(compute_measures, net, repeat=repeat)
            t_1 = one_thread("scaling", n_a, thr, repeat=repeat)
            a, b, _ = net.aggregate_conductances()
            graph = nx.Graph(zip(a.tolist(), b.tolist()))
            block = max((len(c) for c in nx.biconnected_components(graph)), default=1)
            print(f"| {n_a} | {len(atoms)} | {thr / 10:g} nm | {m['n_edges']} | "
                  f"{m['largest_component']} | {block} | {m['percolates_x']} | {t_c:.3f} | "
                  f"{t_m:.3f} | {t_1:.3f} |")
    print()


def lattice_network(side, rng, keep=0.8, decades=20):
    def node(x, y):
        return (x % side) + side * (y % side)

    a, b, s = [], [], []
    for x in range(side):
        for y in range(side):
            a += [node(x, y), node(x, y)]
            b += [node(x + 1, y), node(x, y + 1)]
            s += [int(x == side - 1), 0]
    a, b, s = np.array(a), np.array(b), np.array(s)
    use = rng.random(a.size) < keep
    g = 10.0 ** rng.uniform(-decades / 2, decades / 2, a.size)
    return a[use], b[use], g[use], s[use]


def block_table(sides, repeat=2):
    print("## One biconnected block of m nodes (periodic lattice, 80 % of bonds, g over 20 "
          "decades)\n")
    print("| m | all-pairs resistances (s) | one thread (s) | periodic conductance (s) "
          "| t / m³, one thread (ns) |")
    print("|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    warm_up()
    for k, side in enumerate(sides):
        a, b, g, s = lattice_network(side, rng)
        m = side * side
        t_r, _ = timed(effective_resistances, m, a, b, g, repeat=repeat)
        t_1 = one_thread("block", *sides[:k + 1], repeat=repeat)
        t_p, _ = timed(periodic_conductance, m, a, b, g, s, repeat=repeat)
        print(f"| {m} | {t_r:.3f} | {t_1:.3f} | {t_p:.3f} | {1e9 * t_1 / m**3:.2f} |")
    print()


def accuracy_table(n_networks=10):
    import mpmath as mp

    from ase_vdwcomposite.testing import mp_resistances

    print("## Accuracy of σ̄ against 100-digit mpmath (14 nodes, 24 edges, ratios up to 1e30)"
          "\n")
    rng = np.random.default_rng(5)
    worst, worst_pinv = 0.0, 0.0
    n = 14
    for _ in range(n_networks):
        a = np.arange(1, n)
        b = np.array([rng.integers(i) for i in range(1, n)])
        extra = rng.choice(n, (11, 2))
        extra = extra[extra[:, 0] != extra[:, 1]]
        a, b = np.concatenate([a, extra[:, 0]]), np.concatenate([b, extra[:, 1]])
        g = 10.0 ** rng.uniform(-15, 15, a.size)
        r = rng.uniform(500, 5000, (n, n))
        iu = np.triu_indices(n, 1)
        R = effective_resistances(n, a, b, g)
        Rm = mp_resistances(n, a, b, g)
        with mp.workdps(100):
            ref = mp.fsum(mp.mpf(r[i, j]) / Rm[i][j] for i, j in zip(*iu))
            Lf = np.zeros((n, n))
            np.add.at(Lf, (a, b), -g)
            np.add.at(Lf, (b, a), -g)
            Lf[np.diag_indices(n)] = -Lf.sum(axis=1)
            P = np.linalg.pinv(Lf)
            naive = np.diag(P)[:, None] + np.diag(P)[None, :] - 2 * P
            worst = max(worst, abs(float((np.sum(r[iu] / R[iu]) - ref) / ref)))
            worst_pinv = max(worst_pinv, abs(float((np.sum(r[iu] / naive[iu]) - ref) / ref)))
    print("| method | max relative error of σ̄ |")
    print("|---|---|")
    print(f"| subtraction-free elimination (this package) | {worst:.1e} |")
    print(f"| float64 Laplacian pseudo-inverse | {worst_pinv:.1e} |")
    print()


def estimate_table(sizes, samples=(2000, 8000)):
    """σ̄ exactly (all pairs) against ``sigmabar_estimate`` on the percolating random
    networks of the scaling table (200 nm): time, the estimate's relative error bar and its
    distance from the exact value in error bars."""
    print("## σ̄ by sampled pairs (`sigmabar_estimate`, 40 pairs per grounded node) against "
          "all pairs\n")
    print("| aggregates | largest block | exact σ̄ (s) | samples | estimate (s) | error bar / σ̄ "
          "| (estimate − exact) / error bar |")
    print("|---|---|---|---|---|---|---|")
    for n_a in sizes:
        atoms = random_composite([15] * (n_a // 2) + [5] * (n_a // 2), area_fraction=0.26,
                                 seed=3)
        net = electrical_network(None, Threshold(2000.0),
                                 contacts=Contacts.from_atoms(atoms, reach=2000.0))
        t_x, m = timed(compute_measures, net)
        a, b, _ = net.aggregate_conductances()
        import networkx as nx
        block = max(len(c) for c in nx.biconnected_components(nx.Graph(zip(a.tolist(),
                                                                           b.tolist()))))
        for k in samples:
            t_e, (est, se) = timed(sigmabar_estimate, net, k, k // 40, seed=1)
            print(f"| {n_a} | {block} | {t_x:.3f} | {k} | {t_e:.3f} | {se / m['sigmabar']:.3f} "
                  f"| {(est - m['sigmabar']) / se:+.2f} |")
    print()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller scaling runs")
    ap.add_argument("--big", action="store_true", help="add 4000 aggregates and m = 4096")
    ap.add_argument("--repeat", type=int, default=2, help="repeats of every timing (best taken)")
    ap.add_argument("--one-thread", nargs="+", metavar="KIND", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.one_thread:
        return child(a.one_thread[0], a.one_thread[1:], a.repeat)
    with tempfile.TemporaryDirectory() as tmp:
        trajectory_table(Path(tmp), a.repeat)
    sizes = [250, 500] if a.quick else [250, 500, 1000, 2000] + ([4000] if a.big else [])
    scaling_table(sizes, a.repeat)
    sides = [16, 23] if a.quick else [16, 23, 32, 45] + ([64] if a.big else [])
    block_table(sides, a.repeat)
    estimate_table([1000, 2000] + ([4000] if a.big else []))
    accuracy_table()


if __name__ == "__main__":
    main()
