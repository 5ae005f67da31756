"""``RigidNewton``: the rigid-body trust-region Newton method as an ``ase.optimize`` optimiser.

Drops into ASE scripts beside FIRE and BFGS::

    opt = RigidNewton(atoms, trajectory="relax.traj", logfile="-")
    opt.run(fmax=0.01)

``fmax`` is the convergence threshold on the 2-norm of the rigid-body gradient (eV/Å, torques
divided by the rotation length, see ``minimise.py``) — not ASE's largest atomic force.  As in
:func:`~ase_vdwcomposite.minimise`, the run ends only at a verified minimum: below ``fmax``
a state with negative curvature (a saddle, a plateau) is left along it.
"""
import time

from ase.optimize.optimize import Optimizer

from .minimise import blas_single_thread
from .newton import NewtonOptions, NewtonTrustRegion
from .system import RigidSystem


class RigidNewton(Optimizer):
    """Trust-region Newton over rigid-body coordinates, one accepted step per ``step()``.

    ``run(fmax=...)``: ``fmax`` (eV/Å) bounds the 2-norm of the whole rigid-body gradient
    (aggregate forces and torques / ``length``), not ASE's largest per-atom force; the run
    ends only at a verified minimum.  For ASE's own optimisers with a per-aggregate ``fmax``
    use :class:`~ase_vdwcomposite.rigid.RigidBodyFilter`.

    Parameters
    ----------
    atoms : ase.Atoms
        With a CompositeCalculator; aggregates from RigidAggregates or the tags.
    logfile, trajectory, append_trajectory :
        As for every ASE optimiser.
    length : float, optional
        Rotation length scale, Å (default: the particle radius).
    options : NewtonOptions, optional
        The method's settings (:class:`~ase_vdwcomposite.rigid.newton.NewtonOptions`):
        ``fraction`` of its gap a pair within the well may close in one step, the initial and
        largest trust radius (Å), ``max_rejections`` trial steps per ``step()`` before it gives
        up (the run then stops: no progress), ``curvature_tol`` of the minimum test (eV/Å²).
    """

    def __init__(self, atoms, logfile="-", trajectory=None, append_trajectory=False, *,
                 length=None, options=None, **kwargs):
        super().__init__(atoms, logfile=logfile, trajectory=trajectory,
                         append_trajectory=append_trajectory, **kwargs)
        self.system = RigidSystem(atoms, length)
        options = NewtonOptions() if options is None else options
        with blas_single_thread():
            self.newton = NewtonTrustRegion(self.system, options)
        self.max_rejections = int(options.max_rejections)
        self.curvature_tol = float(options.curvature_tol)
        self.stopped = None
        self.min_eigenvalue = float("nan")

    @property
    def gradient_norm(self):
        """‖g‖₂ of the current state, eV/Å."""
        return self.newton.gradient_norm

    def _saddle_direction(self):
        """The negative-curvature direction to leave along, when ‖g‖ ≤ fmax at a saddle."""
        if self.fmax is None or self.newton.gradient_norm > self.fmax:
            return None
        lam, vec = self.newton.lowest(self.curvature_tol)
        self.min_eigenvalue = lam
        return vec if lam < -self.curvature_tol - self.newton.uncertainty() else None

    def step(self):
        with blas_single_thread():
            direction = self._saddle_direction()
            for _ in range(self.max_rejections):
                if self.newton.step(direction):
                    break
            else:
                self.stopped = "no progress"
        self.system.write(self.optimizable.atoms if hasattr(self.optimizable, "atoms")
                          else self.system.atoms)

    def gradient_converged(self, gradient=None):
        if self.stopped:
            self.max_steps = self.nsteps  # ends the run: Dynamics.irun checks max_steps
        if self.newton.gradient_norm > self.fmax:
            return False
        with blas_single_thread():
            lam, _ = self.newton.lowest(self.curvature_tol)
        self.min_eigenvalue = lam
        return lam >= -self.curvature_tol

    def log(self, gradient=None):
        if self.logfile is None:
            return
        name = self.__class__.__name__
        if self.nsteps == 0:
            self.logfile.write(f"{' ' * len(name)}  {'Step':>4} {'Time':>8} {'Energy':>15}  "
                               f"{'|g| (eV/Å)':>12} {'radius (Å)':>11}\n")
        t = time.strftime("%H:%M:%S")
        self.logfile.write(f"{name}:  {self.nsteps:4d} {t:>8} {self.newton.energy:15.6f}  "
                           f"{self.newton.gradient_norm:12.6f} {self.newton.radius:11.4g}\n")

    def todict(self):
        d = super().todict()
        d.update(fraction=self.newton.fraction, length=self.system.length)
        return d

