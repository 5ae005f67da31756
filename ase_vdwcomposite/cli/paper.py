"""``vdwcomposite paper <experiment> [--quick]``: the paper's experiments end to end."""
import argparse
import shlex
from pathlib import Path

from .common import add_model_options, model_calculator

EPILOG = """\
experiments:
  system1                 System 1 before/after the vdW minimisation; k̄ and ρ̄ against gtol
                          (the paper's Figures 2 and 3)
  strain                  the 50 % isochoric protocol at 22, 26, 30 and 38 %, 20 seeds each:
                          1/k̄ and ρ̄ against time and the phenomena table (Figure 4)
  stress-vs-resistivity   total bond stress and ρ̄ at 30 % with Prony fits (Figure 6)
  conduction-models       30 % under thresholds 0.6/3/10/100 nm and Simmons 1/4 eV (Figure 7)
  all                     the four, in this order

Results go to OUT/<experiment>/ (report.md, PNG figures, CSV tables); the strain runs to
OUT/runs/, shared by the experiments that need them.  A rerun skips finished runs and continues
interrupted ones.  Members run in parallel on the local cores, or on a Dask cluster with
--scheduler tcp://host:port (its workers must see OUT).

examples:
  vdwcomposite paper strain --quick                 # 4 densities × 2 seeds, short protocol
  vdwcomposite paper strain --dim 3 --quick         # the same in 3D (5–20 vol %)
  vdwcomposite paper strain                         # the full experiment (80 runs)
  vdwcomposite paper conduction-models --out results --scheduler tcp://10.0.0.5:8786
"""


def _ints(text):
    try:
        return tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated integers") from None


def _floats(text):
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated numbers") from None


def register(subparsers):
    """Add the ``paper`` command to ``subparsers``; returns its parser."""
    from ..experiments.paper import EXPERIMENTS

    p = subparsers.add_parser(
        "paper", help="reproduce the paper's experiments (ensembles, figures, report)",
        description="Run one of the paper's experiments end to end: ensembles of strain runs "
                    "in parallel, their network analysis, figures and a Markdown report.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiment", choices=EXPERIMENTS + ("all",))
    p.add_argument("--quick", action="store_true",
                   help="the small variant: 2 seeds (system1: 1), steps 4,12,4,12, system1 "
                        "checkpoints to gtol 0.01")
    p.add_argument("-o", "--out", type=Path, default=Path("paper-results"),
                   help="output folder (paper-results)")
    p.add_argument("--seeds", type=int, metavar="N",
                   help="seeds 1..N (default 20, system1 5; quick 2, system1 1)")
    p.add_argument("--seed-list", type=_ints, metavar="S,S,...", help="explicit seeds")
    p.add_argument("--fractions", type=_floats, metavar="F,F,...",
                   help="area fractions of strain (default 0.22,0.26,0.30,0.38)")
    p.add_argument("--steps", type=_ints, metavar="A,B,C,D",
                   help="ramp, hold, release, hold steps (default 20,120,20,120)")
    p.add_argument("--gtols", type=_floats, metavar="G,G,...",
                   help="system1 checkpoints (the first state below each on the way to the "
                        "verified minimum), eV/Å (default 10,1,0.1,0.01,1e-3,1e-4,1e-5)")
    g = p.add_argument_group("model and minimiser (strain runs)")
    g.add_argument("--peak-strain", type=float, metavar="S",
                   help="peak engineering strain of the ramp (0.5: λ = 1.5, the paper's)")
    add_model_options(g)
    g.add_argument("--area", type=float, help="bond cross-section, Å² (5.23e5)")
    g.add_argument("--horizon", type=float, help="bond horizon, Å (3000)")
    g.add_argument("--neck-strength", type=float, metavar="F",
                   help="an aggregate neck carrying more than F at a step's minimum yields "
                        "(the aggregate splits there), eV/Å (1e4 = 16 μN); inf: never")
    g.add_argument("--gtol", type=float,
                   help="‖g‖ tolerance of every strain step, eV/Å (1e-3, the paper's 0.01 "
                        "eV/nm); each step ends at a verified minimum")
    g.add_argument("--method", help="minimiser method (newton)")
    g.add_argument("--dim", type=int, choices=(2, 3), default=2,
                   help="2 (the paper) or 3: the strain study in 3D at volume fractions "
                        "0.05,0.10,0.15,0.20, reported in <out>/strain-3d/")
    g.add_argument("--start-gtol", type=float,
                   help="‖g‖ of the verified minimum each structure starts from, before the "
                        "bonds are made, eV/Å (1e-5)")
    g = p.add_argument_group("execution")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask scheduler (tcp://host:port); default local processes")
    g.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    g.add_argument("--retries", type=int, default=1,
                   help="retries of a member whose failure a retry can change: its worker "
                        "process died or was killed, memory ran out, or the environment "
                        "failed (OSError such as a lost connection); a deterministic error "
                        "(bad input, a jam, a minimiser failure) is not retried (1)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def experiment_from_args(args, name, argv=None):
    """The :class:`~.paper.Experiment` the command line asks for."""
    from ..experiments.paper import quick_or_full
    from ..experiments.runs import PAPER_MODEL

    if args.seeds is not None and args.seeds < 1:
        raise ValueError(f"--seeds {args.seeds}: give at least 1")
    seeds = args.seed_list or (tuple(range(1, args.seeds + 1)) if args.seeds else None)
    case = {k: getattr(args, k) for k in ("area", "horizon", "gtol", "method", "start_gtol")
            if getattr(args, k) is not None}
    if getattr(args, "model", "auto") == "paper" and args.horizon is not None:
        raise ValueError("--model paper is the paper's model, its bond horizon included; "
                         "leave out --horizon")
    case |= model_calculator(args)
    if getattr(args, "model", "auto") == "paper":
        case |= PAPER_MODEL
    if getattr(args, "peak_strain", None) is not None:
        case["strain"] = args.peak_strain
    if getattr(args, "neck_strength", None) is not None:
        case["neck_strength"] = None if args.neck_strength == float("inf") else \
            args.neck_strength
    if getattr(args, "dim", 2) == 3:
        case["dim"] = 3
    command = None
    if argv is not None:
        words = list(argv)
        if args.experiment == "all" and "all" in words:
            words[words.index("all")] = name
        command = "vdwcomposite " + shlex.join(words)
    try:
        return quick_or_full(name, args.quick, out=args.out, seeds=seeds,
                             fractions=args.fractions, steps=args.steps, gtols=args.gtols,
                             scheduler=args.scheduler, workers=args.workers,
                             retries=args.retries, progress=not args.quiet, case=case,
                             command=command)
    except (ValueError, TypeError) as err:  # named as the command line names it
        text = str(err)
        for setting, option in OPTION_OF.items():
            if text.startswith(setting + " "):
                raise type(err)(option + text[len(setting):]) from err
        raise


#: The option of each Experiment / StrainCase setting, as the errors name it.
OPTION_OF = {"strain": "--peak-strain", "start_gtol": "--start-gtol", "gtol": "--gtol",
             "cutoff": "--cutoff", "far_field_tol": "--far-field-tol", "area": "--area",
             "horizon": "--horizon",
             "neck_strength": "--neck-strength",
             "method": "--method", "retries": "--retries", "workers": "--workers",
             "steps": "--steps", "scheduler": "--scheduler", "out": "-o/--out",
             "a fraction": "--fractions: a fraction", "a seed": "--seeds/--seed-list: a seed",
             "a gtols checkpoint": "--gtols: a checkpoint"}


def run(args):
    """Handler of ``paper``: 0 when every member finished, 1 when some failed (the report
    lists them), 2 on bad input."""
    from ..experiments.paper import EXPERIMENTS, run_experiment

    names = EXPERIMENTS if args.experiment == "all" else (args.experiment,)
    # every experiment's settings checked before the first one runs
    exps = [experiment_from_args(args, name, getattr(args, "argv", None)) for name in names]
    status = 0
    for name, exp in zip(names, exps):
        written = []
        path, failed = run_experiment(exp, written)
        print(closing_line(name, exp, path, failed, written))
        status = max(status, 1 if failed else 0)
    return status


def closing_line(name, exp, path, failed, written):
    """What ``paper <name>`` wrote: the report, and of the figures, tables and trajectories
    only those that exist."""
    from ..experiments.runs import run_path

    written = [p for p in written if p.exists()]
    figures = [str(p) for p in written if p.suffix == ".png"]
    tables = [str(p.relative_to(exp.folder)) for p in written if p.suffix == ".csv"]
    if name == "system1":
        trajs = sorted((exp.folder / "runs").glob("*/seed*.traj"))
        where = exp.folder / "runs"
    else:
        trajs = [t for t in (run_path(exp.out, c, s) for c in exp.cases() for s in exp.seeds)
                 if t.exists()]
        where = exp.out / "runs"
    return (f"paper {name}: wrote {path}"
            + (f" ({len(failed)} member(s) FAILED, listed there)" if failed else "")
            + (f", figures {', '.join(figures)}" if figures else "")
            + (f", CSV tables {', '.join(tables)} in {exp.folder}/" if tables else "")
            + (f"; {len(trajs)} trajectories in {where}/" if trajs else ""))
