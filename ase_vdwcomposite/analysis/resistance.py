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

All pairs: a divide-and-conquer over node sets (:func:`_allpairs`, :func:`_cross`) produces
the Schur complement onto every pair with O(m³) work in all for a block of m nodes: about
1.4 m³ multiply-adds when dense (a cross task eliminates each half of one side once and shares
the result between two of its children; 1.9 m³ without that), sparse pivot rows update only
the pairs of their neighbours, dense ones are applied four at a time.  The tasks write each
pair once, by position, into the unused upper triangle of the block's conductance matrix,
which is spread into R at the end (:func:`_spread`).  Blocks of at least :data:`THREAD_MIN`
nodes run the independent tasks on ``NUMBA_NUM_THREADS`` threads (the kernels release the
GIL), with the same result bit for bit.  Components are first split at their cut vertices
(biconnected blocks): resistances across a cut vertex add, a sum of positive terms, so a
tree-like network costs O(Σ b³) for its blocks of b nodes plus O(m²) to assemble.  Measured
timings: ``benchmarks/bench_analysis.py``.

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

from .._jit import jit, jit_nogil

#: Components up to this many nodes are solved as one block (no cut-vertex split).
DIRECT_MAX = 48
#: Blocks of at least this many nodes are solved on several threads (:func:`_workers`).
THREAD_MIN = 512
#: Smallest task of the threaded divide and conquer (tasks below it run in one kernel call).
THREAD_GRAIN = 128


@jit_nogil
def _gather(S, order, n, B):
    """B[:n, :n] = the conductances of the network S among its nodes order[:n] (strict lower
    triangles)."""
    for i in range(n):
        oi = order[i]
        for j in range(i):
            oj = order[j]
            B[i, j] = S[oi, oj] if oi > oj else S[oj, oi]


@jit_nogil
def _eliminate(B, s, nkeep, nz):
    """Eliminate nodes s−1, s−2, … nkeep of the network B[:s, :s] (strict lower triangle) in
    place, leaving the Schur complement onto its first ``nkeep`` nodes in B[:nkeep, :nkeep].

    Each step w_ij += f_i w_kj with f_i = w_ik / d_k and the pivot d_k = Σ_j w_kj: adds,
    multiplies and a divide of non-negative numbers.  A sparse pivot row (≤ a quarter of its
    entries non-zero) updates only the pairs of its neighbours.  Up to four consecutive dense
    pivots are applied together: they first update each other (in order), then every other row
    in one pass, entry by entry in the same order as one pivot at a time — the same numbers,
    bit for bit, with a quarter of the memory traffic.  ``nz``: scratch of ≥ s ints.
    """
    k = s - 1
    while k >= nkeep:
        low = max(k - 3, nkeep)  # rows k … low: pivots of one block
        inv0 = inv1 = inv2 = inv3 = 0.0
        q = 0
        while k - q >= low:
            r = k - q
            d = 0.0
            p = 0
            for j in range(r):
                w = B[r, j]
                if w != 0.0:
                    d += w
                    nz[p] = j
                    p += 1
            if 4 * p <= r:  # sparse row
                if q > 0:
                    break
                if d != 0.0:  # (d == 0: cut off by underflow, spreads beyond ~1e300)
                    inv = 1.0 / d
                    for a in range(p):
                        i = nz[a]
                        f = B[r, i] * inv
                        for b in range(a):
                            j = nz[b]
                            B[i, j] += f * B[r, j]
                q = -1
                break
            inv = 1.0 / d
            if q == 0:
                inv0 = inv
            elif q == 1:
                inv1 = inv
            elif q == 2:
                inv2 = inv
            else:
                inv3 = inv
            for rr in range(r - 1, low - 1, -1):  # the block's later pivots
                f = B[r, rr] * inv
                if f != 0.0:
                    for j in range(rr):
                        B[rr, j] += f * B[r, j]
            q += 1
        if q == -1:  # one sparse pivot done
            k -= 1
            continue
        # rows below the block (those between low and the block's end are done)
        if q == 4:
            for i in range(low):
                f0 = B[k, i] * inv0
                f1 = B[k - 1, i] * inv1
                f2 = B[k - 2, i] * inv2
                f3 = B[k - 3, i] * inv3
                if f0 != 0.0 or f1 != 0.0 or f2 != 0.0 or f3 != 0.0:
                    for j in range(i):
                        v = B[i, j]
                        v += f0 * B[k, j]
                        v += f1 * B[k - 1, j]
                        v += f2 * B[k - 2, j]
                        v += f3 * B[k - 3, j]
                        B[i, j] = v
        else:
            for t in range(q):
                r = k - t
                inv = inv0 if t == 0 else (inv1 if t == 1 else inv2)
                for i in range(low):
                    f = B[r, i] * inv
                    if f != 0.0:
                        for j in range(i):
                            B[i, j] += f * B[r, j]
        k -= q


@jit_nogil
def _reduce(A, keep, nkeep):
    """Schur complement of a Laplacian onto nodes ``keep[:nkeep]``, eliminating the rest.

    ``A`` (m, m): conductances in its strict lower triangle (A[i, j], i > j).  ``keep`` is a
    permutation of range(m); its tail ``keep[nkeep:]`` is eliminated from the last entry
    backwards.  Returns the (nkeep, nkeep) lower-triangular conductances of the complement.
    """
    m = keep.shape[0]
    B = np.empty((m, m))
    _gather(A, keep, m, B)
    _eliminate(B, m, nkeep, np.empty(m, dtype=np.int64))
    return B[:nkeep, :nkeep].copy()


@jit_nogil
def _pair3(w_pq, w_pr, w_qr):
    """Resistance between p and q of a triangle (conductances w), subtraction-free."""
    return 1.0 / (w_pq + w_pr * w_qr / (w_pr + w_qr))


@jit_nogil
def _pairs_direct(B, s, nx, ids, out, scale):
    """Pairs of a network of two or three nodes (lower-triangular conductances ``B`` in units of
    ``scale``, positions ``ids``, ascending): those across the split at ``nx`` (nx > 0), or all
    of them (nx == 0).  out[p, q] (p < q) gets the resistances, in 1/(units of the
    conductances)."""
    if s == 2:
        out[ids[0], ids[1]] = (1.0 / B[1, 0]) / scale
        return
    w10, w20, w21 = B[1, 0], B[2, 0], B[2, 1]
    i0, i1, i2 = ids[0], ids[1], ids[2]
    if nx != 1:  # 0–2 and 1–2 (nx = 0, 2)
        out[i0, i2] = _pair3(w20, w10, w21) / scale
        out[i1, i2] = _pair3(w21, w10, w20) / scale
    if nx != 2:  # 0–1 (nx = 0, 1)
        out[i0, i1] = _pair3(w10, w20, w21) / scale
    if nx == 1:
        out[i0, i2] = _pair3(w20, w10, w21) / scale


@jit_nogil
def _half22(t10, t20, t21, t30, t31, t32, x, y0, y1, out, scale):
    """Pairs x–y0, x–y1 of the network [x, y0, y1, k] (conductances t_ij) with k eliminated:
    the steps of :func:`_eliminate` and :func:`_pairs_direct`, written out."""
    d = t30 + t31 + t32
    if d != 0.0:
        inv = 1.0 / d
        f1 = t31 * inv
        t10 += f1 * t30
        f2 = t32 * inv
        t20 += f2 * t30
        t21 += f2 * t31
    out[x, y0] = _pair3(t10, t20, t21) / scale
    out[x, y1] = _pair3(t20, t10, t21) / scale


@jit_nogil
def _cross22(B, ids, out, scale):
    """The four pairs of a cross task X = {0, 1}, Y = {2, 3}: the same operations as the general
    task (:func:`_x_side` eliminating node 1, then node 0, each followed by the triangle's
    pairs), without its bookkeeping — most tasks are these."""
    i0, i1, i2, i3 = ids[0], ids[1], ids[2], ids[3]
    _half22(B[2, 0], B[3, 0], B[3, 2], B[1, 0], B[2, 1], B[3, 1], i0, i2, i3, out, scale)
    _half22(B[2, 1], B[3, 1], B[3, 2], B[1, 0], B[2, 0], B[3, 0], i1, i2, i3, out, scale)


@jit_nogil
def _halves(nx, s):
    """Split points of a cross task on s nodes, X = [0, nx), Y = [nx, s): X0 = [0, hx),
    X1 = [hx, nx), Y0 = [nx, hy), Y1 = [hy, s); a side of one node is not split (X1 or Y1
    empty)."""
    hx = nx // 2 if nx > 1 else nx
    ny = s - nx
    hy = nx + (ny // 2 if ny > 1 else ny)
    return hx, hy


@jit_nogil
def _x_side(B, s, nx, a, order, T, nz):
    """First half of a cross task's child: from the task (X, Y) in B keep X_a (a = 0, 1) and
    all of Y, eliminating the other half of X.  Writes T (nodes [X_a, Y]) and order[:t] (their
    nodes in B); returns t.  X0 is eliminated from its far end (node 0) towards X1, X1 from
    its end next to Y towards X0."""
    hx, _ = _halves(nx, s)
    t = 0
    for i in range(hx if a == 1 else 0, nx if a == 1 else hx):
        order[t] = i
        t += 1
    for i in range(nx, s):
        order[t] = i
        t += 1
    keep = t
    if a == 0:
        for i in range(hx, nx):
            order[t] = i
            t += 1
    else:
        for i in range(hx - 1, -1, -1):
            order[t] = i
            t += 1
    _gather(B, order, s, T)
    _eliminate(T, s, keep, nz)
    return keep


@jit_nogil
def _y_side(T, t, na, ny, b, order, C, nz):
    """Second half: from T (nodes [X_a (na), Y0, Y1]) keep X_a and Y_b, eliminating the other
    half of Y (Y1 from its far end, Y0 from its end next to Y1).  Writes C and order[:c] (their
    nodes in T); returns c."""
    hy = na + (ny // 2 if ny > 1 else ny)
    c = 0
    for i in range(na):
        order[c] = i
        c += 1
    for i in range(na if b == 0 else hy, hy if b == 0 else t):
        order[c] = i
        c += 1
    keep = c
    for i in range(hy if b == 0 else na, t if b == 0 else hy):
        order[c] = i
        c += 1
    _gather(T, order, t, C)
    _eliminate(C, t, keep, nz)
    return keep


@jit_nogil
def _cross(M, nx0, ids0, out, scale):
    """out[x, y] = the resistance of the pairs x ∈ X = ids0[:nx0], y ∈ Y = ids0[nx0:] (positions,
    those of X below those of Y) of the network ``M`` (strict lower triangle).

    Depth first: a task (X, Y) splits both sides in halves; for each half X_a the other half of
    X is eliminated once (T: X_a ∪ Y), and from T each half of Y in turn (child X_a ∪ Y_b).
    Dense cost ≈ 0.39 s³ per task of s nodes (four separate eliminations onto s/2 nodes cost
    0.58 s³), ≈ 0.78 s³ over the tree below it.  Y_1 is done first (gathered into the next
    depth's matrix), then Y_0 in T itself (its nodes are T's first ones: Y_1 is eliminated in
    place, no copy).  One T and one child matrix per depth, allocated at the start (≈ 2 s0²
    numbers in all).
    """
    s0 = ids0.shape[0]
    if s0 <= 3:
        _pairs_direct(M, s0, nx0, ids0, out, scale)
        return
    if s0 == 4 and nx0 == 2:
        _cross22(M, ids0, out, scale)
        return
    Ms = [M]  # matrix of depth d (d > 0: T's nodes of depth d − 1 before their elimination)
    Ts = []  # T of depth d: a task's nodes before elimination
    ids = [ids0]
    tids = []
    cx, cy = nx0, s0 - nx0  # the largest X and Y at a depth
    while True:
        tc = (cx + 1) // 2 + cy if cx > 1 else cx + cy  # nodes of T after its elimination
        Ts.append(np.empty((cx + cy, cx + cy)))
        tids.append(np.empty(tc, dtype=np.int64))
        if cx + cy <= 3:
            break
        Ms.append(np.empty((tc, tc)))
        cx, cy = (cx + 1) // 2, (cy + 1) // 2
        ids.append(np.empty(cx + cy, dtype=np.int64))
    depth = len(Ts)
    size = np.empty(depth, dtype=np.int64)
    nxs = np.empty(depth, dtype=np.int64)
    phase = np.zeros(depth, dtype=np.int64)
    tsize = np.empty(depth, dtype=np.int64)
    in_t = np.zeros(depth, dtype=np.bool_)  # the matrix of depth d is T of depth d − 1
    order = np.empty(s0, dtype=np.int64)
    nz = np.empty(s0, dtype=np.int64)
    size[0], nxs[0] = s0, nx0
    d = 0
    while d >= 0:
        s, nx, ph = size[d], nxs[d], phase[d]
        if ph == 4 or (s <= 3 and ph > 0):
            d -= 1
            continue
        phase[d] = ph + 1
        B = Ts[d - 1] if in_t[d] else Ms[d]
        idd = ids[d]
        if s <= 3:
            _pairs_direct(B, s, nx, idd, out, scale)
            continue
        if s == 4 and nx == 2:
            _cross22(B, idd, out, scale)
            phase[d] = 4
            continue
        a, b = ph >> 1, 1 - (ph & 1)  # children (X_a, Y_1) before (X_a, Y_0)
        hx, hy = _halves(nx, s)
        if (a == 1 and hx == nx) or (b == 1 and hy == s):
            continue
        na = hx if a == 0 else nx - hx
        T = Ts[d]
        tid = tids[d]
        if b == 1 or hy == s:  # the first child of X_a
            t = _x_side(B, s, nx, a, order, T, nz)
            for i in range(t):
                tid[i] = idd[order[i]]
            tsize[d] = t
            if t <= 3:  # T itself is a leaf: its pairs X_a × Y at once
                _pairs_direct(T, t, na, tid, out, scale)
                phase[d] = 2 * a + 2
                continue
        t = tsize[d]
        idc = ids[d + 1]
        if b == 1:
            c = _y_side(T, t, na, s - nx, 1, order, Ms[d + 1], nz)
            for i in range(c):
                idc[i] = tid[order[i]]
        else:  # T's nodes [X_a, Y_0, Y_1]: eliminate Y_1 in place (what _y_side does for b = 0)
            c = na + hy - nx
            _eliminate(T, t, c, nz)
            idc[:c] = tid[:c]
        d += 1
        size[d], nxs[d], phase[d], in_t[d] = c, na, 0, b == 0

@jit_nogil
def _cross_children(M, nx, ids, a):
    """The children (X_a, Y_0) and (X_a, Y_1) of a cross task of ≥ 4 nodes, computed as in
    :func:`_cross` (the same numbers): their matrices, node ids and |X_a|."""
    s = ids.shape[0]
    T = np.empty((s, s))
    C = np.empty((s, s))
    order = np.empty(s, dtype=np.int64)
    nz = np.empty(s, dtype=np.int64)
    t = _x_side(M, s, nx, a, order, T, nz)
    tid = ids[order[:t]]
    hx, hy = _halves(nx, s)
    na = hx if a == 0 else nx - hx
    mats = []
    idl = []
    for b in range(2 if hy < s else 1):
        c = _y_side(T, t, na, s - nx, b, order, C, nz)
        mats.append(C[:c, :c].copy())
        idl.append(tid[order[:c]])
    return mats, idl, na


@jit_nogil
def _allpairs(A, idx, out, scale):
    """out[p, q] (p < q) = the resistance between the nodes at positions p, q of idx for every
    pair of the connected network with conductances ``A`` (strict lower triangle), by divide
    and conquer over node sets.

    An all-pairs task on m nodes splits them in halves: all pairs of each half (the Schur
    complement onto it; a stack of tasks, as numba's cache cannot hold recursive functions)
    and the pairs across, :func:`_cross`.  O(m³) work in all.  ``out`` may be the block's own
    matrix: its upper triangle is written, only its lower one read.
    """
    mats = [A]
    ids = [idx]
    while len(mats) > 0:
        A = mats.pop()
        idx = ids.pop()
        m = idx.shape[0]
        if m < 2:
            continue
        if m <= 3:
            _pairs_direct(A, m, 0, idx, out, scale)
            continue
        h = m // 2
        mats.append(_reduce(A, np.arange(m), h))
        ids.append(idx[:h].copy())
        far_first = np.concatenate((np.arange(h, m), np.arange(h - 1, -1, -1)))
        mats.append(_reduce(A, far_first, m - h))
        ids.append(idx[h:].copy())
        _cross(A, h, idx, out, scale)


@jit_nogil
def _spread(A, ids, R):
    """R[ids[p], ids[q]] = R[ids[q], ids[p]] = A[p, q] (p < q): the resistances the tasks left
    in the upper triangle of A, mirrored into its lower one (in tiles), then copied row by row
    (the tasks' writes stay within the block's matrix, in the order they were made, instead
    of scattering over R)."""
    m = ids.shape[0]
    tile = 64
    for i0 in range(0, m, tile):
        for j0 in range(0, i0 + 1, tile):
            for i in range(i0, min(i0 + tile, m)):
                for j in range(j0, min(j0 + tile, i)):
                    A[i, j] = A[j, i]
    for p in range(m):
        row = ids[p]
        for q in range(m):
            if q != p:
                R[row, ids[q]] = A[p, q]


def _workers():
    """Threads for the all-pairs resistances of one block: ``NUMBA_NUM_THREADS`` (numba's
    setting, the number of cores by default; 1 runs everything in the calling thread)."""
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def _allpairs_threaded(A, idx, out, scale, workers):
    """:func:`_allpairs` with its independent tasks run on ``workers`` threads (the kernels
    release the GIL).  The same tasks compute the same numbers as in one thread: ``out`` is
    identical bit for bit.

    The top of the divide and conquer is expanded here: all-pairs tasks into their two halves
    (each Schur complement a task of its own) and their cross task, cross tasks into their
    four children (one task per half of X, which eliminates that half's complement once);
    tasks of at most max(:data:`THREAD_GRAIN`, m/8) nodes run whole in one kernel call.
    Every task writes its own pairs of ``out``.
    """
    from concurrent.futures import ThreadPoolExecutor

    grain = max(THREAD_GRAIN, idx.size // 8)
    pending = []

    def all_pairs(A, idx):
        m = idx.size
        if m <= grain:
            _allpairs(A, idx, out, scale)
            return
        h = m // 2
        far_first = np.concatenate((np.arange(h, m), np.arange(h - 1, -1, -1)))
        pending.append(pool.submit(half, A, np.arange(m), h, idx[:h].copy()))
        pending.append(pool.submit(half, A, far_first, m - h, idx[h:].copy()))
        cross(A, h, idx)

    def half(A, keep, nkeep, idx):
        all_pairs(_reduce(A, keep, nkeep), idx)

    def cross(M, nx, ids):
        if ids.size <= grain:
            _cross(M, nx, ids, out, scale)
            return
        for a in range(2 if nx > 1 else 1):
            pending.append(pool.submit(cross_half, M, nx, ids, a))

    def cross_half(M, nx, ids, a):
        mats, idl, na = _cross_children(M, nx, ids, a)
        for C, cid in zip(mats, idl):
            pending.append(pool.submit(cross, C, na, cid))

    with ThreadPoolExecutor(workers) as pool:
        pending.append(pool.submit(all_pairs, A, idx))
        while pending:  # a task adds its subtasks before it ends: empty once all are done
            pending.pop().result()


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


@jit
def _blocks_dfs(m, indptr, nbr):
    """Biconnected components of the connected graph on nodes 0 … m−1 (CSR ``indptr``,
    ``nbr``: both directions, neighbours ascending): Hopcroft–Tarjan with the depth-first
    order and output order of networkx's ``biconnected_components`` (from node 0).  Returns
    (nodes, bounds): block k is nodes[bounds[k]:bounds[k + 1]], sorted."""
    disc = np.full(m, -1, dtype=np.int64)
    low = np.zeros(m, dtype=np.int64)
    tree_at = np.zeros(m, dtype=np.int64)  # where the tree edge into a node sits on the stack
    st_gp = np.empty(m, dtype=np.int64)
    st_p = np.empty(m, dtype=np.int64)
    st_it = np.empty(m, dtype=np.int64)
    n_edges = nbr.shape[0] // 2
    es_a = np.empty(n_edges, dtype=np.int64)
    es_b = np.empty(n_edges, dtype=np.int64)
    mark = np.full(m, -1, dtype=np.int64)
    nodes = np.empty(2 * m, dtype=np.int64)
    bounds = [0]
    disc[0] = 0
    n_disc = 1
    ne = 0
    sp = 0
    st_gp[0], st_p[0], st_it[0] = 0, 0, indptr[0]
    while sp >= 0:
        gp, p = st_gp[sp], st_p[sp]
        if st_it[sp] < indptr[p + 1]:
            c = nbr[st_it[sp]]
            st_it[sp] += 1
            if c == gp:
                continue
            if disc[c] >= 0:
                if disc[c] <= disc[p]:  # back edge
                    low[p] = min(low[p], disc[c])
                    es_a[ne], es_b[ne] = p, c
                    ne += 1
            else:
                disc[c] = low[c] = n_disc
                n_disc += 1
                sp += 1
                st_gp[sp], st_p[sp], st_it[sp] = p, c, indptr[c]
                tree_at[c] = ne
                es_a[ne], es_b[ne] = p, c
                ne += 1
            continue
        sp -= 1
        if sp < 0:
            break
        if sp == 0 or low[p] >= disc[gp]:  # the edges from p's tree edge on: one block
            k = len(bounds) - 1
            at = bounds[-1]
            for e in range(tree_at[p], ne):
                for v in (es_a[e], es_b[e]):
                    if mark[v] != k:
                        mark[v] = k
                        nodes[at] = v
                        at += 1
            nodes[bounds[-1]:at].sort()
            bounds.append(at)
            ne = tree_at[p]
        if sp > 0:
            low[gp] = min(low[p], low[gp])
    return nodes, np.array(bounds)


def _biconnected_blocks(m, a, b):
    """Node arrays (sorted) of the biconnected blocks of a connected graph with edges a < b,
    in the order networkx's ``biconnected_components`` gives them."""
    rows = np.concatenate((a, b))
    cols = np.concatenate((b, a))
    order = np.lexsort((cols, rows))  # neighbours ascending
    indptr = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=m), out=indptr[1:])
    nodes, bounds = _blocks_dfs(m, indptr, cols[order])
    return [nodes[bounds[k]:bounds[k + 1]] for k in range(bounds.size - 1)]


@jit
def _join(R, new, v, old):
    """Across the cut vertex v resistances add: R[u, w] = R[u, v] + R[v, w] for u in ``new``,
    w in ``old`` (and R[w, u])."""
    for u in new:
        ruv = R[u, v]
        for w in old:
            r = ruv + R[v, w]
            R[u, w] = r
            R[w, u] = r


def _block_resistances(ids, a, b, g, R):
    """All-pairs resistances of one connected block into R[ids][:, ids]; merged edges a < b
    (between block-local nodes, ``ids`` their rows in R)."""
    m = ids.size
    if m == 2:
        with np.errstate(over="ignore"):  # beyond the float64 range: inf, as its σ underflows
            R[ids[0], ids[1]] = R[ids[1], ids[0]] = 1.0 / g.sum()
        return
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
    workers = _workers() if m >= THREAD_MIN else 1
    if workers > 1:
        _allpairs_threaded(A, np.arange(m), A, scale, workers)
    else:
        _allpairs(A, np.arange(m), A, scale)
    _spread(A, ids[order], R)


def _component_resistances(ids, a, b, g, R, blocks=None):
    """All-pairs resistances of one connected network of m ≥ 2 nodes (edges a < b between
    local nodes, ``ids`` their rows in R) into R[ids][:, ids].

    ``blocks``: split at cut vertices (True), solve as one block (False), or decide by size
    (None: split above :data:`DIRECT_MAX` nodes).
    """
    m = ids.size
    if blocks is None:
        blocks = m > DIRECT_MAX
    if not blocks or a.size == m * (m - 1) // 2:
        return _block_resistances(ids, a, b, g, R)
    block_nodes = _biconnected_blocks(m, a, b)
    if len(block_nodes) == 1:
        return _block_resistances(ids, a, b, g, R)
    local = np.full(m, -1, dtype=np.int64)
    blocks_of = [[] for _ in range(m)]
    for k, nodes in enumerate(block_nodes):
        for v in nodes:
            blocks_of[v].append(k)

    def solve(nodes):
        local[nodes] = np.arange(nodes.size)
        sel = (local[a] >= 0) & (local[b] >= 0)
        _block_resistances(ids[nodes], local[a[sel]], local[b[sel]], g[sel], R)
        local[nodes] = -1

    nodes0 = block_nodes[0]
    solve(nodes0)
    placed = np.empty(m, dtype=np.int64)  # rows in R of the nodes done
    placed[:nodes0.size] = ids[nodes0]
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
                solve(nodes)
                new = ids[nodes[nodes != v]]
                _join(R, new, ids[v], placed[:n_placed])
                placed[n_placed:n_placed + new.size] = new
                n_placed += new.size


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
        _component_resistances(nodes, local[a[sel]], local[b[sel]], g[sel], R, blocks)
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
