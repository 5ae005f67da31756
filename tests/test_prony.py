"""Prony series: exact time stepping against closed forms, the incremental potential, limits."""
import numpy as np
import pytest

from ase_vdwcomposite import units
from ase_vdwcomposite.potentials.prony import Prony, incremental, step_coefficients

PAPER = Prony.paper()
TWO = Prony.from_mpa(g_inf=1.0, g=(10.0, 3.0), tau=(1.0, 30.0))


def run(prony, times, strains, h0=None):
    """Stress at each of ``times`` from the exact update with strain linear between the given
    (time, strain) points; the first point is reached from (0, 0) by a jump (dt = 0)."""
    h = np.zeros((1, prony.nterms)) if h0 is None else h0
    eps_prev, t_prev = 0.0, times[0]
    out = []
    for t, e in zip(times, strains):
        h = prony.update(h, np.array([e - eps_prev]), t - t_prev)
        out.append(prony.stress(np.array([e]), h)[0])
        eps_prev, t_prev = e, t
    return np.array(out)


def rel_err(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def test_paper_parameters_in_ase_units():
    assert PAPER.g_inf == pytest.approx(1.0 * units.MPa, rel=1e-15)
    assert PAPER.g_k == pytest.approx((10.0 * units.MPa,), rel=1e-15)
    assert PAPER.tau_k == (1.0,)
    assert PAPER.g0 == pytest.approx(11.0 * units.MPa)
    assert PAPER.alpha_k == pytest.approx((10.0 / 11.0,))
    assert PAPER.to_mpa()["g"] == pytest.approx((10.0,))
    assert Prony.fromdict(TWO.todict()) == TWO
    assert PAPER.modulus(0.0) == pytest.approx(PAPER.g0)
    assert PAPER.modulus(np.inf) == pytest.approx(PAPER.g_inf)


@pytest.mark.parametrize("prony", [PAPER, TWO], ids=["paper", "two-term"])
def test_step_strain_follows_the_relaxation_modulus(prony):
    rng = np.random.default_rng(1)
    eps0 = 0.5
    # uneven steps, from 1 ms to 3 s, out to 200 s
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(1e-3, 3.0, 120))])
    sigma = run(prony, times, np.full(times.size, eps0))
    exact = eps0 * prony.modulus(times)
    assert np.max(np.abs(sigma / exact - 1)) < 1e-12


@pytest.mark.parametrize("prony", [PAPER, TWO], ids=["paper", "two-term"])
def test_constant_strain_rate_closed_form(prony):
    rate = 0.025  # 1/s: the paper's 50 % over 20 s
    rng = np.random.default_rng(2)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 2.0, 100))])
    sigma = run(prony, times, rate * times)
    exact = prony.g_inf * rate * times + sum(
        g * tau * rate * -np.expm1(-times / tau) for g, tau in zip(prony.g_k, prony.tau_k))
    assert sigma[0] == 0.0
    assert np.max(np.abs(sigma[1:] / exact[1:] - 1)) < 1e-12


def test_strain_cycle_matches_piecewise_linear_closed_form():
    # the paper's protocol on one bond: ramp to 50 % in 20 s, hold 120 s, back in 20 s, hold
    knots_t = [0.0, 20.0, 140.0, 160.0, 280.0]
    knots_e = [0.0, 0.5, 0.5, 0.0, 0.0]
    times = np.arange(281.0)
    strains = np.interp(times, knots_t, knots_e)
    for prony in (PAPER, TWO):
        sigma = run(prony, times, strains)
        exact = prony.piecewise_linear_stress(times, knots_t, knots_e)
        assert rel_err(sigma, exact) < 1e-13
        # after the release the bond is in compression (the arms still remember the stretch)
        assert sigma[161] < 0


def sinusoid_exact(prony, t, eps0, omega):
    out = prony.g_inf * eps0 * np.sin(omega * t)
    for g, tau in zip(prony.g_k, prony.tau_k):
        wt = omega * tau
        out = out + g * eps0 * wt * (np.cos(omega * t) + wt * np.sin(omega * t)
                                     - np.exp(-t / tau)) / (1 + wt * wt)
    return out


def test_converges_at_second_order_as_dt_goes_to_zero():
    # a strain that is not linear within steps: the update integrates its linear interpolant
    eps0, omega, t_end = 0.5, 1.3, 10.0
    errors = []
    for n in (25, 50, 100, 200, 400):
        times = np.linspace(0.0, t_end, n + 1)
        sigma = run(TWO, times, eps0 * np.sin(omega * times))
        errors.append(rel_err(sigma, sinusoid_exact(TWO, times, eps0, omega)))
    order = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(order - 2.0) < 0.1), (errors, order)
    assert errors[-1] < 1e-4  # Δt = 0.025 s (τ = 1 s, ω = 1.3/s): 5.3e-5


@pytest.mark.parametrize("ratio", [1e-300, 1e-12, 1e-6, 1e6, 1e12, 1e300])
def test_relaxation_times_far_from_the_step_are_stable_and_exact(ratio):
    """τ/Δt from 1e-300 to 1e300: constant rate over 280 steps against the closed form,
    evaluated with expm1 (the textbook 1 − exp(−x) is off by 1e-4 at τ/Δt = 1e12)."""
    dt, rate = 1.0, 0.025
    tau = ratio * dt
    prony = Prony(1.0, (10.0,), (tau,))
    times = np.arange(281.0) * dt
    sigma = run(prony, times, rate * times)
    exact = rate * times + 10.0 * tau * rate * -np.expm1(-times / tau)
    assert np.all(np.isfinite(sigma))
    assert np.max(np.abs(sigma[1:] / exact[1:] - 1)) < 1e-12
    a, b = step_coefficients(dt, prony.g_k, prony.tau_k)
    assert 0.0 <= a[0] <= 1.0 and 0.0 <= b[0] <= 10.0


def test_step_coefficient_limits():
    a, b = step_coefficients(0.0, [2.0, 3.0], [1.0, np.inf])  # instantaneous jump
    assert a.tolist() == [1.0, 1.0] and b.tolist() == [2.0, 3.0]
    a, b = step_coefficients(5.0, [2.0], [np.inf])  # an arm that never relaxes: elastic
    assert a.tolist() == [1.0] and b.tolist() == [2.0]
    x = 1e-12
    a, b = step_coefficients(x, [1.0], [1.0])
    assert b[0] == pytest.approx(1 - x / 2, rel=1e-15)
    with pytest.raises(ValueError, match="dt"):
        step_coefficients(-1.0, [1.0], [1.0])
    with pytest.raises(ValueError, match="tau_k"):
        Prony(1.0, (1.0,), (0.0,))
    with pytest.raises(ValueError, match="moduli"):
        Prony(1.0, (1.0, 2.0), (1.0,))
    with pytest.raises(ValueError, match="G_inf"):
        Prony(-1.0)


def test_incremental_potential_derivatives_are_the_update():
    rng = np.random.default_rng(4)
    eps_n = rng.normal(0, 0.1, 50)
    h = rng.normal(0, 1.0, (50, 2))
    dt = 0.7
    eps = eps_n + rng.normal(0, 0.05, 50)
    w, s, k = TWO.step_potential(eps, eps_n, h, dt)
    # W' is the stress of the exact update at the end of the step
    assert np.allclose(s, TWO.stress(eps, TWO.update(h, eps - eps_n, dt)), rtol=1e-14,
                       atol=1e-14 * np.abs(s).max())
    step = 1e-6
    wp = TWO.step_potential(eps + step, eps_n, h, dt)[0]
    wm = TWO.step_potential(eps - step, eps_n, h, dt)[0]
    assert np.allclose((wp - wm) / (2 * step), s, rtol=1e-8, atol=1e-8 * np.abs(s).max())
    sp = TWO.step_potential(eps + step, eps_n, h, dt)[1]
    sm = TWO.step_potential(eps - step, eps_n, h, dt)[1]
    assert np.allclose((sp - sm) / (2 * step), k, rtol=1e-8)
    assert k[0] == pytest.approx(TWO.tangent(dt))
    # W(ε_n) = ½ G∞ ε_n²; the scalar kernel agrees with the vectorised call
    assert np.allclose(TWO.step_potential(eps_n, eps_n, h, dt)[0], 0.5 * TWO.g_inf * eps_n**2)
    a_k, b_k = TWO.coefficients(dt)
    one = incremental(float(eps[3]), float(eps_n[3]), float(h[3] @ a_k), TWO.g_inf,
                      float(b_k.sum()))
    assert one == pytest.approx((w[3], s[3], k[3]), rel=1e-15)
