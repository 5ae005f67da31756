"""Simple random configurations of rigid aggregates for tests, examples and benchmarks.

Aggregates here are random-walk clusters of touching spheres, placed at random in an
orthorhombic periodic cell with rejection of overlaps.  The paper's diffusion-limited aggregates
and random sequential adsorption are a separate builder (``build/dla.py``, ``build/rsa.py``).
"""
import numpy as np
from ase import Atoms


def random_walk_aggregate(n, radius, dim, rng):
    """``n`` touching spheres (centre distance 2R), centred on their centre of mass; (n, dim) Å.

    Each new sphere touches a randomly chosen earlier one in a random direction and overlaps
    none (rejection).
    """
    pos = np.zeros((1, dim))
    while len(pos) < n:
        base = pos[rng.integers(len(pos))]
        v = rng.normal(size=dim)
        new = base + 2 * radius * v / np.linalg.norm(v)
        if np.all(np.linalg.norm(pos - new, axis=1) >= 2 * radius * (1 - 1e-12)):
            pos = np.vstack([pos, new])
    return pos - pos.mean(axis=0)


def random_rotation(dim, rng):
    """Uniformly random rotation matrix (dim × dim)."""
    if dim == 2:
        a = rng.uniform(0, 2 * np.pi)
        return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def random_composite(sizes, radius=500.0, area_fraction=None, lengths=None, dim=2,
                     min_gap=None, seed=0, max_attempts=2000, lz=1000.0):
    """Aggregates of the given ``sizes`` placed at random without overlap, as ``ase.Atoms``.

    Parameters
    ----------
    sizes : sequence of int
        Particles per aggregate, one entry per aggregate.
    radius : float
        Particle radius R, Å.
    area_fraction : float, optional
        Area (2D) or volume (3D) fraction of the particles; sets a cubic/square cell.
    lengths : sequence of float, optional
        Orthorhombic cell lengths, Å (instead of ``area_fraction``).
    dim : {2, 3}
    min_gap : float, optional
        Smallest surface gap between particles of different aggregates, Å (default 0.01 R).
    seed : int
        Seed of ``numpy.random.default_rng``.
    max_attempts : int
        Placement attempts per aggregate before a clear ``RuntimeError``.
    lz : float
        Length of the third cell vector of a 2D scene, Å (V = area × lz for stress).

    Tags are aggregate ids, numbered along a space-filling (Morton) curve of the aggregate
    centres, atoms grouped by aggregate; ``atoms.info`` holds ``radius`` and ``dimension``.
    2D scenes have z = 0 and pbc (True, True, False).
    """
    rng = np.random.default_rng(seed)
    sizes = [int(s) for s in sizes]
    bad = [k for k, s in enumerate(sizes) if s < 1]
    if bad:
        raise ValueError(f"aggregate {bad[0]} has size {sizes[bad[0]]}; sizes must be >= 1")
    if min_gap is None:
        min_gap = 0.01 * radius
    if lengths is None:
        if area_fraction is None:
            raise ValueError("give area_fraction or lengths")
        unit = np.pi * radius**2 if dim == 2 else 4 / 3 * np.pi * radius**3
        lengths = [(sum(sizes) * unit / area_fraction) ** (1 / dim)] * dim
    lengths = np.asarray(lengths, dtype=float)
    reach = 2 * radius + min_gap
    nbin = np.maximum(1, np.floor(lengths / reach)).astype(int)
    grid = {}
    placed_pos, placed_tag = [], []
    for tag, size in enumerate(sizes):
        body = random_walk_aggregate(size, radius, dim, rng)
        for attempt in range(max_attempts):
            pos = body @ random_rotation(dim, rng).T + rng.uniform(0, 1, dim) * lengths
            if not (_clashes(pos, grid, placed_pos, lengths, nbin, reach)
                    or _meets_own_image(pos, lengths, reach)):
                break
        else:
            raise RuntimeError(
                f"random_composite placed {tag} of {len(sizes)} aggregates; aggregate {tag} "
                f"({size} particles) found no free place in {max_attempts} attempts. "
                "Lower the area fraction or min_gap, or raise max_attempts.")
        for p in pos:
            key = tuple(np.floor(np.mod(p, lengths) / lengths * nbin).astype(int) % nbin)
            grid.setdefault(key, []).append(len(placed_pos))
            placed_pos.append(p)
            placed_tag.append(tag)
    positions, tags = _spatial_order(np.array(placed_pos), np.array(placed_tag), lengths)
    if dim == 2:
        positions = np.column_stack([positions, np.zeros(len(positions))])
        cell = np.diag([lengths[0], lengths[1], lz])
        pbc = (True, True, False)
    else:
        cell = np.diag(lengths)
        pbc = True
    atoms = Atoms(f"C{len(positions)}", positions=positions, cell=cell, pbc=pbc)
    atoms.set_tags(tags)
    atoms.info.update(radius=float(radius), dimension=int(dim))
    return atoms


def _spatial_order(positions, tags, lengths):
    """Renumber aggregates (and their atoms) along a Morton curve of their centres, so that
    aggregates close in space are close in atom order — memory locality for pair loops and
    the Hessian.  Tags become 0, 1, ... in that order."""
    n = tags.max() + 1
    centres = np.array([positions[tags == t].mean(axis=0) for t in range(n)])
    cells = np.floor(np.mod(centres, lengths) / lengths * 1024).astype(np.int64)
    code = np.zeros(n, dtype=np.int64)
    for bit in range(10):
        for k in range(len(lengths)):
            code |= ((cells[:, k] >> bit) & 1) << (bit * len(lengths) + k)
    rank = np.empty(n, dtype=np.int64)
    rank[np.argsort(code, kind="stable")] = np.arange(n)
    new_tags = rank[tags]
    order = np.argsort(new_tags, kind="stable")
    return positions[order], new_tags[order]


def _clashes(pos, grid, placed, lengths, nbin, reach):
    dim = len(lengths)
    offsets = np.array(np.meshgrid(*[[-1, 0, 1]] * dim, indexing="ij")).reshape(dim, -1).T
    for p in pos:
        key = np.floor(np.mod(p, lengths) / lengths * nbin).astype(int)
        for o in offsets:
            for k in grid.get(tuple((key + o) % nbin), ()):
                d = placed[k] - p
                d -= lengths * np.round(d / lengths)
                if d @ d < reach * reach:
                    return True
    return False


def _meets_own_image(pos, lengths, reach):
    """Whether an aggregate comes within ``reach`` of one of its own periodic images."""
    d = pos[None, :, :] - pos[:, None, :]
    dim = len(lengths)
    for shift in np.array(np.meshgrid(*[[-1, 0, 1]] * dim, indexing="ij")).reshape(dim, -1).T:
        if not shift.any():
            continue
        x = d + shift * lengths
        if np.einsum("abk,abk->ab", x, x).min() < reach * reach:
            return True
    return False
