"""Effective resistances and periodic conductance: known networks and 100-digit references."""
import mpmath as mp
import numpy as np
import pytest
from ase_vdwcomposite.testing import mp_resistances

from ase_vdwcomposite.analysis import effective_resistances, periodic_conductance


def mp_periodic_power(n, a, b, g, s, dps=100):
    """min over v of Σ g (v_a − v_b + s)² with mpmath (node 0 grounded)."""
    with mp.workdps(dps):
        L = mp.zeros(n, n)
        rhs = mp.zeros(n, 1)
        const = mp.mpf(0)
        for x, y, w, t in zip(a, b, g, s):
            x, y, w, t = int(x), int(y), mp.mpf(float(w)), mp.mpf(int(t))
            const += w * t * t
            if x == y:
                continue
            L[x, y] -= w
            L[y, x] -= w
            L[x, x] += w
            L[y, y] += w
            rhs[x, 0] -= w * t  # minus the gradient of the linear term w t (v_x − v_y)
            rhs[y, 0] += w * t
        v = mp.lu_solve(L[1:, 1:], rhs[1:, 0])
        return const - sum(rhs[k + 1, 0] * v[k] for k in range(n - 1))


def random_network(rng, n, extra, decades):
    """A connected network: a random tree plus ``extra`` edges, log-uniform conductances."""
    a = [i for i in range(1, n)]
    b = [int(rng.integers(i)) for i in range(1, n)]
    for _ in range(extra):
        x, y = rng.choice(n, 2, replace=False)
        a.append(int(x))
        b.append(int(y))
    g = 10.0 ** rng.uniform(-decades / 2, decades / 2, len(a))
    return np.array(a), np.array(b), g


def test_series_parallel_triangle():
    R = effective_resistances(4, [0, 1, 2], [1, 2, 3], [1.0, 2.0, 4.0])
    assert R[0, 3] == pytest.approx(1 + 0.5 + 0.25, rel=1e-15)
    R = effective_resistances(2, [0, 0, 1], [1, 1, 0], [1.0, 1.0, 1.0])  # parallel: g = 3
    assert R[0, 1] == pytest.approx(1 / 3, rel=1e-15)
    R = effective_resistances(3, [0, 1, 2], [1, 2, 0], [1.0, 1.0, 1.0])
    np.testing.assert_allclose(R[np.triu_indices(3, 1)], 2 / 3, rtol=1e-15)


def test_disconnected_isolated_and_empty():
    R = effective_resistances(5, [0, 2, 1], [1, 3, 1], [1.0, 2.0, 7.0])  # (1, 1): self-loop
    assert R[0, 1] == 1.0 and R[2, 3] == 0.5
    assert np.isinf(R[0, 2]) and np.isinf(R[4, 0]) and np.all(np.diag(R) == 0)
    R = effective_resistances(3, [], [], [])
    assert np.isinf(R[np.triu_indices(3, 1)]).all()


def test_a_resistance_beyond_float64_is_inf_without_a_warning():
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        R = effective_resistances(2, [0], [1], [1e-310])  # a subnormal Simmons conductance
    assert R[0, 1] == np.inf == R[1, 0]


def test_bad_edges_named():
    with pytest.raises(ValueError, match=r"edge 1 \(1–2\) has conductance -1.0"):
        effective_resistances(3, [0, 1], [1, 2], [1.0, -1.0])
    with pytest.raises(ValueError, match="edge 0 joins nodes 0 and 3"):
        effective_resistances(3, [0], [3], [1.0])


@pytest.mark.parametrize("seed", range(4))
def test_matches_mpmath_for_conductance_ratios_1e30(seed):
    """The hard case: conductances spanning 30 decades.  A float64 pseudo-inverse is off by
    orders of magnitude here; the subtraction-free elimination stays at eps level."""
    rng = np.random.default_rng(seed)
    n = 14
    a, b, g = random_network(rng, n, extra=10, decades=30)
    ref = mp_resistances(n, a, b, g)
    r = rng.uniform(500, 5000, (n, n))  # stand-in centre distances for σ̄
    for blocks in (False, True):
        R = effective_resistances(n, a, b, g, blocks=blocks)
        iu = np.triu_indices(n, 1)
        rel = max(abs(float((mp.mpf(R[i, j]) - ref[i][j]) / ref[i][j])) for i, j in zip(*iu))
        assert rel < 1e-13
        sigma = float(np.sum(r[iu] / R[iu]))
        sigma_ref = mp.fsum(mp.mpf(r[i, j]) / ref[i][j] for i, j in zip(*iu))
        assert abs(float((sigma - sigma_ref) / sigma_ref)) < 1e-13
    # the naive route, for the record: lose digits by eps · g_max / g_min
    L = np.zeros((n, n))
    np.add.at(L, (a, b), -g)
    np.add.at(L, (b, a), -g)
    L[np.diag_indices(n)] = -L.sum(axis=1)
    P = np.linalg.pinv(L)
    naive = np.diag(P)[:, None] + np.diag(P)[None, :] - 2 * P
    worst = max(abs(float((mp.mpf(naive[i, j]) - ref[i][j]) / ref[i][j])) for i, j in zip(*iu))
    assert worst > 1e-3


def test_block_split_matches_direct_on_a_larger_tree_like_network():
    rng = np.random.default_rng(7)
    n = 120
    a, b, g = random_network(rng, n, extra=25, decades=20)
    R1 = effective_resistances(n, a, b, g, blocks=True)
    R2 = effective_resistances(n, a, b, g, blocks=False)
    np.testing.assert_allclose(R1, R2, rtol=1e-12)


def test_biconnected_blocks_match_networkx():
    """The cut-vertex split's blocks (numba DFS): the node sets of networkx's
    biconnected_components, in its order (the assembly across cut vertices follows it)."""
    import networkx as nx

    from ase_vdwcomposite.analysis.resistance import _biconnected_blocks, _merged

    rng = np.random.default_rng(9)
    graphs = [(2, [0], [1]), (5, [0, 0, 0, 0], [1, 2, 3, 4]), (4, [0, 1, 2], [1, 2, 3]),
              (5, [0, 1, 2, 3, 0], [1, 2, 3, 4, 4]), (5, [0, 1, 0, 2, 3], [1, 2, 2, 3, 4])]
    for n in (10, 40, 150, 150):
        a, b, _ = random_network(rng, n, extra=int(rng.integers(1, n // 3)), decades=1)
        graphs.append((n, a, b))
    n_split = 0
    for n, a, b in graphs:
        a, b, _ = _merged(n, np.array(a), np.array(b), np.ones(len(a)))
        graph = nx.Graph()
        graph.add_nodes_from(range(n))
        graph.add_edges_from(zip(a.tolist(), b.tolist()))
        want = [sorted(c) for c in nx.biconnected_components(graph)]
        got = _biconnected_blocks(n, a, b)
        assert [list(c) for c in got] == want
        n_split += len(want) > 2
    assert n_split >= 5


def test_periodic_square_lattice():
    """L_x × L_y periodic lattice of unit conductances: G_x = L_y / L_x, G_y = L_x / L_y."""
    lx, ly = 5, 3

    def node(x, y):
        return (x % lx) + lx * (y % ly)

    a, b, sx, sy = [], [], [], []
    for x in range(lx):
        for y in range(ly):
            a += [node(x, y), node(x, y)]
            b += [node(x + 1, y), node(x, y + 1)]
            sx += [int(x == lx - 1), 0]
            sy += [0, int(y == ly - 1)]
    g = np.ones(len(a))
    assert periodic_conductance(lx * ly, a, b, g, sx) == pytest.approx(ly / lx, rel=1e-14)
    assert periodic_conductance(lx * ly, a, b, g, sy) == pytest.approx(lx / ly, rel=1e-14)


def test_periodic_ring_self_image_and_tree():
    # ring of 4 conductances g = 1, 2, 4, 8 crossing the boundary once: series
    assert periodic_conductance(4, [0, 1, 2, 3], [1, 2, 3, 0], [1, 2, 4, 8], [0, 0, 0, 1]) \
        == pytest.approx(1 / (1 + 1 / 2 + 1 / 4 + 1 / 8), rel=1e-15)
    # a node touching its own image: the whole drop across one contact
    assert periodic_conductance(1, [0], [0], [3.0], [1]) == 3.0
    # a tree that crosses the boundary carries no current
    assert periodic_conductance(3, [0, 1], [1, 2], [1.0, 1.0], [1, 0]) == 0.0


@pytest.mark.parametrize("seed", range(3))
def test_periodic_matches_mpmath_with_wide_spread(seed):
    rng = np.random.default_rng(10 + seed)
    n = 12
    a, b, g = random_network(rng, n, extra=12, decades=30)
    s = rng.integers(-1, 2, a.size)
    ref = mp_periodic_power(n, a, b, g, s)
    got = periodic_conductance(n, a, b, g, s)
    assert abs(float((got - ref) / ref)) < 1e-12


def test_components_refuse_edges_outside_the_graph():
    from ase_vdwcomposite.analysis.resistance import components
    assert components(0, [], []) == (0, pytest.approx([]))
    count, label = components(4, [2, 1, 3], [1, 1, 3])  # a self-loop and edges either way
    assert count == 3 and list(label) == [0, 1, 1, 2]
    for a, b, bad in (([0], [5], "5"), ([0], [-1], "-1"), ([7], [0], "7")):
        with pytest.raises(ValueError, match=f"edge 0 joins nodes .*{bad}"):
            components(2, a, b)


def max_rel_error(R, ref, n):
    iu = np.triu_indices(n, 1)
    return max(abs(float((mp.mpf(R[i, j]) - ref[i][j]) / ref[i][j])) for i, j in zip(*iu))


def one_block(rng, n, decades):
    """A ring of n nodes with n chords: one biconnected block, log-uniform conductances."""
    a = np.concatenate([np.arange(n), rng.integers(0, n, n)])
    b = np.concatenate([(np.arange(n) + 1) % n, rng.integers(0, n, n)])
    keep = a != b
    a, b = a[keep], b[keep]
    return a, b, 10.0 ** rng.uniform(-decades / 2, decades / 2, a.size)


def periodic_lattice(side, rng, keep=0.8, decades=20):
    """benchmarks/bench_analysis.py's worst case: a periodic square lattice, 80 % of its bonds."""
    x, y = np.divmod(np.arange(side * side), side)
    a = np.concatenate([x * side + y, x * side + y])
    b = np.concatenate([((x + 1) % side) * side + y, x * side + (y + 1) % side])
    use = rng.random(a.size) < keep
    return a[use], b[use], 10.0 ** rng.uniform(-decades / 2, decades / 2, use.sum())


def test_elimination_in_blocks_of_pivots_is_bit_for_bit_one_pivot_at_a_time():
    """_eliminate applies up to four dense pivots in one pass over the rows; the result must
    be the same numbers as eliminating one pivot at a time (numba, same flags)."""
    from numba import njit

    from ase_vdwcomposite._jit import FASTMATH
    from ase_vdwcomposite.analysis.resistance import _reduce

    @njit(fastmath=FASTMATH, error_model="numpy")
    def one_at_a_time(A, keep, nkeep):
        m = keep.shape[0]
        B = np.zeros((m, m))
        for i in range(m):
            for j in range(i):
                B[i, j] = A[max(keep[i], keep[j]), min(keep[i], keep[j])]
        for k in range(m - 1, nkeep - 1, -1):
            d = 0.0
            for j in range(k):
                d += B[k, j]
            if d == 0.0:
                continue
            for i in range(k):
                f = B[k, i] * (1.0 / d)
                if f != 0.0:
                    for j in range(i):
                        B[i, j] += f * B[k, j]
        return B[:nkeep, :nkeep]

    rng = np.random.default_rng(1)
    n_blocked = 0
    for n, density in ((60, 1.0), (61, 0.5), (200, 0.03), (90, 0.1)):
        A = np.tril(10.0 ** rng.uniform(-12, 12, (n, n)) * (rng.random((n, n)) < density), -1)
        A[np.arange(1, n), np.arange(n - 1)] += 1.0
        keep = rng.permutation(n)
        for nkeep in (1, 6, n // 2, n - 3):
            got = np.tril(_reduce(A, keep, nkeep), -1)
            want = np.tril(one_at_a_time(A, keep, nkeep), -1)
            assert np.array_equal(got, want), (n, density, nkeep)
            n_blocked += density >= 0.5 and n - nkeep >= 4
    assert n_blocked >= 4


def test_two_by_two_tasks_match_mpmath():
    """The written-out 2 × 2 cross task (most tasks of a large block) on four-node networks
    over 30 decades, one of them without the edge 0–1 and one whose node 1 hangs by one edge."""
    from ase_vdwcomposite.analysis.resistance import _cross22

    rng = np.random.default_rng(40)
    pairs = [(1, 0), (2, 0), (3, 0), (2, 1), (3, 1), (3, 2)]
    for case in range(6):
        g = 10.0 ** rng.uniform(-15, 15, 6)
        if case == 4:
            g[0] = 0.0
        if case == 5:
            g[[0, 4]] = 0.0
        B = np.zeros((4, 4))
        for (i, j), w in zip(pairs, g):
            B[i, j] = w
        R = np.full((4, 4), np.nan)
        _cross22(B, np.arange(4), R, 1.0)
        ref = mp_resistances(4, [i for i, _ in pairs], [j for _, j in pairs], g)
        for x in (0, 1):
            for y in (2, 3):
                assert np.isnan(R[y, x])  # only the upper triangle is written
                assert abs(float((mp.mpf(R[x, y]) - ref[x][y]) / ref[x][y])) < 1e-14


@pytest.mark.parametrize("seed", range(2))
def test_one_large_block_matches_mpmath_over_24_decades(seed):
    """64 nodes in one block: the divide and conquer runs six levels deep (32 × 32 pairs down
    to 1 × 1), with its eliminations shared between children, on 24 decades."""
    rng = np.random.default_rng(20 + seed)
    n = 64
    a, b, g = one_block(rng, n, decades=24)
    assert g.max() / g.min() > 1e20
    ref = mp_resistances(n, a, b, g, dps=60)
    R = effective_resistances(n, a, b, g)
    assert max_rel_error(R, ref, n) < 1e-12


def test_tree_like_network_with_cut_vertices_matches_mpmath():
    """A random tree plus 25 edges (60 nodes, 24 decades): blocks of several sizes joined at
    cut vertices, each block through the divide and conquer, with and without the split."""
    import networkx as nx

    rng = np.random.default_rng(8)
    n = 60
    a, b, g = random_network(rng, n, extra=25, decades=24)
    graph = nx.Graph(zip(a.tolist(), b.tolist()))
    sizes = sorted(len(c) for c in nx.biconnected_components(graph))
    assert len(sizes) > 5 and sizes[-1] >= 16 and nx.number_of_nodes(graph) == n
    ref = mp_resistances(n, a, b, g, dps=60)
    for blocks in (None, False):
        R = effective_resistances(n, a, b, g, blocks=blocks)
        assert max_rel_error(R, ref, n) < 1e-12


def spy_on_threads(monkeypatch, resistance):
    """Record the worker count of every threaded all-pairs call."""
    calls = []
    threaded = resistance._allpairs_threaded

    def spy(*args):
        calls.append(args[-1])
        return threaded(*args)

    monkeypatch.setattr(resistance, "_allpairs_threaded", spy)
    return calls


def test_threads_match_mpmath_and_one_thread(monkeypatch):
    """The threaded divide and conquer (forced on for 64 nodes, tasks of 8 nodes) runs the same
    tasks: R equals the one-thread R bit for bit and mpmath to 1e-12."""
    from ase_vdwcomposite.analysis import resistance

    rng = np.random.default_rng(30)
    n = 64
    a, b, g = one_block(rng, n, decades=24)
    calls = spy_on_threads(monkeypatch, resistance)
    monkeypatch.setattr(resistance, "_workers", lambda: 2)
    monkeypatch.setattr(resistance, "THREAD_MIN", 0)
    monkeypatch.setattr(resistance, "THREAD_GRAIN", 8)
    R = effective_resistances(n, a, b, g)
    assert calls == [2]
    monkeypatch.setattr(resistance, "_workers", lambda: 1)
    assert np.array_equal(R, effective_resistances(n, a, b, g)) and calls == [2]
    assert max_rel_error(R, mp_resistances(n, a, b, g, dps=60), n) < 1e-12


def test_threads_on_a_large_lattice_block_match_one_thread(monkeypatch):
    """A 557-node block (above THREAD_MIN) of a periodic lattice: threads (default grain)
    against one thread, bit for bit; symmetric, positive, zero on the diagonal."""
    from ase_vdwcomposite.analysis import resistance

    n = 24 * 24
    a, b, g = periodic_lattice(24, np.random.default_rng(0))
    calls = spy_on_threads(monkeypatch, resistance)
    monkeypatch.setattr(resistance, "_workers", lambda: 2)
    R = effective_resistances(n, a, b, g)
    assert calls == [2]
    monkeypatch.setattr(resistance, "_workers", lambda: 1)
    R1 = effective_resistances(n, a, b, g)
    assert np.array_equal(R, R1) and calls == [2]
    finite = np.isfinite(R)
    assert finite.sum() > 0.8 * n * n and np.array_equal(R, R.T) and np.all(np.diag(R) == 0)
    assert np.all(R[finite & ~np.eye(n, dtype=bool)] > 0)
