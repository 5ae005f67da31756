"""Quasi-static equilibrium of rigid aggregates: energy minimisation over rigid-body coordinates,
stopped only at a verified local minimum.

Coordinates and gradient: per aggregate the centre (Å) and the rotation scaled by a length L
(default the particle radius R), so g = (−F_a, −τ_a / L) is in eV/Å and ‖g‖₂ is taken over the
whole system.  ``converged`` means a verified minimum (:mod:`.equilibrium`): ‖g‖₂ ≤ gtol *and*
no negative curvature beyond −``curvature_tol`` apart from the exact zero modes.  A state with a
small gradient at a saddle or on a plateau is left along its negative curvature.

The paper's gtol (0.01, no unit) read as eV/nm is our 1e-3 eV/Å.  The default gtol,
:data:`DEFAULT_GTOL`, is the tolerance at which k̄ and log10 ρ̄ agree with the verified minimum
of the same start on every start of ``benchmarks/bench_equilibrium.py`` (see
``docs/minimiser.md``); a looser gtol stops early on the flat tail of the potential.

Methods (``method=``):

* ``"newton"`` (``"auto"`` picks it up to :attr:`.NewtonOptions.dense_limit` coordinates):
  trust-region Newton on the analytic reduced Hessian with curved steps (:mod:`.newton`).
* ``"lbfgs"``: limited-memory BFGS with a backtracking (Armijo) line search whose first trial
  is capped by the step bound (:mod:`.lbfgs`).
* ``"trust-exact"``, ``"trust-krylov"``, ``"trust-ncg"``: scipy's trust-region methods on the
  same coordinates, the step bound applied as a barrier (:mod:`.scipy_adapter`).

The gradient methods end with the same test (:mod:`.handover`).  Every setting is a field of
:class:`.NewtonOptions`, passed as ``options=``.
"""
import time

import numpy as np
from threadpoolctl import ThreadpoolController

from ..errors import plain
from .handover import gradient_then_test
from .newton import NewtonOptions, NewtonTrustRegion
from .system import RigidSystem

_CONTROLLER = []

#: Default gtol of :func:`minimise`, eV/Å (see the module docstring).
DEFAULT_GTOL = 1e-5

METHODS = ("auto", "newton", "lbfgs", "trust-exact", "trust-krylov", "trust-ncg")


def blas_single_thread():
    """Context limiting BLAS to one thread (the controller, whose library scan costs ~2 ms, is
    made once)."""
    if not _CONTROLLER:
        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0].limit(limits=1, user_api="blas")


def minimise(atoms, gtol=DEFAULT_GTOL, method="auto", maxiter=10000, *, length=None,
             options=None, callback=None, trial_callback=None):
    """Minimise the energy of ``atoms`` over the rigid-body coordinates of its aggregates, to a
    verified local minimum.

    Parameters
    ----------
    atoms : ase.Atoms
        With a :class:`~ase_vdwcomposite.CompositeCalculator` (whose pair list bounds every
        step: no overlap, contacts followed), or any ASE calculator with forces and the
        property ``hessian`` (e.g. an ASE ``SumCalculator``; steps are then bounded by the trust
        radius only).  Aggregates from the attached :class:`~ase_vdwcomposite.RigidAggregates`
        or the tags.  Updated in place.
    gtol : float
        ‖g‖₂ ≤ gtol, eV/Å (torques divided by ``length``), is the first half of the test
        (default :data:`DEFAULT_GTOL`); the second is the curvature test.
    method : str
        One of :data:`METHODS` (default ``"auto"``: ``"newton"`` up to
        ``options.dense_limit`` coordinates, ``"lbfgs"`` beyond).
    maxiter : int
        Iteration limit (then ``status == "step limit"``).
    length : float, optional
        Rotation length scale L, Å (default: the particle radius).
    options : NewtonOptions, optional
        The minimiser's settings (:class:`~ase_vdwcomposite.rigid.newton.NewtonOptions`): the
        step bound's ``fraction``, the trust radius, the curvature tolerance of the test, …
    callback : callable, optional
        ``callback(system, result_so_far)`` after every accepted step.
    trial_callback : callable, optional
        ``trial_callback(newton)`` after every trial step of the Newton method, accepted or
        not, with the :class:`~ase_vdwcomposite.rigid.newton.NewtonTrustRegion`
        (``newton.last_step``, a :class:`~ase_vdwcomposite.rigid.newton.TrialStep`, says what
        limited the step; ``benchmarks/profile_newton.py``).

    Returns
    -------
    MinimiseResult

    Raises :class:`~ase_vdwcomposite.OverlapError` before any work when the start overlaps.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if not (np.isfinite(gtol) and gtol > 0):
        raise ValueError(f"gtol must be a positive gradient norm in eV/Å, got {plain(gtol)}")
    if int(maxiter) < 0:
        raise ValueError(f"maxiter must be >= 0, got {plain(maxiter)}")
    options = NewtonOptions() if options is None else options
    if not isinstance(options, NewtonOptions):
        raise TypeError(f"options must be a NewtonOptions, got {type(options).__name__}")
    system = RigidSystem(atoms, length)
    maxiter = int(maxiter)
    t0 = time.perf_counter()
    if method == "auto":
        method = "newton" if system.ndof <= options.dense_limit else "lbfgs"
        label = "auto"
    else:
        label = method
    # the dense algebra is small: BLAS threads only contend (7× slower eigh on 2 busy cores)
    with blas_single_thread():
        if method == "newton":
            res = NewtonTrustRegion(system, options).run(gtol, maxiter, None, callback,
                                                         trial_callback)
        else:
            res = gradient_then_test(system, method, gtol, maxiter, options, callback,
                                     trial_callback)
    res.method = label if label == method else f"{label} ({method})"
    system.write()
    res.wall_time = time.perf_counter() - t0
    res.nfev, res.nhev = system.nevaluations, system.nhessians
    res.min_gap = system.smallest_gap()
    res.curvature_tol = float(options.curvature_tol)
    return res
