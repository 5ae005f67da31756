"""Diffusion-limited aggregation: contacts, no overlaps, connectivity, reproducibility, bad
input, the exact return to the launch sphere, the distance map, and the fractal dimension."""
import numpy as np
import pytest
from scipy import integrate, stats
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import pdist, squareform

from ase_vdwcomposite._jit import jit
from ase_vdwcomposite.build import dla
from ase_vdwcomposite.build.dla import dla_aggregate, fractal_dimension, fractal_fit

R = 500.0  # Å, the paper's particle radius
DIMS = [2, 3]


@pytest.fixture(scope="module", params=DIMS)
def cluster(request):
    dim = request.param
    return dim, dla_aggregate(600, R, dim=dim, rng=7)


def test_shape_and_centre(cluster):
    dim, pos = cluster
    assert pos.shape == (600, dim)
    assert np.all(np.isfinite(pos))
    assert np.abs(pos.mean(axis=0)).max() < 1e-9 * R


def test_every_particle_touches_an_earlier_one(cluster):
    _, pos = cluster
    dist = squareform(pdist(pos))
    for k in range(1, len(pos)):
        gap = np.min(np.abs(dist[k, :k] - 2 * R))
        assert gap <= 1e-9 * 2 * R, f"particle {k}: nearest earlier contact off by {gap} Å"


def test_no_overlaps(cluster):
    _, pos = cluster
    assert pdist(pos).min() >= 2 * R * (1 - 1e-12)


def test_contact_graph_connected(cluster):
    _, pos = cluster
    dist = squareform(pdist(pos))
    i, j = np.nonzero(np.abs(dist - 2 * R) <= 1e-9 * 2 * R)
    graph = coo_matrix((np.ones(len(i)), (i, j)), shape=(len(pos),) * 2)
    ncomp, _ = connected_components(graph, directed=False)
    assert ncomp == 1


@pytest.mark.parametrize("dim", DIMS)
def test_reproducible_with_a_seed(dim):
    a = dla_aggregate(200, R, dim, rng=3)
    b = dla_aggregate(200, R, dim, rng=np.random.default_rng(3))
    c = dla_aggregate(200, R, dim, rng=4)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > R


@pytest.mark.parametrize("dim", DIMS)
def test_lengths_scale_with_the_radius(dim):
    """No hidden length scale: R = 512 Å (a power of two, so floating point scales exactly)
    gives the R = 1 Å aggregate times 512."""
    np.testing.assert_allclose(dla_aggregate(300, 512.0, dim, rng=5),
                               512.0 * dla_aggregate(300, 1.0, dim, rng=5), rtol=0,
                               atol=1e-9 * 512)


@pytest.mark.parametrize("dim", DIMS)
def test_single_particle_at_origin(dim):
    pos = dla_aggregate(1, R, dim, rng=0)
    assert pos.shape == (1, dim)
    np.testing.assert_array_equal(pos, np.zeros((1, dim)))


@pytest.mark.parametrize("kwargs, name", [
    ({"n": 0}, "n="), ({"n": -3}, "n="), ({"n": 2.5}, "n="), ({"n": "10"}, "n="),
    ({"n": True}, "n="), ({"radius": 0.0}, "radius="), ({"radius": -1.0}, "radius="),
    ({"radius": np.nan}, "radius="), ({"radius": np.inf}, "radius="),
    ({"radius": "big"}, "radius="), ({"dim": 1}, "dim="), ({"dim": 4}, "dim="),
    ({"dim": "2"}, "dim="), ({"rng": "seed"}, "rng="),
])
def test_bad_input_names_the_parameter(kwargs, name):
    args = {"n": 10, "radius": R, "dim": 2, "rng": 0} | kwargs
    with pytest.raises(ValueError, match=name):
        dla_aggregate(**args)


# ------------------------------------------------------------ exactness of the pieces


@jit
def _return_samples(r, a, dim, rng, count):
    """``count`` draws of (cos θ, sin θ) from the return kernel (a loop in numba: a call from
    Python costs ~60 µs)."""
    out = np.empty((count, 2))
    for k in range(count):
        out[k, 0], out[k, 1] = dla._return_cosine(r, a, dim, rng)
    return out


def _ks_against_density(samples, density, peak, far):
    """p-value of a KS test of ``samples`` against ``density`` (normalised here) on the
    interval between ``peak`` and ``far``; the reference CDF is integrated numerically on a
    grid that refines geometrically towards the peak end."""
    grid = peak + (far - peak) * np.concatenate([[0.0], np.geomspace(1e-9, 1.0, 3000)])
    cdf = np.concatenate([[0.0], np.cumsum([integrate.quad(density, grid[k], grid[k + 1])[0]
                                            for k in range(len(grid) - 1)])])
    cdf /= cdf[-1]
    if far < peak:
        grid, cdf = grid[::-1], 1.0 - cdf[::-1]
    return stats.kstest(samples, lambda x: np.interp(x, grid, cdf)).pvalue


@pytest.mark.parametrize("r_over_a", [1.05, 1.6, 4.0])
def test_return_to_launch_circle_2d_follows_poisson_kernel(r_over_a):
    """2D: the angle θ of the first hitting point of the circle of radius a, seen from r > a,
    has the exterior Poisson kernel density (r² − a²) / (2π (r² + a² − 2ar cos θ))."""
    a, r = 1.0, r_over_a
    rng = np.random.default_rng(11)
    cs = _return_samples(r, a, 2, rng, 20000)
    th = np.arctan2(cs[:, 1], cs[:, 0])
    p = _ks_against_density(th, lambda t: (r * r - a * a) / (r * r + a * a - 2 * a * r
                                                              * np.cos(t)), 0.0, np.pi)
    assert p > 1e-3


@pytest.mark.parametrize("r_over_a", [1.05, 1.6, 4.0])
def test_return_to_launch_sphere_3d_hits_with_a_over_r_and_harmonic_measure(r_over_a):
    """3D: the walker comes back with probability a/r, and cos θ of the hitting point then
    has density ∝ |x − y|⁻³ = (r² + a² − 2ar cos θ)^(−3/2)."""
    a, r = 1.0, r_over_a
    rng = np.random.default_rng(12)
    ct = _return_samples(r, a, 3, rng, 40000)[:, 0]
    hit = ~np.isnan(ct)
    p_hit = a / r
    assert abs(hit.mean() - p_hit) < 4 * np.sqrt(p_hit * (1 - p_hit) / len(ct))
    p = _ks_against_density(ct[hit], lambda t: (r * r + a * a - 2 * a * r * t) ** -1.5,
                            1.0, -1.0)
    assert p > 1e-3


@pytest.mark.parametrize("dim", DIMS)
def test_distance_map_is_a_lower_bound(dim):
    """The per-cell bound used for first-passage jumps never exceeds the true distance to the
    nearest centre, and the 3^d-cell search is exact below one cell."""
    radius = 1.0
    pos = dla_aggregate(400, radius, dim, rng=2)
    pos -= pos[0]
    reach, h = dla.MAP_REACH[dim - 2], dla.CELL * radius
    half = np.abs(pos).max() + 3 * h
    m, lo, head, nxt, dmap = dla._new_grid(half, h, dim, len(pos), pos, reach)
    rng = np.random.default_rng(0)
    # points everywhere, and points close to the particles
    pts = np.concatenate([rng.uniform(-half, half, (3000, dim)),
                          pos[rng.integers(len(pos), size=3000)]
                          + rng.normal(scale=1.5 * radius, size=(3000, dim))])
    idx = np.empty(dim, dtype=np.int64)
    for x in pts[np.all(np.abs(pts) < -lo, axis=1)]:
        true = np.linalg.norm(pos - x, axis=1).min()
        flat = dla._cell_of(x, lo, h, m, dim, idx)
        assert dmap[flat] <= true * (1 + 1e-12)
        near = dla._nearest(x, pos, head, nxt, idx, m, dim, h)
        assert near <= true * (1 + 1e-12)
        if true < h:
            assert near == pytest.approx(true, rel=1e-12)


# ------------------------------------------------------------ fractal dimension


def test_fractal_dimension_of_known_shapes():
    """The estimator itself: a straight chain has D = 1, a compact disc (discs on a triangular
    lattice, added by distance from the centre) D = 2, a compact ball D = 3."""
    chain = np.column_stack([2 * R * np.arange(500), np.zeros(500)])
    assert fractal_dimension(chain, R) == pytest.approx(1.0, abs=0.02)
    ij = np.array(np.meshgrid(np.arange(-40, 41), np.arange(-40, 41))).reshape(2, -1).T
    tri = 2 * R * np.column_stack([ij[:, 0] + 0.5 * ij[:, 1], np.sqrt(3) / 2 * ij[:, 1]])
    tri = tri[np.argsort(np.linalg.norm(tri, axis=1), kind="stable")][:3000]
    cube = 2 * R * np.array(np.meshgrid(*[np.arange(-20, 21)] * 3)).reshape(3, -1).T
    cube = cube[np.argsort(np.linalg.norm(cube, axis=1), kind="stable")][:30000]
    for method in ("gyration", "seed"):
        assert fractal_dimension(tri, R, method) == pytest.approx(2.0, abs=0.05)
        assert fractal_dimension(cube, R, method) == pytest.approx(3.0, abs=0.08)


def test_fractal_fit_bad_input():
    with pytest.raises(ValueError, match="method="):
        fractal_fit(np.zeros((100, 2)), R, method="box")
    with pytest.raises(ValueError, match="n >= 40"):
        fractal_fit(np.zeros((10, 2)), R)
    compact = 2 * R * np.array(np.meshgrid(np.arange(7), np.arange(7))).reshape(2, -1).T
    with pytest.raises(ValueError, match="too small for method='seed'"):
        fractal_fit(compact, R, method="seed")


def test_fractal_dimension_2d_dla():
    """2D DLA has D = 1.71.  Single 2000-particle clusters scatter by ±0.08 about it (measured:
    1.711 ± 0.078 over 100 clusters), so the test averages 8 clusters (standard error 0.03) and
    allows ±0.1: more than 3 standard errors, and far from compact growth (D = 2)."""
    d = [fractal_dimension(dla_aggregate(2000, R, 2, rng=s), R) for s in range(8)]
    assert np.mean(d) == pytest.approx(1.71, abs=0.1), d


def test_fractal_dimension_3d_dla():
    """3D DLA has D ≈ 2.50.  At 3000 particles single clusters scatter by ±0.12 (measured:
    2.53 ± 0.12 over 60 clusters); 8 clusters give a standard error of 0.04, so ±0.15 is about
    3.5 of them, and still excludes compact growth (D = 3) and 2D-like growth (D < 2.3)."""
    d = [fractal_dimension(dla_aggregate(3000, R, 3, rng=s), R) for s in range(8)]
    assert np.mean(d) == pytest.approx(2.50, abs=0.15), d
