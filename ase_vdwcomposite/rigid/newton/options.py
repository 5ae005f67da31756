"""The settings of the rigid-body minimiser, in one frozen object.

:class:`NewtonOptions` is passed to :func:`~ase_vdwcomposite.minimise` (``options=``),
:class:`~ase_vdwcomposite.RigidNewton` and :class:`.NewtonTrustRegion`, as ASE's optimisers take
their settings in the constructor.  Change a setting with ``dataclasses.replace(options, ...)``
or ``NewtonOptions(landings=0)``; nothing is read from module state at run time.  The defaults
are the measured ones of docs/minimiser.md.
"""
from dataclasses import dataclass

import numpy as np

from ...errors import plain
from ..equilibrium import CURVATURE_TOL, DENSE_LIMIT

#: The first trust radius by default, and where ``trust_radius=None`` finds no Newton step, Å.
TRUST_RADIUS = 10.0


@dataclass(frozen=True)
class NewtonOptions:
    """Settings of :func:`~ase_vdwcomposite.minimise` (units in brackets).

    Step bound and trust region
        ``fraction``: a pair within the van der Waals well may close by this fraction of its
        gap in one step, one farther out onto the well's minimum (0 < fraction < 1).
        ``trust_radius`` [Å]: the first trust radius; None: the length of the Newton step when
        the start's model is positive definite (a start near a minimum), else 10 Å.
        ``max_trust_radius`` [Å].  ``max_rejections``: rejected trial steps in a row after
        which the run stops (no progress).  ``radius_memory``, ``radius_relax``: after a
        rejected step of length L a large scene's radius regrows to radius_memory·L at most,
        relaxed by radius_relax per step accepted at that cap (:func:`.radius.next_radius`).

    Subproblem
        ``subproblem_rtol``: relative tolerance of ‖p‖ = Δ.  ``sparse``: the model as a sparse
        matrix with the translations pinned (True), dense (False), or chosen (None) from
        ``sparse_newton`` coordinates on when the reduced Hessian fills at most
        ``sparse_density`` of its entries.  ``single_precision``: a large scene factorises its
        dense subproblem in single precision and refines in double.

    Landings (:mod:`.landing`)
        ``landings``: approaching pairs a step may land on the well (0: the step stops where
        the first one lands).  ``landing_resolves``: factorisations a large scene's landing step
        may spend lowering μ onto the trust radius.  ``landing_penalty``: the penalty on the
        landed pairs' distances in those factorisations, × μ.

    Large scenes
        ``large_scene``: coordinates from which a scene is large (landed steps lower μ, the
        radius remembers rejections, single precision).  ``convex_approach`` [eV/Å]: while
        ‖g‖ exceeds it, a large scene's model drops the negative radial curvature of pairs that
        are not contacts (0: never).  ``model_curvature`` [eV/Å²]: that model also drops the
        pairs whose |U'/r| and |U''| are both at most this (0: none).

    Minimum test (:mod:`..equilibrium`)
        ``curvature_tol`` [eV/Å²]: the negative-curvature tolerance.  ``dense_limit``:
        coordinates up to which the test and ``method="auto"``'s Newton are dense.
        ``max_escapes``: negative-curvature steps of one minimisation at most.
        ``polish_limit``: Newton steps that try to resolve a negative curvature within the
        Hessian's uncertainty before it is followed as a real one.

    Curved steps (:mod:`.contacts`)
        ``sparse_contacts``: contacts beyond which J Jᵀ is factorised as a sparse matrix.
        ``project_iterations``: Gauss–Newton iterations of the projection at most (three times
        as many with a sparse factor, whose later corrections are conjugate-gradient solves).
        ``krylov_rtol``, ``krylov_iterations``: their relative tolerance and iteration limit.
        ``project_tolerance`` [Å]: the residual of the projected contact distances that ends
        the projection.
    """
    fraction: float = 0.1
    trust_radius: float | None = TRUST_RADIUS
    max_trust_radius: float = 1e4
    max_rejections: int = 60
    radius_memory: float = 0.7
    radius_relax: float = 1.25
    subproblem_rtol: float = 0.1
    sparse: bool | None = None
    sparse_newton: int = 2000
    sparse_density: float = 0.03
    single_precision: bool = True
    landings: int = 64
    landing_resolves: int = 4
    landing_penalty: float = 10.0
    large_scene: int = 600
    convex_approach: float = 1.0
    model_curvature: float = 1e-8
    curvature_tol: float = CURVATURE_TOL
    dense_limit: int = DENSE_LIMIT
    max_escapes: int = 200
    polish_limit: int = 30
    sparse_contacts: int = 400
    project_iterations: int = 8
    krylov_rtol: float = 1e-4
    krylov_iterations: int = 50
    project_tolerance: float = 1e-8

    def __post_init__(self):
        if not 0 < self.fraction < 1:
            raise ValueError(f"fraction must lie in (0, 1), got {plain(self.fraction)}")
        if self.trust_radius is not None and not (np.isfinite(self.trust_radius)
                                                  and self.trust_radius > 0):
            raise ValueError(f"trust_radius must be a positive length in Å or None, got "
                             f"{plain(self.trust_radius)}")
        if not self.max_trust_radius > 0:
            raise ValueError(f"max_trust_radius must be a positive length in Å, got "
                             f"{plain(self.max_trust_radius)}")
        if not (np.isfinite(self.curvature_tol) and self.curvature_tol > 0):
            raise ValueError(f"curvature_tol must be a positive curvature in eV/Å², got "
                             f"{plain(self.curvature_tol)}")
        for name in ("max_rejections", "landings", "landing_resolves", "large_scene",
                     "dense_limit", "max_escapes", "polish_limit", "sparse_contacts",
                     "project_iterations", "krylov_iterations", "sparse_newton"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 0:
                raise ValueError(f"{name} must be a whole number ≥ 0, got {plain(value)}")
        for name in ("radius_memory", "radius_relax", "subproblem_rtol", "sparse_density",
                     "landing_penalty", "convex_approach", "model_curvature", "krylov_rtol",
                     "project_tolerance"):
            value = getattr(self, name)
            if not (value >= 0):  # (inf allowed: radius_memory = inf is plain doubling)
                raise ValueError(f"{name} must be ≥ 0, got {plain(value)}")
