"""The paper's experiments as presets: ``system1``, ``strain``, ``stress-vs-resistivity`` and
``conduction-models`` (``vdwcomposite paper <experiment>``).

Each writes into ``<out>/<experiment>/``: ``report.md``, figures (PNG), CSV tables; the strain
runs themselves go to ``<out>/runs/`` where the experiments share them (all three strain-based
experiments use the 30 % runs; analyses are cached beside the runs per conduction model).
Members run in parallel (:func:`~.ensemble.run_members`: local processes, or a Dask cluster),
finished ones are skipped on a rerun, and an interrupted strain run continues from its last
frame.

An :class:`Experiment` holds the settings of one invocation, every one checked when it is
made (before any folder or member); :meth:`Experiment.quick` gives the small variant (fewer
seeds and steps) for demos and tests.  A member that fails keeps what it wrote (a strain run
its frames up to the failing step, which a rerun resumes); the report lists it with where it
stopped, its error and its attempts.
"""
import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from .. import units
from ..analysis import Simmons, Table, Threshold, ensemble_table
from ..analysis.trajectory import model_units
from ..errors import plain
from ..protocols.schedule import check_number
from .ensemble import Member, check_execution, run_members
from .phenomena import Phases, growth_with_density, phenomena, stress_time_constant
from .runs import (
    FRACTIONS,
    FRACTIONS_3D,
    PAPER_STEPS,
    StrainCase,
    analysis_member,
    run_path,
    stopped_at,
    strain_member,
    warm_build,
    warm_strain,
)

EXPERIMENTS = ("system1", "strain", "stress-vs-resistivity", "conduction-models")
#: The :class:`~.runs.StrainCase` settings an :class:`Experiment`'s ``case`` may hold.
_CASE_FIELDS = {f.name for f in dataclasses.fields(StrainCase)} - {"fraction", "steps"}
#: Conduction model of the strain experiments (the paper's 3 nm threshold).
DEFAULT_MODEL = Threshold(3 * units.nm)


def paper_models():
    """The conduction models of the paper's Figure 7: thresholds 0.6, 3, 10 and 100 nm and
    Simmons tunnelling with barriers 1 and 4 eV."""
    models = [Threshold(d * units.nm) for d in (0.6, 3, 10, 100)]
    models += [Simmons(1.0), Simmons(4.0)]
    return {m.label: m for m in models}


@dataclass(frozen=True)
class Experiment:
    """Settings of one experiment invocation.

    name : one of :data:`EXPERIMENTS`
    out : output folder (runs in ``out/runs``, results in ``out/<name>``)
    fractions : area fractions (strain; the others use 0.30); volume fractions in 3D
        (default :data:`~.runs.FRACTIONS_3D`)
    seeds : seeds of every ensemble (default 1–20, the paper's count; system1: 1–5)
    steps : ramp, hold, release, hold step counts
    gtols : gtol checkpoints of ``system1``, eV/Å, decreasing: the states where ‖g‖ first
        falls below each (a gradient stop there) on the way to the verified minimum
    system1_maxiter : iteration budget of each ``system1`` run
    scheduler : Dask scheduler address (``tcp://host:port``); None for local processes
    workers : local worker processes (default: the machine's cores)
    retries : retries of a member whose failure a retry can change (a worker death, memory,
        an environmental OSError: :func:`~.ensemble.retryable`); deterministic errors are not
        retried
    case : further :class:`~.runs.StrainCase` settings (cutoff, area, horizon, gtol, method,
        dim: 3 for the strain study in 3D)
    command : the command line that made it (for the report)
    """
    name: str
    out: Path = Path("paper-results")
    fractions: tuple = FRACTIONS
    seeds: tuple = None
    steps: tuple = PAPER_STEPS
    gtols: tuple = (10.0, 1.0, 0.1, 0.01, 1e-3, 1e-4, 1e-5)
    system1_maxiter: int = 30000
    scheduler: object = None
    workers: int = None
    retries: int = 1
    progress: object = True
    case: dict = field(default_factory=dict)
    command: str = None

    def __post_init__(self):
        if self.name not in EXPERIMENTS:
            raise ValueError(f"unknown experiment {self.name!r}; choose one of "
                             f"{', '.join(EXPERIMENTS)}")
        object.__setattr__(self, "out", Path(self.out))
        if self.out.exists() and not self.out.is_dir():
            raise NotADirectoryError(f"out {self.out} is a file, not a folder")
        if not isinstance(self.case, dict):
            raise TypeError(f"case must be a dict of StrainCase settings, got "
                            f"{type(self.case).__name__}")
        unknown = sorted(set(self.case) - _CASE_FIELDS)
        if unknown:
            raise TypeError(f"case: unknown StrainCase setting {unknown[0]!r}; known: "
                            f"{', '.join(sorted(_CASE_FIELDS))}")
        if self.seeds is None:
            object.__setattr__(self, "seeds", tuple(range(1, 6 if self.name == "system1" else 21)))
        for s in self.seeds:
            check_number("a seed", s, "", "a whole number", inclusive=True, whole=True)
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        if not self.seeds:
            raise ValueError("an experiment needs at least one seed")
        object.__setattr__(self, "fractions", tuple(self.fractions))
        if not self.fractions:
            raise ValueError("an experiment needs at least one fraction")
        for f in self.fractions:
            check_number("a fraction", f, "", "an area/volume fraction", maximum=1.0)
        gtols = tuple(self.gtols) if isinstance(self.gtols, (tuple, list)) else (self.gtols,)
        if not gtols:
            raise ValueError("gtols must hold at least one gtol checkpoint (eV/Å)")
        for g in gtols:
            check_number("a gtols checkpoint", g, "eV/Å", "a gradient norm")
        object.__setattr__(self, "gtols", tuple(float(g) for g in gtols))
        check_number("system1_maxiter", self.system1_maxiter, "", "a whole number of iterations",
                     minimum=1, inclusive=True, whole=True)
        check_execution(retries=self.retries, workers=self.workers, scheduler=self.scheduler,
                        progress=self.progress)
        if self.command is not None and not isinstance(self.command, str):
            raise TypeError(f"command must be a string, got {type(self.command).__name__}")
        for what, values in (("seed", self.seeds), ("fraction", self.fractions)):
            if len(set(values)) != len(values):
                raise ValueError(f"a {what} is given twice: {values!r}")
        if self.dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {plain(self.dim)}")
        if self.dim == 3 and self.name != "strain":
            raise ValueError(f"{self.name} is a 2D experiment of the paper; only strain runs "
                             "in 3D (dim=3)")
        if self.dim == 3 and self.fractions == FRACTIONS:
            object.__setattr__(self, "fractions", FRACTIONS_3D)
        if self.name != "strain" and self.fractions == FRACTIONS:
            object.__setattr__(self, "fractions", (0.30,))
        if self.name in ("stress-vs-resistivity", "conduction-models") and \
                len(self.fractions) != 1:
            raise ValueError(f"{self.name} analyses one density; got fractions "
                             f"{plain(self.fractions)}")
        self.cases()  # every strain setting (system1: its cutoff) checked before any work

    @classmethod
    def quick(cls, name, **kw):
        """The small variant: 2 seeds (1 for system1), steps 4/12/4/12, system1's checkpoints
        down to gtol 0.01 (and its minimum)."""
        base = dict(seeds=(1,) if name == "system1" else (1, 2), steps=(4, 12, 4, 12),
                    gtols=(10.0, 1.0, 0.1, 0.01))
        return cls(name, **(base | kw))

    @property
    def dim(self):
        """2 (the paper) or 3: the dimension of the strain cases (``case["dim"]``)."""
        return int(self.case.get("dim", 2))

    @property
    def folder(self):
        """``out/<name>``; ``out/<name>-3d`` for 3D (so the 2D report stays)."""
        return self.out / (self.name if self.dim == 2 else f"{self.name}-3d")

    def cases(self):
        return [StrainCase(f, steps=self.steps, **self.case) for f in self.fractions]


# --- running members -------------------------------------------------------------------------
def _members_done(members, exp, what, log=None, warmup=()):
    """Run ``members`` (after the ``warmup`` callables, see :func:`.run_members`); ``log`` (a
    list) gets (what, members run now, reused, failed, their summed wall time in s) for the
    report."""
    if not members:
        return {}
    report = run_members(members, scheduler=exp.scheduler, workers=exp.workers,
                         retries=exp.retries, progress=exp.progress, warmup=warmup)
    if exp.progress:
        print(f"{what}: {report}", file=_stream(exp.progress), flush=True)
    if log is not None:
        seconds = sum(float(r.get("wall_time", 0.0)) for r in report.results.values())
        log.append((what, len(report.ran), len(report.skipped), len(report.failed), seconds))
    return report


def _result(report, key):
    """What a member's function returned (also for a member skipped on a rerun)."""
    r = report.results[key]
    return r["result"] if isinstance(r, dict) and "result" in r and "key" in r else r


def _stream(progress):
    import sys
    return sys.stderr if progress is True else progress


def _failure(what, report, key, traj=None, strain=False):
    """A failed member as the report lists it: ``key``, ``what``, ``error`` (one line),
    ``notes``,
    ``attempts``, ``retryable``, ``traj`` (its trajectory, if any) and, for a strain run,
    where it stopped (:func:`~.runs.stopped_at`: frames kept, step, time s, strain)."""
    f = report.failures.get(key, {})
    error = f.get("error") or report.failed[key].splitlines()[0]
    out = dict(key=key, what=what, error=error, notes=list(f.get("notes", [])),
               attempts=int(f.get("attempts", 1)),
               retryable=bool(f.get("retryable", False)),
               traj=None if traj is None else str(traj))
    if strain:
        out.update(stopped_at(traj))
    return out


def ensure_runs(exp, log=None, failures=None):
    """Run (or skip, or continue) every strain member of ``exp``; returns
    ({(case, seed): trajectory}, failures {key: message}).  ``failures``, a list if given,
    gets each failure as data (:func:`_failure`: error, attempts, the step it stopped at)."""
    members, paths = [], {}
    for case in exp.cases():
        for seed in exp.seeds:
            traj = run_path(exp.out, case, seed)
            key = f"{case.key}/seed{seed:02d}"
            paths[key] = (case, seed), traj
            members.append(Member(key, strain_member,
                                  dict(traj=str(traj), case=case.todict(), seed=int(seed)),
                                  traj.with_suffix(".done.json")))
    todo = [m for m in members if not m.done.exists()]
    # two workers compile the kernels once between them instead of each compiling all
    warm = [partial(w, todo[0].kwargs["case"]) for w in (warm_strain, warm_build)] if todo else []
    report = _members_done(members, exp, "strain runs", log, warm)
    failed = dict(report.failed) if report else {}
    if failures is not None:
        failures += [_failure("strain run", report, key, paths[key][1], strain=True)
                     for key in failed]
    return {run: traj for key, (run, traj) in paths.items() if key not in failed}, failed


def ensure_tables(exp, runs, models, tag, log=None, failures=None):
    """Analysis tables of every run under ``models`` (cached as ``seedNN.<tag>.csv``);
    returns ({(case, seed): Table}, failures); ``failures`` as in :func:`ensure_runs`."""
    members, csvs = [], {}
    for (case, seed), traj in runs.items():
        csv = traj.with_name(f"{traj.stem}.{tag}.csv")
        key = f"{case.key}/seed{seed:02d}/{tag}"
        csvs[key] = (case, seed), csv
        members.append(Member(key, analysis_member,
                              dict(traj=str(traj), csv=str(csv), models=models),
                              csv.with_suffix(".done.json")))
    report = _members_done(members, exp, f"analysis ({tag})", log)
    failed = dict(report.failed) if report else {}
    if failures is not None:
        failures += [_failure(f"analysis ({tag})", report, key) for key in failed]
    tables = {run: Table.read_csv(csv) for key, (run, csv) in csvs.items() if key not in failed}
    return tables, failed


# --- ensemble tables ------------------------------------------------------------------------
def summary_table(tables, label, unit=None):
    """The ensemble mean and standard error over runs of the columns the report uses:
    ``time`` (s), ``strain``, ``kbar``, ``inverse_kbar``, ``rhobar`` (1/(g·Å); inf when a run
    has no conducting network), ``log10_rhobar``, ``sigmabar`` (g·Å) and ``stress`` (total
    bond stress Σ|σ_b|, MPa), each with ``<name>_sem``; ``n_runs``.  ``unit`` is the model's
    conductance unit g (default: as the run tables say; ``"1"`` for a threshold)."""
    derived = []
    for t in tables:
        kbar = t[f"{label}:kbar"]
        rho = t[f"{label}:rhobar"]
        with np.errstate(divide="ignore"):
            derived.append(Table(dict(time=t["time"], strain=t["strain"], kbar=kbar,
                                      inverse_kbar=1.0 / kbar, rhobar=rho,
                                      log10_rhobar=np.log10(rho),
                                      sigmabar=t[f"{label}:sigmabar"],
                                      stress=t["bond_stress_sum"] / units.MPa)))
    ens = ensemble_table(derived)
    out = Table(dict(time=ens["time"], strain=ens["strain"]), {"time": "s"})
    if unit is not None:
        u = model_units(unit)
        g, rho, sig = u["kbar"], u["rhobar"], u["sigmabar"]
    else:
        g, rho, sig = ((tables[0].unit(f"{label}:{m}") for m in ("kbar", "rhobar", "sigmabar"))
                       if tables else ("", "", ""))
    unit_of = {"kbar": g, "inverse_kbar": f"1/{g}" if g else "", "rhobar": rho,
               "log10_rhobar": "", "sigmabar": sig, "stress": "MPa"}  # (the columns' order)
    for name, u in unit_of.items():
        out.add(name, ens[f"{name}:mean"], u)
        out.add(f"{name}_sem", ens[f"{name}:sem"], u)
    out.add("n_runs", ens["n_runs"])
    return out


# --- the experiments --------------------------------------------------------------------------
def run_experiment(exp, written=None):
    """Run ``exp`` (an :class:`Experiment`, its settings checked when it was made) end to end;
    returns the report's path and the failures {member key: message} (empty when every member
    finished).  ``written``, a list if given, gets the path of every file of the experiment's
    folder this call wrote (the report, figures, tables)."""
    from . import report
    t0 = time.perf_counter()
    log, failures, files = [], [], []
    exp.folder.mkdir(parents=True, exist_ok=True)
    if exp.name == "system1":
        result, failed = _system1(exp, log, failures)
    else:
        runs, failed = ensure_runs(exp, log, failures)
        models = paper_models() if exp.name == "conduction-models" else \
            {DEFAULT_MODEL.label: DEFAULT_MODEL}
        tag = "models" if exp.name == "conduction-models" else DEFAULT_MODEL.label
        tables, failed_analysis = ensure_tables(exp, runs, models, tag, log, failures)
        failed |= failed_analysis
        result = _strain_results(exp, tables, models, files)
    result["wall_time"] = time.perf_counter() - t0
    result["members"] = log
    result["failed"] = failed
    result["failures"] = failures
    result["written"] = files
    path = report.write(exp, result)
    if written is not None:
        written += [path] + [f for f in files if f != path]
    return path, failed


def _strain_results(exp, tables, models, written=None):
    """Per case: run tables, summary tables (CSV; their paths appended to ``written``),
    phenomena per model."""
    written = [] if written is None else written
    phases = Phases.from_steps(exp.steps)
    cases = []
    for case in exp.cases():
        runs = [tables[case, s] for s in exp.seeds if (case, s) in tables]
        if not runs:
            continue
        entry = dict(case=case, runs=runs, seeds=[s for s in exp.seeds if (case, s) in tables],
                     summaries={}, phenomena={})
        (exp.folder / "full").mkdir(exist_ok=True)  # every column of every model, mean and sem
        full = exp.folder / "full" / f"ensemble_f{case.fraction:.2f}.csv"
        ensemble_table(runs).write_csv(full)
        written.append(full)
        tau_stress = stress_time_constant(runs, phases)  # one stress for every model
        for label in models:
            summ = summary_table(runs, label, getattr(models[label], "unit", None))
            name = f"ensemble_f{case.fraction:.2f}" + ("" if len(models) == 1 else f"_{label}")
            summ.write_csv(exp.folder / f"{name}.csv")
            written.append(exp.folder / f"{name}.csv")
            entry["summaries"][label] = summ
            entry["phenomena"][label] = [
                phenomena(runs, f"{label}:rhobar", phases, tau_stress=tau_stress),
                phenomena(runs, f"{label}:kbar", phases, inverse=True, tau_stress=tau_stress)]
        cases.append(entry)
    growth = {}
    if len(cases) > 1:
        for label in models:
            growth[label] = growth_with_density([c["case"].fraction for c in cases],
                                                [c["phenomena"][label][0].peak for c in cases])
    return dict(cases=cases, phases=phases, models=models, growth=growth)


#: The side of System 1's periodic square, Å (the paper's 3900 nm).
SYSTEM1_SIDE = 3900 * units.nm


def system1_member(traj, seed, gtols, maxiter, calculator=None):
    """System 1 (the paper's mixture in a 3900 nm square) from the RSA start of ``seed``,
    minimised once to a verified minimum (:func:`~ase_vdwcomposite.minimise` with its default
    gtol, at most ``maxiter`` iterations); the frames of ``traj`` are the start, the state where
    ‖g‖ first fell below each of ``gtols`` (eV/Å, decreasing: what a gradient stop at that gtol
    returns, the paper's Fig. 3) and the verified minimum (``info['verified']``).
    ``calculator``: CompositeCalculator parameters (default its own: the ``"auto"`` cutoff).
    Returns the stages' statistics, the minimum last."""
    from ase.io import Trajectory

    from ..build import composite
    from ..calculators.composite import CompositeCalculator
    from ..rigid.minimise import minimise
    from ..rigid.system import RigidSystem
    from .runs import PAPER_MIXTURE

    atoms = composite([list(m) for m in PAPER_MIXTURE], radius=units.PAPER_RADIUS,
                      cell=[SYSTEM1_SIDE] * 2, seed=int(seed))
    params = dict(calculator or {})
    atoms.calc = CompositeCalculator(**params)
    todo = sorted((float(g) for g in gtols), reverse=True)
    stages = []
    t0 = time.perf_counter()
    tmp = Path(str(traj) + ".tmp")
    Path(traj).parent.mkdir(parents=True, exist_ok=True)
    with Trajectory(str(tmp), "w") as out:

        def frame(gtol, nit, gnorm, verified, positions=None):
            snap = atoms.copy()
            if positions is not None:
                snap.positions[:, :positions.shape[1]] = positions
            snap.calc = CompositeCalculator(**params)
            snap.info.update(gtol=float(gtol), nit=int(nit), gradient_norm=float(gnorm),
                             converged=bool(verified), verified=bool(verified))
            energy = snap.get_potential_energy()
            out.write(snap)
            return energy

        def crossed(system, res):
            gnorm = res.history[-1][1] if res.history else res.gradient_norm
            while todo and gnorm <= todo[0]:
                g = todo.pop(0)
                e = frame(g, res.nit, gnorm, False, system.positions())
                stages.append(dict(gtol=g, nit=int(res.nit), converged=False, verified=False,
                                   gradient_norm=float(gnorm), energy=float(e),
                                   wall_time=time.perf_counter() - t0, status="crossed"))

        system = RigidSystem(atoms)
        _, forces, _ = system.evaluate()
        g0 = float(np.linalg.norm(system.gradient(forces, system.arms())))
        frame(np.inf, 0, g0, False)
        while todo and g0 <= todo[0]:  # stages the start already meets: the start itself
            g = todo.pop(0)
            stages.append(dict(gtol=g, nit=0, converged=False, verified=False,
                               gradient_norm=g0, energy=float(frame(g, 0, g0, False)),
                               wall_time=0.0, status="crossed"))
        res = minimise(atoms, maxiter=int(maxiter), callback=crossed)
        for g in todo:  # not reached within maxiter: the state the run ended in
            stages.append(dict(gtol=g, nit=int(res.nit), converged=False, verified=False,
                               gradient_norm=float(res.gradient_norm),
                               energy=float(frame(g, res.nit, res.gradient_norm, False)),
                               wall_time=float(res.wall_time), status="not reached"))
        frame(res.gradient_norm, res.nit, res.gradient_norm, res.verified)
        stages.append(dict(gtol=float(res.gtol), nit=int(res.nit),
                           converged=bool(res.converged), verified=bool(res.verified),
                           gradient_norm=float(res.gradient_norm), energy=float(res.energy),
                           min_eigenvalue=float(res.min_eigenvalue),
                           wall_time=float(res.wall_time), status=res.status))
    tmp.replace(traj)
    return dict(traj=str(traj), stages=stages, wall_time=time.perf_counter() - t0)


def system1_calculator(exp):
    """The CompositeCalculator parameters of ``exp``'s System 1 (its case's model settings)."""
    return {k: exp.case[k] for k in ("cutoff", "cutoff_mode", "far_field_tol")
            if k in exp.case}


def _system1(exp, log, failures=None):
    members, paths = [], {}
    settings = dict(gtols=[float(g) for g in exp.gtols], maxiter=int(exp.system1_maxiter),
                    calculator=system1_calculator(exp))
    digest = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:8]
    for seed in exp.seeds:  # runs keyed by the settings, like StrainCase.key
        traj = exp.folder / "runs" / digest / f"seed{seed:02d}.traj"
        paths[f"system1/seed{seed:02d}"] = seed, traj
        members.append(Member(f"system1/seed{seed:02d}", system1_member,
                              dict(traj=str(traj), seed=int(seed), gtols=list(exp.gtols),
                                   maxiter=exp.system1_maxiter,
                                   calculator=system1_calculator(exp)),
                              traj.with_suffix(".done.json")))
    report = _members_done(members, exp, "system1", log)
    if failures is not None:
        failures += [_failure("system1 run", report, key, paths[key][1])
                     for key in report.failed]
    from ..analysis import analyze_trajectory
    tables, stages = {}, {}
    for key, (seed, traj) in paths.items():
        if key in report.failed:
            continue
        tables[seed] = analyze_trajectory(traj, conduction=DEFAULT_MODEL)
        stages[seed] = _result(report, key)["stages"]
    paths = {seed: traj for seed, traj in paths.values()}
    return (dict(tables=tables, stages=stages, paths=paths, label=DEFAULT_MODEL.label),
            dict(report.failed))


def quick_or_full(name, quick=False, **kw):
    """The :class:`Experiment` ``name`` (its quick variant with ``quick``), with overrides."""
    kw = {k: v for k, v in kw.items() if v is not None}
    return Experiment.quick(name, **kw) if quick else Experiment(name, **kw)


__all__ = ["EXPERIMENTS", "Experiment", "run_experiment", "paper_models", "summary_table",
           "ensure_runs", "ensure_tables", "system1_member", "quick_or_full"]
