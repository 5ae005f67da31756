"""``vdwcomposite build``: DLA aggregates placed by RSA → an ASE structure file."""
import numpy as np

from .common import lengths, mixture


def summary(atoms):
    """One-paragraph description of a built structure."""
    tags = atoms.get_tags()
    _, sizes = np.unique(tags, return_counts=True)
    kinds, counts = np.unique(sizes, return_counts=True)
    mix = ", ".join(f"{c} × {k}" for k, c in sorted(zip(kinds, counts), reverse=True))
    dim = atoms.info.get("dimension", 3)
    lengths = atoms.cell.lengths()[:dim] / 10
    what = "area" if dim == 2 else "volume"
    frac = atoms.info.get("fraction", float("nan"))
    cell = " × ".join(f"{x:.1f}" for x in lengths)
    extra = f", lz = {atoms.cell.lengths()[2] / 10:g} nm" if dim == 2 else ""
    return (f"{len(atoms)} particles in {len(sizes)} aggregates ({mix}); {what} fraction "
            f"{frac:.3f}; cell {cell} nm ({dim}D{extra}); radius "
            f"{atoms.info.get('radius', float('nan')) / 10:g} nm; seed {atoms.info.get('seed')}")


def register(sub):
    """Add ``build`` to the sub-parsers ``sub``."""
    b = sub.add_parser("build", help="build a structure of DLA aggregates placed by RSA",
                       description="Build DLA aggregates placed by random sequential adsorption "
                                   "and write them as an ASE structure file.")
    b.add_argument("--mixture", type=mixture, default=[(25, 15), (25, 5)],
                   help="COUNTxSIZE,... aggregates (default: the paper's 25x15,25x5)")
    b.add_argument("--fraction", type=float, help="area (2D) / volume (3D) fraction, e.g. 0.30")
    b.add_argument("--cell", type=lengths, help="cell lengths, Å, comma-separated")
    b.add_argument("--radius", type=float, default=500.0, help="particle radius, Å (500)")
    b.add_argument("--dim", type=int, choices=(2, 3), default=2)
    b.add_argument("--seed", type=int, default=None, help="random seed (default: drawn, stored)")
    b.add_argument("--min-gap", type=float, default=None,
                   help="smallest surface gap at placement, Å (default 0.01 R)")
    b.add_argument("--max-attempts", type=int, default=10000,
                   help="placement tries per aggregate (10000)")
    b.add_argument("--order", default="largest-first",
                   choices=("largest-first", "given", "shuffled"))
    b.add_argument("--placement", default="auto", choices=("auto", "rsa", "compress"),
                   help="RSA only, RSA at a quarter of the fraction then compression, or "
                        "compression where RSA fails (auto, the default)")
    b.add_argument("-o", "--output", default="structure.traj",
                   help="output file, any ASE format by extension (structure.traj)")
    b.add_argument("--png", help="also draw the structure to this picture (2D)")
    b.set_defaults(func=run)
    return b



def run(args):
    import sys

    from ase.io import write

    from ..build import composite

    if (args.fraction is None) == (args.cell is None):
        raise SystemExit("vdwcomposite build: give exactly one of --fraction and --cell")
    def progress(step, fraction):
        print(f"vdwcomposite build: compressing, step {step}: {what} fraction {fraction:.4f}",
              file=sys.stderr, flush=True)

    what = "area" if args.dim == 2 else "volume"
    atoms = composite(args.mixture, radius=args.radius, fraction=args.fraction, cell=args.cell,
                      dim=args.dim, seed=args.seed, min_gap=args.min_gap,
                      max_attempts=args.max_attempts, order=args.order,
                      placement=args.placement, progress=progress)
    write(args.output, atoms)
    print(summary(atoms))
    print(f"wrote {args.output}")
    if args.png:
        from ..plotting import save_structure
        save_structure(atoms, args.png, title=f"{atoms.info['fraction']:.0%}, seed {args.seed}")
        print(f"wrote {args.png}")


