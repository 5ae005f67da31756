"""The fast paths of :func:`~ase_vdwcomposite.protocols.deformation.deform` give the bits of
their plain forms (a strain run's frames depend on every rounding of the separation sweeps)."""
import numpy as np
import pytest

from ase_vdwcomposite._jit import jit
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


def _crowd(seed, dim, n=120, naggregates=25, box=4000.0, contact=1000.0):
    """Sweep inputs of a crowded scene: particles of random aggregates (unsorted ids), the
    pairs of different aggregates within 1.5 contacts (some across a periodic offset) and
    target gaps of up to 2 Å."""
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
                if np.linalg.norm(pos[j] + o - pos[i]) < 1.5 * contact:
                    i_p.append(i), j_p.append(j), off_p.append(o)
    order = np.argsort(agg_n, kind="stable")
    count = np.bincount(agg_n)
    start_a = np.concatenate([[0], np.cumsum(count)]).astype(np.int64)
    return (pos, np.array(i_p, np.int64), np.array(j_p, np.int64), np.array(off_p), agg_n,
            order, start_a, count.astype(float), rng.uniform(0.0, 2.0, len(i_p)), contact)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("max_sweeps, max_move", [(3, np.inf), (500, np.inf), (500, 50.0)])
def test_the_separation_sweeps_in_aggregate_order_are_the_plain_sweeps(dim, max_sweeps,
                                                                         max_move):
    args = _crowd(7 + dim, dim)
    results = []
    for kernel in (_separate_plain, deformation._separate):
        pos = args[0].copy()
        shift_a = np.zeros((args[7].size, dim))
        out = kernel(pos, *args[1:], max_sweeps, max_move, shift_a)
        results.append((out, pos, shift_a))
    (out0, pos0, sh0), (out1, pos1, sh1) = results
    assert out0[2] > 0  # the crowd was pushed apart
    assert out0 == out1
    assert pos0.tobytes() == pos1.tobytes() and sh0.tobytes() == sh1.tobytes()
