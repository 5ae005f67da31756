"""Simple random configurations of rigid aggregates for tests, examples and benchmarks.

Aggregates here are random-walk clusters of touching spheres, placed at random in an
periodic cell by random sequential adsorption (``rsa.py``).  The paper's structures, with
diffusion-limited aggregates, come from :func:`~ase_vdwcomposite.build.composite`.
"""
import numpy as np

from .composite import build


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
        Placement attempts per aggregate before a :class:`~.rsa.PlacementError` (a RuntimeError).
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
    return build(sizes, radius, area_fraction, lengths, dim, rng, min_gap=min_gap,
                 max_attempts=max_attempts, lz=lz, aggregate=random_walk_aggregate,
                 wrap=False)
