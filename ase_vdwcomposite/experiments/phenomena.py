"""The piezoresistive phenomena of the paper, measured on runs of the strain protocol.

A run of the paper's protocol has four phases: ramp (steps 1 … a), hold (… a + b), release
(… a + b + c) and hold (… n).  For a measure y (ρ̄ of one conduction model, or 1/k̄) of one run:

* **rise** — ``max(y[1:a+1]) / y[0]``: the largest response to the stretch (the peak during the
  ramp against the start); **ramp end** — ``y[a] / y[0]``, the change at full strain.
* **decay** — ``1 − y[a+b] / y[a]``: the relative fall of y during the first hold.
* **peak** — ``max(y[a+b+c:]) / y[n] − 1``: the secondary peak on release, the height of the
  largest value from the end of the release (strain back at 0) on above the level y relaxes to
  at the end of the second hold; 0 when y only rises during that hold (no transient peak).
  It does not depend on the sign of the response to the stretch.
* **time constants** — a Prony series fitted over both holds (shared τ,
  :func:`~ase_vdwcomposite.analysis.fit_prony`) to the ensemble mean of y and, beside it, of
  the total bond stress Σ|σ_b|.

Ratios are summarised over seeds as the geometric mean with the standard error of log10 (the
spread of ρ̄ spans decades); decays and peaks as mean ± standard error; the fits' τ as the fit
to the ensemble mean with a bootstrap over seeds for its uncertainty.  A run whose y is not
finite where a ratio needs it (ρ̄ = inf: no conducting network) is left out of that ratio and
counted.  How the peak grows with density is the weighted least-squares slope of the mean peak
against the area fraction.
"""
from dataclasses import dataclass, field

import numpy as np

from ..analysis.fit import fit_prony


@dataclass(frozen=True)
class Phases:
    """Frame indices where the phases of the paper's protocol end."""
    ramp: int
    hold: int
    release: int
    end: int

    @classmethod
    def from_steps(cls, steps):
        a, b, c, d = (int(s) for s in steps)
        return cls(a, a + b, a + b + c, a + b + c + d)

    def holds(self, time):
        """(t_start, t_end) of the two holds, s."""
        t = np.asarray(time, dtype=float)
        return [(t[self.ramp], t[self.hold]), (t[self.release], t[self.end])]


@dataclass
class Estimate:
    """A value with its standard error and the number of runs that entered it."""
    value: float
    error: float
    n: int
    excluded: int = 0

    def __str__(self):
        if not np.isfinite(self.value):
            return "n/a"
        extra = f", {self.excluded} run(s) without a finite value" if self.excluded else ""
        return f"{self.value:.3g} ± {self.error:.2g} (n = {self.n}{extra})"


def _mean(values):
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v)
    n = int(ok.sum())
    if n == 0:
        return Estimate(float("nan"), float("nan"), 0, int(v.size))
    err = float(np.std(v[ok], ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    return Estimate(float(v[ok].mean()), err, n, int(v.size - n))


def _geometric(ratios):
    """Geometric mean of positive ratios; ``error`` is the standard error of log10."""
    r = np.asarray(ratios, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        logs = np.where(np.isfinite(r) & (r > 0), np.log10(r), np.nan)
    est = _mean(logs)
    return Estimate(10.0 ** est.value if np.isfinite(est.value) else float("nan"), est.error,
                    est.n, est.excluded)


def run_phenomena(y, phases):
    """(rise, ramp end, decay, peak) of one run's series ``y`` (one value per frame)."""
    y = np.asarray(y, dtype=float)
    if y.size != phases.end + 1:
        raise ValueError(f"a run of this protocol has {phases.end + 1} frames, the series "
                         f"{y.size}")
    def ratio(a, b):  # nan unless both are finite and positive (ρ̄ = inf: no network)
        return float(a / b) if np.isfinite(a) and np.isfinite(b) and a > 0 and b > 0 \
            else float("nan")

    rise = ratio(np.max(y[1:phases.ramp + 1]), y[0])
    end = ratio(y[phases.ramp], y[0])
    decay = 1.0 - ratio(y[phases.hold], y[phases.ramp])
    peak = ratio(np.max(y[phases.release:]), y[phases.end]) - 1.0
    return rise, end, decay, peak


@dataclass
class TimeConstant:
    """A one-term Prony fit over the holds: τ (s) and α = G₁/G₀ of the two holds; ``error``
    says where ``tau_error`` comes from ("bootstrap" over runs, or "fit" covariance when
    fewer than two resamplings could be fitted); ``runs`` used and ``excluded`` (a non-finite
    value in a hold)."""
    tau: float
    tau_error: float
    alpha: tuple
    rms: float
    success: bool
    error: str = "bootstrap"
    runs: int = 0
    excluded: int = 0

    def meaningless(self, hold):
        """Why this τ says nothing for holds of ``hold`` s, or None when it does: no fit, τ
        beyond the hold (the decay is not resolved; a fit whose τ runs away stops there
        too), a fit that did not converge, or an error as large as τ (an ill-conditioned
        fit)."""
        if not np.isfinite(self.tau):
            return "no fit"
        if self.tau > hold:
            return f"τ beyond the {hold:g} s hold: not resolved"
        if not self.success:
            return "the fit did not converge"
        if not np.isfinite(self.tau_error) or self.tau_error >= self.tau:
            return "ill-conditioned: error ≥ τ"
        return None

    def __str__(self):
        if not np.isfinite(self.tau):
            return "n/a"
        if not self.success:
            return f"{self.tau:.3g} s (fit did not converge)"
        extra = "" if self.error == "bootstrap" else f" ({self.error} error)"
        extra += f", {self.excluded} run(s) left out" if self.excluded else ""
        return f"{self.tau:.3g} ± {self.tau_error:.2g} s{extra}"


def fit_holds(time, y, phases, n_terms=1):
    """Prony series (shared τ) fitted over the two holds of ``y`` against ``time``; None
    when the fit cannot be made (too few finite points, singular, not converging)."""
    try:
        return fit_prony(time, y, n_terms=n_terms, segments=phases.holds(time))
    except (ValueError, RuntimeError, np.linalg.LinAlgError):
        return None


def time_constant(time, series, phases, rng=None, bootstrap=50, n_terms=1):
    """Prony fit (shared τ) over the holds of the mean of ``series`` (runs × frames), with the
    standard deviation of τ over ``bootstrap`` resamplings of the runs as its error (infinite
    when a resampling's fit does not converge)."""
    series = np.atleast_2d(np.asarray(series, dtype=float))
    in_holds = np.r_[phases.ramp:phases.hold + 1, phases.release:phases.end + 1]
    keep = np.isfinite(series[:, in_holds]).all(axis=1)
    excluded = int((~keep).sum())
    series = series[keep]
    if len(series) == 0:
        return TimeConstant(float("nan"), float("nan"), (), float("nan"), False,
                            excluded=excluded)

    def fit(rows):
        return fit_holds(time, rows.mean(axis=0), phases, n_terms)

    best = fit(series)
    if best is None:
        return TimeConstant(float("nan"), float("nan"), (), float("nan"), False,
                            runs=len(series), excluded=excluded)
    rng = np.random.default_rng(0) if rng is None else rng
    taus = []
    if len(series) > 1:
        for _ in range(bootstrap):
            f = fit(series[rng.integers(0, len(series), len(series))])
            # a resampling whose τ runs away (no convergence) counts as τ = ∞: dropping it
            # would give the spread of the others, a tight error for an unresolved τ
            taus.append(f.tau[0, -1] if f is not None and f.success else np.inf)
    source = "bootstrap" if len(taus) > 1 else "fit"
    if len(taus) > 1:
        err = float(np.std(taus, ddof=1)) if np.isfinite(taus).all() else np.inf
    else:
        err = float(best.tau_err[0, -1])
    return TimeConstant(float(best.tau[0, -1]), err,
                        tuple(float(a) for a in best.alpha[:, -1]), float(best.rms),
                        bool(best.success), source, len(series), excluded)


@dataclass
class Phenomena:
    """Phenomena of one parameter set (e.g. one density) for one measure."""
    measure: str
    rise: Estimate
    ramp_end: Estimate
    decay: Estimate
    peak: Estimate
    tau: TimeConstant
    tau_stress: TimeConstant
    runs: int
    per_run: dict = field(default_factory=dict)

    def row(self):
        return dict(measure=self.measure, runs=self.runs, rise=self.rise.value,
                    rise_log10_sem=self.rise.error, ramp_end=self.ramp_end.value,
                    ramp_end_log10_sem=self.ramp_end.error, decay=self.decay.value,
                    decay_sem=self.decay.error, peak=self.peak.value, peak_sem=self.peak.error,
                    tau=self.tau.tau, tau_err=self.tau.tau_error, tau_stress=self.tau_stress.tau,
                    tau_stress_err=self.tau_stress.tau_error)


def stress_time_constant(tables, phases, stress="bond_stress_sum", rng=None):
    """:func:`time_constant` of the total bond stress column ``stress`` over the runs."""
    time = np.asarray(tables[0]["time"], dtype=float)
    stresses = np.array([np.asarray(t[stress], dtype=float) for t in tables])
    return time_constant(time, stresses, phases, rng)


def phenomena(tables, column, phases, stress="bond_stress_sum", inverse=False, rng=None,
              tau_stress=None):
    """:class:`Phenomena` of ``column`` over the runs ``tables`` (analysis tables, one per
    seed); ``inverse`` measures 1/column (1/k̄).  ``tau_stress``: the runs'
    :func:`stress_time_constant`, when already computed for another column."""
    if not tables:
        raise ValueError(f"phenomena of {column!r}: no runs")
    ys = np.array([np.asarray(t[column], dtype=float) for t in tables])
    if inverse:
        with np.errstate(divide="ignore"):
            ys = 1.0 / ys
    per = np.array([run_phenomena(y, phases) for y in ys]).reshape(-1, 4)
    time = np.asarray(tables[0]["time"], dtype=float)
    if tau_stress is None:
        tau_stress = stress_time_constant(tables, phases, stress, rng)
    name = f"1/{column}" if inverse else column
    return Phenomena(name, _geometric(per[:, 0]), _geometric(per[:, 1]), _mean(per[:, 2]),
                     _mean(per[:, 3]), time_constant(time, ys, phases, rng), tau_stress,
                     len(tables),
                     dict(rise=per[:, 0], ramp_end=per[:, 1], decay=per[:, 2], peak=per[:, 3]))


def growth_with_density(fractions, peaks):
    """Weighted least-squares slope d(peak)/d(fraction) with its standard error, from
    :class:`Estimate` peaks at the area ``fractions``; (nan, nan) with fewer than 2 points."""
    x = np.asarray(fractions, dtype=float)
    y = np.array([p.value for p in peaks])
    e = np.array([p.error for p in peaks])
    ok = np.isfinite(y)
    if ok.sum() < 2:
        return float("nan"), float("nan")
    x, y, e = x[ok], y[ok], e[ok]
    known = np.isfinite(e) & (e > 0)
    if not known.any():  # no seed-to-seed errors (one seed each): unweighted, error from scatter
        if x.size < 3:
            return float(np.polyfit(x, y, 1)[0]), float("nan")
        (slope, _), cov = np.polyfit(x, y, 1, cov=True)
        return float(slope), float(np.sqrt(cov[0, 0]))
    # a point without an error of its own gets the largest error of the others
    w = 1.0 / np.where(known, e, e[known].max())**2
    a = np.vstack([x, np.ones_like(x)]).T
    cov = np.linalg.inv(a.T @ (a * w[:, None]))
    slope, _ = cov @ (a.T @ (w * y))
    return float(slope), float(np.sqrt(cov[0, 0]))
