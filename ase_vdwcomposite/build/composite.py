"""One call from a mixture of aggregate sizes to an ``ase.Atoms`` of rigid aggregates.

Aggregates are grown by diffusion-limited aggregation (``dla.py``) and placed by random
sequential adsorption (``rsa.py``) in a periodic square (2D) or cubic (3D) cell, or a given cell.
"""
import numbers

import numpy as np
from ase import Atoms

from .. import __version__, units
from ..errors import plain
from .compress import compress
from .rsa import PlacementError, cell_for_fraction, particle_measure, place, spatial_order

ORDERS = ("largest-first", "given", "shuffled")
PLACEMENTS = ("auto", "rsa", "compress")


def _dla(n, radius, dim, rng):
    from .dla import dla_aggregate
    return dla_aggregate(n, radius, dim, rng)


def composite(mixture, radius=units.PAPER_RADIUS, fraction=None, cell=None, dim=2, seed=None,
              *, min_gap=None, max_attempts=10000, restarts=5, order="largest-first", lz=None,
              rigid=True, aggregate=None, placement="auto", progress=None):
    """Rigid aggregates grown by DLA and placed by random sequential adsorption, as ``ase.Atoms``.

    Parameters
    ----------
    mixture : list of (int, int), or str
        (count, particles per aggregate) pairs; the paper's System 1 is ``[(25, 15), (25, 5)]``,
        or as the command line writes it, ``"25x15,25x5"`` (:func:`parse_mixture`).
    radius : float
        Particle radius R, Å (default 500 Å = 50 nm).
    fraction : float, optional
        Area (2D) or volume (3D) fraction of the particles; sets a square (cubic) cell.
    cell : array, optional
        The periodic cell instead of ``fraction``, Å: d lengths, or a (d, d) or (3, 3) matrix of
        row vectors (2D: the in-plane 2 × 2 block is used).
    dim : {2, 3}
    seed : int, optional
        Seed of ``numpy.random.default_rng``; ``None`` draws one, which is stored in
        ``atoms.info['seed']`` so the structure can be rebuilt.
    min_gap : float, optional
        Smallest surface gap between particles of different aggregates at placement, Å
        (default 0.01 R = 5 Å for the paper's particles).
    max_attempts : int
        Placement tries per aggregate before :class:`~ase_vdwcomposite.build.PlacementError`
        (the aggregate is regrown every 200 tries).
    restarts : int
        Placements from scratch after a failed one before the error (default 5).
    order : {"largest-first", "given", "shuffled"}
        Placement order of the aggregates.  Largest first (default) places dense mixtures that
        other orders cannot; ``"given"`` follows ``mixture``.
    lz : float, optional
        Length of the third cell vector of a 2D scene, Å (default 2R: a monolayer of particles);
        stress uses V = area × lz.
    rigid : bool
        Attach the :class:`~ase_vdwcomposite.RigidAggregates` constraint (default True).
    aggregate : callable, optional
        ``aggregate(n, radius, dim, rng) -> (n, dim)`` body-frame shapes instead of DLA.
    placement : {"auto", "rsa", "compress"}
        ``"rsa"``: random sequential adsorption only (the paper's; it jams near 7 % volume
        fraction for 50-particle DLA aggregates in 3D, near 40 % area fraction for System 1's
        mixture in 2D).  ``"compress"``: RSA at a quarter of the fraction in a larger cell, then the
        cell is compressed to the requested one (:func:`~.compress.compress`: rigid shapes
        kept, no pair closer than ``min_gap``; it jams at 14–15 % for 200 × 50 in 3D and
        refuses beyond where the packing jams).  ``"auto"`` (default): RSA, and compression
        when RSA fails — so every structure RSA can place is RSA's, unchanged, at the price
        of the failed attempts (~20 s for 200 × 50 at 10 % in 3D; pass ``"compress"`` to skip
        them).
    progress : callable, optional
        ``progress(step, fraction)`` after every accepted shrink of a compression (a long one
        — minutes for 10⁴ particles near where they jam — shows how far it got).

    Returns
    -------
    ase.Atoms
        One carbon atom per particle, tags = aggregate ids (numbered along a Morton curve of the
        aggregate centres, atoms grouped by aggregate), positions wrapped into the cell, 2D
        scenes with z = 0 and pbc (True, True, False).  ``atoms.info`` holds ``radius`` (Å),
        ``dimension``, ``fraction`` (as built), ``units``, ``seed`` and ``builder`` (the
        parameters of this call).
    """
    dim = _check_dim(dim)
    radius = _positive("radius", radius)
    mixture = _pairs(mixture)
    sizes = _sizes(mixture)
    if order not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, got {order!r}")
    if placement not in PLACEMENTS:
        raise ValueError(f"placement must be one of {PLACEMENTS}, got {placement!r}")
    if seed is None:
        seed = int(np.random.SeedSequence().entropy % 2**63)
    rng = np.random.default_rng(seed)
    min_gap = 0.01 * radius if min_gap is None else float(min_gap)
    if order == "largest-first":
        sizes = sorted(sizes, reverse=True)
    elif order == "shuffled":
        sizes = [sizes[i] for i in rng.permutation(len(sizes))]
    atoms = build(sizes, radius, fraction, cell, dim, rng,
                  min_gap=min_gap, max_attempts=max_attempts, lz=lz, restarts=restarts,
                  aggregate=_dla if aggregate is None else aggregate, placement=placement,
                  progress=progress)
    atoms.info["seed"] = int(seed)
    atoms.info["builder"] = {
        "name": "ase_vdwcomposite.build.composite", "version": __version__,
        "mixture": [[int(c), int(k)] for c, k in mixture], "order": order,
        "fraction": None if fraction is None else float(fraction),
        "min_gap": min_gap, "max_attempts": int(max_attempts),
        "restarts": int(restarts),
        "aggregate": "dla" if aggregate is None else getattr(aggregate, "__name__", "custom"),
        "placement": atoms.info.pop("placement"),
    }
    if rigid:
        from ..rigid.constraint import RigidAggregates
        RigidAggregates.attach(atoms)
    return atoms


def build(sizes, radius, fraction, cell, dim, rng, *, min_gap=None, max_attempts=10000, lz=None,
          aggregate, wrap=True, restarts=0, placement="rsa", progress=None):
    """Aggregates of ``sizes`` (placement order) shaped by ``aggregate`` and placed by RSA (and
    compression, see :func:`composite`'s ``placement``); ``ase.Atoms`` without constraint (see
    :func:`composite` for the parameters).  With ``wrap=False`` every aggregate stays in one
    piece (centre in the cell, particles may lie outside it).  ``atoms.info['placement']`` says
    how it was placed (``"rsa"`` or ``"compress"``)."""
    min_gap = 0.01 * radius if min_gap is None else float(min_gap)
    if lz is None:
        lz = 2 * radius
    lz = _positive("lz", lz)
    lattice = _cell(cell, fraction, sum(sizes), radius, dim)
    failed = None
    if placement != "compress":
        try:
            pos, index = _adsorb(sizes, radius, dim, rng, lattice, min_gap, max_attempts,
                                 restarts, aggregate)
            used = "rsa"
        except PlacementError as err:
            if placement == "rsa":
                raise
            failed = err
    if placement == "compress" or failed is not None:
        target = sum(sizes) * particle_measure(radius, dim) / abs(np.linalg.det(lattice))
        for dilution in (4.0, 16.0, 64.0):  # RSA at a quarter of the fraction, or less
            start = lattice * dilution ** (1.0 / dim)
            try:
                pos, index = _adsorb(sizes, radius, dim, rng, start, min_gap, max_attempts, 0,
                                     aggregate)
                break
            except PlacementError:
                if dilution == 64.0:
                    raise
        try:
            pos, lattice = compress(pos, index, start, target, radius, min_gap,
                                    progress=progress)
        except PlacementError as err:
            before = "" if failed is None else f"{failed}; then "
            raise PlacementError(f"{before}{err}") from None
        used = "compress"
    if wrap:
        frac = pos @ np.linalg.inv(lattice)
        pos = (frac - np.floor(frac)) @ lattice
    pos, tags = spatial_order(pos, index, lattice)
    if dim == 2:
        pos = np.column_stack([pos, np.zeros(len(pos))])
        full = np.zeros((3, 3))
        full[:2, :2] = lattice
        full[2, 2] = lz
        pbc = (True, True, False)
    else:
        full, pbc = lattice, (True, True, True)
    atoms = Atoms(f"C{len(pos)}", positions=pos, cell=full, pbc=pbc, tags=tags)
    covered = len(pos) * particle_measure(radius, dim) / abs(np.linalg.det(lattice))
    atoms.info.update(radius=float(radius), dimension=int(dim), fraction=float(covered),
                      units="Å, eV", placement=used)
    return atoms


def _adsorb(sizes, radius, dim, rng, lattice, min_gap, max_attempts, restarts, aggregate):
    """RSA of fresh aggregates of ``sizes`` in ``lattice``, from scratch up to ``restarts``
    more times; ``(positions, index)`` as :func:`~.rsa.place`."""
    for trial in range(int(restarts) + 1):
        shapes = [np.asarray(aggregate(k, radius, dim, rng), dtype=float) for k in sizes]
        for k, s in zip(sizes, shapes):
            if s.shape != (k, dim):
                raise ValueError(f"aggregate shape for {k} particles has shape {s.shape}, "
                                 f"expected {(k, dim)}")
        try:
            return place(shapes, lattice, min_gap, rng, max_attempts, radius=radius,
                         regrow=lambda k: aggregate(k, radius, dim, rng))
        except PlacementError as err:
            if trial == int(restarts):
                raise PlacementError(f"{err} (after {restarts} restarts from scratch)") \
                    from None


def _check_dim(dim):
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {plain(dim)}")
    return int(dim)


def _positive(name, value):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number (Å), got {plain(value)}") from None
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive length in Å, got {plain(value)}")
    return v


#: The forms of a mixture, for error messages.
MIXTURE_FORMS = ("a list of (count, particles per aggregate) pairs, e.g. [(25, 15), (25, 5)], "
                 "or a string COUNTxSIZE,..., e.g. '25x15,25x5'")


def parse_mixture(text):
    """``"25x15,25x5"`` → [(25, 15), (25, 5)]: comma-separated COUNTxSIZE entries (count ×
    particles per aggregate; ``×`` and ``X`` also separate).  ValueError naming the entry."""
    out = []
    for part in str(text).split(","):
        try:
            count, size = part.strip().lower().replace("×", "x").split("x")
            out.append((int(count), int(size)))
        except ValueError:
            raise ValueError(f"mixture entry {part.strip()!r} of {text!r}: expected COUNTxSIZE "
                             "(count x particles per aggregate), e.g. '25x15,25x5'") from None
    return out


def _pairs(mixture):
    """The (count, particles per aggregate) pairs of ``mixture`` (pairs or a string)."""
    if isinstance(mixture, str):
        return parse_mixture(mixture)
    try:
        pairs = [tuple(m) for m in mixture]
    except TypeError:
        raise ValueError(f"mixture must be {MIXTURE_FORMS}; got {plain(mixture)}") from None
    for i, m in enumerate(pairs):
        if len(m) != 2 or not all(isinstance(x, numbers.Integral) for x in m):
            raise ValueError(f"mixture entry {i} is {plain(m)}; expected (count, particles "
                             f"per aggregate), two integers (mixture: {MIXTURE_FORMS})")
    return [(int(c), int(k)) for c, k in pairs]


def _sizes(pairs):
    sizes = []
    for i, (count, k) in enumerate(pairs):
        if count < 0 or k < 1:
            raise ValueError(f"mixture entry {i} is {(count, k)}: count must be >= 0 and "
                             "particles per aggregate >= 1")
        sizes += [k] * count
    if not sizes:
        raise ValueError(f"mixture {pairs} has no aggregates")
    return sizes


def _cell(cell, fraction, nparticles, radius, dim):
    """The periodic (d, d) lattice from ``cell`` or ``fraction``."""
    if (cell is None) == (fraction is None):
        raise ValueError("give exactly one of fraction (area/volume fraction) and cell (Å)")
    if cell is None:
        return np.eye(dim) * cell_for_fraction(nparticles, radius, float(fraction), dim)
    c = np.asarray(cell, dtype=float)
    if c.shape == (dim,):
        c = np.diag(c)
    elif c.shape == (3, 3) and dim == 2:
        if c[:2, 2].any() or c[2, :2].any():
            raise ValueError("a 2D cell must have in-plane a1, a2 and a3 along z; got "
                             f"{c.tolist()}")
        c = c[:2, :2]
    if c.shape != (dim, dim):
        raise ValueError(f"cell must be {dim} lengths or a ({dim}, {dim}) matrix, Å; "
                         f"got shape {np.shape(cell)}")
    if not np.isfinite(c).all() or abs(np.linalg.det(c)) <= 0:
        raise ValueError(f"cell {c.tolist()} is degenerate or not finite")
    return c
