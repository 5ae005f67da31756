"""Conduction models: the conductance g_k of one particle pair as a function of its surface gap.

A model is a small object with a ``threshold`` (Å; pairs whose surface gap d = |r| − 2R is not
strictly below it carry no current), a ``label`` (used in column names), a ``unit`` (of its
conductances) and ``__call__(gap_p) -> g_p`` on an array of gaps in Å.

* :class:`Threshold` — g_k = 1 (dimensionless: one contact) for d < distance; the paper's model
  (thresholds 0.6, 3, 10 and 100 nm).
* :class:`Simmons` — the low-voltage Simmons tunnelling conductance, siemens.
* :class:`Custom` — any callable g(d); a bare callable passed as ``conduction`` is wrapped in
  ``Custom(func)`` (threshold 3 nm).
"""
import numpy as np
from ase import units as _u

from ..errors import OverlapError, plain

#: Default tunnelling threshold, Å (3 nm, the paper's "reasonable maximum distance").
DEFAULT_THRESHOLD = 30.0


class GapError(OverlapError):
    """A conduction model got a surface gap it cannot evaluate (Simmons: d ≤ 0).

    Attributes ``index`` (position in the gap array the model was called with), ``gap`` (Å) and,
    when raised by the network builder, ``i``, ``j`` (atoms) and ``shift`` (periodic image of j).
    """

    def __init__(self, message, gap, index=None, i=None, j=None, shift=None, reason=None):
        ValueError.__init__(self, message)
        self.gap, self.index, self.shift = float(gap), index, shift
        self.reason = reason or message
        self.i = None if i is None else int(i)
        self.j = None if j is None else int(j)


def _gaps(gap_p):
    gap_p = np.asarray(gap_p, dtype=float)
    bad = np.flatnonzero(np.isnan(gap_p))
    if bad.size:
        raise ValueError(f"surface gap {bad[0]} is NaN")
    return gap_p


class Threshold:
    """Constant conductance g_k = 1 for every pair with surface gap strictly below ``distance``.

    Parameters
    ----------
    distance : float
        Tunnelling threshold, Å (the paper: 6, 30, 100 and 1000 Å; 30 Å = 3 nm by default).

    Conductances are dimensionless (unit ``"1"``: a count of contacts), so k̄ counts contacts
    per aggregate and σ̄ is in Å.  (Frames with overlapping particles never get here: the
    analysis refuses them, :class:`~ase_vdwcomposite.OverlapError`.)
    """

    unit = "1"

    def __init__(self, distance=DEFAULT_THRESHOLD):
        if not (np.isfinite(distance) and distance > 0):
            raise ValueError("Threshold distance must be a positive gap in Å, got "
                             f"{plain(distance)}")
        self.threshold = float(distance)

    @property
    def label(self):
        return f"threshold_{self.threshold / _u.nm:g}nm"

    @property
    def title(self):
        """For figures: ``"tunnelling threshold 3 nm"``."""
        return f"tunnelling threshold {self.threshold / _u.nm:g} nm"

    def __call__(self, gap_p):
        """g_k (dimensionless) for surface gaps ``gap_p`` (Å)."""
        return (_gaps(gap_p) < self.threshold).astype(float)

    def __repr__(self):
        return f"Threshold({self.threshold:g})"


class Simmons:
    """Low-voltage Simmons tunnelling conductance through a rectangular barrier.

    g(d) = A_c · e² √(2 m ΔE) / (h² d) · exp(−4π d √(2 m ΔE) / h)

    with e, m the electron charge and mass and h Planck's constant (CODATA 2014, as
    ``ase.units``).  This is the dimensionally correct form of the paper's equation (its
    exponent lacks √(2mΔE) and its prefactor the area/gap factor; docs/model.md §8).  The decay
    constant 4π√(2mΔE)/h is 10.25 nm⁻¹ at 1 eV and 20.49 nm⁻¹ at 4 eV.

    Parameters
    ----------
    barrier : float
        Tunnelling barrier ΔE, eV (the paper: 1 and 4 eV).
    area : float
        Contact area A_c, Å² (default 100 Å² = 1 nm²).  It scales every conductance alike, so
        only ratios of measures depend on it.
    threshold : float
        Pairs with a surface gap not below ``threshold`` (Å, default 30 Å) are left out.

    Conductances are in siemens.  A gap d ≤ 0 (touching or overlapping particles) raises
    :class:`GapError`; the network builder re-raises it naming the two atoms.
    """

    unit = "S"

    def __init__(self, barrier, area=100.0, threshold=DEFAULT_THRESHOLD):
        for name, value in (("barrier", barrier), ("area", area), ("threshold", threshold)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"Simmons {name} must be positive and finite, got {plain(value)}")
        self.barrier = float(barrier)
        self.area = float(area)
        self.threshold = float(threshold)
        p = np.sqrt(2.0 * _u._me * self.barrier * _u._e)               # √(2mΔE), kg m/s
        self.decay = 4.0 * np.pi * p / _u._hplanck * 1e-10              # 1/Å
        # A_c e² √(2mΔE) / h², in S·m; divided by d in m below
        self._prefactor_sm = self.area * 1e-20 * _u._e**2 * p / _u._hplanck**2

    @property
    def label(self):
        return f"simmons_{self.barrier:g}eV"

    @property
    def title(self):
        """For figures: ``"Simmons tunnelling, ΔE = 1 eV"``."""
        return f"Simmons tunnelling, ΔE = {self.barrier:g} eV"

    def __call__(self, gap_p):
        """g (S) for surface gaps ``gap_p`` (Å); 0 at and beyond ``threshold``."""
        gap_p = _gaps(gap_p)
        bad = np.flatnonzero(gap_p <= 0)
        if bad.size:
            k = int(bad[0])
            raise GapError(f"Simmons conductance needs a positive surface gap; gap {k} is "
                           f"{gap_p[k]:.6g} Å", gap_p[k], index=k,
                           reason="Simmons conductance needs a positive surface gap")
        g = self._prefactor_sm / (gap_p * 1e-10) * np.exp(-self.decay * gap_p)
        return np.where(gap_p < self.threshold, g, 0.0)

    def __repr__(self):
        return (f"Simmons(barrier={self.barrier:g}, area={self.area:g}, "
                f"threshold={self.threshold:g})")


class Custom:
    """A user function g(d) as a conduction model.

    Parameters
    ----------
    func : callable
        ``func(gap_p)`` with surface gaps in Å.  Called with a 1-D float array (of the pairs
        whose gap is below ``threshold``); a function that returns a scalar for an array is
        called once per gap instead.  Values must be finite and ≥ 0 (0: no conduction).
    threshold : float
        Largest gap considered, Å (default 30 Å): pairs at or beyond it carry no current.
    label : str, optional
        Column label (default ``func.__name__``).
    unit : str
        Unit of the conductances, for documentation and plots (default ``"g"``).
    """

    def __init__(self, func, threshold=DEFAULT_THRESHOLD, label=None, unit="g"):
        if not callable(func):
            raise TypeError(f"conduction must be a model or a callable g(d), got {func!r}")
        if not (np.isfinite(threshold) and threshold > 0):
            raise ValueError(f"threshold must be a positive gap in Å, got {plain(threshold)}")
        self.func = func
        self.threshold = float(threshold)
        self.label = label or getattr(func, "__name__", "custom")
        self.unit = unit

    def __call__(self, gap_p):
        gap_p = _gaps(gap_p)
        try:
            g = np.asarray(self.func(gap_p), dtype=float)
        except (TypeError, ValueError):  # a scalar function
            g = None
        if g is None or g.shape != gap_p.shape:
            g = np.array([float(self.func(x)) for x in gap_p]).reshape(gap_p.shape)
        bad = np.flatnonzero(~(np.isfinite(g) & (g >= 0)))
        if bad.size:
            k = int(bad[0])
            why = f"returned {float(g[k])!r}; conductances must be finite and >= 0"
            raise GapError(f"conduction function {self.label!r} {why} (gap {gap_p[k]:.6g} Å)",
                           gap_p[k], index=k, reason=f"the function {why}")
        return np.where(gap_p < self.threshold, g, 0.0)

    def __repr__(self):
        return f"Custom({self.label}, threshold={self.threshold:g})"


def as_conduction(conduction):
    """A conduction model from ``conduction``: None → ``Threshold(30 Å)``, a model (anything
    with ``threshold``, ``label`` and ``__call__``) as is, a plain callable → ``Custom``."""
    if conduction is None:
        return Threshold()
    if all(hasattr(conduction, a) for a in ("threshold", "label")) and callable(conduction):
        return conduction
    return Custom(conduction)
