"""Exact, subtraction-free effective resistances and periodic conductances of resistor networks.

Why not a Laplacian pseudo-inverse: R_ij = L⁺_ii + L⁺_jj − 2 L⁺_ij cancels; with conductances
spanning many decades (Simmons tunnelling: 1e26 on a small network) float64 loses about
eps · g_max / g_min relative (docs/model.md §7; ``networkx.resistance_distance`` alike).

What is done instead (Grassmann–Taksar–Heyman): nodes are eliminated by Schur complements of the
Laplacian written in its conductances, w_ij += w_ik w_kj / d_k, with the pivot d_k = Σ_j w_kj
formed as a sum of the current conductances.  Every operation adds, multiplies or divides
non-negative numbers, so each entry keeps a relative error of a few eps per elimination it went
through, whatever the spread of the conductances.  The effective conductance between i and j is
the single off-diagonal entry of the Schur complement onto {i, j}.

All pairs: a divide-and-conquer over node sets (:func:`_allpairs`) produces
the Schur complement onto every pair with O(m³) work in all for a block of m nodes (about 4 m³
multiply-adds when dense; sparse rows are updated pair by pair).  Components are first split at
their cut vertices (biconnected blocks): resistances across a cut vertex add, a sum of positive
terms, so a tree-like network costs O(Σ b³) for its blocks of b nodes plus O(m²) to assemble.
Measured timings: ``benchmarks/bench_analysis.py``.

Periodic conductance (:func:`periodic_conductance`): star–mesh elimination of the network on the
torus with a unit potential drop per period; each edge carries a winding (the potential jump it
crosses), eliminated nodes produce edges whose winding is the path's, parallel edges with
different windings are merged into one edge plus a dissipated power that is a positive term.
Only differences of windings are subtracted (exact while they are integers).
"""
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import reverse_cuthill_mckee

from .._jit import jit

#: Components up to this many nodes are solved as one block (no cut-vertex split).
DIRECT_MAX = 48


@jit
def _reduce(A, keep, nkeep):
    """Schur complement of a Laplacian onto nodes ``keep[:nkeep]``, eliminating the rest.

    ``A`` (m, m): conductances in its strict lower triangle (A[i, j], i > j).  ``keep`` is a
    permutation of range(m); its tail ``keep[nkeep:]`` is eliminated from the last entry
    backwards.  Returns the (nkeep, nkeep) lower-triangular conductances of the complement.
    """
    m = keep.shape[0]
    B = np.empty((m, m))
    for i in range(m):
        oi = keep[i]
        for j in range(i):
            oj = keep[j]
            B[i, j] = A[oi, oj] if oi > oj else A[oj, oi]
    nz = np.empty(m, dtype=np.int64)
    for k in range(m - 1, nkeep - 1, -1):
        d = 0.0
        p = 0
        for j in range(k):
            w = B[k, j]
            if w != 0.0:
                d += w
                nz[p] = j
                p += 1
        if d == 0.0:  # cut off by underflow (spreads beyond ~1e300): leave it out
            continue
        inv = 1.0 / d
        if 4 * p > k:  # dense row: contiguous loops vectorise
            for i in range(k):
                f = B[k, i] * inv
                if f != 0.0:
                    for j in range(i):
                        B[i, j] += f * B[k, j]
        else:
            for a in range(p):
                i = nz[a]
                f = B[k, i] * inv
                for b in range(a):
                    j = nz[b]
                    B[i, j] += f * B[k, j]
    return B[:nkeep, :nkeep].copy()


@jit
def _pair3(w_pq, w_pr, w_qr):
    """Resistance between p and q of a triangle (conductances w), subtraction-free."""
    return 1.0 / (w_pq + w_pr * w_qr / (w_pr + w_qr))


@jit
def _pairs_direct(A, nx, idx, R):
    """Pairs of a network of two or three nodes (lower-triangular conductances ``A``): those
    across the split at ``nx`` (nx > 0), or all of them (nx == 0)."""
    m = idx.shape[0]
    if m == 2:
        r = 1.0 / A[1, 0]
        R[idx[0], idx[1]] = r
        R[idx[1], idx[0]] = r
        return
    w10, w20, w21 = A[1, 0], A[2, 0], A[2, 1]
    for p, q in ((0, 1), (0, 2), (1, 2)):
        if nx == 0 or (p < nx) != (q < nx):
            if q == 1:
                r = _pair3(w10, w20, w21)
            elif p == 0:
                r = _pair3(w20, w10, w21)
            else:
                r = _pair3(w21, w10, w20)
            R[idx[p], idx[q]] = r
            R[idx[q], idx[p]] = r


@jit
def _allpairs(A, idx, R):
    """R[idx[i], idx[j]] for every pair of the connected network with conductances ``A``
    (strict lower triangle), by divide and conquer over node sets.

    Tasks on a stack (numba's cache cannot hold recursive functions): ``(A, idx, 0)`` — all
    pairs of the network A on nodes idx; ``(A, idx, nx)`` — the pairs (x, y) with x < nx ≤ y.
    An all-pairs task splits its nodes in halves: all pairs of each half (the Schur complement
    onto it) and the pairs across.  A cross task splits both sides in halves and passes each
    of the four combinations its Schur complement.  O(m³) work in all.
    """
    mats = [A]
    ids = [idx]
    nxs = [0]
    keep = np.empty(A.shape[0], dtype=np.int64)
    while len(mats) > 0:
        A = mats.pop()
        idx = ids.pop()
        nx = nxs.pop()
        m = idx.shape[0]
        if m < 2:
            continue
        if m <= 3:
            _pairs_direct(A, nx, idx, R)
            continue
        if nx == 0:
            h = m // 2
            mats.append(_reduce(A, np.arange(m), h))
            ids.append(idx[:h].copy())
            nxs.append(0)
            far_first = np.concatenate((np.arange(h, m), np.arange(h - 1, -1, -1)))
            mats.append(_reduce(A, far_first, m - h))
            ids.append(idx[h:].copy())
            nxs.append(0)
            mats.append(A)
            ids.append(idx)
            nxs.append(h)
            continue
        ny = m - nx
        hx = nx // 2 if nx > 1 else nx
        hy = ny // 2 if ny > 1 else ny
        for a in range(2):
            x0, x1 = (0, hx) if a == 0 else (hx, nx)
            if x1 == x0:
                continue
            for b in range(2):
                y0, y1 = (nx, nx + hy) if b == 0 else (nx + hy, m)
                if y1 == y0:
                    continue
                t = 0
                for i in range(x0, x1):
                    keep[t] = i
                    t += 1
                for i in range(y0, y1):
                    keep[t] = i
                    t += 1
                nk = t
                for i in range(m):
                    if not ((x0 <= i < x1) or (y0 <= i < y1)):
                        keep[t] = i
                        t += 1
                mats.append(_reduce(A, keep[:m], nk))
                ids.append(idx[keep[:nk]])
                nxs.append(x1 - x0)


def _checked_edges(n, edge_a, edge_b, edge_g):
    edge_a = np.asarray(edge_a, dtype=np.int64).reshape(-1)
    edge_b = np.asarray(edge_b, dtype=np.int64).reshape(-1)
    edge_g = np.asarray(edge_g, dtype=float).reshape(-1)
    if not edge_a.shape == edge_b.shape == edge_g.shape:
        raise ValueError(f"edge_a, edge_b and edge_g differ in length: {edge_a.size}, "
                         f"{edge_b.size}, {edge_g.size}")
    bad = np.flatnonzero(~(np.isfinite(edge_g) & (edge_g >= 0)))
    if bad.size:
        k = int(bad[0])
        raise ValueError(f"edge {k} ({edge_a[k]}–{edge_b[k]}) has conductance "
                         f"{float(edge_g[k])!r}; conductances must be finite and >= 0")
    _check_nodes(n, edge_a, edge_b)
    return edge_a, edge_b, edge_g


def _check_nodes(n, edge_a, edge_b):
    """ValueError naming the first edge with an end outside the nodes 0 … n−1."""
    out = np.flatnonzero((edge_a < 0) | (edge_a >= n) | (edge_b < 0) | (edge_b >= n))
    if out.size:
        k = int(out[0])
        raise ValueError(f"edge {k} joins nodes {edge_a[k]} and {edge_b[k]}; nodes are 0 … "
                         f"{n - 1}")


def _merged(n, edge_a, edge_b, edge_g):
    """Edges (a < b) with parallel edges summed; self-loops and g = 0 left out."""
    use = (edge_a != edge_b) & (edge_g > 0)
    a = np.minimum(edge_a[use], edge_b[use])
    b = np.maximum(edge_a[use], edge_b[use])
    key, inv = np.unique(a * n + b, return_inverse=True)
    return key // n, key % n, np.bincount(inv.reshape(-1), weights=edge_g[use],
                                          minlength=key.size)


def components(n, edge_a, edge_b):
    """(number of components, label (n,) per node) of the undirected graph on n nodes with
    edges edge_a–edge_b (scipy.sparse.csgraph); components are numbered in the order of their
    smallest node."""
    a = np.asarray(edge_a, dtype=np.int64).reshape(-1)
    b = np.asarray(edge_b, dtype=np.int64).reshape(-1)
    if a.size != b.size:
        raise ValueError(f"edge_a has {a.size} entries, edge_b {b.size}")
    _check_nodes(n, a, b)
    # CSR built directly (half the cost of a COO conversion on the ~50-node graphs of a frame)
    order = np.argsort(a, kind="stable")
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(a, minlength=n), out=indptr[1:])
    graph = scipy.sparse.csr_matrix((np.ones(a.size), b[order].astype(np.int32), indptr),
                                    shape=(n, n))
    count, label = scipy.sparse.csgraph.connected_components(graph, directed=False)
    return int(count), label.astype(np.int64)


def _groups(label, n_groups):
    """Node indices of each label 0 … n_groups−1 (sorted within a group)."""
    order = np.argsort(label, kind="stable")
    bounds = np.searchsorted(label[order], np.arange(n_groups + 1))
    return [order[bounds[c]:bounds[c + 1]] for c in range(n_groups)]


def _block_resistances(m, a, b, g):
    """All-pairs resistances (m, m) of one connected block; merged edges a < b (local ids)."""
    R = np.zeros((m, m))
    if m == 2:
        R[0, 1] = R[1, 0] = 1.0 / g.sum()
        return R
    scale = g.max()
    if m > DIRECT_MAX:  # band ordering: each half of the split touches the other half narrowly
        graph = coo_matrix((g, (a, b)), shape=(m, m)).tocsr()
        order = reverse_cuthill_mckee(graph + graph.T, symmetric_mode=True).astype(np.int64)
    else:
        order = np.arange(m)
    rank = np.empty(m, dtype=np.int64)
    rank[order] = np.arange(m)
    A = np.zeros((m, m))
    ra, rb = rank[a], rank[b]
    np.add.at(A, (np.maximum(ra, rb), np.minimum(ra, rb)), g / scale)
    _allpairs(A, order, R)
    with np.errstate(over="ignore"):  # beyond the float64 range: inf, as its σ underflows
        return R / scale


def _component_resistances(m, a, b, g, blocks=None):
    """All-pairs resistances (m, m) of one connected network of m ≥ 2 nodes (edges a < b).

    ``blocks``: split at cut vertices (True), solve as one block (False), or decide by size
    (None: split above :data:`DIRECT_MAX` nodes).
    """
    if blocks is None:
        blocks = m > DIRECT_MAX
    if not blocks or a.size == m * (m - 1) // 2:
        return _block_resistances(m, a, b, g)
    import networkx as nx

    graph = nx.Graph()
    graph.add_nodes_from(range(m))
    graph.add_edges_from(zip(a.tolist(), b.tolist()))
    block_nodes = [np.sort(np.fromiter(c, dtype=np.int64)) for c in
                   nx.biconnected_components(graph)]
    if len(block_nodes) == 1:
        return _block_resistances(m, a, b, g)
    local = np.full(m, -1, dtype=np.int64)
    blocks_of = [[] for _ in range(m)]
    for k, nodes in enumerate(block_nodes):
        for v in nodes:
            blocks_of[v].append(k)

    def solve(nodes):
        local[nodes] = np.arange(nodes.size)
        sel = (local[a] >= 0) & (local[b] >= 0)
        Rb = _block_resistances(nodes.size, local[a[sel]], local[b[sel]], g[sel])
        local[nodes] = -1
        return Rb

    R = np.zeros((m, m))
    nodes0 = block_nodes[0]
    R[np.ix_(nodes0, nodes0)] = solve(nodes0)
    placed = np.empty(m, dtype=np.int64)
    placed[:nodes0.size] = nodes0
    n_placed = nodes0.size
    done = np.zeros(len(block_nodes), dtype=bool)
    done[0] = True
    stack = [0]
    while stack:
        k = stack.pop()
        for v in block_nodes[k]:
            for kk in blocks_of[v]:
                if done[kk]:
                    continue
                done[kk] = True
                stack.append(kk)
                nodes = block_nodes[kk]
                Rb = solve(nodes)
                at = int(np.flatnonzero(nodes == v)[0])
                new = np.flatnonzero(nodes != v)
                old = placed[:n_placed]
                # across the cut vertex v resistances add: R(u, w) = R_block(u, v) + R(v, w)
                cross = Rb[new, at][:, None] + R[v, old][None, :]
                R[np.ix_(nodes[new], old)] = cross
                R[np.ix_(old, nodes[new])] = cross.T
                R[np.ix_(nodes[new], nodes[new])] = Rb[np.ix_(new, new)]
                placed[n_placed:n_placed + new.size] = nodes[new]
                n_placed += new.size
    return R


def effective_resistances(n, edge_a, edge_b, edge_g, blocks=None):
    """Effective resistance between every pair of nodes of a resistor network.

    Parameters
    ----------
    n : int
        Number of nodes (isolated nodes included).
    edge_a, edge_b : array_like of int, shape (E,)
        End nodes of each edge; parallel edges add, self-loops are ignored.
    edge_g : array_like of float, shape (E,)
        Edge conductances, any unit g (≥ 0; 0 means no edge).
    blocks : bool or None
        Split components at cut vertices (default: for components of more than
        :data:`DIRECT_MAX` nodes).  Only speed depends on it.

    Returns
    -------
    R : ndarray, shape (n, n)
        Resistances in 1/g: 0 on the diagonal, ``inf`` between different components.  Every
        finite entry is accurate to a small multiple of n·eps relative, for any spread of
        conductances within the float64 range (each block is rescaled by its largest g); a
        resistance beyond that range comes out inf.
    """
    a, b, g = _merged(n, *_checked_edges(n, edge_a, edge_b, edge_g))
    n_comp, label = components(n, a, b)
    R = np.full((n, n), np.inf)
    np.fill_diagonal(R, 0.0)
    size = np.bincount(label, minlength=n_comp)
    comp_e = label[a]
    pair = size[comp_e] == 2  # components of one edge (merged edges: exactly one)
    with np.errstate(over="ignore"):  # 1/g beyond the float64 range is inf, as documented
        R[a[pair], b[pair]] = R[b[pair], a[pair]] = 1.0 / g[pair]
    local = np.empty(n, dtype=np.int64)
    for c, nodes in enumerate(_groups(label, n_comp)):
        if nodes.size < 3:
            continue
        local[nodes] = np.arange(nodes.size)
        sel = comp_e == c
        R[np.ix_(nodes, nodes)] = _component_resistances(nodes.size, local[a[sel]],
                                                         local[b[sel]], g[sel], blocks)
    return R


@jit
def _periodic_power(n, edge_a, edge_b, edge_g, edge_s):
    """Power dissipated in a periodic network under a unit potential drop per period.

    Edge e from a to b (copy of b at winding s_e) carries I = g_e (v_a − v_b + s_e).  Nodes
    are eliminated (fewest neighbours first) by star–mesh transforms that keep windings;
    parallel edges merge into one edge plus a constant power.  Returns the power (g units).
    """
    W = np.zeros((n, n))
    S = np.zeros((n, n))  # S[i, j]: winding of the edge oriented i → j, S[j, i] = −S[i, j]
    deg = np.zeros(n, dtype=np.int64)
    power = 0.0
    for e in range(edge_a.shape[0]):
        a, b, g, s = edge_a[e], edge_b[e], edge_g[e], edge_s[e]
        if g == 0.0:
            continue
        if a == b:  # contact with an own periodic image: fixed drop s
            power += g * s * s
            continue
        if W[a, b] == 0.0:
            deg[a] += 1
            deg[b] += 1
            W[a, b] = W[b, a] = g
            S[a, b], S[b, a] = s, -s
        else:
            power += _merge(W, S, a, b, g, s)
    alive = np.ones(n, dtype=np.bool_)
    nz = np.empty(n, dtype=np.int64)
    for _ in range(n - 1):
        k, best = -1, n + 1
        for i in range(n):
            if alive[i] and deg[i] < best:
                k, best = i, deg[i]
        p = 0
        d = 0.0
        for j in range(n):
            if alive[j] and j != k and W[k, j] != 0.0:
                nz[p] = j
                p += 1
                d += W[k, j]
        if d == 0.0:
            p = 0
        for u in range(p):
            i = nz[u]
            f = W[k, i] / d
            for v in range(u):
                j = nz[v]
                c = f * W[k, j]
                t = S[i, k] + S[k, j]  # winding of the path i → k → j
                if W[i, j] == 0.0:
                    deg[i] += 1
                    deg[j] += 1
                    W[i, j] = W[j, i] = c
                    S[i, j], S[j, i] = t, -t
                else:
                    power += _merge(W, S, i, j, c, t)
        for u in range(p):
            i = nz[u]
            deg[i] -= 1
            W[i, k] = W[k, i] = 0.0
        alive[k] = False
    return power


@jit
def _merge(W, S, i, j, c, t):
    """Add an edge (conductance c, winding t, oriented i → j) to the edge (i, j) in place.

    g1 (x + s1)² + g2 (x + s2)² = (g1 + g2)(x + s̄)² + g1 g2 / (g1 + g2) (s1 − s2)²; returns the
    constant (second) term.
    """
    w = W[i, j]
    delta = t - S[i, j]
    wn = w + c
    s_new = S[i, j] + delta * (c / wn)
    W[i, j] = W[j, i] = wn
    S[i, j] = s_new
    S[j, i] = -s_new
    return (w * (c / wn)) * delta * delta


def periodic_conductance(n, edge_a, edge_b, edge_g, edge_winding):
    """Conductance of a periodic network under a unit potential drop per cell period.

    Parameters
    ----------
    n : int
        Number of nodes.
    edge_a, edge_b : array_like of int, shape (E,)
        Edge ends; edge e joins node a to the copy of node b that is ``edge_winding[e]`` cell
        periods further along the axis (a == b: a node touching its own image).
    edge_g : array_like of float, shape (E,)
        Conductances, unit g.
    edge_winding : array_like of int, shape (E,)
        Periods crossed along the axis, integer.

    Returns
    -------
    float
        G = total current through a cross-section normal to the axis when the potential drops
        by 1 per cell period along it (the dissipated power Σ g (Δv + s)²), unit g.  For a
        periodic square lattice of L_x × L_y unit conductances G = L_y / L_x.  0 when no
        cluster wraps along the axis.
    """
    edge_a, edge_b, edge_g = _checked_edges(n, edge_a, edge_b, edge_g)
    edge_s = np.asarray(edge_winding, dtype=float).reshape(-1)
    if edge_s.shape != edge_a.shape:
        raise ValueError(f"edge_winding has {edge_s.size} entries for {edge_a.size} edges")
    live = edge_g > 0
    edge_a, edge_b, edge_g, edge_s = edge_a[live], edge_b[live], edge_g[live], edge_s[live]
    n_comp, label = components(n, edge_a, edge_b)
    comp_e = label[edge_a]
    local = np.empty(n, dtype=np.int64)
    total = 0.0
    for c, nodes in enumerate(_groups(label, n_comp)):
        sel = comp_e == c
        if not edge_s[sel].any():
            continue
        local[nodes] = np.arange(nodes.size)
        g = edge_g[sel]
        scale = g.max()
        total += scale * _periodic_power(nodes.size, local[edge_a[sel]], local[edge_b[sel]],
                                         g / scale, edge_s[sel])
    return total
