"""Landings: a Newton step that lands approaching pairs on the van der Waals well instead of
stopping where the first one reaches it.

The step bound (:meth:`RigidSystem.step_bound`) cuts a trial step at the first pair that would
close past the well.  A landing instead adds that pair to a set and re-solves the subproblem's
model g·q + ½ qᵀ(M + μI)q with the linear distance of every pair in the set held on the well
(the solve of M + μI is the subproblem's last factorisation, so a pair costs one solve), and
goes on while another pair limits the new step:

* an approaching pair (gap beyond the well's outer part) lands on the well and joins the end
  point's projection (:meth:`.NewtonTrustRegion._project`);
* a contact in the well's outer part (between well/(1 − fraction) and the contact gap) settles
  onto the well's minimum;
* a contact in the inner part closes by exactly its budget, fraction·gap.

The landed pairs take away the directions μ was chosen for, so a landed step falls well inside
the trust radius.  In a large scene (:attr:`.NewtonOptions.large_scene`) μ is then lowered by
Newton on 1/‖q(μ)‖ − 1/Δ of the constrained problem, with factorisations of M + μI + ρRᵀR (R
the landed rows, ρ a penalty that vanishes on the constraints), up to
:attr:`.NewtonOptions.landing_resolves` times.  Of all candidate steps the one of lowest model
value is taken.
"""
from dataclasses import dataclass

import numpy as np

from .contacts import Contacts

#: A landed pair that limits a step to α ≥ 1 − LANDED_ROUNDING does so by rounding (its linear
#: distance sits on the well, its path is not linear): the step counts as a full one.
LANDED_ROUNDING = 1e-6


def full(alpha):
    """Whether a step cut to ``alpha`` is a full one but for rounding."""
    return alpha >= 1.0 - LANDED_ROUNDING


@dataclass(frozen=True)
class Landed:
    """The landing's step: ``q`` (ndof,) cut to ``alpha``; ``landed`` the indices (into the
    neighbour list) of the pairs landed on the well, which join the end point's projection;
    ``count`` the pairs landed or settled; ``boundary`` whether q lies on the trust radius;
    ``end`` why the landing ended (for profiles)."""
    q: np.ndarray
    alpha: float
    landed: list
    count: int
    boundary: bool
    end: str


class Landing:
    """One landing from the subproblem's step ``p`` cut to ``alpha`` (see the module
    docstring).  ``newton`` is the :class:`.NewtonTrustRegion` whose model, radius and options
    it uses; ``sol`` the subproblem's :class:`.Solution` (its solve, factorise and μ); ``gz``
    the gradient without its zero-mode part; ``projected`` the gap below which contacts are
    projected (0: none)."""

    def __init__(self, newton, p, alpha, projected, sol, gz):
        s = self.system = newton.system
        self.newton, self.gz, self.projected = newton, gz, projected
        opt = newton.options
        self.fraction, self.landing, self.radius = newton.fraction, newton.landing, newton.radius
        self.rtol = opt.subproblem_rtol
        self.start = (s.centres, s.rotations)
        self.best = (p, alpha, [], 0, False, newton.model_value(alpha * p), s.bound_limit)
        self.mask = np.zeros(s.pair_count(), dtype=np.bool_)
        self.sel, self.rows, self.rhs, self.cols, self.chosen = [], [], [], [], set()
        self.outer = self.landing / (1.0 - self.fraction)  # beyond: a budget ends on the well
        self.first = max(projected, self.outer)
        self.target = s.contact_distance + self.landing
        self.keep = newton.keep if newton.sparse else None
        mu = sol.mu
        self.factorise, self.solve, self.mu = sol.factorise, sol.solve, mu
        self.resolves = opt.landing_resolves if newton.large and sol.factorise is not None \
            and mu is not None and mu > 0 else 0
        self.lo, self.hi = 0.0, mu
        self.rho = 0.0 if mu is None else opt.landing_penalty * mu  # eV/Å² per Å² of distance
        self.p, self.q, self.a = p, p, alpha
        self.over = self.cut = self.lowered = False
        self.landings = newton.landings

    def run(self):
        """The step of lowest model value among the candidates (:class:`Landed`)."""
        while True:
            if self.a >= 1.0 or self.over or self.cut:
                end = self._lower_mu()
            else:
                end = self._next_pair()
            if end:
                break
        self.system.bound_limit = self.best[6]  # (what limited the step taken, for profiles)
        q, a, landed, count, boundary = self.best[:5]
        return Landed(q, a, landed, count, boundary, end)

    def _apply(self, f, b):
        if self.keep is None:
            return f(b)
        y = np.zeros_like(b)
        y[self.keep] = f(b[self.keep])
        return y

    def _onto_rows(self, v, miss):
        """v − Y λ with R Y λ = ``miss`` (Y = (M + μI)⁻¹Rᵀ, the columns ``cols``)."""
        y = np.array(self.cols).T
        jy = np.array(self.rows) @ y
        return v - y @ np.linalg.solve(0.5 * (jy + jy.T), miss)

    def _constrained(self, p):
        """q = p − Y λ with every landing row's linear distance on its target."""
        return self._onto_rows(p, np.array([row @ p - d - tiny for row, (d, tiny) in
                                            zip(self.rows, self.rhs)]))

    def _lower_mu(self):
        """A free step (α = 1, or beyond the radius, or cut by a landed pair's path): move μ
        while the step misses the radius.  Returns why the landing ends, or "" to go on."""
        n = self.newton
        qn = n.norm(self.q)
        if not self.sel or self.resolves <= 0:
            return "resolves spent" if self.sel else "free"
        if self.cut:  # the lowered μ's step is cut by a landed pair's path: back up
            self.lo = self.mu
        elif qn < (1.0 - self.rtol) * self.radius and self.mu > 0:
            self.hi = self.mu
        elif qn > (1.0 + self.rtol) * self.radius:
            self.lo = self.mu
        else:
            return "on the radius"
        lo, hi, mu = self.lo, self.hi, self.mu
        dq = self.q
        y = self._apply(self.solve, dq)
        y = self._onto_rows(y, np.array(self.rows) @ y)  # −dq/dμ of the constrained step
        qy = float(dq @ y)
        trial = mu - (1.0 / qn - 1.0 / self.radius) * qn**3 / qy if qy > 0 else lo
        trial = trial if lo < trial < hi and not self.cut else 0.5 * (lo + hi)
        self.cut = False
        f = None
        rmat = np.array(self.rows)
        rk = rmat if self.keep is None else rmat[:, self.keep]
        while self.resolves > 0 and f is None:
            self.resolves -= 1
            f = self.factorise(trial, rk, self.rho)
            if f is None:
                self.lo, trial = trial, 0.5 * (trial + hi)
        if f is None:
            return "not definite"
        self.mu, self.solve, self.lowered = trial, f, True
        # (the penalty ρ‖Rq − r‖² vanishes on the constraints: the same constrained
        # minimiser, with M + μI + ρRᵀR definite where only the landed directions were not)
        self.p = -self._apply(self.solve, self.gz - self.rho * (
            rmat.T @ np.array([d + t for d, t in self.rhs])))
        self.cols = list(self._apply(self.solve, rmat.T).T)  # (all rows in one solve)
        try:
            self.q = self._constrained(self.p)
        except np.linalg.LinAlgError:
            return "singular"
        self.over = n.norm(self.q) > (1.0 + self.rtol) * self.radius
        if self.over:
            return ""  # (beyond the radius: not a candidate)
        self._candidate(on_radius=True)
        return ""

    def _next_pair(self):
        """The step is cut at α < 1: add the pair that limits it to the set and re-solve.
        Returns why the landing ends, or "" to go on."""
        s = self.system
        if len(self.chosen) >= self.landings:
            return "landings"
        lim = s.bound_limit
        if self.resolves > 0 and lim in self.chosen:  # a landed pair limits the step
            if full(self.a):
                self.a = 1.0  # (by rounding: the candidate keeps its α)
                return ""
            if self.lowered:  # by its path's curvature, after a lowered μ
                self.cut = True
                return ""
        if lim < 0 or lim in self.chosen:
            return "landed pair" if lim >= 0 else "reach"
        pair = Contacts(s, *self.start, 0.0, sel=np.array([lim]))
        r0, jc, jv = pair.rows(*self.start)
        gap = r0[0] - s.contact_distance
        # a contact in the well's outer part, projected already, settles onto the well's
        # minimum (holding or settling one in the inner part took more steps on strain
        # ramps); one in the inner part closes by its budget
        settle = self.projected and self.outer < gap < self.projected
        if gap > self.first:  # an approaching pair: lands, and joins the projection
            self.mask[lim] = True
            self.sel.append(lim)
        elif not (settle or 0.0 < gap < self.projected):
            return "contact"
        self.chosen.add(lim)
        row = pair.tdot(jc, jv, np.ones(1))
        if self.keep is not None:
            row[~self.keep] = 0.0
        self.rows.append(row)
        self.cols.append(self._apply(self.solve, row))
        if gap > self.first or settle:
            # a hair outside the well, so that rounding cannot cut the step at these pairs
            self.rhs.append((self.target - r0[0], 1e-9 * (r0[0] - self.target)))
        else:  # a contact closes by its budget, a hair less
            self.rhs.append((-self.fraction * gap, 1e-6 * self.fraction * gap))
        try:
            self.q = self._constrained(self.p)
        except np.linalg.LinAlgError:
            return "singular"
        self._candidate(on_radius=False)
        return ""

    def _candidate(self, on_radius):
        """Bound the step ``q`` and keep it when its model value is the lowest so far."""
        s, n = self.system, self.newton
        self.a, _ = s.step_bound(self.q, self.fraction, self.landing, self.projected,
                                 landed=self.mask)
        m = n.model_value(self.a * self.q)
        if m < self.best[5]:
            on = on_radius and full(self.a) and \
                n.norm(self.q) >= (1.0 - self.rtol) * self.radius
            self.best = (self.q, self.a, list(self.sel), len(self.chosen), bool(on), m,
                         s.bound_limit)
