"""Prony-series fits of time series (stress, resistivity) with uncertainties.

On a segment s starting at t₀ₛ (e.g. a hold phase of the strain protocol):

    y(t) = G∞ₛ + Σᵢ Gᵢₛ exp(−(t − t₀ₛ)/τᵢ)

fitted by ``scipy.optimize.least_squares`` (τ through log τ, so τ > 0).  As the paper's Abaqus
fits report it: G₀ = G∞ + Σᵢ Gᵢ (the value at the segment start) and αᵢ = Gᵢ / G₀.  Units are
those of y and t.  Uncertainties are one standard error from the covariance (Jᵀ J)⁻¹ scaled by
the residual variance (or by the given ``sigma``), propagated to α and τ linearly.
"""
from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy.optimize import least_squares


def prony_series(t, g_inf, g_i, tau_i, t0=0.0):
    """G∞ + Σᵢ Gᵢ exp(−(t − t0)/τᵢ) at times ``t`` (units of y; t, τ in one time unit)."""
    t = np.asarray(t, dtype=float)
    g_i = np.atleast_1d(np.asarray(g_i, dtype=float))
    tau_i = np.atleast_1d(np.asarray(tau_i, dtype=float))
    return g_inf + np.exp(-(t[..., None] - t0) / tau_i) @ g_i


def constant_segments(t, x, min_points=3, rtol=1e-9):
    """(t_start, t_end) of the runs of at least ``min_points`` consecutive rows over which
    ``x`` (e.g. the strain column) stays constant — the hold phases of a protocol."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    same = np.isclose(x[1:], x[:-1], rtol=rtol, atol=rtol * np.nanmax(np.abs(x), initial=0))
    out, start = [], 0
    for k in range(1, x.size + 1):
        if k == x.size or not same[k - 1]:
            if k - start >= min_points:
                out.append((float(t[start]), float(t[k - 1])))
            start = k
    return out


@dataclass
class PronyFit:
    """Result of :func:`fit_prony`; arrays are indexed (segment, term).

    Attributes: ``segments`` (t_start, t_end) per segment, ``t0`` (start times), ``g_inf`` and
    ``g_inf_err`` (S,), ``g`` and ``g_err`` (S, n), ``tau`` and ``tau_err`` (S, n; equal rows
    when τ is shared), ``g0`` and ``g0_err`` (S,), ``alpha`` and ``alpha_err`` (S, n),
    ``rms`` (residual root mean square, units of y), ``n_points``, ``cov`` (covariance of the
    fitted parameter vector [G∞ₛ…, Gᵢₛ…, log τᵢ…]; for independent segments block diagonal,
    one such block per segment) and ``success``.  Terms are sorted by τ.
    """

    segments: list
    t0: np.ndarray
    g_inf: np.ndarray
    g_inf_err: np.ndarray
    g: np.ndarray
    g_err: np.ndarray
    tau: np.ndarray
    tau_err: np.ndarray
    g0: np.ndarray
    g0_err: np.ndarray
    alpha: np.ndarray
    alpha_err: np.ndarray
    rms: float
    n_points: int
    cov: np.ndarray
    success: bool

    def predict(self, t, segment=0):
        """The fitted series of ``segment`` at times ``t``."""
        return prony_series(t, self.g_inf[segment], self.g[segment], self.tau[segment],
                            self.t0[segment])

    def __str__(self):
        lines = []
        for s, (a, b) in enumerate(self.segments):
            lines.append(f"segment {s} [{a:g}, {b:g}]: G∞ = {self.g_inf[s]:.6g} ± "
                         f"{self.g_inf_err[s]:.2g}, G0 = {self.g0[s]:.6g} ± {self.g0_err[s]:.2g}")
            for i in range(self.g.shape[1]):
                lines.append(f"  term {i + 1}: α = {self.alpha[s, i]:.6g} ± "
                             f"{self.alpha_err[s, i]:.2g}, τ = {self.tau[s, i]:.6g} ± "
                             f"{self.tau_err[s, i]:.2g}, G = {self.g[s, i]:.6g} ± "
                             f"{self.g_err[s, i]:.2g}")
        lines.append(f"rms residual {self.rms:.3g} over {self.n_points} points")
        return "\n".join(lines)


#: Residual evaluations of a Prony fit before it is declared not converged (``success`` False).
MAX_EVALUATIONS = 100


def fit_prony(t, y, n_terms=1, segments=None, shared_tau=True, sigma=None, tau_guess=None):
    """Least-squares Prony-series fit over one or more segments of a time series.

    Parameters
    ----------
    t, y : array_like (m,)
        Times and values (any units; NaN rows are dropped).
    n_terms : int
        Number of exponential terms.
    segments : sequence of (t_start, t_end), optional
        Windows to fit (inclusive), each with its own G∞ and amplitudes Gᵢ and its own time
        origin t₀ = its first time; default the whole series.  :func:`constant_segments`
        finds the hold phases.
    shared_tau : bool
        One set of τᵢ for all segments (default) or independent fits per segment.
    sigma : array_like (m,) or float, optional
        Standard deviation of y; then the uncertainties use it (absolute), otherwise the
        residual variance.
    tau_guess : sequence of float, optional
        Starting τᵢ (default: the best of a grid spanning the sampling step to 3× the
        segment length, amplitudes solved linearly for each).

    Returns
    -------
    PronyFit
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    y = np.asarray(y, dtype=float).reshape(-1)
    if t.shape != y.shape:
        raise ValueError(f"t has {t.size} values, y {y.size}")
    n_terms = int(n_terms)
    if n_terms < 1:
        raise ValueError(f"n_terms must be >= 1, got {n_terms}")
    sig = np.broadcast_to(np.asarray(1.0 if sigma is None else sigma, dtype=float), t.shape)
    if segments is None:
        segments = [(np.nanmin(t), np.nanmax(t))]
    segments = [(float(a), float(b)) for a, b in segments]
    if not shared_tau and len(segments) > 1:
        parts = [fit_prony(t, y, n_terms, [seg], True, sigma, tau_guess) for seg in segments]
        return _concatenate(parts)
    ok = np.isfinite(t) & np.isfinite(y)
    sel, t0 = [], []
    for k, (a, b) in enumerate(segments):
        rows = np.flatnonzero(ok & (t >= a) & (t <= b))
        if rows.size < 2 * n_terms + 1:
            raise ValueError(f"segment {k} [{a:g}, {b:g}] has {rows.size} finite points; "
                             f"{n_terms} terms need at least {2 * n_terms + 1}")
        sel.append(rows)
        t0.append(t[rows].min())
    n_seg = len(segments)
    seg_of = np.concatenate([np.full(r.size, k) for k, r in enumerate(sel)])
    rows = np.concatenate(sel)
    ts, ys, ss = t[rows] - np.asarray(t0)[seg_of], y[rows], sig[rows]
    if np.any(ss <= 0):
        raise ValueError("sigma must be positive")

    def design(log_tau):
        """(m, S·(1+n)) matrix of the linear parameters [G∞ₛ, Gᵢₛ]."""
        ex = np.exp(-ts[:, None] / np.exp(log_tau)[None, :])
        X = np.zeros((ts.size, n_seg * (1 + n_terms)))
        X[np.arange(ts.size), seg_of] = 1.0
        for i in range(n_terms):
            X[np.arange(ts.size), n_seg + seg_of * n_terms + i] = ex[:, i]
        return X

    def linear(log_tau):
        X = design(log_tau) / ss[:, None]
        coef, *_ = np.linalg.lstsq(X, ys / ss, rcond=None)
        return coef, float(np.sum((X @ coef - ys / ss) ** 2))

    if tau_guess is None:
        dt = np.diff(np.unique(ts))
        lo = dt.min() if dt.size else 1.0
        hi = 3.0 * max(ts.max(), lo)
        grid = np.geomspace(lo, hi, 14)
        best = min((linear(np.log(np.array(c)))[1], c) for c in combinations(grid, n_terms))
        log_tau0 = np.log(np.array(best[1]))
    else:
        log_tau0 = np.log(np.asarray(tau_guess, dtype=float).reshape(n_terms))
    coef0, _ = linear(log_tau0)
    p0 = np.concatenate([coef0, log_tau0])
    n_lin = coef0.size

    def residual(p):
        return (design(p[n_lin:]) @ p[:n_lin] - ys) / ss

    amp = n_seg + seg_of[:, None] * n_terms + np.arange(n_terms)[None, :]  # column of Gᵢₛ

    def jacobian(p):
        """∂r/∂[G∞ₛ, Gᵢₛ] = X/σ; ∂r/∂log τᵢ = Gᵢₛ e^(−t/τᵢ) t/τᵢ / σ (analytic: finite
        differences cost a residual per parameter and iteration)."""
        X = design(p[n_lin:])
        x = ts[:, None] / np.exp(p[n_lin:])[None, :]
        return np.hstack([X, p[amp] * np.exp(-x) * x]) / ss[:, None]

    # converging fits take ≤ 15 evaluations (the paper's holds); beyond 100 τ runs away (a
    # decay the segments do not resolve), and the default 100·n_par would only waste time
    res = least_squares(residual, p0, jac=jacobian,
                        method="lm" if ts.size > p0.size else "trf", x_scale="jac",
                        max_nfev=MAX_EVALUATIONS)
    p = res.x
    m, n_par = ts.size, p.size
    resid = res.fun
    J = res.jac
    u, sv, vt = np.linalg.svd(J, full_matrices=False)
    keep = sv > sv.max() * 1e-12
    cov = (vt[keep].T / sv[keep] ** 2) @ vt[keep]
    if sigma is None:
        cov *= float(resid @ resid) / max(m - n_par, 1)
    rms = float(np.sqrt(np.mean((resid * ss) ** 2)))
    return _result(segments, np.asarray(t0), p, cov, n_seg, n_terms, rms, m, res.success)


def _result(segments, t0, p, cov, n_seg, n, rms, m, success):
    """Unpack a parameter vector [G∞ₛ, Gᵢₛ, log τᵢ] and its covariance into a PronyFit."""
    order = np.argsort(p[n_seg + n_seg * n:])
    n_par = p.size
    perm = np.arange(n_par)
    for s in range(n_seg):
        perm[n_seg + s * n: n_seg + (s + 1) * n] = n_seg + s * n + order
    perm[n_seg + n_seg * n:] = n_seg + n_seg * n + order
    p, cov = p[perm], cov[np.ix_(perm, perm)]
    err = np.sqrt(np.clip(np.diag(cov), 0, None))
    g_inf, g_inf_err = p[:n_seg], err[:n_seg]
    g = p[n_seg:n_seg + n_seg * n].reshape(n_seg, n)
    g_err = err[n_seg:n_seg + n_seg * n].reshape(n_seg, n)
    log_tau = p[n_seg + n_seg * n:]
    tau = np.tile(np.exp(log_tau), (n_seg, 1))
    tau_err = np.tile(np.exp(log_tau) * err[n_seg + n_seg * n:], (n_seg, 1))
    g0 = g_inf + g.sum(axis=1)
    g0_err = np.empty(n_seg)
    alpha_err = np.empty((n_seg, n))
    for s in range(n_seg):
        idx = np.concatenate([[s], n_seg + s * n + np.arange(n)])
        c = cov[np.ix_(idx, idx)]
        grad0 = np.ones(n + 1)
        g0_err[s] = np.sqrt(max(grad0 @ c @ grad0, 0.0))
        for i in range(n):  # α_i = G_i / (G∞ + Σ G_j)
            grad = -g[s, i] / g0[s] ** 2 * np.ones(n + 1)
            grad[1 + i] += 1.0 / g0[s]
            alpha_err[s, i] = np.sqrt(max(grad @ c @ grad, 0.0))
    return PronyFit(list(segments), t0, g_inf, g_inf_err, g, g_err, tau, tau_err, g0, g0_err,
                    g / g0[:, None], alpha_err, rms, int(m), cov, bool(success))


def _concatenate(parts):
    """One PronyFit from independent single-segment fits."""
    cat = {name: np.concatenate([getattr(f, name) for f in parts]) for name in
           ("t0", "g_inf", "g_inf_err", "g", "g_err", "tau", "tau_err", "g0", "g0_err",
            "alpha", "alpha_err")}
    n_points = sum(f.n_points for f in parts)
    rms = float(np.sqrt(sum(f.rms**2 * f.n_points for f in parts) / n_points))
    sizes = [f.cov.shape[0] for f in parts]
    cov = np.zeros((sum(sizes), sum(sizes)))
    at = 0
    for f, k in zip(parts, sizes):
        cov[at:at + k, at:at + k] = f.cov
        at += k
    return PronyFit([s for f in parts for s in f.segments], cov=cov, rms=rms,
                    n_points=n_points, success=all(f.success for f in parts), **cat)
