"""Random sequential adsorption of rigid aggregates into a periodic cell (2D or 3D).

Each aggregate in turn gets a uniformly random centre in the cell and a uniformly random
orientation; the try is rejected when any of its particles comes closer than a minimum surface
gap to a particle of an aggregate already placed, or to a periodic image of itself (images
included, any cell shape).  After ``max_attempts`` rejections of one aggregate placement stops
with :class:`PlacementError`, which says how far it got.

The overlap test is a numba kernel over a cell list in fractional coordinates (bins at least one
interaction reach wide in perpendicular distance), so one try costs about a microsecond.
"""
import numpy as np

from .._jit import jit
from ..errors import plain
from ..neighbours import lattice_geometry


class PlacementError(RuntimeError):
    """Random sequential adsorption found no free place for an aggregate."""


def random_rotation(dim, rng):
    """Uniformly random proper rotation matrix (dim × dim) from ``rng``."""
    if dim == 2:
        a = rng.uniform(0, 2 * np.pi)
        return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def particle_measure(radius, dim):
    """Area (2D, Å²) or volume (3D, Å³) of one particle of radius ``radius`` (Å)."""
    return np.pi * radius**2 if dim == 2 else 4.0 / 3.0 * np.pi * radius**3


def cell_for_fraction(nparticles, radius, fraction, dim):
    """Side of the square (2D) or cube (3D) cell, Å, in which ``nparticles`` of radius
    ``radius`` (Å) cover the area (volume) fraction ``fraction``."""
    if not (0 < fraction < 1):
        raise ValueError("fraction must be an area/volume fraction in (0, 1), got "
                         f"{plain(fraction)}")
    return (nparticles * particle_measure(radius, dim) / fraction) ** (1.0 / dim)


@jit
def bin_of(f, nbin):
    """Flat index of the cell-list bin of the fractional position ``f`` (d,) in a grid of
    ``nbin`` (d,) bins (clipped into the grid)."""
    b = 0
    for k in range(f.shape[0]):
        i = int(np.floor(f[k] * nbin[k]))
        i = min(max(i, 0), nbin[k] - 1)
        b = b * nbin[k] + i
    return b


@jit
def bin_block(f, nbin, nb, lo, hi):
    """The block of bins around the fractional position ``f`` (its bin ± 1 per direction,
    every bin of a direction with fewer than 3): fills ``nb`` (its bin), ``lo``, ``hi``;
    returns the number of bins in the block (each visited once by :func:`block_bin`)."""
    total = 1
    for c in range(f.shape[0]):
        nb[c] = min(max(int(np.floor(f[c] * nbin[c])), 0), nbin[c] - 1)
        if nbin[c] < 3:
            lo[c], hi[c] = 0, nbin[c] - 1
        else:
            lo[c], hi[c] = nb[c] - 1, nb[c] + 1
        total *= hi[c] - lo[c] + 1
    return total


@jit
def block_bin(m, nbin, lo, hi):
    """Flat index of the ``m``-th bin of the block from :func:`bin_block`."""
    b = 0
    for c in range(nbin.shape[0]):
        span = hi[c] - lo[c] + 1
        b = b * nbin[c] + (lo[c] + m % span) % nbin[c]
        m //= span
    return b


@jit
def _image_clash(df, lattice, reach2):
    """Whether some image of the fractional displacement ``df`` (wrapped to [−½, ½)) is
    shorter than the reach."""
    d = df.shape[0]
    nimg = 3**d
    for m in range(nimg):
        code = m
        r2 = 0.0
        for c in range(d):
            x = 0.0
            mm = code
            for k in range(d):
                s = mm % 3 - 1
                mm //= 3
                x += (df[k] + s) * lattice[k, c]
            r2 += x * x
        if r2 < reach2:
            return True
    return False


@jit
def fits(unwrapped, frac_new, frac_all, head, nxt, nbin, lattice, reach2, own=True,
          owner=None, skip=-1):
    """Whether an aggregate at fractional positions ``frac_new`` (k, d; wrapped into [0, 1))
    clears every placed particle (cell list ``head``/``nxt`` over ``frac_all``) — apart from
    those with ``owner[j] == skip`` (the aggregate itself, when it is in the list) — and, with
    ``own``, its own periodic images (from its unwrapped fractional positions ``unwrapped``;
    the caller may skip them when the aggregate is smaller than the cell)."""
    k, d = frac_new.shape
    df = np.empty(d)
    base = np.empty(d)
    shift = np.empty(d)
    nimg = 3**d
    # own images: pairs p, q (p == q included) at every non-zero lattice shift near −df
    for p in range(k if own else 0):
        for q in range(k):
            for c in range(d):
                df[c] = unwrapped[q, c] - unwrapped[p, c]
                base[c] = -np.floor(df[c] + 0.5)
            for m in range(nimg):
                mm = m
                zero = True
                for c in range(d):
                    shift[c] = base[c] + mm % 3 - 1
                    mm //= 3
                    if shift[c] != 0:
                        zero = False
                if zero:
                    continue
                r2 = 0.0
                for c in range(d):
                    x = 0.0
                    for kk in range(d):
                        x += (df[kk] + shift[kk]) * lattice[kk, c]
                    r2 += x * x
                if r2 < reach2:
                    return False
    # placed particles in neighbouring bins
    nb = np.empty(d, dtype=np.int64)
    lo = np.empty(d, dtype=np.int64)
    hi = np.empty(d, dtype=np.int64)
    for p in range(k):
        total = bin_block(frac_new[p], nbin, nb, lo, hi)
        for m in range(total):
            j = head[block_bin(m, nbin, lo, hi)]
            while j >= 0:
                if owner is not None and owner[j] == skip:
                    j = nxt[j]
                    continue
                for c in range(d):
                    x = frac_all[j, c] - frac_new[p, c]
                    df[c] = x - np.floor(x + 0.5)
                if _image_clash(df, lattice, reach2):
                    return False
                j = nxt[j]
    return True


def needs_own_images(body, perp, reach):
    """Whether an aggregate of body-frame positions ``body`` (k, d; Å) can meet its own
    periodic image in a cell of perpendicular widths ``perp`` (Å): only when its diameter
    plus ``reach`` exceeds the narrowest width (an image is at least that far, minus the
    diameter, from any particle)."""
    body = np.asarray(body, dtype=float)
    extent = float(np.sqrt(((body - body.mean(axis=0)) ** 2).sum(axis=1)).max(initial=0.0))
    return 2.0 * extent + reach >= float(np.min(perp))


def place(shapes, cell, min_gap, rng, max_attempts=10000, radius=None, regrow=None,
          reshape_every=200):
    """Place rigid aggregates by random sequential adsorption in a fully periodic cell.

    Parameters
    ----------
    shapes : list of (k, d) arrays
        Body-frame particle positions of each aggregate, Å, in placement order.
    cell : (d, d) array
        Periodic cell, rows are lattice vectors, Å.
    min_gap : float
        Smallest surface gap between particles of different aggregates (and between an
        aggregate and its own images), Å.
    rng : numpy.random.Generator
    max_attempts : int
        Tries per aggregate before :class:`PlacementError`.
    radius : float
        Particle radius R, Å (contact distance 2R).
    regrow : callable, optional
        ``regrow(k) -> (k, d)`` a fresh shape of k particles; then an aggregate that found no
        place in ``reshape_every`` tries is regrown (the paper generates a new aggregate per
        try; a new shape every 200 tries keeps most of that at a fraction of the cost and
        lets dense mixtures place what one unlucky shape cannot).

    Returns ``(positions (N, d), index (N,))``: positions (not wrapped into the cell, every
    aggregate in one piece) and the placement index of each particle's aggregate.
    Raises :class:`PlacementError` after ``max_attempts`` tries of one aggregate.
    """
    lattice = np.asarray(cell, dtype=float)
    d = lattice.shape[0]
    if not (np.isfinite(min_gap) and min_gap >= 0):
        raise ValueError(f"min_gap must be a non-negative length in Å, got {plain(min_gap)}")
    if int(max_attempts) < 1:
        raise ValueError(f"max_attempts must be >= 1, got {plain(max_attempts)}")
    reach = 2 * radius + min_gap
    _, perp = lattice_geometry(lattice, np.ones(d, bool))
    nbin = np.maximum(1, np.floor(perp / reach)).astype(np.int64)
    if np.prod(nbin.astype(float)) > 5e7:
        raise ValueError(f"cell of {perp.tolist()} Å needs {np.prod(nbin):.3g} bins; too large")
    inv = np.linalg.inv(lattice)
    ntotal = sum(len(s) for s in shapes)
    frac_all = np.empty((ntotal, d))
    head = np.full(int(np.prod(nbin)), -1, dtype=np.int64)
    nxt = np.full(ntotal, -1, dtype=np.int64)
    positions = np.empty((ntotal, d))
    index = np.empty(ntotal, dtype=np.int64)
    filled = 0
    reach2 = reach * reach
    for a, body in enumerate(shapes):
        body = np.asarray(body, dtype=float)
        for attempt in range(int(max_attempts)):
            if regrow is not None and attempt and attempt % reshape_every == 0:
                body = np.asarray(regrow(len(body)), dtype=float)
            if attempt == 0 or (regrow is not None and attempt % reshape_every == 0):
                own = needs_own_images(body, perp, reach)
            pos = body @ random_rotation(d, rng).T + rng.uniform(0, 1, d) @ lattice
            unwrapped = pos @ inv
            frac = unwrapped - np.floor(unwrapped)
            if fits(unwrapped, frac, frac_all, head, nxt, nbin, lattice, reach2, own):
                break
        else:
            done = sum(len(s) for s in shapes[:a])
            measure = done * particle_measure(radius, d) / abs(np.linalg.det(lattice))
            raise PlacementError(
                f"random sequential adsorption placed {a} of {len(shapes)} aggregates ({done} of "
                f"{ntotal} particles, fraction {measure:.3f}); aggregate {a} ({len(body)} "
                f"particles) found no free place in {max_attempts} attempts with min_gap "
                f"{min_gap:g} Å. Lower the fraction or min_gap, try another seed, or raise "
                "max_attempts")
        for p in range(len(body)):
            i = filled + p
            frac_all[i] = frac[p]
            b = bin_of(frac[p], nbin)
            nxt[i] = head[b]
            head[b] = i
        positions[filled:filled + len(body)] = pos
        index[filled:filled + len(body)] = a
        filled += len(body)
    return positions, index


def spatial_order(positions, index, cell):
    """Renumber aggregates (and their atoms) along a Morton curve of their centres, so that
    aggregates close in space are close in atom order — memory locality for the pair loops and
    the Hessian.  Returns ``(positions, tags)`` with tags 0, 1, ... in that order and atoms
    grouped by tag."""
    cell = np.asarray(cell, dtype=float)
    dim = cell.shape[0]
    n = index.max() + 1
    counts = np.bincount(index, minlength=n)
    centres = np.zeros((n, dim))
    np.add.at(centres, index, positions)
    centres /= counts[:, None]
    frac = centres @ np.linalg.inv(cell)
    cells = np.floor((frac - np.floor(frac)) * 1024).astype(np.int64)
    code = np.zeros(n, dtype=np.int64)
    for bit in range(10):
        for k in range(dim):
            code |= ((cells[:, k] >> bit) & 1) << (bit * dim + k)
    rank = np.empty(n, dtype=np.int64)
    rank[np.argsort(code, kind="stable")] = np.arange(n)
    tags = rank[index]
    order = np.argsort(tags, kind="stable")
    return positions[order], tags[order]
