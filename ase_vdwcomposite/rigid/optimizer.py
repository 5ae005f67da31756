"""``RigidNewton``: the rigid-body trust-region Newton method as an ``ase.optimize`` optimiser.

Drops into ASE scripts beside FIRE and BFGS::

    opt = RigidNewton(atoms, trajectory="relax.traj", logfile="-")
    opt.run(fmax=0.01)

``fmax`` is the convergence threshold on the 2-norm of the rigid-body gradient (eV/Å, torques
divided by the rotation length, see ``minimise.py``) — not ASE's largest atomic force.
"""
import time

from ase.optimize.optimize import Optimizer

from .minimise import NewtonTrustRegion, blas_single_thread
from .system import RigidSystem


class RigidNewton(Optimizer):
    """Trust-region Newton over rigid-body coordinates, one accepted step per ``step()``.

    Parameters
    ----------
    atoms : ase.Atoms
        With a CompositeCalculator; aggregates from RigidAggregates or the tags.
    logfile, trajectory, append_trajectory :
        As for every ASE optimiser.
    length : float, optional
        Rotation length scale, Å (default: the particle radius).
    fraction : float
        Largest fraction of a pair's gap one step may close (default 0.5).
    trust_radius, max_trust_radius : float
        Initial and largest trust radius, Å.
    max_rejections : int
        Trial steps per ``step()`` before it gives up (the run then stops: no progress).
    """

    def __init__(self, atoms, logfile="-", trajectory=None, append_trajectory=False, *,
                 length=None, fraction=0.5, trust_radius=10.0, max_trust_radius=1000.0,
                 max_rejections=60, **kwargs):
        super().__init__(atoms, logfile=logfile, trajectory=trajectory,
                         append_trajectory=append_trajectory, **kwargs)
        self.system = RigidSystem(atoms, length)
        with blas_single_thread():
            self.newton = NewtonTrustRegion(self.system, fraction, trust_radius,
                                            max_trust_radius)
        self.max_rejections = int(max_rejections)
        self.stopped = None

    @property
    def gradient_norm(self):
        """‖g‖₂ of the current state, eV/Å."""
        return self.newton.gradient_norm

    def step(self):
        with blas_single_thread():
            for _ in range(self.max_rejections):
                if self.newton.step():
                    break
            else:
                self.stopped = "no progress"
        self.system.write(self.optimizable.atoms if hasattr(self.optimizable, "atoms")
                          else self.system.atoms)

    def gradient_converged(self, gradient=None):
        if self.stopped:
            self.max_steps = self.nsteps  # ends the run: Dynamics.irun checks max_steps
        return self.newton.gradient_norm <= self.fmax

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

