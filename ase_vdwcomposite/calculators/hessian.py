"""Sparsity pattern of a pair Hessian in scipy BSR form ((3N, 3N), 3×3 blocks, atom order).

The pattern depends only on the pair list, so it is built once per neighbour-list build; each
Hessian evaluation then scatters pair blocks into fixed slots (no sorting on the hot path).
"""
import numpy as np
import scipy.sparse

from .._jit import jit


@jit
def _pattern(n, i_p, j_p):
    npair = i_p.shape[0]
    # candidate columns per row: the diagonal plus both directions of every pair
    cnt = np.ones(n + 1, dtype=np.int64)
    cnt[0] = 0
    for p in range(npair):
        if i_p[p] != j_p[p]:
            cnt[i_p[p] + 1] += 1
            cnt[j_p[p] + 1] += 1
    for a in range(n):
        cnt[a + 1] += cnt[a]
    cols = np.empty(cnt[n], dtype=np.int64)
    src = np.empty(cnt[n], dtype=np.int64)  # -1 diagonal, 2p (i,j) block, 2p+1 (j,i) block
    fill = cnt[:-1].copy()
    for a in range(n):
        cols[fill[a]] = a
        src[fill[a]] = -1
        fill[a] += 1
    for p in range(npair):
        i, j = i_p[p], j_p[p]
        if i != j:
            cols[fill[i]] = j
            src[fill[i]] = 2 * p
            fill[i] += 1
            cols[fill[j]] = i
            src[fill[j]] = 2 * p + 1
            fill[j] += 1
    indptr = np.zeros(n + 1, dtype=np.int64)
    indices = np.empty(cnt[n], dtype=np.int64)
    slot_ij = np.empty(npair, dtype=np.int64)
    slot_ji = np.empty(npair, dtype=np.int64)
    slot_d = np.empty(n, dtype=np.int64)
    nnz = 0
    for a in range(n):
        seg = cols[cnt[a]:cnt[a + 1]]
        order = np.argsort(seg)
        last = -1
        for k in order:
            c = seg[k]
            if c != last:
                indices[nnz] = c
                nnz += 1
                last = c
            s = src[cnt[a] + k]
            if s == -1:
                slot_d[a] = nnz - 1
            elif s % 2 == 0:
                slot_ij[s // 2] = nnz - 1
            else:
                slot_ji[s // 2] = nnz - 1
        indptr[a + 1] = nnz
    for p in range(npair):  # a particle with its own image: its block is the diagonal one
        if i_p[p] == j_p[p]:
            slot_ij[p] = slot_d[i_p[p]]
            slot_ji[p] = slot_d[i_p[p]]
    return indptr, indices[:nnz].copy(), slot_ij, slot_ji, slot_d


_SHARED = {}  # the last patterns of HessianPattern.of, oldest first
_SHARED_SIZE = 4


class HessianPattern:
    """BSR pattern for ``n`` atoms and the pairs (i_p, j_p); ``slot_ij``, ``slot_ji`` and
    ``slot_d`` give the block index of H[i, j], H[j, i] and H[i, i]."""

    def __init__(self, n, i_p, j_p):
        self.n = int(n)
        (self.indptr, self.indices, self.slot_ij, self.slot_ji,
         self.slot_d) = _pattern(self.n, i_p, j_p)

    @classmethod
    def of(cls, n, i_p, j_p):
        """The pattern for these pairs, shared with the last patterns asked for with the same
        ``n`` and pair arrays (equal content: a bond list kept from one strain step to the
        next); read its arrays, do not change them."""
        i_p, j_p = np.ascontiguousarray(i_p), np.ascontiguousarray(j_p)
        key = (int(n), i_p.dtype.str, j_p.dtype.str, i_p.tobytes(), j_p.tobytes())
        pattern = _SHARED.get(key)
        if pattern is None:
            pattern = cls(n, i_p, j_p)
            _SHARED[key] = pattern
            while len(_SHARED) > _SHARED_SIZE:
                del _SHARED[next(iter(_SHARED))]
        return pattern

    @property
    def nblocks(self):
        return self.indices.shape[0]

    def matrix(self, data):
        """scipy BSR matrix (3N, 3N) from block data of shape (nblocks, 3, 3)."""
        return scipy.sparse.bsr_matrix((data, self.indices, self.indptr),
                                       shape=(3 * self.n, 3 * self.n))

    def blocks(self, data):
        """The matrix of :meth:`matrix` as its BSR arrays (:class:`BlockHessian`), without
        building the scipy matrix (whose constructor's checks cost more than a reduction)."""
        return BlockHessian(self, data)


class BlockHessian:
    """A pair Hessian's BSR arrays ``indptr``, ``indices`` and ``data`` ((nblocks, 3, 3),
    eV/Å²) of a :class:`HessianPattern`: what a reduction onto rigid-body coordinates reads;
    :meth:`tobsr` gives the scipy matrix."""

    def __init__(self, pattern, data):
        self.pattern = pattern
        self.indptr, self.indices, self.data = pattern.indptr, pattern.indices, data

    def tobsr(self):
        """scipy BSR matrix (3N, 3N)."""
        return self.pattern.matrix(self.data)
