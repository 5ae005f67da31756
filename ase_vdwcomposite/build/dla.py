"""Off-lattice particle–cluster diffusion-limited aggregation (Witten & Sander 1981), 2D and 3D.

Spheres of radius R arrive one at a time by Brownian motion from infinity and stick where they
first touch the cluster, at centre distance exactly 2R from the particle they hit.  The
dimension is data: one code path, split only where the math differs (how a walker outside
the launch sphere returns to it, :func:`_return_cosine`).

The walk is exact for Brownian motion except in a thin shell next to the cluster:

* **Launch.**  Seen from infinity, the first point where a Brownian walker meets a sphere
  centred on the seed is uniform on it, so walkers start uniformly on the *launch sphere*
  (circle in 2D) of radius ``a = r_max + 2R + LAUNCH_MARGIN·R`` (``r_max``: farthest particle
  centre from the seed), which encloses every point where a walker can touch the cluster.
* **Far from the cluster** (free distance ℓ = nearest centre distance − 2R > ``STEP·R``), the
  walker jumps to a uniform point of the sphere of radius ℓ about itself: the first-exit
  point of Brownian motion from a ball that holds no part of the cluster.  Any lower bound of ℓ
  keeps this exact; a distance map on a cell grid gives one cheaply (below).
* **Near the cluster** (ℓ ≤ ``STEP·R``), the walker takes a straight step of length ``STEP·R``
  in a uniformly random direction; the first contact along the segment is found analytically
  (ray against the spheres of radius 2R about the nearby particles) and the walker is placed
  there, at centre distance 2R from the particle hit and no nearer to any other.  This shell
  (``STEP`` = 0.1: a tenth of a radius) is the only approximation of Brownian motion.
* **Outside the launch sphere** (r > a) there is no kill circle: the walker goes back to the
  launch sphere with the exact distribution of its first hitting point (harmonic measure seen
  from the walker).  In 2D Brownian motion is recurrent and that point has the exterior Poisson
  kernel of the circle, a wrapped Cauchy law in the polar angle with ρ = a/r.  In 3D the walker
  comes back with probability a/r, hitting at an angle θ whose law ∝ |x − y|⁻³ has an invertible
  CDF; otherwise it escapes to infinity and is replaced by a fresh walker, uniform on the sphere.

Nearest-particle distances come from a cell grid centred on the seed (cells of side
``CELL·R`` ≥ 2R + step, rebuilt at twice the size it needs whenever the launch sphere
approaches its edge) that keeps, per cell, a linked
list of its particles and a lower bound on the distance from any point of the cell to the nearest
particle centre (exact box–point distances, kept within ``MAP_REACH`` cells of each particle,
capped beyond).  The exact nearest distance is searched among the 3^d cells about the walker only
when the map says a particle may be closer than one cell.

All kernels are top-level numba functions and take a ``numpy.random.Generator`` (numba draws
from its bit generator: no hidden global random state).  Lengths are in Å.
"""
import numbers

import numpy as np

from .._jit import jit
from ..errors import plain

STEP = 0.1
"""Step length near the cluster and threshold of the first-passage jumps, in units of R.
(Measured: the fractal dimension does not change between 0.02 and 0.5, nor does the speed.)"""
CELL = 2.5
"""Cell side of the grid, in units of R (≥ 2 + STEP, so 3^d cells hold every possible hit)."""
LAUNCH_MARGIN = 2.0
"""Gap between the launch sphere and the farthest point of contact, in units of R."""
MAP_REACH = (8, 6)
"""Cells about each particle within which the distance map is exact, for d = 2 and d = 3;
beyond it the map holds the bound MAP_REACH·CELL·R."""


def dla_aggregate(n, radius, dim=2, rng=None):
    """Off-lattice particle–cluster DLA aggregate of ``n`` touching spheres; (n, dim) Å.

    Parameters
    ----------
    n : int
        Number of particles, ≥ 1.
    radius : float
        Particle radius R, Å (> 0, finite).
    dim : {2, 3}
        Dimension of space.
    rng : numpy.random.Generator or int or None
        Source of randomness; an int or None is passed to ``numpy.random.default_rng``.  The
        same seed gives the same aggregate.

    Returns
    -------
    positions : ndarray, shape (n, dim)
        Particle centres, Å, in order of attachment (row 0 is the seed), centred on the centre
        of mass (equal masses: the mean is 0).  Every particle but the seed touches an earlier
        one at centre distance 2R; no two are closer than 2R.

    See the module docstring for the algorithm.
    """
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got n={plain(n)}")
    if (isinstance(radius, (bool, np.bool_)) or not isinstance(radius, numbers.Real)
            or not (np.isfinite(radius) and radius > 0)):
        raise ValueError(f"radius must be a positive finite number (Å), got radius={plain(radius)}")
    if isinstance(dim, (bool, np.bool_)) or dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got dim={plain(dim)}")
    dim = int(dim)
    if not isinstance(rng, np.random.Generator):
        try:
            rng = np.random.default_rng(rng)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"rng must be a numpy.random.Generator, an int seed or None, "
                             f"got rng={rng!r}") from exc
    pos = _grow(int(n), float(radius), dim, MAP_REACH[dim - 2], STEP, CELL, LAUNCH_MARGIN, rng,
                np.zeros(5, dtype=np.int64))
    return pos - pos.mean(axis=0)


def fractal_dimension(positions, radius, method="gyration"):
    """Mass–radius fractal dimension D of an aggregate grown particle by particle.

    Parameters
    ----------
    positions : array_like, shape (n, d)
        Particle centres, Å, in order of attachment, seed first (as returned by
        :func:`dla_aggregate`; any translation).
    radius : float
        Particle radius R, Å.
    method : {"gyration", "seed"}
        ``"gyration"`` (default, the robust one): over the growth history, D is the slope of
        log k against log Rg(k), Rg(k) the radius of gyration of the first k particles (which
        *are* the DLA cluster of k particles: later arrivals do not move earlier ones), at 30
        log-spaced k from max(20, n/20) to n.  ``"seed"``: D is the slope of log N(<r) against
        log r, N(<r) the number of centres within r of the seed, at 30 log-spaced r from 2
        diameters (skipping the packing of the first shells) to 0.4 r_max (keeping away from
        the outer, still-growing zone; r_max: farthest centre from the seed).

    Returns
    -------
    float
        D.  :func:`fractal_fit` gives the curve and the fitted line.

    Notes
    -----
    Measured on clusters of :func:`dla_aggregate`: ``"gyration"`` gives 1.711 ± 0.078 (mean ±
    standard deviation between clusters; 100 clusters) for 2D clusters of 2000 particles and
    2.53 ± 0.12 (60 clusters) for 3D clusters of 3000, the accepted 1.71 and 2.50 of DLA; a
    single cluster is thus known only to about ±0.1.  The seed-centred count ``"seed"``
    scatters a little less but comes out low at these sizes (1.64 ± 0.06 in 2D, 2.33 ± 0.10 in
    3D, and still about 1.66 and 2.35 at 50 000 and 30 000 particles): the density about the
    growth centre approaches its asymptotic power law slowly.
    """
    return fractal_fit(positions, radius, method)["dimension"]


def fractal_fit(positions, radius, method="gyration"):
    """The fit behind :func:`fractal_dimension`, with its data.

    Returns a dict: ``dimension`` (D), ``prefactor`` (c in mass = c·(size/2R)^D), ``size``
    and ``mass`` (the whole curve: Rg(k) in Å and k for ``"gyration"``, sorted distances r from
    the seed in Å and N(<r) for ``"seed"``), ``fit_size`` and ``fit_mass`` (the points fitted)
    and ``method``.  Raises ``ValueError`` for fewer than 40 particles, an unknown method, or
(``"seed"``) an aggregate reaching less than 10 diameters from the seed.
    """
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 2 or pos.shape[0] < 40:
        raise ValueError(f"positions must have shape (n, d) with n >= 40 for a fractal "
                         f"dimension, got shape {pos.shape}")
    n = pos.shape[0]
    if method == "gyration":
        mass = np.arange(1, n + 1)
        centred = pos - pos[0]
        first = np.cumsum(centred, axis=0) / mass[:, None]
        second = np.cumsum(np.einsum("nc,nc->n", centred, centred)) / mass
        size = np.sqrt(np.maximum(second - np.einsum("nc,nc->n", first, first), 0.0))
        k = np.unique(np.geomspace(max(20, n // 20), n, 30).astype(int))
        fit_size, fit_mass = size[k - 1], k
    elif method == "seed":
        size = np.sort(np.linalg.norm(pos - pos[0], axis=1))
        mass = np.arange(1, n + 1)
        if 0.4 * size[-1] <= 8 * radius:
            raise ValueError(f"the aggregate reaches only {size[-1] / (2 * radius):.3g} "
                             f"diameters from the seed: too small for method='seed'")
        fit_size = np.geomspace(4 * radius, 0.4 * size[-1], 30)
        fit_mass = np.searchsorted(size, fit_size, side="right")
    else:
        raise ValueError(f"method must be 'gyration' or 'seed', got method={method!r}")
    slope, intercept = np.polyfit(np.log(fit_size / (2 * radius)), np.log(fit_mass), 1)
    return {"dimension": float(slope), "prefactor": float(np.exp(intercept)), "size": size,
            "mass": mass, "fit_size": fit_size, "fit_mass": fit_mass, "method": method}


# ----------------------------------------------------------------------------- numba kernels

@jit
def _random_direction(dim, rng, out):
    """Uniform unit vector in ``dim`` dimensions into ``out`` (normalised Gaussian)."""
    s = 0.0
    while s < 1e-20:
        s = 0.0
        for k in range(dim):
            out[k] = rng.standard_normal()
            s += out[k] * out[k]
    s = np.sqrt(s)
    for k in range(dim):
        out[k] /= s


@jit
def _return_cosine(r, a, dim, rng):
    """First hitting point of the sphere of radius ``a`` for a Brownian walker at distance
    ``r > a`` from its centre, as (cos θ, sin θ ≥ 0) of the angle θ to the walker's direction;
    (NaN, NaN) when a 3D walker escapes to infinity instead (probability 1 − a/r).

    2D: exterior Poisson kernel (r² − a²) / (2π |x − y|²), the wrapped Cauchy law with
    ρ = a/r, sampled by θ = 2 atan((r − a)/(r + a) · tan(π(u − ½))) (the sign of θ is left to
    the caller's random perpendicular).  3D: the walker hits with probability a/r, and then
    the density of cos θ is ∝ |x − y|⁻³; its CDF inverts to the distance
    |x − y| = (r − a)(r + a) / (r − a + 2au), and 1 ∓ cos θ follow without cancellation.
    """
    if dim == 2:
        th = 2.0 * np.arctan((r - a) / (r + a) * np.tan(np.pi * (rng.random() - 0.5)))
        return np.cos(th), np.abs(np.sin(th))
    if rng.random() * r >= a:
        return np.nan, np.nan
    u = rng.random()
    dist = (r - a) * (r + a) / (r - a + 2.0 * a * u)
    one_minus = (dist - (r - a)) * (dist + (r - a)) / (2.0 * a * r)
    one_plus = ((r + a) - dist) * ((r + a) + dist) / (2.0 * a * r)
    return 1.0 - one_minus, np.sqrt(max(one_minus * one_plus, 0.0))


@jit
def _cell_of(x, lo, h, m, dim, idx):
    """Cell indices of point x (clamped to the grid) into ``idx``; returns the flat index."""
    flat = 0
    stride = 1
    for k in range(dim):
        c = int(np.floor((x[k] - lo) / h))
        c = min(max(c, 0), m - 1)
        idx[k] = c
        flat += c * stride
        stride *= m
    return flat


@jit
def _neighbour_cell(idx, off, width, m, dim):
    """Flat index of the cell at offset number ``off`` of a (width)^d block centred on cell
    ``idx``, or −1 outside the grid (dimension-general decoding of the offset)."""
    half = width // 2
    flat = 0
    stride = 1
    for k in range(dim):
        c = idx[k] + off % width - half
        off //= width
        if c < 0 or c >= m:
            return -1
        flat += c * stride
        stride *= m
    return flat


@jit
def _add_particle(pos, j, dim, lo, h, m, reach, head, nxt, dmap, idx, iwork, gap2):
    """Insert particle j into its cell's list and lower the distance map in the cells within
    ``reach`` cells of it (odometer over the block; the squared box–point distance is a sum of
    per-axis terms, tabulated first).  Scratch: ``idx`` int (dim,), ``iwork`` int (3, dim),
    ``gap2`` float (dim, 2·reach + 1)."""
    first, last, c = iwork[0], iwork[1], iwork[2]
    p = pos[j]
    flat = _cell_of(p, lo, h, m, dim, idx)
    nxt[j] = head[flat]
    head[flat] = j
    for k in range(dim):
        first[k] = max(idx[k] - reach, 0)
        last[k] = min(idx[k] + reach, m - 1)
        c[k] = first[k]
        for q in range(first[k], last[k] + 1):
            cell_lo = lo + q * h
            g = max(cell_lo - p[k], p[k] - (cell_lo + h), 0.0)
            gap2[k, q - first[k]] = g * g
    while True:
        flat = 0
        stride = 1
        d2 = 0.0
        for k in range(dim):
            flat += c[k] * stride
            stride *= m
            d2 += gap2[k, c[k] - first[k]]
        d = np.sqrt(d2)
        dmap[flat] = min(dmap[flat], d)
        k = 0
        while k < dim:
            c[k] += 1
            if c[k] <= last[k]:
                break
            c[k] = first[k]
            k += 1
        if k == dim:
            return


@jit
def _new_grid(half_width, h, dim, count, pos, reach):
    """Grid covering [−half_width, half_width]^d with every particle < count inserted."""
    m = int(np.ceil(2.0 * half_width / h))
    lo = -0.5 * m * h
    ncell = m ** dim
    head = np.full(ncell, -1, dtype=np.int64)
    nxt = np.full(pos.shape[0], -1, dtype=np.int64)
    dmap = np.full(ncell, reach * h)
    idx = np.empty(dim, dtype=np.int64)
    iwork = np.empty((3, dim), dtype=np.int64)
    gap2 = np.empty((dim, 2 * reach + 1))
    for j in range(count):
        _add_particle(pos, j, dim, lo, h, m, reach, head, nxt, dmap, idx, iwork, gap2)
    return m, lo, head, nxt, dmap


@jit
def _nearest(x, pos, head, nxt, idx, m, dim, cap):
    """Distance from x to the nearest particle centre in the 3^d cells about cell ``idx``,
    or ``cap`` if none is nearer (every particle outside the block is ≥ one cell away)."""
    best2 = cap * cap
    for off in range(3 ** dim):
        c = _neighbour_cell(idx, off, 3, m, dim)
        if c < 0:
            continue
        j = head[c]
        while j >= 0:
            d2 = 0.0
            for k in range(dim):
                t = x[k] - pos[j, k]
                d2 += t * t
            best2 = min(best2, d2)
            j = nxt[j]
    return np.sqrt(best2)


@jit
def _first_hit(x, u, length, contact, pos, head, nxt, idx, m, dim):
    """First contact of the segment x + t·u, 0 ≤ t ≤ length (|u| = 1), with the spheres of
    radius ``contact`` about the particles of the 3^d cells about ``idx``: (t, particle) or
    (inf, −1).  Roots of t² + 2bt + c = 0 with b = u·(x − p), c = |x − p|² − contact²; the
    smaller root is formed as c / (−b + √(b² − c)) to avoid cancellation."""
    t_best = np.inf
    j_best = -1
    c2 = contact * contact
    for off in range(3 ** dim):
        cell = _neighbour_cell(idx, off, 3, m, dim)
        if cell < 0:
            continue
        j = head[cell]
        while j >= 0:
            b = 0.0
            w2 = 0.0
            for k in range(dim):
                w = x[k] - pos[j, k]
                b += u[k] * w
                w2 += w * w
            c = w2 - c2
            if b < 0.0:
                disc = b * b - c
                if disc >= 0.0:
                    t = c / (-b + np.sqrt(disc)) if c > 0.0 else 0.0
                    if t <= length and t < t_best:
                        t_best = t
                        j_best = j
            j = nxt[j]
    return t_best, j_best


@jit
def _grow(n, radius, dim, reach, step_r, cell_r, margin_r, rng, stats):
    """Positions (n, dim) of a DLA cluster grown from a seed at the origin (see module doc).

    Adds to ``stats`` (int64, 5): first-passage jumps, near steps, returns to the launch
    sphere, escapes to infinity, grid rebuilds."""
    pos = np.zeros((n, dim))
    contact = 2.0 * radius
    step = step_r * radius
    h = cell_r * radius
    margin = margin_r * radius
    r_max = 0.0
    a = contact + margin
    half_width = 2.0 * (a + reach * h)
    m, lo, head, nxt, dmap = _new_grid(half_width, h, dim, 1, pos, reach)
    x = np.empty(dim)
    u = np.empty(dim)
    v = np.empty(dim)
    idx = np.empty(dim, dtype=np.int64)
    iwork = np.empty((3, dim), dtype=np.int64)
    gap2 = np.empty((dim, 2 * reach + 1))
    for count in range(1, n):
        _random_direction(dim, rng, u)
        for k in range(dim):
            x[k] = a * u[k]
        while True:
            flat = _cell_of(x, lo, h, m, dim, idx)
            bound = dmap[flat]
            if bound < h:
                bound = max(bound, _nearest(x, pos, head, nxt, idx, m, dim, h))
            ell = bound - contact
            _random_direction(dim, rng, u)
            if ell > step:
                stats[0] += 1
                for k in range(dim):
                    x[k] += ell * u[k]
            else:
                stats[1] += 1
                t, j = _first_hit(x, u, step, contact, pos, head, nxt, idx, m, dim)
                if j >= 0:
                    # contact point, then put it at exactly 2R from the particle hit
                    s = 0.0
                    for k in range(dim):
                        v[k] = x[k] + t * u[k] - pos[j, k]
                        s += v[k] * v[k]
                    s = contact / np.sqrt(s)
                    for k in range(dim):
                        pos[count, k] = pos[j, k] + s * v[k]
                    break
                for k in range(dim):
                    x[k] += step * u[k]
            r2 = 0.0
            for k in range(dim):
                r2 += x[k] * x[k]
            r = np.sqrt(r2)
            if r > a:
                stats[2] += 1
                cos_t, sin_t = _return_cosine(r, a, dim, rng)
                if np.isnan(cos_t):  # escaped (3D): a fresh walker from infinity
                    stats[3] += 1
                    _random_direction(dim, rng, u)
                    for k in range(dim):
                        x[k] = a * u[k]
                    continue
                # random unit vector v perpendicular to x
                dot = 0.0
                while True:
                    _random_direction(dim, rng, v)
                    dot = 0.0
                    for k in range(dim):
                        dot += v[k] * x[k] / r
                    s = 0.0
                    for k in range(dim):
                        v[k] -= dot * x[k] / r
                        s += v[k] * v[k]
                    if s > 1e-12:
                        break
                s = np.sqrt(s)
                for k in range(dim):
                    x[k] = a * (cos_t * x[k] / r + sin_t * v[k] / s)
        r2 = 0.0
        for k in range(dim):
            r2 += pos[count, k] * pos[count, k]
        r_max = max(r_max, np.sqrt(r2))
        a = r_max + contact + margin
        if a + 2.0 * h > -lo:
            stats[4] += 1
            m, lo, head, nxt, dmap = _new_grid(2.0 * (a + reach * h), h, dim, count + 1, pos,
                                               reach)
        else:
            _add_particle(pos, count, dim, lo, h, m, reach, head, nxt, dmap, idx, iwork, gap2)
    return pos
