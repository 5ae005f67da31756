"""The fast paths of :func:`~ase_vdwcomposite.protocols.deformation.deform` give the bits of
their plain forms (a strain run's frames depend on every rounding of the separation sweeps)."""
import numpy as np
import pytest

from ase_vdwcomposite import RigidAggregates
from ase_vdwcomposite._jit import jit
from ase_vdwcomposite.build import random_composite
from ase_vdwcomposite.protocols import deformation


@jit
def _separate_plain(pos, i_p, j_p, off_pc, agg_n, order, start_a, size_a, target_p, contact,
                    max_sweeps, max_move, shift_a):
    """The sweeps on the positions in their own order, each push moving the aggregate's
    particles through ``order``."""
    npair = i_p.shape[0]
    d = pos.shape[1]
    dv = np.empty(d)
    shift0_a = shift_a.copy()
    pushes = 0
    for sweep in range(max_sweeps + 1):
        bad = 0
        gmin = np.inf
        for p in range(npair):
            i = i_p[p]
            j = j_p[p]
            r2 = 0.0
            for k in range(d):
                dv[k] = pos[j, k] + off_pc[p, k] - pos[i, k]
                r2 += dv[k] * dv[k]
            r = np.sqrt(r2)
            gap = r - contact
            if gap >= target_p[p] - 1e-9:
                if gap < gmin:
                    gmin = gap
                continue
            if sweep == max_sweeps:
                return 3, sweep, pushes, gmin
            ai = agg_n[i]
            aj = agg_n[j]
            if ai == aj:
                return 2, sweep, pushes, gmin
            delta = (target_p[p] - gap) * (1 + 1e-6) + 1e-9
            wi = size_a[aj] / (size_a[ai] + size_a[aj])
            for k in range(d):
                n = dv[k] / r
                si = -wi * delta * n
                sj = (1.0 - wi) * delta * n
                for m in range(start_a[ai], start_a[ai + 1]):
                    pos[order[m], k] += si
                for m in range(start_a[aj], start_a[aj + 1]):
                    pos[order[m], k] += sj
                shift_a[ai, k] += si
                shift_a[aj, k] += sj
            bad += 1
            pushes += 1
        if bad == 0:
            return 0, sweep, pushes, gmin
        moved = 0.0
        for a in range(shift_a.shape[0]):
            m2 = 0.0
            for k in range(d):
                x = shift_a[a, k] - shift0_a[a, k]
                m2 += x * x
            moved = max(moved, m2)
        if np.sqrt(moved) > max_move:
            return 1, sweep + 1, pushes, gmin
    return 3, max_sweeps, pushes, gmin


def _crowd(seed, dim, n=120, naggregates=25, box=4000.0, contact=1000.0, target=2.0):
    """Sweep inputs of a crowded scene: particles of random aggregates (unsorted ids), the
    pairs of different aggregates within 3 contacts (a list with a skin; some across a
    periodic offset) and target gaps between ``target`` / 2 and ``target``, Å."""
    rng = np.random.default_rng(seed)
    agg_n = rng.integers(0, naggregates, n).astype(np.int64)
    agg_n[:naggregates] = np.arange(naggregates)
    pos = rng.uniform(0.0, box, (n, dim))
    off = np.zeros(dim)
    off[0] = box
    i_p, j_p, off_p = [], [], []
    for i in range(n):
        for j in range(i + 1, n):
            if agg_n[i] == agg_n[j]:
                continue
            for o in (np.zeros(dim), off):
                if np.linalg.norm(pos[j] + o - pos[i]) < 3.0 * contact:
                    i_p.append(i), j_p.append(j), off_p.append(o)
    order = np.argsort(agg_n, kind="stable")
    count = np.bincount(agg_n)
    start_a = np.concatenate([[0], np.cumsum(count)]).astype(np.int64)
    return (pos, np.array(i_p, np.int64), np.array(j_p, np.int64), np.array(off_p), agg_n,
            order, start_a, count.astype(float), rng.uniform(0.5 * target, target, len(i_p)), contact)


@pytest.mark.parametrize("dim, n, box, max_sweeps, max_move, target, status", [
    (2, 120, 4000.0, 3, np.inf, 2.0, 3), (2, 120, 4000.0, 500, np.inf, 2.0, 3),
    (2, 120, 4000.0, 500, 50.0, 2.0, 1), (3, 120, 4000.0, 3, np.inf, 2.0, 3),
    (2, 30, 8000.0, 500, np.inf, 2.0, 0), (3, 40, 6000.0, 500, np.inf, 2.0, 0),
    (3, 40, 6000.0, 500, np.inf, 800.0, 0)])
def test_the_separation_sweeps_are_the_plain_sweeps(dim, n, box, max_sweeps, max_move, target,
                                                     status):
    """In aggregate order and passing over the pairs far above their targets, the sweeps push
    the same pairs by the same bits; the smallest gap is the same when they end (status 0)."""
    args = _crowd(7 + dim, dim, n=n, box=box, target=target)
    results = []
    for kernel in (_separate_plain, deformation._separate):
        pos = args[0].copy()
        shift_a = np.zeros((args[7].size, dim))
        out = kernel(pos, *args[1:], max_sweeps, max_move, shift_a)
        results.append((out, pos, shift_a))
    (out0, pos0, sh0), (out1, pos1, sh1) = results
    gaps = np.linalg.norm(args[0][args[2]] + args[3] - args[0][args[1]], axis=1) - args[9]
    assert (gaps > args[8] + 0.5 * args[9]).any()  # pairs far above their targets
    assert out0[0] == status and out0[2] > 0  # the crowd was pushed apart
    assert out0[:3] == out1[:3]
    if status == 0:
        assert np.float64(out0[3]).tobytes() == np.float64(out1[3]).tobytes()
    assert pos0.tobytes() == pos1.tobytes() and sh0.tobytes() == sh1.tobytes()


def test_the_smallest_gap_counts_the_pairs_passed_over():
    """A pair far above its target (gap 600 Å, target 0) is passed over by the sweeps, yet it
    is the smallest gap when the near pairs' are all wide (795 Å)."""
    pos = np.array([[0.0, 0.0], [1795.0, 0.0], [0.0, 1600.0]])
    i_p, j_p = np.array([0, 0], np.int64), np.array([1, 2], np.int64)
    agg_n = np.arange(3, dtype=np.int64)
    args = (i_p, j_p, np.zeros((2, 2)), agg_n, agg_n.copy(), np.arange(4, dtype=np.int64),
            np.ones(3), np.array([790.0, 0.0]), 1000.0, 500, np.inf)
    for kernel in (_separate_plain, deformation._separate):
        assert kernel(pos.copy(), *args, np.zeros((3, 2))) == (0, 0, 0, 600.0)


def test_the_start_gaps_of_a_split_steps_first_half_are_the_steps():
    """A jammed increment is undone by ``restore``; the first half of the split step starts
    from that state and takes the start gaps of the whole step: the gaps made again there
    have the same bits."""
    atoms = random_composite([5, 4, 4, 3, 3, 2, 2, 1], area_fraction=0.3, seed=1, min_gap=1.0)
    con = RigidAggregates.attach(atoms)
    pos0, cell0 = atoms.positions.copy(), atoms.cell.array.copy()
    rows0, g0 = deformation._start_gaps(atoms, con, 2.0 * con.radius, 50.0)
    assert rows0.shape[0] > 0  # pairs closer than the floor (50 Å)
    con.set_cell(atoms, cell0 @ np.diag([1.1, 1.0 / 1.1, 1.0]))  # a trial increment ...
    atoms.positions[:, :2] += 3.0  # ... and its pushes
    con.restore(atoms, pos0, cell0)
    rows1, g1 = deformation._start_gaps(atoms, con, 2.0 * con.radius, 50.0)
    assert rows0.tobytes() == rows1.tobytes() and g0.tobytes() == g1.tobytes()
