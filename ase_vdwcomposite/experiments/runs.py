"""The members of the paper's ensembles: one strain run of one seed, one analysis of one run.

A :class:`StrainCase` is a parameter set (area fraction, protocol, bonds, minimiser); its runs
live in ``<out>/runs/<case.key>/seedNN.traj`` with a log beside each, so experiments that need
the same case (``strain``, ``stress-vs-resistivity`` and ``conduction-models`` all use the 30 %
runs) share them, and a rerun continues or skips them.  The member functions are module-level
so that worker processes and Dask workers can import them.
"""
import hashlib
import json
import numbers
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .. import units
from ..calculators.bonds import DEFAULT_BOND_AREA, DEFAULT_HORIZON
from ..calculators.composite import FAR_FIELD_TOL
from ..rigid.necks import NECK_STRENGTH

#: The paper's mixture: 25 aggregates of 15 particles and 25 of 5.
PAPER_MIXTURE = ((25, 15), (25, 5))
#: The paper's area fractions of the strain experiment.
FRACTIONS = (0.22, 0.26, 0.30, 0.38)
#: Volume fractions of the 3D strain experiment (``--dim 3``): the 5–20 vol % of carbon-black
#: composites of interest.  The paper's mixture places by RSA up to 15 %; 20 % is compressed
#: (:func:`~ase_vdwcomposite.build.composite`'s ``placement="auto"``).
FRACTIONS_3D = (0.05, 0.10, 0.15, 0.20)
#: The paper's model: its 800 nm cutoff with plain truncation (as LAMMPS truncates), the
#: calibrated bonds (``vdwcomposite paper --model paper``).
PAPER_MODEL = dict(cutoff=units.PAPER_CUTOFF, cutoff_mode="truncate", horizon=DEFAULT_HORIZON)
#: The paper's step counts: ramp, hold, release, hold (Δt = 1 s).
PAPER_STEPS = (20, 120, 20, 120)
#: StrainCase fields that the key leaves out at the value given here (the behaviour of a case
#: without the field), so that the runs of such cases keep their folders.
_LATER_FIELDS = {"start_gtol": None, "predictor": False, "neck_strength": None,
                 "cutoff_mode": "smooth"}


@dataclass(frozen=True)
class StrainCase:
    """One parameter set of the strain ensembles (every length in Å, times in s).

    fraction : area fraction of the structure (cell side from it, the paper's mixture)
    steps : ramp, hold, release, hold step counts of the paper's protocol (Δt = 1 s)
    strain : peak engineering strain (0.5: λ = 1.5, isochoric uniaxial)
    cutoff : van der Waals cutoff, Å, or ``"auto"`` (default: the smallest whose far-field
        force bound at the case's density is at most ``far_field_tol``, :meth:`cutoff_value`;
        the paper's model is :data:`PAPER_MODEL`)
    cutoff_mode : truncation at the cutoff, ``"smooth"`` (default), ``"shift"`` or
        ``"truncate"`` (the paper's and LAMMPS's; :mod:`~ase_vdwcomposite.potentials.cutoff`)
    far_field_tol : the ``"auto"`` cutoff's far-field force tolerance, eV/Å per particle
        (:data:`~ase_vdwcomposite.calculators.composite.FAR_FIELD_TOL`)
    area : bond cross-section a_b, Å²
        (:data:`~ase_vdwcomposite.calculators.bonds.DEFAULT_BOND_AREA`)
    horizon : bond horizon (centre distance), Å
    gtol : minimiser tolerance of every step, eV/Å (1e-3: the paper's 0.01 read as eV/nm;
        chosen by measurement, :data:`~ase_vdwcomposite.protocols.runner.STEP_GTOL`)
    method : minimiser method
    dim : 2 (the paper) or 3
    start_gtol : equilibrate the structure to a verified minimum with this ‖g‖ (eV/Å, at most
        :data:`~ase_vdwcomposite.protocols.runner.START_MAXITER` iterations) before the bonds
        are made; default :data:`~ase_vdwcomposite.rigid.minimise.DEFAULT_GTOL` (1e-5)
    predictor : ramp steps start from the linear response of the last equilibrium and hold
        steps from the Newton step (``run_strain(predictor=)``); False: the affine start and a
        fixed trust radius
    neck_strength : a neck carrying more than this force at a step's minimum yields, eV/Å
        (:data:`~ase_vdwcomposite.rigid.necks.NECK_STRENGTH`, 1e4 eV/Å); None: necks never
        yield (:mod:`~ase_vdwcomposite.protocols.yielding`)
    """
    fraction: float
    steps: tuple = PAPER_STEPS
    strain: float = 0.5
    cutoff: object = "auto"
    cutoff_mode: str = "smooth"
    far_field_tol: float = FAR_FIELD_TOL
    area: float = DEFAULT_BOND_AREA
    horizon: float = DEFAULT_HORIZON
    gtol: float = 1e-3
    method: str = "newton"
    dim: int = 2
    mixture: tuple = field(default=PAPER_MIXTURE)
    start_gtol: float = 1e-5
    predictor: bool = True
    neck_strength: float = NECK_STRENGTH

    def __post_init__(self):
        from ..calculators.composite import CompositeCalculator
        from ..errors import plain
        from ..protocols.schedule import Protocol, check_number
        from ..rigid.minimise import METHODS

        check_number("fraction", self.fraction, "", "an area/volume fraction", maximum=1.0)
        steps = tuple(self.steps) if isinstance(self.steps, (tuple, list)) else ()
        if len(steps) != 4 or any(isinstance(s, bool) or not isinstance(s, (int, float)) or
                                  int(s) != s or s < 1 for s in steps):
            raise ValueError(f"steps must be four step counts >= 1 (ramp, hold, release, "
                             f"hold), got {', '.join(map(plain, steps)) or repr(self.steps)}")
        check_number("strain", self.strain, "", "a peak engineering strain", minimum=-1.0)
        if self.cutoff != "auto":
            check_number("cutoff", self.cutoff, "Å", "a cutoff (centre distance)")
        for name, unit, what in (("far_field_tol", "eV/Å", "a force"),
                                 ("area", "Å²", "a bond cross-section"),
                                 ("horizon", "Å", "a bond horizon (centre distance)"),
                                 ("gtol", "eV/Å", "a gradient norm")):
            check_number(name, getattr(self, name), unit, what)
        if self.start_gtol is not None:
            check_number("start_gtol", self.start_gtol, "eV/Å", "a gradient norm")
        if self.neck_strength is not None:
            check_number("neck_strength", self.neck_strength, "eV/Å", "a force")
            object.__setattr__(self, "neck_strength", float(self.neck_strength))
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.dim not in (2, 3) or isinstance(self.dim, bool):
            raise ValueError(f"dim must be 2 or 3, got {plain(self.dim)}")
        if not isinstance(self.predictor, bool):
            raise TypeError(f"predictor must be True or False, got {self.predictor!r}")
        try:
            mixture = tuple(tuple(int(x) if isinstance(x, numbers.Integral) else x for x in m)
                            for m in self.mixture)
            ok = bool(mixture) and all(len(m) == 2 and all(
                isinstance(x, numbers.Integral) and not isinstance(x, bool) and x >= 1
                for x in m)
                for m in mixture)
        except TypeError:
            ok = False
        if not ok:
            raise ValueError(f"mixture must be (count, particles per aggregate) pairs of whole "
                             f"numbers >= 1, got {self.mixture!r}")
        object.__setattr__(self, "steps", tuple(int(s) for s in self.steps))
        for name in ("fraction", "strain", "area", "horizon", "gtol", "far_field_tol") + \
                (("cutoff",) if self.cutoff != "auto" else ()):
            object.__setattr__(self, name, float(getattr(self, name)))  # 4000 and 4000.0: one key
        object.__setattr__(self, "dim", int(self.dim))
        if self.start_gtol is not None:
            object.__setattr__(self, "start_gtol", float(self.start_gtol))
        object.__setattr__(self, "mixture", mixture)
        Protocol.paper(self.strain, 1.0, self.steps).check(self.dim)  # λ = 1 + strain > 0
        CompositeCalculator(radius=units.PAPER_RADIUS, **self.calculator)  # cutoff > 2R, mode

    @property
    def calculator(self):
        """The :class:`~ase_vdwcomposite.calculators.CompositeCalculator` parameters of the
        runs: the cutoff (Å or ``"auto"``), its mode and, for ``"auto"``, its tolerance."""
        out = {"cutoff": self.cutoff, "cutoff_mode": self.cutoff_mode}
        if self.cutoff == "auto":
            out["far_field_tol"] = self.far_field_tol
        return out

    def cutoff_value(self):
        """The cutoff the runs use, Å (``"auto"`` resolved at the case's particle density)."""
        from ..build.rsa import particle_measure
        from ..calculators.composite import CompositeCalculator

        density = self.fraction / particle_measure(units.PAPER_RADIUS, self.dim)
        return CompositeCalculator(**self.calculator).cutoff_at(density, self.dim)

    @property
    def key(self):
        """Folder name: the fraction, plus a hash of every other setting (so that a changed
        setting never reuses runs made with another)."""
        d = asdict(self)
        for name, absent in _LATER_FIELDS.items():  # (at that value: the key without it)
            if d[name] == absent:
                del d[name]
        if self.cutoff != "auto":  # (the tolerance only shapes an "auto" cutoff)
            del d["far_field_tol"]
        digest = hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:8]
        return f"f{self.fraction:.2f}-{digest}"

    def todict(self):
        return asdict(self)

    @property
    def fraction_name(self):
        """"area fraction" (2D) or "volume fraction" (3D), for reports and figures."""
        return "volume fraction" if self.dim == 3 else "area fraction"

    def describe_cutoff(self):
        """"cutoff 800 nm (truncate)", or for ``"auto"`` the resolved value and its rule."""
        value = f"cutoff {self.cutoff_value() / units.nm:g} nm ({self.cutoff_mode}"
        if self.cutoff == "auto":
            return value + f"; auto: far field ≤ {self.far_field_tol:g} eV/Å a particle)"
        return value + ")"

    def describe(self):
        start = "" if self.start_gtol is None else \
            f", start a verified minimum to {self.start_gtol:g} eV/Å"
        return (f"area fraction {self.fraction:.2f}, steps {'/'.join(map(str, self.steps))}, "
                f"peak strain {self.strain:g}, {self.describe_cutoff()}, bond area "
                f"{self.area:.3g} Å², horizon {self.horizon:g} Å, gtol {self.gtol:g} eV/Å, "
                f"{self.method}{start}, necks "
                + ("never yield" if self.neck_strength is None else
                   f"yield above {self.neck_strength:g} eV/Å"))


def run_path(out, case, seed):
    """Trajectory of ``seed`` of ``case`` under the output folder ``out``."""
    return Path(out) / "runs" / case.key / f"seed{int(seed):02d}.traj"


def strain_member(traj, case, seed):
    """Build the structure of ``seed`` and run (or continue) the strain protocol of ``case``
    (a dict of :class:`StrainCase` fields) into ``traj``; progress goes to ``traj``'s
    ``.log``.  Returns a JSON summary of the run."""
    from ..build import composite
    from ..frames import read_frame, readable_frames
    from ..protocols.runner import resume_strain, run_strain
    from ..protocols.schedule import Protocol

    case = StrainCase(**case)
    traj = Path(traj)
    traj.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with open(traj.with_suffix(".log"), "a") as log:
        try:
            if traj.exists() and readable_frames(traj):
                res = resume_strain(traj, progress=log)
            else:
                atoms = composite([list(m) for m in case.mixture], radius=units.PAPER_RADIUS,
                                  fraction=case.fraction, dim=case.dim, seed=int(seed))
                protocol = Protocol.paper(case.strain, 1.0, case.steps)
                # frame 0 is the start equilibrated to case.start_gtol (one minimisation)
                res = run_strain(atoms, traj, protocol, horizon=case.horizon, area=case.area,
                                 calculator=case.calculator, gtol=case.gtol,
                                 method=case.method, progress=log,
                                 start_gtol=case.start_gtol, predictor=case.predictor,
                                 neck_strength=case.neck_strength)
        except Exception as err:  # the log says why the run ended (the frames stay)
            notes = "".join(f" ({n})" for n in getattr(err, "__notes__", []))
            print(f"failed: {type(err).__name__}: {err}{notes}", file=log)
            raise
        print(res, file=log)
    first = read_frame(traj, 0, rigid=False).info
    start = dict(converged=bool(first["converged"]), gradient_norm=float(first["gradient_norm"]),
                 nit=int(first["nit"]), wall_time=float(first["minimise_time"]))
    if not res.complete:
        raise RuntimeError(f"{traj}: the run stopped at frame {res.frames}")
    return dict(traj=str(traj), frames=res.frames, steps_run=res.steps_run,
                wall_time=time.perf_counter() - t0,
                start_equilibration=start)


def stopped_at(traj):
    """Where the strain run in ``traj`` stands: ``frames`` (readable frames kept, 0 if none),
    ``step`` (the step that comes next: the one that failed, 0 for the start, None when the
    protocol is complete), ``nsteps``, ``time`` (s) and ``strain`` of that step;
    ``error_reading`` instead when the file cannot be read."""
    from ..frames import read_frame, readable_frames
    from ..protocols.runner import RunSettings

    traj = Path(traj)
    where = dict(frames=0, step=0, nsteps=None, time=0.0, strain=0.0)
    try:
        n = readable_frames(traj) if traj.is_file() else 0
        if n:
            last = read_frame(traj, n - 1, rigid=False, state=True)
            prot = RunSettings.fromdict(last.info["strain_run"]).protocol
            step = n if n <= prot.nsteps else None
            where.update(frames=n, step=step, nsteps=prot.nsteps,
                         time=None if step is None else float(prot.time(step)),
                         strain=None if step is None else float(prot.strain(step)))
    except (OSError, ValueError, KeyError) as err:  # an unreadable file: say so, no more
        where.update(step=None, error_reading=f"{type(err).__name__}: {err}")
    return where


def analysis_member(traj, csv, models):
    """Analyse every frame of ``traj`` under the conduction ``models`` (dict label → model)
    and write the table to ``csv``.  Returns a JSON summary."""
    from ..analysis import analyze_trajectory

    t0 = time.perf_counter()
    table = analyze_trajectory(traj, conduction=models)
    Path(csv).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(str(csv) + ".tmp")
    table.write_csv(tmp)
    tmp.replace(csv)
    return dict(csv=str(csv), rows=len(table), wall_time=time.perf_counter() - t0)


# --- warm-ups: the members' numba kernels compiled once, split over two workers --------------
def warm_strain(case):
    """Compile the kernels of a strain run (pair sum, Hessian, minimiser, bonds, deformation)
    with a 4-step run of 8 random-walk aggregates: no DLA, which :func:`warm_build` compiles
    meanwhile in another worker.  ``case``: a :class:`StrainCase` dict."""
    import tempfile

    from ..build.simple import random_composite
    from ..protocols.runner import run_strain
    from ..protocols.schedule import Protocol

    case = StrainCase(**case)
    atoms = random_composite([5] * 8, radius=units.PAPER_RADIUS, area_fraction=case.fraction,
                             dim=case.dim, seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        run_strain(atoms, Path(tmp) / "warm.traj", Protocol.paper(case.strain, 1.0, (1, 1, 1, 1)),
                   horizon=case.horizon, area=case.area, calculator=case.calculator,
                   gtol=case.gtol, method=case.method, progress=False,
                   start_gtol=case.start_gtol, predictor=case.predictor,
                                 neck_strength=case.neck_strength)


def warm_build(case):
    """Compile the kernels of the DLA build and of the network analysis: a small
    :func:`~ase_vdwcomposite.build.composite`, and the analysis of four particles on a square
    lattice whose contacts wind around the cell (a periodic, biconnected network)."""
    from ase import Atoms

    from ..analysis.trajectory import analyze_frames
    from ..build import composite

    case = StrainCase(**case)
    composite([(2, 5)], radius=units.PAPER_RADIUS, fraction=case.fraction, dim=case.dim, seed=1)
    a = 2 * units.PAPER_RADIUS + 1.0 * units.nm
    dim = case.dim
    corners = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)] if dim == 2 else \
        [(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    lattice = Atoms("C" * len(corners), positions=[[a * x for x in c] for c in corners],
                    cell=[2 * a, 2 * a, 2 * a if dim == 3 else a], pbc=(True, True, dim == 3),
                    tags=range(len(corners)))
    lattice.info.update(radius=units.PAPER_RADIUS, dimension=dim)
    analyze_frames([lattice])
