"""``vdwcomposite strain STRUCTURE -o run.traj``: a strain protocol → one frame per step."""
import argparse
import sys
from pathlib import Path

from .common import mixture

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
                        "(start it if it has no frames)")
    g = p.add_argument_group("structure")
    g.add_argument("--build", type=float, metavar="FRACTION",
                   help="build a structure with this area/volume fraction instead of reading one")
    g.add_argument("--seed", type=int, default=None, help="seed of --build")
    g.add_argument("--mixture", type=mixture, default=[(25, 15), (25, 5)],
                   help="COUNTxSIZE,... aggregates of --build (default 25x15,25x5)")
    g.add_argument("--dim", type=int, choices=(2, 3), default=2, help="dimension of --build")
    g.add_argument("--radius", type=float, default=500.0, help="particle radius of --build, Å")
    g.add_argument("--no-equilibrate", action="store_true",
                   help="create the bonds without minimising the structure first")
    g = p.add_argument_group("protocol")
    g.add_argument("--protocol", default="paper",
                   help="'paper' (50 %%, Δt 1 s, 20 ramp + 120 hold + 20 release + 120 hold) "
                        "or segments like ramp:0.5:20,hold:120,ramp:0:20,hold:120")
    g.add_argument("--steps", type=_steps, help="step counts of the paper protocol's four "
                   "segments, e.g. 2,6,2,6")
    g.add_argument("--strain", type=float, default=0.5,
                   help="peak strain of the paper protocol (0.5: λ = 1.5)")
    g.add_argument("--dt", type=float, default=1.0, help="time step, s (1)")
    g.add_argument("--mode", choices=[m for m in MODES if m != "linear"], default="isochoric",
                   help="deformation: isochoric uniaxial (paper), uniaxial, biaxial, shear")
    g.add_argument("--poisson", type=float, default=0.0, help="Poisson ratio of --mode uniaxial")
    g.add_argument("--ratio", type=float, default=1.0, help="εy/εx of --mode biaxial")
    g.add_argument("--stop-after", type=int, metavar="STEP",
                   help="stop once this step is written (continue later with --resume)")
    g = p.add_argument_group("matrix and minimiser")
    g.add_argument("--horizon", type=float, default=DEFAULT_HORIZON,
                   help=f"bond horizon (centre distance), Å ({DEFAULT_HORIZON:g})")
    g.add_argument("--area", type=float, default=DEFAULT_BOND_AREA,
                   help=f"bond cross-section, Å² ({DEFAULT_BOND_AREA:g})")
    g.add_argument("--g-inf", type=float, default=1.0, help="long-term modulus G∞, MPa (1)")
    g.add_argument("--terms", type=_terms, default=[(10.0, 1.0)],
                   help="Prony terms G:TAU (MPa:s), comma-separated (10:1)")
    g.add_argument("--gtol", type=float, default=1e-3,
                   help="‖g‖ tolerance of every step, eV/Å (1e-3, the paper's 0.01 eV/nm); each "
                        "step ends at a verified minimum")
    g.add_argument("--start-gtol", type=float, default=None,
                   help="‖g‖ tolerance of the start's equilibration, eV/Å (1e-5)")
    g.add_argument("--method", default="newton", help="minimiser method (newton)")
    g.add_argument("--maxiter", type=int, default=10000, help="iterations per minimisation")
    g.add_argument("--cutoff", type=float, default=None, help="vdW cutoff, Å (8000)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)
    return p


def run(args):
    """Handler of ``strain``: 0 when done (errors propagate to the command's one-line report)."""
    from ..potentials.prony import Prony
    from ..protocols.deformation import Deformation
    from ..protocols.strain import Protocol, readable_frames, resume_strain, run_strain

    progress = not args.quiet
    if args.resume and args.output.exists() and readable_frames(args.output):
        res = resume_strain(args.output, stop_after=args.stop_after, progress=progress)
    else:
        if (args.structure is None) == (args.build is None):
            raise ValueError("give a STRUCTURE file or --build FRACTION (exactly one)")
        atoms = _structure(args)
        deformation = Deformation(args.mode, poisson=args.poisson, ratio=args.ratio)
        if args.protocol == "paper":
            protocol = Protocol.paper(args.strain, args.dt, args.steps or (20, 120, 20, 120),
                                      deformation)
        else:
            if args.steps is not None:
                raise ValueError("--steps applies to --protocol paper only")
            protocol = Protocol.parse(args.protocol, args.dt, deformation)
        prony = Prony.from_mpa(args.g_inf, [g for g, _ in args.terms],
                               [t for _, t in args.terms])
        calculator = {} if args.cutoff is None else {"cutoff": args.cutoff}
        res = run_strain(atoms, args.output, protocol, horizon=args.horizon, prony=prony,
                         area=args.area, calculator=calculator, gtol=args.gtol,
                         method=args.method, maxiter=args.maxiter,
                         equilibrate=not args.no_equilibrate, resume=args.resume,
                         stop_after=args.stop_after, progress=progress,
                         start_gtol=args.start_gtol)
    if progress:
        print(res, file=sys.stderr)
    return 0


def _structure(args):
    if args.build is not None:
        from ..build import composite
        return composite(args.mixture, radius=args.radius, fraction=args.build, dim=args.dim,
                         seed=args.seed)
    from ase.io import read
    return read(args.structure)
