"""Periodic Verlet neighbour list with cell lists (numba), for d = 2 or 3 dimensions.

Pairs follow ASE's ``neighbor_list('ijS')`` meaning: D = pos[j] − pos[i] + S @ cell.  The list is a
*half* list (each unordered pair once: i < j, or i == j with S lexicographically positive), of
pairs of *different* particles' copies within ``cutoff + skin``, minus the pairs inside one copy of
one rigid aggregate.  Cutoffs larger than half the cell give several images of one pair (and
pairs of a particle with its own images); triclinic cells are binned in fractional coordinates.

Aggregates are the sets of atoms with one tag.  Which copies of two particles of one aggregate
belong to the *same* copy of the aggregate is found by unwrapping each aggregate along its own
contacts (:func:`aggregate_images`); an aggregate and its own periodic image do interact.
"""
import functools

import numpy as np

from ._jit import jit

from .errors import AggregateError, GeometryError, plain
from .geometry import CONTACT_TOLERANCE


def lattice_geometry(cell, pbc):
    """Lattice for binning: periodic rows of ``cell`` kept, non-periodic ones replaced by unit
    vectors spanning the orthogonal complement (positions there are not wrapped).

    Returns ``(lattice, perp)``: (d, d) rows and the distance between lattice planes per axis, Å
    (new arrays on each call).  Raises :class:`GeometryError` for a degenerate periodic cell,
    naming the axis.
    """
    cell = np.ascontiguousarray(cell, dtype=float)
    pbc = np.ascontiguousarray(pbc, dtype=bool)
    # (a neighbour-list build asks twice per cell, a strain step's evaluations for few cells)
    lattice, perp = _lattice_geometry(cell.tobytes(), cell.shape, pbc.tobytes())
    return lattice.copy(), perp.copy()


@functools.lru_cache(maxsize=8)
def _lattice_geometry(cell_bytes, shape, pbc_bytes):
    cell = np.frombuffer(cell_bytes, dtype=float).reshape(shape)
    pbc = np.frombuffer(pbc_bytes, dtype=bool)
    d = cell.shape[0]
    lattice = cell.copy()
    per = np.flatnonzero(pbc)
    for k in per:
        if not np.linalg.norm(cell[k]) > 0:
            raise GeometryError(f"cell vector {k} has zero length but axis {k} is periodic "
                                "(set a cell or make that axis non-periodic)")
    if per.size:
        _, sv, vt = np.linalg.svd(cell[per])
        if sv.min() <= 1e-12 * sv.max():
            raise GeometryError(f"periodic cell vectors {list(per)} are linearly dependent")
        complement = vt[per.size:]
    else:
        complement = np.eye(d)
    lattice[~pbc] = complement
    vol = abs(np.linalg.det(lattice))
    perp = np.array([vol / _cross_norm(np.delete(lattice, k, axis=0)) for k in range(d)])
    return lattice, perp


def _cross_norm(rows):
    """|a × b| in 3D, |a| in 2D, 1 in 1D: the (d−1)-volume spanned by the other rows."""
    if rows.shape[0] == 0:
        return 1.0
    if rows.shape[0] == 1:
        return np.linalg.norm(rows[0])
    return np.linalg.norm(np.cross(rows[0], rows[1]))


@jit(inline="always")
def _image_r2(frac, lattice, a, b, img_a, base, off):
    """|x_b + base + off − x_a − img_a|² in Å² (fractional images, Cartesian result)."""
    d = frac.shape[1]
    r2 = 0.0
    for k in range(d):
        x = 0.0
        for m in range(d):
            x += (frac[b, m] + base[m] + off[m] - frac[a, m] - img_a[m]) * lattice[m, k]
        r2 += x * x
    return r2


@jit(inline="always")
def nearest_image(frac, pbc, a, b, img_a, out):
    """Image of b (fractional, periodic axes only) nearest to a's image img_a, into ``out``."""
    for k in range(frac.shape[1]):
        out[k] = -np.int64(np.floor(frac[b, k] - frac[a, k] - img_a[k] + 0.5)) if pbc[k] else 0


@jit
def _aggregate_images(frac, lattice, pbc, offsets, order, starts, lo2, hi2, perp_min):
    """Integer image per atom that makes each aggregate contiguous, and a check of the result.

    ``order`` lists atoms grouped by aggregate, ``starts`` the group boundaries; ``offsets``
    (n_o, d) are the neighbouring images searched ({−1, 0, 1} on periodic axes, 0 elsewhere;
    row 0 is the zero offset; only it is needed for distances below half of ``perp_min``, the
    smallest distance between lattice planes).  Two particles of one aggregate are in contact when
    lo2 ≤ r² ≤ hi2 for one of their images.  Returns (images (N, d), status, group, atom a,
    atom b, r²): status 0 ok; 1 group not connected (a: an atom not reached, b: its nearest
    reached one); 2 a and b of one copy overlap (r² < lo2); 3 a and an image of b of another
    copy of the same aggregate are closer than sqrt(hi2).
    """
    n, d = frac.shape
    nofs = offsets.shape[0]
    hi = np.sqrt(hi2)
    nofs_contact = nofs if 2.0 * hi >= perp_min else 1  # rounding finds the nearest image
    images = np.zeros((n, d), dtype=np.int64)
    done = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    base = np.zeros(d, dtype=np.int64)
    for g in range(starts.shape[0] - 1):
        a, b = starts[g], starts[g + 1]
        root = order[a]
        done[root] = True
        queue[0] = root
        head, tail = 0, 1
        while head < tail:
            i = queue[head]
            head += 1
            for kk in range(a, b):
                j = order[kk]
                if done[j]:
                    continue
                nearest_image(frac, pbc, i, j, images[i], base)
                for o in range(nofs_contact):
                    r2 = _image_r2(frac, lattice, i, j, images[i], base, offsets[o])
                    if lo2 <= r2 <= hi2:
                        for k in range(d):
                            images[j, k] = base[k] + offsets[o, k]
                        done[j] = True
                        queue[tail] = j
                        tail += 1
                        break
        if tail != b - a:
            # name an atom that was not reached and its nearest reached member
            best, ba, bb = np.inf, -1, -1
            for kk in range(a, b):
                j = order[kk]
                if done[j]:
                    continue
                for ll in range(a, b):
                    i = order[ll]
                    if not done[i]:
                        continue
                    nearest_image(frac, pbc, i, j, images[i], base)
                    for o in range(nofs):
                        r2 = _image_r2(frac, lattice, i, j, images[i], base, offsets[o])
                        if r2 < best:
                            best, ba, bb = r2, j, i
            return images, 1, g, ba, bb, best
        # the copies: no overlap inside one, no contact between two
        for kk in range(a, b):
            i = order[kk]
            for ll in range(kk, b):
                j = order[ll]
                r2 = _image_r2(frac, lattice, i, j, images[i], images[j], offsets[0])
                if i != j and r2 < lo2:  # the same copy
                    return images, 2, g, i, j, r2
                if np.sqrt(r2) + hi < perp_min:  # no other copy of j can come within hi
                    continue
                for o in range(1, nofs):
                    r2 = _image_r2(frac, lattice, i, j, images[i], images[j], offsets[o])
                    if r2 <= hi2:
                        return images, 3, g, i, j, r2
    return images, 0, -1, -1, -1, 0.0


def aggregate_images(positions, cell, pbc, tags, contact, tolerance=CONTACT_TOLERANCE):
    """Images n (N, d) so that positions + n @ cell puts every aggregate in one piece.

    Two particles of one aggregate are in contact when the centre distance of some image pair
    lies within ``contact · (1 ± tolerance)`` (``contact`` = 2R, Å).  Raises
    :class:`AggregateError` naming the tag and atoms when an aggregate is not connected by
    contacts, when two of its particles overlap, or when it touches its own periodic image.
    """
    positions = np.asarray(positions, dtype=float)
    lattice, perp = lattice_geometry(cell, pbc)
    pbc = np.asarray(pbc, dtype=bool)
    frac = positions @ _inverse_lattice(cell, pbc)
    order = np.argsort(tags, kind="stable")
    st = tags[order]
    starts = np.concatenate(([0], np.flatnonzero(st[1:] != st[:-1]) + 1, [len(tags)]))
    lo, hi = contact * (1 - tolerance), contact * (1 + tolerance)
    offsets = _image_offsets(pbc.tobytes())
    perp_min = perp[pbc].min(initial=np.inf)
    images, status, g, a, b, r2 = _aggregate_images(frac, lattice, pbc, offsets, order, starts,
                                                    lo * lo, hi * hi, perp_min)
    if status:
        tag = int(st[starts[g]])
        dist = float(np.sqrt(r2))
        members = np.sort(order[starts[g]:starts[g + 1]])
        what = {
            1: f"atom {a} is not in contact with the others: its nearest member is atom {b} at "
               f"{dist:.6g} Å (contact: {contact:.6g} Å within relative {tolerance:g}); "
               f"members {_short(members)}. Tags must be aggregate ids: one tag per rigid "
               "aggregate of touching particles",
            2: f"its atoms {a} and {b} overlap (centre distance {dist:.6g} Å < {contact:.6g} Å)",
            3: f"it touches or overlaps its own periodic image: atom {a} and an image of atom "
               f"{b} are {dist:.6g} Å apart (≤ {contact:.6g} Å); the cell is too small for "
               "this aggregate",
        }[status]
        raise AggregateError(f"aggregate with tag {tag}: {what}")
    images[:, ~pbc] = 0
    return images


@functools.lru_cache(maxsize=8)
def _image_offsets(pbc_bytes):
    """The neighbouring images {−1, 0, 1} on periodic axes (0 elsewhere), row 0 the zero
    offset, (n_o, d) int."""
    pbc = np.frombuffer(pbc_bytes, dtype=bool)
    axes = [np.array([0, -1, 1]) if p else np.array([0]) for p in pbc]
    out = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    return out


def _short(idx, n=10):
    s = ", ".join(str(int(i)) for i in idx[:n])
    return f"[{s}{', ...' if len(idx) > n else ''}]"


@jit
def _build(frac, lattice, pbc, nbins, reach, smax, tags, body, rc2, capacity):
    """Half list of (i, j, shift id) within sqrt(rc2) from wrapped fractional coordinates.

    The wrapped shift S_w of a pair is encoded as sid = Σ_k (S_w[k] + smax[k]) · stride[k].
    Returns (i, j, sid, count); count > capacity means the arrays were too small (call again).
    """
    n, d = frac.shape
    nb = 1
    for k in range(d):
        nb *= nbins[k]
    # bin of each atom, counting sort into bins
    bin_of = np.empty(n, dtype=np.int64)
    cnt = np.zeros(nb + 1, dtype=np.int64)
    for a in range(n):
        lin = 0
        for k in range(d):
            c = np.int64(np.floor(frac[a, k] * nbins[k]))
            c = min(max(c, 0), nbins[k] - 1)
            lin = lin * nbins[k] + c
        bin_of[a] = lin
        cnt[lin + 1] += 1
    for b in range(nb):
        cnt[b + 1] += cnt[b]
    members = np.empty(n, dtype=np.int64)
    fill = cnt[:-1].copy()
    for a in range(n):
        members[fill[bin_of[a]]] = a
        fill[bin_of[a]] += 1
    pos = frac @ lattice
    i_p = np.empty(capacity, dtype=np.int64)
    j_p = np.empty(capacity, dtype=np.int32)
    sid_p = np.empty(capacity, dtype=np.int32)
    count = 0
    nofs = 1
    for k in range(d):
        nofs *= 2 * reach[k] + 1
    coord = np.empty(d, dtype=np.int64)
    tgt = np.empty(d, dtype=np.int64)
    shift = np.empty(d, dtype=np.int64)
    off = np.empty(d)
    for bi in range(nb):
        rem = bi
        for k in range(d - 1, -1, -1):
            coord[k] = rem % nbins[k]
            rem //= nbins[k]
        for o in range(nofs):
            rem = o
            ok = True
            lin = 0
            for k in range(d - 1, -1, -1):
                t = coord[k] + rem % (2 * reach[k] + 1) - reach[k]
                rem //= 2 * reach[k] + 1
                if pbc[k]:
                    shift[k] = t // nbins[k]
                    tgt[k] = t - shift[k] * nbins[k]
                else:
                    if t < 0 or t >= nbins[k]:
                        ok = False
                    shift[k] = 0
                    tgt[k] = t
            if not ok:
                continue
            sid = 0
            for k in range(d):
                lin = lin * nbins[k] + tgt[k]
                sid = sid * (2 * smax[k] + 1) + shift[k] + smax[k]
            for k in range(d):
                off[k] = 0.0
                for m in range(d):
                    off[k] += shift[m] * lattice[m, k]
            for ii in range(cnt[bi], cnt[bi + 1]):
                i = members[ii]
                for jj in range(cnt[lin], cnt[lin + 1]):
                    j = members[jj]
                    if j < i:
                        continue
                    if j == i:
                        positive = False
                        for k in range(d):
                            if shift[k] != 0:
                                positive = shift[k] > 0
                                break
                        if not positive:
                            continue
                    r2 = 0.0
                    for k in range(d):
                        x = pos[j, k] + off[k] - pos[i, k]
                        r2 += x * x
                    if r2 >= rc2:
                        continue
                    if tags[i] == tags[j]:
                        same = True
                        for k in range(d):
                            if shift[k] != body[j, k] - body[i, k]:
                                same = False
                                break
                        if same:
                            continue
                    if count < capacity:
                        i_p[count] = i
                        j_p[count] = j
                        sid_p[count] = sid
                    count += 1
    return i_p, j_p, sid_p, count


@jit
def _sort_by_first(n, i_p, j_p, sid_p):
    """Counting sort of the pairs by i: (indptr (n+1), i, j, sid) in CSR order."""
    indptr = np.zeros(n + 1, dtype=np.int64)
    for q in range(i_p.shape[0]):
        indptr[i_p[q] + 1] += 1
    for a in range(n):
        indptr[a + 1] += indptr[a]
    fill = indptr[:-1].copy()
    i2 = np.empty_like(i_p)
    j2 = np.empty_like(j_p)
    s2 = np.empty_like(sid_p)
    for q in range(i_p.shape[0]):
        t = fill[i_p[q]]
        fill[i_p[q]] += 1
        i2[t] = i_p[q]
        j2[t] = j_p[q]
        s2[t] = sid_p[q]
    return indptr, i2, j2, s2


@jit
def _moved_beyond(positions, pos0, limit2):
    """Whether any atom moved by more than sqrt(limit2) (any move at all when limit2 == 0)."""
    for a in range(positions.shape[0]):
        r2 = 0.0
        for k in range(positions.shape[1]):
            x = positions[a, k] - pos0[a, k]
            r2 += x * x
        if r2 > limit2 or (limit2 == 0.0 and r2 > 0.0) or r2 != r2:
            return True
    return False


@jit
def _grid(frac, lattice, perp, pbc, rl):
    """The cell-list grid of a build, in place and in one pass: ``frac`` (N, d) wrapped into
    [0, 1) on periodic axes and rescaled to [0, 1) on the others (whose ``lattice`` rows and
    ``perp`` entries are stretched by the same span).  Returns (wrap (N, d) int: the periodic
    images removed, nbins (d,), reach (d,) bins searched each way, smax (d,) the largest
    wrapped shift), with ``rl`` the list's radius (Å)."""
    n, d = frac.shape
    wrap = np.zeros((n, d), dtype=np.int64)
    for k in range(d):
        if pbc[k]:
            for a in range(n):
                w = np.int64(np.floor(frac[a, k]))
                wrap[a, k] = w
                frac[a, k] = frac[a, k] - w
        else:  # the extent of the atoms rescaled to [0, 1)
            lo, hi = 0.0, 0.0
            for a in range(n):
                lo = min(lo, frac[a, k])
                hi = max(hi, frac[a, k])
            span = hi - lo + 1.0
            for m in range(d):
                lattice[k, m] *= span
            perp[k] *= span
            for a in range(n):
                frac[a, k] = (frac[a, k] - lo) / span
    top = max(8 * n, 64)
    nbins = np.empty(d, dtype=np.int64)
    total = 1
    for k in range(d):
        nbins[k] = np.int64(np.floor(min(max(perp[k] / rl, 1.0), float(top))))
        total *= nbins[k]
    while total > top:  # bounded memory for tiny cutoffs in huge cells
        total = 1
        for k in range(d):
            nbins[k] = max(1, nbins[k] // 2)
            total *= nbins[k]
    reach = np.empty(d, dtype=np.int64)
    smax = np.zeros(d, dtype=np.int64)
    for k in range(d):
        reach[k] = np.int64(np.ceil(rl * nbins[k] / perp[k]))
        if pbc[k]:
            smax[k] = reach[k] // nbins[k] + 1
        else:
            reach[k] = min(reach[k], nbins[k])
    return wrap, nbins, reach, smax


def _inverse_lattice(cell, pbc):
    """np.linalg.inv of :func:`lattice_geometry`'s lattice (kept for the last few cells;
    read-only)."""
    cell = np.ascontiguousarray(cell, dtype=float)
    pbc = np.ascontiguousarray(pbc, dtype=bool)
    return _inverse_of(cell.tobytes(), cell.shape, pbc.tobytes())


@functools.lru_cache(maxsize=8)
def _inverse_of(cell_bytes, shape, pbc_bytes):
    out = np.linalg.inv(_lattice_geometry(cell_bytes, shape, pbc_bytes)[0])
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=16)
def _shift_table(smax):
    """S_w (n_s, d) int of every wrapped shift id, |S_w[k]| ≤ smax[k] (read-only)."""
    grids = np.meshgrid(*[np.arange(-m, m + 1) for m in smax], indexing="ij")
    out = np.stack([g.ravel() for g in grids], axis=1)
    out.flags.writeable = False
    return out


class NeighbourList:
    """Verlet list of inter-aggregate pairs within ``cutoff + skin``.

    Parameters
    ----------
    cutoff : float
        Interaction cutoff r_c, Å.
    skin : float
        Verlet skin, Å: the list holds pairs within r_c + skin and is rebuilt only when an atom
        moved more than skin/2 since the last build, or the cell, pbc, tags or number of atoms
        changed.
    contact : float
        Contact centre distance of two particles of one aggregate (2R), Å.
    contact_tolerance : float
        Relative tolerance on ``contact`` when unwrapping aggregates (default 1e-4).

    After :meth:`update` the pairs are stored sorted by i (CSR): pair q joins ``i_p[q]`` and
    ``j_p[q]`` (``indptr_n[i]:indptr_n[i+1]`` are the pairs of atom i) with integer shift
    ``S_p[q]`` and Cartesian offset ``offset_pc[q]`` = S @ cell (Å), relative to the positions
    as given.  The compact form the kernels read: ``wrap_nc`` (N, d) Å and ``shift_sc`` (n_s, d)
    Å with ``sid_p``, so that D = (pos[j] − wrap_nc[j]) − (pos[i] − wrap_nc[i]) +
    shift_sc[sid_p].  ``images_n`` makes each aggregate contiguous (positions + images_n @
    cell); ``builds`` counts rebuilds.
    """

    def __init__(self, cutoff, skin, contact, contact_tolerance=CONTACT_TOLERANCE):
        if not (np.isfinite(cutoff) and cutoff > 0):
            raise ValueError(f"cutoff must be a positive distance in Å, got {plain(cutoff)}")
        if not (np.isfinite(skin) and skin >= 0):
            raise ValueError(f"skin must be a non-negative distance in Å, got {plain(skin)}")
        self.cutoff = float(cutoff)
        self.skin = float(skin)
        self.contact = float(contact)
        self.contact_tolerance = float(contact_tolerance)
        self.builds = 0
        self._state = None

    def needs_rebuild(self, positions, cell, pbc, tags):
        if self._state is None:
            return True
        pos0, cell0, pbc0, tags0 = self._state
        # byte comparisons: exact, and an order of magnitude cheaper than np.array_equal here
        if (positions.shape != pos0.shape or cell.tobytes() != cell0.tobytes()
                or pbc.tobytes() != pbc0.tobytes() or tags.tobytes() != tags0.tobytes()):
            return True
        return _moved_beyond(positions, pos0, 0.25 * self.skin**2)

    def update(self, positions, cell, pbc, tags):
        """Rebuild if needed; returns True when the list was rebuilt.

        ``positions`` (N, d), ``cell`` (d, d) rows, ``pbc`` (d,), ``tags`` (N,) aggregate ids.
        """
        positions = np.ascontiguousarray(positions, dtype=float)
        cell = np.asarray(cell, dtype=float)
        pbc = np.asarray(pbc, dtype=bool)
        tags = np.ascontiguousarray(tags, dtype=np.int64)
        if not self.needs_rebuild(positions, cell, pbc, tags):
            return False
        self._rebuild(positions, cell, pbc, tags)
        self._state = (positions.copy(), cell.copy(), pbc.copy(), tags.copy())
        self.builds += 1
        return True

    def _rebuild(self, positions, cell, pbc, tags):
        n, d = positions.shape
        rl = self.cutoff + self.skin
        lattice, perp = lattice_geometry(cell, pbc)
        frac = positions @ _inverse_lattice(cell, pbc)
        wrap, nbins, reach, smax = _grid(frac, lattice, perp, pbc, rl)
        body = aggregate_images(positions, cell, pbc, tags, self.contact, self.contact_tolerance)
        # body image relative to the wrapped position: u = w + (wrap + body) @ cell
        gw = wrap + body
        density = n / np.prod(perp)
        vol = np.pi * rl**2 if d == 2 else 4.0 / 3.0 * np.pi * rl**3
        capacity = int(1.3 * 0.5 * n * density * vol) + 16 * n + 64
        while True:
            i_p, j_p, sid_p, count = _build(frac, lattice, pbc, nbins, reach, smax, tags, gw,
                                            rl * rl, capacity)
            if count <= capacity:
                break
            capacity = count
        self.indptr_n, self.i_p, self.j_p, self.sid_p = _sort_by_first(
            n, i_p[:count], j_p[:count], sid_p[:count])
        self.shift_s = _shift_table(tuple(int(m) for m in smax)).copy()  # S_w of each shift id
        self.shift_sc = self.shift_s @ cell
        self.wrap_n = wrap
        self.wrap_nc = wrap @ cell
        self.images_n = body

    @property
    def npairs(self):
        return self.i_p.shape[0]

    @property
    def S_p(self):
        """Integer shifts (P, d) relative to the positions as given (ASE's S)."""
        return self.shift_s[self.sid_p] - self.wrap_n[self.j_p] + self.wrap_n[self.i_p]

    @property
    def offset_pc(self):
        """S @ cell per pair, Å."""
        return (self.shift_sc[self.sid_p] - self.wrap_nc[self.j_p] + self.wrap_nc[self.i_p])
