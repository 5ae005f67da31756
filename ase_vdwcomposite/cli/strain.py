"""``vdwcomposite strain STRUCTURE -o run.traj``: a strain protocol → one frame per step."""
import argparse
import sys
from pathlib import Path

from .common import add_model_options, mixture, model_calculator

EPILOG = """\
Lengths in Å, moduli in MPa, times in s, gradient norms in eV/Å. Every step is a frame of the
trajectory (time, strain, stretch, energies, total bond stress, virial stress, minimiser
statistics and the full bond state), so an interrupted run continues with --resume and gives
the frames an uninterrupted run would.

examples:
  vdwcomposite strain --build 0.30 --seed 1 -o run.traj       # the paper's protocol at 30 %
  vdwcomposite strain structure.traj -o run.traj --steps 2,6,2,6
  vdwcomposite strain -o run.traj --resume                    # continue an interrupted run
  vdwcomposite strain structure.traj -o shear.traj --protocol ramp:0.2:10,hold:10 --mode shear
"""


def _steps(text):
    try:
        out = tuple(int(x) for x in text.split(","))
    except ValueError:
        out = ()
    if len(out) != 4:
        raise argparse.ArgumentTypeError(f"--steps {text!r}: expected four step counts (ramp, "
                                         "hold, release, hold), e.g. 20,120,20,120")
    return out


def _terms(text):
    try:
        pairs = [tuple(float(x) for x in part.split(":")) for part in text.split(",")]
    except ValueError:
        pairs = [()]
    if not all(len(p) == 2 for p in pairs):
        raise argparse.ArgumentTypeError(f"--terms {text!r}: expected G:TAU pairs (MPa:s), "
                                         "e.g. 10:1 or 10:1,3:30")
    return pairs


def register(subparsers):
    """Add the ``strain`` command to ``subparsers``; returns its parser (handler in
    ``func``)."""
    from ..calculators.bonds import DEFAULT_BOND_AREA, DEFAULT_HORIZON
    from ..protocols.deformation import MODES

    p = subparsers.add_parser(
        "strain", help="run a strain protocol (viscoelastic bonds) → trajectory",
        description="Deform a structure step by step (cell deformation, viscoelastic history, "
                    "energy minimisation) and write every step to an ASE trajectory.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("structure", nargs="?", type=Path,
                   help="structure file (tags = aggregates, info['radius']); or use --build")
    p.add_argument("-o", "--output", type=Path, default=Path("strain.traj"),
                   help="trajectory to write (strain.traj)")
    p.add_argument("--resume", action="store_true",
                   help="continue OUTPUT from its last complete frame with its own settings "
                        "(start it if it has no frames); an option given that differs from "
                        "the stored setting is refused")
    g = p.add_argument_group("structure")
    g.add_argument("--build", type=float, metavar="FRACTION",
                   help="build a structure with this area/volume fraction instead of reading one")
    g.add_argument("--seed", type=int, default=None, help="seed of --build")
    g.add_argument("--mixture", type=mixture, default=None,
                   help="COUNTxSIZE,... aggregates of --build (default 25x15,25x5)")
    g.add_argument("--dim", type=int, choices=(2, 3), default=None,
                   help="dimension of --build (2)")
    g.add_argument("--radius", type=float, default=None,
                   help="particle radius of --build, Å (500)")
    g.add_argument("--no-equilibrate", action="store_true",
                   help="create the bonds without minimising the structure first")
    g = p.add_argument_group("protocol")
    g.add_argument("--protocol", default=None,
                   help="'paper' (50 %%, Δt 1 s, 20 ramp + 120 hold + 20 release + 120 hold) "
                        "or segments like ramp:0.5:20,hold:120,ramp:0:20,hold:120")
    g.add_argument("--steps", type=_steps, help="step counts of the paper protocol's four "
                   "segments, e.g. 2,6,2,6")
    g.add_argument("--strain", type=float, default=None,
                   help="peak strain of the paper protocol (0.5: λ = 1.5)")
    g.add_argument("--dt", type=float, default=None, help="time step, s (1)")
    g.add_argument("--mode", choices=[m for m in MODES if m != "linear"], default=None,
                   help="deformation: isochoric uniaxial (paper, the default), uniaxial, "
                        "biaxial, shear")
    g.add_argument("--poisson", type=float, default=None,
                   help="Poisson ratio of --mode uniaxial (0)")
    g.add_argument("--ratio", type=float, default=None, help="εy/εx of --mode biaxial (1)")
    g.add_argument("--stop-after", type=int, metavar="STEP",
                   help="stop once this step is written (continue later with --resume)")
    g = p.add_argument_group("matrix and minimiser")
    g.add_argument("--horizon", type=float, default=None,
                   help=f"bond horizon (centre distance), Å ({DEFAULT_HORIZON:g})")
    g.add_argument("--area", type=float, default=None,
                   help=f"bond cross-section, Å² ({DEFAULT_BOND_AREA:g})")
    g.add_argument("--g-inf", type=float, default=None, help="long-term modulus G∞, MPa (1)")
    g.add_argument("--terms", type=_terms, default=None,
                   help="Prony terms G:TAU (MPa:s), comma-separated (10:1)")
    g.add_argument("--gtol", type=float, default=None,
                   help="‖g‖ tolerance of every step, eV/Å (1e-3, the paper's 0.01 eV/nm); each "
                        "step ends at a verified minimum")
    g.add_argument("--start-gtol", type=float, default=None,
                   help="‖g‖ tolerance of the start's equilibration, eV/Å (1e-5)")
    g.add_argument("--method", default=None, help="minimiser method (newton)")
    g.add_argument("--maxiter", type=int, default=None,
                   help="iterations per minimisation (10000)")
    add_model_options(g)
    g.add_argument("--neck-strength", type=float, default=None, metavar="F",
                   help="an aggregate neck carrying more than F at a step's minimum yields "
                        "(the aggregate splits there), eV/Å (1e4 = 16 μN); inf: never")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)
    return p


#: Defaults of the options left unset on the command line (None there: so that --resume can
#: tell an option given from one left out).
DEFAULTS = dict(protocol="paper", strain=0.5, dt=1.0, mode="isochoric", poisson=0.0, ratio=1.0,
                g_inf=1.0, terms=[(10.0, 1.0)], gtol=1e-3, method="newton", maxiter=10000,
                mixture=[(25, 15), (25, 5)], dim=2, radius=500.0)
#: The option of each setting, as errors name it.
OPTIONS = dict(path="-o/--output", protocol="--protocol", horizon="--horizon", area="--area",
               gtol="--gtol", start_gtol="--start-gtol", method="--method", maxiter="--maxiter",
               stop_after="--stop-after", cutoff="--cutoff", far_field_tol="--far-field-tol",
               prony="--g-inf/--terms",
               equilibrate="--no-equilibrate", predictor="the predictor")


def _option(name):
    return OPTIONS.get(name, "--" + name.replace("_", "-"))


def run(args):
    """Handler of ``strain``: 0 when done (errors propagate to the command's one-line report).
    Every option is checked before the structure is built or read and before any file is
    written."""
    from ..calculators.bonds import DEFAULT_BOND_AREA, DEFAULT_HORIZON
    from ..frames import read_frame, readable_frames
    from ..protocols.runner import check_strain, resume_strain, run_strain

    progress = not args.quiet
    from ..rigid.necks import NECK_STRENGTH

    defaults = dict(DEFAULTS, horizon=DEFAULT_HORIZON, area=DEFAULT_BOND_AREA,
                    neck_strength=NECK_STRENGTH)
    given = {k for k in defaults if getattr(args, k) is not None}
    for k, v in defaults.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    protocol, prony, calculator = _settings(args, given)
    if args.output.is_dir():
        raise IsADirectoryError(f"-o/--output {args.output} is a folder, not a trajectory file")
    kw = dict(horizon=args.horizon, prony=prony, area=args.area, calculator=calculator,
              gtol=args.gtol, method=args.method, maxiter=args.maxiter,
              equilibrate=not args.no_equilibrate, resume=args.resume,
              stop_after=args.stop_after, progress=progress, start_gtol=args.start_gtol,
              neck_strength=None if args.neck_strength == float("inf") else args.neck_strength)
    have = readable_frames(args.output) if args.output.is_file() else 0
    if have and not args.resume:
        raise FileExistsError(f"-o/--output {args.output} exists with {have} frames; pass "
                              "--resume to continue it, or remove it")
    if have:
        dim = int(read_frame(args.output, 0, rigid=False).info.get("dimension", 2))
        check_strain(None, args.output, protocol, **kw, dim=dim, label=_option)
        _check_resume(args, given, protocol, prony, calculator)
        res = resume_strain(args.output, stop_after=args.stop_after, progress=progress)
    else:
        if (args.structure is None) == (args.build is None):
            raise ValueError("give a STRUCTURE file or --build FRACTION (exactly one)")
        if args.build is not None:
            _check_build(args)
            check_strain(None, args.output, protocol,
                         **dict(kw, calculator=dict(calculator, radius=args.radius)),
                         dim=args.dim, label=_option)
            atoms = _structure(args)
        else:
            only = [f"--{k}" for k in ("mixture", "dim", "radius") if k in given]
            only += ["--seed"] if args.seed is not None else []
            if only:
                raise ValueError(f"{', '.join(only)} appl{'ies' if len(only) == 1 else 'y'} "
                                 "to --build only, not to a STRUCTURE file")
            atoms = _structure(args)  # reading a file is cheap
            check_strain(atoms, args.output, protocol, **kw, label=_option)
        res = run_strain(atoms, args.output, protocol, **kw)
    if progress:
        print(res, file=sys.stderr)
    return 0


def _settings(args, given):
    """(protocol, prony, calculator parameters) of the options, each number checked."""
    from ..potentials.prony import Prony
    from ..protocols.deformation import Deformation
    from ..protocols.schedule import Protocol, check_number

    if args.structure is not None and args.build is not None:
        raise ValueError("give a STRUCTURE file or --build FRACTION, not both")
    if args.protocol != "paper":
        if args.steps is not None:
            raise ValueError("--steps applies to --protocol paper only")
        if "strain" in given:
            raise ValueError("--strain applies to --protocol paper only (a segment ramp:S:N "
                             "names its own strain)")
    check_number("--dt", args.dt, "s", "a time step")
    check_number("--poisson", args.poisson, "", "a finite number", minimum=-float("inf"))
    check_number("--ratio", args.ratio, "", "a finite number", minimum=-float("inf"))
    check_number("--strain", args.strain, "", "a peak engineering strain", minimum=-1.0)
    deformation = Deformation(args.mode, poisson=args.poisson, ratio=args.ratio)
    if args.protocol == "paper":
        protocol = Protocol.paper(args.strain, args.dt, args.steps or (20, 120, 20, 120),
                                  deformation)
    else:
        protocol = Protocol.parse(args.protocol, args.dt, deformation)
    check_number("--g-inf", args.g_inf, "MPa", "a modulus", inclusive=True)
    for g, tau in args.terms:
        check_number("a --terms modulus G", g, "MPa", "a modulus", inclusive=True)
        check_number("a --terms relaxation time TAU", tau, "s", "a time")
    prony = Prony.from_mpa(args.g_inf, [g for g, _ in args.terms], [t for _, t in args.terms])
    if args.no_equilibrate and args.start_gtol is not None:
        raise ValueError("--start-gtol is the tolerance of the equilibration that "
                         "--no-equilibrate leaves out: give one of them")
    return protocol, prony, model_calculator(args)


def _check_build(args):
    """The --build options: fraction, seed, mixture, radius."""
    from ..protocols.schedule import check_number

    check_number("--build", args.build, "", "an area/volume fraction", maximum=1.0)
    if args.seed is not None:
        check_number("--seed", args.seed, "", "a whole number", inclusive=True, whole=True)
    check_number("--radius", args.radius, "Å", "a particle radius")
    for count, size in args.mixture:
        if count < 1 or size < 1:
            raise ValueError(f"--mixture {count}x{size}: counts and sizes must be >= 1")


def _check_resume(args, given, protocol, prony, calculator):
    """Refuse options that differ from the settings stored in OUTPUT, naming both."""
    from ..protocols.runner import differences_text, stored_differences
    from ..frames import read_frame
    from ..errors import plain

    path = args.output
    protocol_given = bool(given & {"protocol", "strain", "dt", "mode", "poisson", "ratio"}) \
        or args.steps is not None
    mine = {k: getattr(args, k) if k in given else None
            for k in ("gtol", "method", "maxiter", "horizon", "area", "neck_strength")}
    if mine["neck_strength"] == float("inf"):
        mine["neck_strength"] = -1.0  # (stored_differences: −1, necks never yield)
    diffs = stored_differences(
        path, protocol=protocol if protocol_given else None, calculator=calculator or None,
        **mine, prony=prony if given & {"g_inf", "terms"} else None,
        equilibrate=False if args.no_equilibrate else None, start_gtol=args.start_gtol)
    texts = [differences_text(diffs, path, _option)] if diffs else []
    info = read_frame(path, 0, rigid=False).info
    builder = info.get("builder", {})
    stored = dict(build=builder.get("fraction"), seed=info.get("seed"),
                  mixture=[tuple(m) for m in builder.get("mixture", [])] or None,
                  dim=info.get("dimension"), radius=info.get("radius"))
    for name, value in stored.items():
        mine = getattr(args, name)
        if mine is None or (name in DEFAULTS and name not in given):
            continue
        mine = [tuple(m) for m in mine] if name == "mixture" else mine
        if value is None or mine != value:
            show = (lambda v: ",".join(f"{c}x{n}" for c, n in v)) if name == "mixture" \
                else plain
            texts.append(f"--{name} {show(mine)} differs from the stored "
                         f"{'fraction' if name == 'build' else name} "
                         f"{'unknown' if value is None else show(value)} of {path}")
    if texts:
        raise ValueError("; ".join(texts) + "; leave the option out to continue the run with "
                         "its own settings, or write another -o/--output")


def _structure(args):
    if args.build is not None:
        from ..build import composite
        return composite(args.mixture, radius=args.radius, fraction=args.build, dim=args.dim,
                         seed=args.seed)
    if not args.structure.is_file():
        raise FileNotFoundError(f"STRUCTURE {args.structure}: no such file")
    from ase.io import read
    return read(args.structure)
