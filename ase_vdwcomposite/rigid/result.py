"""What a minimisation returns: :class:`MinimiseResult`, one row of history per accepted step."""
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .equilibrium import CURVATURE_TOL


class HistoryRow(NamedTuple):
    """One accepted step: energy (eV), ‖g‖ (eV/Å), the step's fraction α of its trial (1:
    whole; the line search's t for L-BFGS; NaN for scipy's methods) and the trust radius after
    it (Å; NaN for the methods without one)."""
    energy: float
    gradient_norm: float
    alpha: float
    radius: float


@dataclass
class MinimiseResult:
    """Outcome of :func:`~ase_vdwcomposite.minimise`.

    ``status`` is ``"converged"`` (a verified minimum: ``converged`` and ``verified`` True),
    ``"step limit"`` or ``"no progress"``.  ``min_eigenvalue`` is the smallest eigenvalue of the
    reduced Hessian (outside the exact zero modes) checked at the returned state, eV/Å² (NaN
    when ‖g‖ never reached gtol there); ``escapes`` counts the steps taken along negative
    curvature from states with ‖g‖ ≤ gtol.
    """
    converged: bool
    status: str
    message: str
    gradient_norm: float    #: ‖g‖₂ at the returned state, eV/Å
    energy: float           #: eV
    nit: int                #: iterations (trial steps)
    nfev: int               #: energy + force evaluations
    nhev: int               #: Hessian evaluations
    method: str
    gtol: float
    wall_time: float        #: s
    min_gap: float = np.nan  #: smallest surface gap between aggregates at the end, Å
    history: list = field(default_factory=list)  #: a :class:`HistoryRow` per accepted step
    min_eigenvalue: float = np.nan  #: eV/Å², see above
    verified: bool = False  #: the returned state passed the minimum test
    escapes: int = 0        #: negative-curvature steps
    curvature_tol: float = CURVATURE_TOL  #: eV/Å²

    def __str__(self):
        lam = "" if not np.isfinite(self.min_eigenvalue) else \
            f", λ_min = {self.min_eigenvalue:.3g} eV/Å²"
        return (f"{self.method}: {self.status} after {self.nit} iterations ({self.nfev} "
                f"evaluations, {self.nhev} Hessians, {self.wall_time:.3g} s): ‖g‖ = "
                f"{self.gradient_norm:.3g} eV/Å (gtol {self.gtol:g}){lam}, "
                f"E = {self.energy:.10g} eV")

    @classmethod
    def start(cls, method, gtol, gradient_norm=np.nan, energy=np.nan):
        """An empty result of ``method`` (no iterations yet)."""
        return cls(False, "step limit", "", gradient_norm, energy, 0, 0, 0, method, gtol, 0.0)

    def stop(self, status, message, converged=False):
        """End with ``status``: ``converged`` marks a verified minimum."""
        self.status, self.message, self.converged = status, message, converged
        self.verified = converged
        return True

    def finished(self, gnorm, gtol, maxiter):
        """Record ‖g‖ and stop (True) when ‖g‖ ≤ gtol (status ``"gradient"``: the minimum
        test follows, :mod:`.handover`) or at the iteration limit."""
        self.gradient_norm = gnorm
        if gnorm <= gtol:
            self.status = "gradient"
            self.message = f"‖g‖ = {gnorm:.3g} ≤ gtol = {gtol:g} eV/Å (minimum test pending)"
            return True
        if self.nit >= maxiter:
            self.status = "step limit"
            self.message = f"step limit: {maxiter} iterations, ‖g‖ = {gnorm:.3g} eV/Å"
            return True
        return False
