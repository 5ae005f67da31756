"""Everaers pair potential: accuracy against a 60-digit reference, and behaviour."""
import mpmath as mp
import numpy as np
import pytest

from ase_vdwcomposite import Everaers, units
from ase_vdwcomposite.potentials.everaers import everaers_single

R = 500.0
A = units.PAPER_HAMAKER
RATIOS = [1.0, 10.0, R / 3.4, 1e3, 1e4]  # R / sigma

TOL = {0: 1e-10, 1: 1e-10, 2: 1e-8}


def reference(r, R, sigma, A, dps=60):
    """(value, |repulsive| + |attractive|) of U, U', U'' at the float r, textbook formula in
    mpmath with ``dps`` digits; derivatives by mpmath.diff (independent of our algebra)."""
    with mp.workdps(dps):
        r, R, s, A = (mp.mpf(x) for x in (r, R, sigma, A))

        def att(x):
            return -A / 6 * (2 * R**2 / (x**2 - 4 * R**2) + 2 * R**2 / x**2
                             + mp.log((x**2 - 4 * R**2) / x**2))

        def rep(x):
            return A / 37800 * s**6 / x * ((x**2 - 14 * R * x + 54 * R**2) / (x - 2 * R)**7
                                           + (x**2 + 14 * R * x + 54 * R**2) / (x + 2 * R)**7
                                           - (2 * x**2 - 60 * R**2) / x**7)
        out = []
        for k in range(3):
            a, b = mp.diff(att, r, k), mp.diff(rep, r, k)
            out.append((a + b, abs(a) + abs(b)))
        return out


def naive(r, R, sigma, A):
    """The textbook float64 transcription of the paper's equation (1) and its derivatives."""
    r2, R2 = r * r, R * R
    att = -A / 6 * (2 * R2 / (r2 - 4 * R2) + 2 * R2 / r2 + np.log((r2 - 4 * R2) / r2))
    rep = A / 37800 * sigma**6 / r * ((r2 - 14 * R * r + 54 * R2) / (r - 2 * R)**7
                                      + (r2 + 14 * R * r + 54 * R2) / (r + 2 * R)**7
                                      - (2 * r2 - 60 * R2) / r**7)
    datt = -A / 6 * (-4 * R2 * r / (r2 - 4 * R2)**2 - 4 * R2 / r**3
                     + 2 * r / (r2 - 4 * R2) - 2 / r)
    # d/dr of rep = (A σ⁶/37800) d/dr [T(r)/r], T the bracket
    T = ((r2 - 14 * R * r + 54 * R2) / (r - 2 * R)**7 + (r2 + 14 * R * r + 54 * R2) / (r + 2 * R)**7
         - (2 * r2 - 60 * R2) / r**7)
    dT = ((2 * r - 14 * R) / (r - 2 * R)**7 - 7 * (r2 - 14 * R * r + 54 * R2) / (r - 2 * R)**8
          + (2 * r + 14 * R) / (r + 2 * R)**7 - 7 * (r2 + 14 * R * r + 54 * R2) / (r + 2 * R)**8
          - 4 * r / r**7 + 7 * (2 * r2 - 60 * R2) / r**8)
    drep = A / 37800 * sigma**6 * (dT / r - T / r2)
    return att + rep, datt + drep


def regions(sigma):
    return {
        "contact": 2 * R * (1 + np.logspace(-8, -2, 13)),
        "well": 2 * R + sigma * np.linspace(0.3, 6.0, 12),
        "mid (2.02R-20R)": R * np.geomspace(2.02, 20, 16),
        "tail (20R-1000R)": R * np.geomspace(20, 1000, 12),
    }


def relative_error(value, ref):
    v, mag = ref
    return float(abs(mp.mpf(value) - v) / max(abs(v), 1e-4 * mag))


def accuracy_table():
    """{(R/σ, region): [max rel. error of U, U', U'' (ours); of U, U' (naive)]}."""
    table = {}
    for ratio in RATIOS:
        sigma = R / ratio
        pot = Everaers(R, sigma, A)
        for name, rs in regions(sigma).items():
            worst = np.zeros(5)
            for r in rs:
                ref = reference(r, R, sigma, A)
                ours = pot.single(r)
                nv = naive(r, R, sigma, A)
                for k in range(3):
                    worst[k] = max(worst[k], relative_error(ours[k], ref[k]))
                for k in range(2):
                    worst[3 + k] = max(worst[3 + k], relative_error(nv[k], ref[k]))
            table[ratio, name] = worst
    return table


@pytest.fixture(scope="module")
def table():
    return accuracy_table()


def test_accuracy_against_60_digit_reference(table):
    for (ratio, name), worst in table.items():
        for k in range(3):
            assert worst[k] <= TOL[k], (ratio, name, k, worst[k])


def test_naive_formula_fails_where_ours_passes(table):
    # the tail loses all digits in the textbook form (docs/model.md §3), ours keeps them
    for ratio in RATIOS:
        worst = table[ratio, "tail (20R-1000R)"]
        assert worst[3] > 0.1 and worst[0] <= 1e-14
        assert worst[4] > 0.1 and worst[1] <= 1e-14
        # at 20R the naive form is at the edge of the tolerance, ours 1000x inside it
        assert table[ratio, "mid (2.02R-20R)"][4] > 0.5 * TOL[1]
        assert table[ratio, "mid (2.02R-20R)"][1] < 1e-3 * TOL[1]


def test_naive_fails_beyond_20R():
    pot = Everaers(R, 3.4, A)
    r = 40 * R
    ref = reference(r, R, 3.4, A)
    assert relative_error(naive(r, R, 3.4, A)[0], ref[0]) > TOL[0]
    assert relative_error(pot.energy(r), ref[0]) < 1e-14


def test_vectorised_equals_single_and_shapes():
    pot = Everaers(R, 3.4, A)
    r = np.array([[1000.5, 1200.0], [3000.0, 9000.0]])
    e, d1, d2 = pot.energy(r), pot.first_derivative(r), pot.second_derivative(r)
    assert e.shape == d1.shape == d2.shape == (2, 2)
    for idx in np.ndindex(r.shape):
        assert (e[idx], d1[idx], d2[idx]) == pot.single(r[idx])
    assert pot(1200.0) == pot.energy(1200.0) == e[0, 1]
    assert np.ndim(pot.energy(1200.0)) == 0


def test_paper_well_matches_design_notes():
    pot = Everaers(units.PAPER_RADIUS, units.PAPER_SIGMA, units.PAPER_HAMAKER)
    rmin, umin = pot.minimum()
    assert rmin - 2 * units.PAPER_RADIUS == pytest.approx(1.9304, abs=1e-4)
    assert umin == pytest.approx(-11.023, abs=1e-3)
    r = np.linspace(rmin, rmin + 3.0, 30001)
    assert pot.first_derivative(r).max() == pytest.approx(3.264, abs=1e-3)


def test_overlap_gives_inf_energy():
    pot = Everaers(R, 3.4, A)
    for r in (2 * R, 2 * R - 1.0, 0.0):
        u, du, d2u = pot.single(r)
        assert u == np.inf and du == -np.inf and d2u == np.inf
    assert np.isnan(pot.energy(np.nan))


def test_minimum_energy_scales_with_sigma():
    # docs/model.md §3: the well depth scales about as 1/sigma, U beyond a few sigma does not depend
    # on it
    u1 = Everaers(R, 3.4, A).minimum()[1]
    u2 = Everaers(R, 6.8, A).minimum()[1]
    assert u1 / u2 == pytest.approx(2.0, rel=0.05)
    r = 2 * R + 60.0
    assert Everaers(R, 3.4, A).energy(r) == pytest.approx(Everaers(R, 6.8, A).energy(r), rel=1e-6)


@pytest.mark.parametrize("kw, match", [
    (dict(radius=-1.0), "radius"), (dict(radius=0.0), "radius"), (dict(sigma=np.nan), "sigma"),
    (dict(hamaker=0.0), "hamaker"), (dict(radius=(500.0, 400.0)), "unequal radii"),
])
def test_bad_parameters(kw, match):
    args = dict(radius=R, sigma=3.4, hamaker=A) | kw
    with pytest.raises((ValueError, NotImplementedError), match=match):
        Everaers(**args)


def test_equal_radius_pair_accepted():
    assert Everaers((R, R), 3.4, A).radius == R


def test_kernel_is_single_pair_function():
    pot = Everaers(R, 3.4, A)
    assert everaers_single(1500.0, pot.params, 2) == pot.single(1500.0)


if __name__ == "__main__":  # print the accuracy table (for the closing note)
    t = accuracy_table()
    print(f"{'R/sigma':>8} {'region':>18} {'U':>9} {'dU':>9} {'d2U':>9} {'naive U':>9} "
          f"{'naive dU':>9}")
    for (ratio, name), w in t.items():
        print(f"{ratio:>8.4g} {name:>18} " + " ".join(f"{x:9.1e}" for x in w))
