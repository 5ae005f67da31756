"""The strain runner: one trajectory frame per time step of a :class:`~.schedule.Protocol`.

**The runner** (:func:`run_strain`).  Frame 0 is the start: the structure (van der Waals
equilibrated first unless told otherwise) with fresh bonds at t = 0.  Step k = 1 … n then

1. opens the step [t_{k−1}, t_k] on the bond state of frame k − 1 (history frozen);
2. deforms the cell to ``reference_cell @ F(s_k).T`` with rigid aggregates
   (:func:`~.deformation.deform`: centres follow the cell, orientations kept, then the
   predicted non-affine motion of the linear response, :mod:`.response`; pairs left too close
   are separated; a jammed step is split in halves with a minimisation at ``RELAX_GTOL`` ×
   gtol between them); a hold step leaves the cell alone;
3. minimises the energy (vdW + the bonds' incremental potential) over the rigid-body
   coordinates (:func:`~ase_vdwcomposite.minimise`);
4. closes the step — :func:`~ase_vdwcomposite.calculators.bonds.advance` updates the internal
   variables exactly at the minimised strains — and appends frame k.

**A step is a function of the previous frame alone**: the runner reads frame k − 1 back from
the trajectory, rebuilds the atoms, the rigid-aggregate constraint and a fresh calculator from
it, and runs the step.  An interrupted run (``kill -9`` at any moment) therefore resumes from its
file (:func:`resume_strain`, ``vdwcomposite strain --resume``) and produces bit-for-bit the
frames an uninterrupted run writes — only ``minimise_time`` (wall clock) differs.  A last frame
that cannot be read (a truncated file) is dropped with a warning before resuming.

**Frames** are defined in :mod:`ase_vdwcomposite.frames`: the step's scalars in ``info``
(:data:`~ase_vdwcomposite.frames.FIELDS`, e.g. ``bond_stress_sum``, the paper's Σ_b |σ_b| in
eV/Å³, beside the calculator's virial ``stress``), the calculator results, and the step's state
— bond state and run settings — stored binary beside the atoms.
"""
import functools
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from ase.calculators.calculator import all_changes
from ase.io import Trajectory

from .. import frames, units
from ..calculators.bonds import (DEFAULT_BOND_AREA, DEFAULT_HORIZON, BondState, advance,
                                 create_bonds)
from ..calculators.composite import CompositeCalculator
from ..potentials.everaers import Everaers
from ..rigid.constraint import RigidAggregates, scene_of
from ..potentials.prony import Prony
from ..rigid.minimise import DEFAULT_GTOL, METHODS, blas_single_thread, minimise
from ..rigid.newton import NewtonOptions
from ..rigid.newton.options import TRUST_RADIUS
from .deformation import JammedError, Separation, deform, deformed_cell
from ..frames import readable_frames
from . import response
from ..errors import plain
from .schedule import Protocol, check_number
from .yielding import settle
from ..rigid.necks import NECK_STRENGTH, neck_loads
from ..geometry import Scene, particle_radius
from ..neighbours import NeighbourList

FORMAT = "ase_vdwcomposite.strain/2"
#: Formats :meth:`RunSettings.fromdict` reads (1: the state as JSON in ``info``).
FORMATS = ("ase_vdwcomposite.strain/1", FORMAT)
#: Default ‖g‖ tolerance of every step, eV/Å: the paper's 0.01 read as eV/nm.  Measured
#: (docs/strain.md, benchmarks/bench_step_tolerance.py): every step a verified minimum, the
#: phenomena at 30 and 38 % (20 seeds) at gtol 1e-2, 1e-3, 1e-4 are within 0.3 standard
#: errors of 1e-5's, and tightening beyond 1e-3 changes nothing while 1e-2 → 1e-3 moves them
#: by up to 0.15 errors, for the same cost (Newton converges quadratically at a minimum).
STEP_GTOL = 1e-3
#: Tolerance of the minimisations between the halves of a split deformation, × gtol.
RELAX_GTOL = 10.0
#: Iteration limit of the start's equilibration at least (from a random structure).
START_MAXITER = 30000



# --- settings of a run ---------------------------------------------------------------------------
@dataclass(frozen=True)
class RunSettings:
    """What a run needs besides the previous frame (stored in every frame as ``strain_run``)."""
    protocol: Protocol
    reference_cell: tuple          #: the cell at step 0, Å (3 × 3)
    calculator: dict = field(default_factory=dict)  #: CompositeCalculator parameters
    gtol: float = STEP_GTOL        #: eV/Å
    method: str = "newton"
    maxiter: int = 10000
    #: A ramp step starts from the linear response of the previous equilibrium
    #: (``response.py``) and a hold step's minimisation from the Newton step; settings stored
    #: without this field read back False.
    predictor: bool = True
    #: A neck carrying more than this at a step's minimum yields (:mod:`.yielding`), eV/Å;
    #: None: necks never yield.
    neck_strength: float = NECK_STRENGTH

    def todict(self):
        return dict(format=FORMAT, protocol=self.protocol.todict(),
                    reference_cell=np.array(self.reference_cell, dtype=float),
                    calculator=json.dumps(self.calculator, sort_keys=True), gtol=self.gtol,
                    method=self.method, maxiter=self.maxiter, nsteps=self.protocol.nsteps,
                    predictor=self.predictor,
                    neck_strength=-1.0 if self.neck_strength is None else self.neck_strength)

    @classmethod
    def fromdict(cls, d):
        if d.get("format") not in FORMATS:
            raise ValueError(f"not a strain-run frame (format {d.get('format')!r}, expected "
                             f"{FORMAT!r})")
        return cls(Protocol.fromdict(d["protocol"]),
                   tuple(map(tuple, np.asarray(d["reference_cell"], dtype=float))),
                   json.loads(d["calculator"]), float(d["gtol"]), d["method"],
                   int(d["maxiter"]), bool(d.get("predictor", False)),
                   _strength(d.get("neck_strength", NECK_STRENGTH)))

    def same_as(self, other):
        return json.dumps(_plain(self.todict()), sort_keys=True) == \
            json.dumps(_plain(other.todict()), sort_keys=True)


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def _calculator_parameters(calculator):
    """Plain JSON-able parameters of a CompositeCalculator (or a dict of them)."""
    if calculator is None:
        return {}
    p = dict(calculator.parameters) if isinstance(calculator, CompositeCalculator) \
        else dict(calculator)
    unknown = [k for k in p if k not in CompositeCalculator.default_parameters]
    if unknown:
        raise TypeError(f"unknown CompositeCalculator parameter {unknown[0]!r}")
    return {k: (None if v is None else (float(v) if not isinstance(v, str) else v))
            for k, v in p.items()}


# --- frames ------------------------------------------------------------------------------------
def _strength(stored):
    """A stored neck strength (−1: necks never yield) as :attr:`RunSettings.neck_strength`."""
    return None if float(stored) < 0 else float(stored)


def _settings(atoms, protocol, calculator, gtol, method, maxiter, predictor=True,
              neck_strength=NECK_STRENGTH):
    """The settings of a run on ``atoms`` (its cell is the reference cell; the calculator's
    radius defaults to ``atoms.info['radius']``)."""
    params = _calculator_parameters(calculator)
    if "radius" not in params and "radius" in atoms.info:
        params["radius"] = float(atoms.info["radius"])
    return RunSettings(protocol, tuple(map(tuple, atoms.cell.array)), params, float(gtol),
                       method, int(maxiter), bool(predictor),
                       None if neck_strength is None else float(neck_strength))


def _evaluated(atoms):
    """The particle forces of ``atoms``, eV/Å, from one evaluation of every property a frame
    stores (energy, forces, stress; kept by the calculator for the frame: get_* would make one
    evaluation each)."""
    calc = atoms.calc
    if calc.check_state(atoms) or not {"energy", "forces", "stress"} <= calc.results.keys():
        calc.calculate(atoms, ["energy", "forces", "stress"], all_changes)
    return calc.results["forces"]


def _record(atoms, calc, state_after, step, settings, res, sep, yields=()):
    """The frame of a finished step (or of the start, step 0); ``yields``: the necks that
    yielded in it.  ``calc`` is ``atoms.calc``."""
    _evaluated(atoms)
    # the results belong to the atoms now (checked once above): read without a state check
    terms = calc.get_energy_terms()
    bonds = calc.get_bond_results()
    dim = state_after.dim
    prot = settings.protocol
    f3 = np.eye(3)
    f3[:dim, :dim] = prot.gradient(step, dim)
    info = dict(step=int(step), time=float(prot.time(step)), strain=prot.strain(step),
                stretch=1.0 + prot.strain(step), deformation_gradient=f3,
                energy_vdw=float(terms.get("vdw", 0.0)),
                energy_bonds=float(terms.get("bonds", 0.0)),
                elastic_energy=float(bonds["elastic_energy"]),
                bond_stress_sum=float(bonds["stress_sum"]), nbonds=int(state_after.nbonds),
                gtol=float(settings.gtol),
                nit=int(res.nit) if res is not None else 0,
                nfev=int(res.nfev) if res is not None else 0,
                gradient_norm=float(res.gradient_norm) if res is not None else float("nan"),
                converged=bool(res.converged) if res is not None else False,
                minimise_status=res.status if res is not None else "not run",
                minimise_time=float(res.wall_time) if res is not None else 0.0,
                separation_pairs=int(sep.pairs) if sep is not None else 0,
                separation_shift=float(sep.max_shift) if sep is not None else 0.0,
                deform_increments=int(sep.increments) if sep is not None else 0,
                necks_yielded=len(yields),
                bonds=state_after.todict(), strain_run=settings.todict())
    # forces: the residual after the rigid projection (what ASE's fmax judges); the particle
    # forces beside them in info
    info[frames.PARTICLE_FORCES] = calc.get_forces()
    energy = float(calc.get_potential_energy())
    results = dict(energy=energy, free_energy=energy,
                   forces=frames.residual_forces(atoms, info[frames.PARTICLE_FORCES]),
                   stress=calc.get_stress())
    return frames.frame(atoms, info, results)


def _well_gap(params):
    """Surface gap of the Everaers well for calculator parameters ``params``, Å."""
    p = dict(CompositeCalculator.default_parameters) | dict(params)
    radius = units.PAPER_RADIUS if p["radius"] is None else p["radius"]
    return _well_gap_of(float(radius), float(p["sigma"]), float(p["hamaker"]))


@functools.lru_cache(maxsize=16)
def _well_gap_of(radius, sigma, hamaker):
    return Everaers(radius, sigma, hamaker).well_gap


def _neck_need(atoms, strength):
    """What a jammed step would need, for its error: the most loaded neck and its load."""
    try:
        loads = neck_loads(atoms, atoms.calc.get_forces(atoms), particle_radius(atoms))
    except Exception as err:  # (the error of the jam matters more than this one)
        return f"the necks' loads could not be computed ({err})"
    if not loads.load_k.size:
        return "no aggregate has a neck that could yield"
    k = int(np.argmax(loads.load_k))
    held = "necks never yield (neck_strength None)" if strength is None else \
        f"against a neck strength of {plain(strength)} eV/Å"
    return (f"the most loaded neck carries {loads.load_k[k]:.4g} eV/Å (particles "
            f"{int(loads.i_k[k])} and {int(loads.j_k[k])}), {held}: a strength below that "
            "lets the aggregate yield")


class StepError(RuntimeError):
    """A step whose minimisation ends without a verified minimum from every start."""


def step_frame(frame, step=None):
    """The frame after one step from ``frame`` (a frame of a strain run, step k − 1): the pure
    step function of the runner.  Returns the new frame (step k), always at a verified minimum:
    where the minimisation from the predicted start ends without one, the step is taken again
    from the affine start (a hold step: from a 10 Å trust radius instead of the Newton step);
    where that ends without one too, raises :class:`StepError`."""
    settings = RunSettings.fromdict(frame.info["strain_run"])
    step = int(frame.info["step"]) + 1 if step is None else int(step)
    spent = []
    with blas_single_thread():
        for predicted in ((True, False) if settings.predictor else (False,)):
            atoms, calc, state, res, sep, yields = _step(frame, settings, step, predicted)
            if res.converged:
                break
            spent.append(res)
        else:
            starts = "either start" if len(spent) > 1 else "its start"
            raise StepError(f"no verified minimum from {starts}: {res}; "
                            f"{_step_need(atoms, res, settings)}")
        for r in spent:  # the work of a start that ended without a minimum counts too
            res.nit, res.nfev = res.nit + r.nit, res.nfev + r.nfev
            res.wall_time += r.wall_time
        return _record(atoms, calc, advance(state, scene_of(atoms)), step, settings, res, sep,
                       yields)


def _step(frame, settings, step, predicted):
    """Deform and minimise one step from ``frame``: (atoms, calculator, the step's bond state,
    MinimiseResult with the relaxations' work, Separation, the necks that yielded).  With
    ``predicted`` a ramp step starts from the linear response and a hold step's minimisation
    from the Newton step."""
    prot = settings.protocol
    atoms = frames.structure(frame)
    state = BondState.fromdict(frame.info["bonds"]).with_step(prot.dt)
    cell = deformed_cell(settings.reference_cell, prot.gradient(step, state.dim))
    calc = CompositeCalculator(bonds=state, **settings.calculator)
    atoms.calc = calc
    relaxations, yields = [], []
    floor = _well_gap(settings.calculator)

    def settled(a, **kw):  # minimise; a neck loaded beyond its strength yields
        done, broke = settle(a, lambda b: minimise(b, **kw), settings.neck_strength, floor,
                             _evaluated)
        yields.extend(broke)
        return done

    def relax(a):  # between the halves of a step split by deform (jammed contacts)
        relaxations.extend(settled(a, gtol=RELAX_GTOL * settings.gtol,
                                   method=settings.method, maxiter=settings.maxiter))
        return relaxations[-1]  # (named in deform's error should the step still jam)

    radius = TRUST_RADIUS
    if np.array_equal(cell, atoms.cell.array):
        sep = Separation()  # a hold step: nothing to deform
        if predicted:  # near the last minimum: the Newton step first
            radius = None
    else:
        try:
            sep = deform(atoms, cell, floor=floor, relax=relax,
                         predict=response.predictor if predicted else None)
        except JammedError as err:
            raise JammedError(f"{err}; {_neck_need(atoms, settings.neck_strength)}") from None
    *more, res = settled(atoms, gtol=settings.gtol, method=settings.method,
                         maxiter=settings.maxiter, options=NewtonOptions(trust_radius=radius))
    relaxations.extend(more)
    res.nit += sum(r.nit for r in relaxations)
    res.nfev += sum(r.nfev for r in relaxations)
    res.wall_time += sum(r.wall_time for r in relaxations)
    return atoms, calc, state, res, sep, yields


def _step_need(atoms, res, settings):
    """The closest pair of a step that found no minimum, and what the step would need."""
    scene = Scene.from_atoms(atoms)
    contact = 2.0 * particle_radius(atoms)
    nl = NeighbourList(contact + 10.0, 0.0, contact)
    nl.update(scene.positions, scene.cell, scene.pbc, scene.tags)
    closest = "no pair within 10 Å"
    if nl.npairs:
        d = scene.positions[nl.j_p] - scene.positions[nl.i_p] + nl.S_p @ scene.cell
        gaps = np.sqrt(np.einsum("pc,pc->p", d, d)) - contact
        p = int(np.argmin(gaps))
        i, j = int(nl.i_p[p]), int(nl.j_p[p])
        closest = (f"the closest pair, particles {i} and {j} (aggregates "
                   f"{int(scene.tags[i])} and {int(scene.tags[j])}), at a gap of "
                   f"{gaps[p]:.3f} Å")
    need = (f"more than maxiter {settings.maxiter} iterations" if res.status == "step limit"
            else "a start from which the minimiser makes progress")
    return f"{closest}; the step needs {need}"


def start_frame(atoms, protocol, *, horizon=DEFAULT_HORIZON, prony=None,
                area=DEFAULT_BOND_AREA, calculator=None, gtol=STEP_GTOL, method="newton",
                maxiter=10000, equilibrate=True, start_gtol=None, predictor=True,
                neck_strength=NECK_STRENGTH):
    """Frame 0 of a run: ``atoms`` (if ``equilibrate``, first brought to a verified van der
    Waals minimum with ‖g‖ ≤ ``start_gtol``, eV/Å, default :data:`DEFAULT_GTOL`) with bonds
    created at t = 0.  Returns (frame, MinimiseResult or None)."""
    settings = _settings(atoms, protocol, calculator, gtol, method, maxiter, predictor,
                         neck_strength)
    params = settings.calculator
    with blas_single_thread():
        work = atoms.copy()
        work.info = dict(atoms.info)
        if "radius" not in work.info:
            work.info["radius"] = float(params.get("radius", units.PAPER_RADIUS))
        RigidAggregates.attach(work)
        calc = CompositeCalculator(**params)
        work.calc = calc
        res = minimise(work, gtol=DEFAULT_GTOL if start_gtol is None else start_gtol,
                       method=method, maxiter=max(maxiter, START_MAXITER)) \
            if equilibrate else None
        state = create_bonds(work, horizon=horizon, prony=prony, area=area, time=0.0,
                             dt=protocol.dt)
        calc.set_bonds(state)
        frame = _record(work, calc, state, 0, settings, res, None)
    return frame, res


# --- checks before any work ----------------------------------------------------------------------
def _name(label, name):
    return name if label is None else label(name)


def check_strain(atoms=None, path=None, protocol="paper", *, horizon=DEFAULT_HORIZON,
                 prony=None, area=DEFAULT_BOND_AREA, calculator=None, gtol=STEP_GTOL,
                 method="newton", maxiter=10000, equilibrate=True, resume=False,
                 stop_after=None, progress=True, start_gtol=None, predictor=True, dim=None,
                 label=None, neck_strength=NECK_STRENGTH):
    """Check every setting of :func:`run_strain` before any work; returns the
    :class:`Protocol`.  Raises ValueError or TypeError in one line naming the parameter
    (``label(name)`` if given, e.g. the command-line option), its value and unit.

    ``atoms`` may be None (the structure is not built yet): then ``dim`` (2 or 3, default 2)
    is the dimension the protocol is checked in, and the calculator's radius is its own (or
    500 Å)."""
    n = functools.partial(_name, label)
    if atoms is not None:
        from ase import Atoms
        if not isinstance(atoms, Atoms):
            raise TypeError(f"atoms must be an ase.Atoms, got {type(atoms).__name__}")
        if len(atoms) == 0:
            raise ValueError("atoms has no particles")
        if "radius" in atoms.info:
            check_number("atoms.info['radius']", atoms.info["radius"], "Å", "a particle radius")
        if dim is None:
            dim = int(atoms.info.get("dimension", 2 if not atoms.pbc[2] else 3))
    dim = 2 if dim is None else dim
    if path is not None:
        path = Path(path)
        if path.is_dir():
            raise IsADirectoryError(f"{n('path')} {path} is a folder, not a trajectory file")
        parent = next((p for p in path.absolute().parents if p.exists()), None)
        if parent is not None and not parent.is_dir():
            raise NotADirectoryError(f"{n('path')} {path}: {parent} is a file, not a folder")
    if isinstance(protocol, str):
        protocol = Protocol.parse(protocol)
    if not isinstance(protocol, Protocol):
        raise TypeError(f"{n('protocol')} must be a Protocol or a spec string, got "
                        f"{type(protocol).__name__}")
    protocol.check(dim)
    check_number(n("horizon"), horizon, "Å", "a bond horizon (centre distance)")
    check_number(n("area"), area, "Å²", "a bond cross-section")
    if prony is not None and not isinstance(prony, Prony):
        raise TypeError(f"{n('prony')} must be a Prony series, got {type(prony).__name__}")
    check_number(n("gtol"), gtol, "eV/Å", "a gradient norm")
    if neck_strength is not None:
        check_number(n("neck_strength"), neck_strength, "eV/Å", "a force")
    if start_gtol is not None:
        check_number(n("start_gtol"), start_gtol, "eV/Å", "a gradient norm")
    if method not in METHODS:
        raise ValueError(f"{n('method')} must be one of {', '.join(METHODS)}, got {method!r}")
    check_number(n("maxiter"), maxiter, "", "a whole number of iterations", minimum=1,
                 inclusive=True, whole=True)
    if stop_after is not None:
        check_number(n("stop_after"), stop_after, "", "a step number", inclusive=True,
                     whole=True)
    for name, flag in (("equilibrate", equilibrate), ("resume", resume),
                       ("predictor", predictor)):
        if not isinstance(flag, (bool, np.bool_)):
            raise TypeError(f"{n(name)} must be True or False, got {flag!r}")
    if progress is not None and not isinstance(progress, bool) and \
            not hasattr(progress, "write"):
        raise TypeError(f"{n('progress')} must be True, False or a file, got "
                        f"{type(progress).__name__}")
    if calculator is not None and not isinstance(calculator, (dict, CompositeCalculator)):
        raise TypeError(f"{n('calculator')} must be a dict of CompositeCalculator parameters "
                        f"or a CompositeCalculator, got {type(calculator).__name__}")
    params = _calculator_parameters(calculator)
    if "cutoff" in params and params["cutoff"] != "auto":
        check_number(n("cutoff"), params["cutoff"], "Å", "a cutoff (centre distance)")
    if "radius" not in params and atoms is not None and "radius" in atoms.info:
        params["radius"] = float(atoms.info["radius"])
    calc = CompositeCalculator(**params)  # the parameters' own checks (cutoff > 2R, ...)
    if atoms is not None:
        calc.radius_for(atoms)
    return protocol


#: Units of the settings :func:`stored_differences` compares.
_UNITS = dict(gtol="eV/Å", start_gtol="eV/Å", neck_strength="eV/Å", horizon="Å", area="Å²",
              cutoff="Å", far_field_tol="eV/Å", radius="Å", hamaker="eV", sigma="Å",
              switch_width="Å", skin="Å", contact_tolerance="Å")


def stored_differences(path, *, protocol=None, calculator=None, gtol=None, method=None,
                       maxiter=None, predictor=None, neck_strength=None, horizon=None,
                       area=None, prony=None,
                       equilibrate=None, start_gtol=None):
    """The given settings (None: not given) that differ from those stored in the strain run
    ``path``, as (name, given, stored) triples.  ``calculator`` is compared key by key for the
    keys it has; ``start_gtol`` differs when the stored start's ‖g‖ (its ``stored``) lies above
    it."""
    first = frames.read_frame(path, 0, rigid=False, state=True)
    last = frames.read_frame(path, -1, rigid=False, state=True)
    theirs = RunSettings.fromdict(last.info["strain_run"])
    bonds = BondState.fromdict(first.info["bonds"])
    out = []

    def differ(name, given, stored):
        if given is not None and given != stored:
            out.append((name, given, stored))

    if protocol is not None:
        protocol = Protocol.parse(protocol) if isinstance(protocol, str) else protocol
        if json.dumps(_plain(protocol.todict()), sort_keys=True) != \
                json.dumps(_plain(theirs.protocol.todict()), sort_keys=True):
            out.append(("protocol", str(protocol), str(theirs.protocol)))
    if calculator is not None:
        mine = _calculator_parameters(calculator)
        stored = dict(CompositeCalculator.default_parameters) | theirs.calculator
        for key in sorted(mine):
            differ(key, mine[key], stored.get(key))
    differ("gtol", None if gtol is None else float(gtol), theirs.gtol)
    differ("method", method, theirs.method)
    differ("maxiter", None if maxiter is None else int(maxiter), theirs.maxiter)
    differ("predictor", None if predictor is None else bool(predictor), theirs.predictor)
    if neck_strength is not None:  # (−1: necks never yield, stored as None)
        differ("neck_strength", _strength(neck_strength), theirs.neck_strength)
    differ("horizon", None if horizon is None else float(horizon), float(bonds.horizon))
    differ("area", None if area is None else float(area), float(bonds.area))
    if prony is not None and prony.todict() != bonds.prony.todict():
        out.append(("prony", prony, bonds.prony))
    equilibrated = first.info.get("minimise_status", "") != "not run"
    differ("equilibrate", None if equilibrate is None else bool(equilibrate), equilibrated)
    if start_gtol is not None and equilibrated and \
            float(first.info["gradient_norm"]) > float(start_gtol):
        out.append(("start_gtol", float(start_gtol), float(first.info["gradient_norm"])))
    return out


def differences_text(differences, path, label=None):
    """One line naming every difference of :func:`stored_differences` (given and stored)."""
    parts = []
    for name, given, stored in differences:
        u = f" {_UNITS[name]}" if name in _UNITS else ""
        if name == "equilibrate":
            parts.append(f"{_name(label, name)} ({'' if given else 'no '}equilibration) differs "
                         f"from the stored start of {path} ({'' if stored else 'not '}"
                         "equilibrated)")
            continue
        if name == "start_gtol":
            parts.append(f"{_name(label, name)} {plain(given)}{u} lies below the ‖g‖ "
                         f"{plain(stored)}{u} of the stored start of {path}")
            continue
        show = (lambda v: str(v)) if name in ("protocol", "prony") else plain
        parts.append(f"{_name(label, name)} {show(given)}{u} differs from the stored {name} "
                     f"{show(stored)}{u} of {path}")
    return "; ".join(parts)


# --- the runner --------------------------------------------------------------------------------
@dataclass
class StrainResult:
    """What :func:`run_strain` did: the file, frames in it, steps run now and their wall
    times (s), and whether the protocol is complete."""
    path: Path
    frames: int
    steps_run: int
    wall_time: float
    step_times: list
    complete: bool

    def __str__(self):
        mean = np.mean(self.step_times) if self.step_times else float("nan")
        return (f"{self.path}: {self.frames} frames ({'complete' if self.complete else 'partial'}"
                f"), {self.steps_run} steps run in {self.wall_time:.1f} s ({mean:.3g} s/step)")


def run_strain(atoms, path, protocol="paper", *, horizon=DEFAULT_HORIZON, prony=None,
               area=DEFAULT_BOND_AREA, calculator=None, gtol=STEP_GTOL, method="newton",
               maxiter=10000, equilibrate=True, resume=False, stop_after=None, progress=True,
               start_gtol=None, predictor=True, neck_strength=NECK_STRENGTH):
    """Run a strain protocol on ``atoms`` and write every step to the trajectory ``path``.

    Parameters
    ----------
    atoms : ase.Atoms
        The structure (tags = aggregates, ``info['radius']``); not modified.  Ignored when
        resuming a file that already has frames.
    path : str or Path
        ASE trajectory to write (``.traj``).
    protocol : Protocol or str
        ``"paper"`` (default), a spec for :meth:`Protocol.parse`, or a :class:`Protocol`.
    horizon : float
        Bond horizon, Å (default 3000 Å).
    prony : Prony, optional
        Relaxation modulus of the bonds (default the paper's).
    area : float
        Bond cross-section a_b, Å² (default 5.23e5 Å²; see
        :data:`~ase_vdwcomposite.calculators.bonds.DEFAULT_BOND_AREA`).
    calculator : dict or CompositeCalculator, optional
        Parameters of the van der Waals term (default the paper's).
    gtol : float
        Minimiser tolerance on ‖g‖₂ of every step, eV/Å (default :data:`STEP_GTOL`, 1e-3):
        each step ends at a verified minimum with ‖g‖ ≤ gtol (see
        :func:`~ase_vdwcomposite.minimise`).
    method : str
        Minimiser method (default ``"newton"``).
    maxiter : int
        Iteration limit of one minimisation.
    equilibrate : bool
        Minimise ``atoms`` without bonds before creating them (default True).
    start_gtol : float, optional
        Tolerance of that equilibration, eV/Å (default :data:`DEFAULT_GTOL`, 1e-5: a polished
        verified minimum, what the strain study must start from).
    predictor : bool
        Start each ramp step from the linear response of the previous equilibrium
        (:mod:`.response`) and each hold step's minimisation with the Newton step (default
        True); False: the affine move alone and a 10 Å initial trust radius.
    neck_strength : float or None
        A neck of an aggregate that carries more than this force at a step's minimum yields:
        the aggregate splits there (:mod:`.yielding`), eV/Å (default
        :data:`~ase_vdwcomposite.rigid.necks.NECK_STRENGTH`, 1e4 eV/Å = 16 μN); None: necks
        never yield, and a chain the deformation crushes jams the run.
    resume : bool
        If ``path`` has frames, continue it (its settings must equal the ones given) instead
        of refusing to overwrite.
    stop_after : int, optional
        Stop once this step is written (for runs in chunks); default the whole protocol.
    progress : bool or file
        One line per step on stderr (or the given file); False for none.

    Returns
    -------
    StrainResult

    Every setting is checked (:func:`check_strain`) before the equilibration, so a refused run
    leaves no file; resuming refuses settings that differ from the stored ones, naming both.
    A step that fails leaves the frames before it in ``path`` (its error names the step).
    """
    path = Path(path)
    settings = dict(horizon=horizon, prony=prony, area=area, calculator=calculator, gtol=gtol,
                    method=method, maxiter=maxiter, equilibrate=equilibrate, resume=resume,
                    stop_after=stop_after, progress=progress, start_gtol=start_gtol,
                    predictor=predictor, neck_strength=neck_strength)
    check_strain(None, path, "paper", **settings)  # the path first: is it a run?
    have = readable_frames(path) if path.is_file() else 0
    if have and not resume:
        raise FileExistsError(f"{path} exists with {have} frames; pass resume=True (--resume) "
                              "to continue it, or remove it")
    if have:
        first = frames.read_frame(path, 0, rigid=False, state=True)
        protocol = check_strain(None, path, protocol, **settings,
                                dim=int(first.info.get("dimension", 2)))
        mine = _settings(first, protocol, calculator, gtol, method, maxiter, predictor,
                         neck_strength)
        differences = stored_differences(
            path, protocol=protocol,
            calculator=dict(CompositeCalculator.default_parameters) | mine.calculator,
            gtol=gtol, method=method, maxiter=maxiter, predictor=predictor,
            neck_strength=-1.0 if neck_strength is None else neck_strength, horizon=horizon,
            area=area, prony=Prony.paper() if prony is None else prony,
            equilibrate=equilibrate, start_gtol=start_gtol)
        if differences:
            raise ValueError(f"{path} was written with other settings: "
                             f"{differences_text(differences, path)}; resume it with "
                             "resume_strain(path) or vdwcomposite strain --resume without "
                             "changing the protocol, bond or minimiser options")
        return resume_strain(path, stop_after=stop_after, progress=progress)
    protocol = check_strain(atoms, path, protocol, **settings)
    out = _stream(progress)
    t0 = time.perf_counter()
    if out:
        print(f"strain: {len(atoms)} particles, protocol {protocol}, {protocol.nsteps} steps "
              f"→ {path}", file=out, flush=True)
    frame, res = start_frame(atoms, protocol, horizon=horizon, prony=prony, area=area,
                             calculator=calculator, gtol=gtol, method=method, maxiter=maxiter,
                             equilibrate=equilibrate, start_gtol=start_gtol,
                             predictor=predictor, neck_strength=neck_strength)
    path.parent.mkdir(parents=True, exist_ok=True)
    with Trajectory(str(path), "w") as traj:
        frames.write(traj, frame)
    if out:
        eq = f"equilibrated: {res}" if res is not None else "not equilibrated"
        print(f"strain: step 0: {frame.info['nbonds']} bonds (horizon {horizon:g} Å), {eq}",
              file=out, flush=True)
    result = resume_strain(path, stop_after=stop_after, progress=progress)
    result.wall_time = time.perf_counter() - t0
    return result


def resume_strain(path, *, stop_after=None, progress=True):
    """Continue the strain run in ``path`` from its last readable frame (dropping a truncated
    one with a warning) to the end of its protocol, or to step ``stop_after``.  The frames are
    those an uninterrupted run writes, to the last bit (except ``minimise_time``)."""
    path = Path(path)
    if stop_after is not None:
        check_number("stop_after", stop_after, "", "a step number", inclusive=True, whole=True)
    if progress is not None and not isinstance(progress, bool) and \
            not hasattr(progress, "write"):
        raise TypeError(f"progress must be True, False or a file, got {type(progress).__name__}")
    if path.is_dir():
        raise IsADirectoryError(f"{path} is a folder, not a trajectory file")
    n = readable_frames(path)
    if n == 0:
        raise ValueError(f"{path}: no frames to resume from (start the run with run_strain)")
    out = _stream(progress)
    frame = frames.read_frame(path, n - 1, rigid=False, state=True)
    settings = RunSettings.fromdict(frame.info["strain_run"])
    try:  # a file written by hand or by other code: its settings are checked before a step
        check_number("gtol", settings.gtol, "eV/Å", "a gradient norm")
        check_number("maxiter", settings.maxiter, "", "a whole number of iterations",
                     minimum=1, inclusive=True, whole=True)
        if settings.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got "
                             f"{settings.method!r}")
    except ValueError as err:
        raise ValueError(f"{path} stores a setting no step can run with: {err}") from None
    total = settings.protocol.nsteps
    last = total if stop_after is None else min(int(stop_after), total)
    k = int(frame.info["step"])
    if k != n - 1:
        raise ValueError(f"{path}: frame {n - 1} holds step {k}; a strain trajectory has one "
                         "frame per step")
    t0 = time.perf_counter()
    times = []
    if out and k < last:
        print(f"strain: {'resuming' if k else 'running'} {path} at step {k + 1}/{total}",
              file=out, flush=True)
        print(LOG_LEGEND, file=out, flush=True)
    with Trajectory(str(path), "a") as traj:
        while k < last:
            ts = time.perf_counter()
            # the frame just written is the next step's only input: the same numbers reading
            # it back gives (binary float64), so a resumed run makes the same frames
            try:
                frame = step_frame(frame, k + 1)
            except Exception as err:  # where it failed; the frames before it stay in the file
                prot = settings.protocol
                err.add_note(f"at step {k + 1} of {total}: t = {plain(prot.time(k + 1))} s, "
                             f"strain {plain(prot.strain(k + 1))}; {path} keeps steps 0–{k}")
                raise
            frames.write(traj, frame)
            k += 1
            times.append(time.perf_counter() - ts)
            if out:
                print(_progress_line(frame, total, times[-1]), file=out, flush=True)
    return StrainResult(path, k + 1, len(times), time.perf_counter() - t0, times, k == total)


def _stream(progress):
    if progress is True:
        return sys.stderr
    return progress or None


#: What the columns of the per-step log line mean (printed once at the start of a run).
LOG_LEGEND = ("per step: time t, strain, total bond stress Σ|σ_b|, energy E, minimiser iterations "
              "nit and final ‖g‖ (eV/Å); 'pushed N': particle pairs the cell move brought "
              "closer than the well, separated before minimising (in k increments when the "
              "contacts jammed); wall time of the step")


def _progress_line(frame, total, seconds):
    i = frame.info
    flag = "" if i["converged"] else f"  NOT CONVERGED ({i['minimise_status']})"
    return (f"step {i['step']:4d}/{total}  t = {i['time']:7.4g} s  strain = {i['strain']:6.4f}  "
            f"Σ|σ| = {i['bond_stress_sum'] / units.MPa:9.4g} MPa  "
            f"E = {frame.get_potential_energy():11.6g} eV  nit = {i['nit']:4d}  "
            f"‖g‖ = {i['gradient_norm']:.2e}  "
            f"pushed {i['separation_pairs']:3d}"
            + (f" ({i['deform_increments']} increments)" if i["deform_increments"] > 1 else "")
            + f"  {seconds:6.2f} s{flag}")
