"""The ``vdwcomposite`` command: ``build`` structures, ``view`` them in ase gui (and more
sub-commands registered by the analysis and run modules)."""
import argparse
import sys

import numpy as np


def _mixture(text):
    """``25x15,25x5`` → [(25, 15), (25, 5)] (count × particles per aggregate)."""
    out = []
    for part in text.split(","):
        try:
            count, size = part.lower().replace("×", "x").split("x")
            out.append((int(count), int(size)))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"mixture entry {part!r}: expected COUNTxSIZE, e.g. 25x15,25x5") from None
    return out


def _lengths(text):
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"cell {text!r}: expected lengths in Å, e.g. "
                                         "36000,36000") from None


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


def cmd_build(args):
    from ase.io import write

    from .build import composite

    if (args.fraction is None) == (args.cell is None):
        raise SystemExit("vdwcomposite build: give exactly one of --fraction and --cell")
    atoms = composite(args.mixture, radius=args.radius, fraction=args.fraction, cell=args.cell,
                      dim=args.dim, seed=args.seed, min_gap=args.min_gap,
                      max_attempts=args.max_attempts, order=args.order)
    write(args.output, atoms)
    print(summary(atoms))
    print(f"wrote {args.output}")
    if args.png:
        from .plot import save_structure
        save_structure(atoms, args.png, title=f"{atoms.info['fraction']:.0%}, seed {args.seed}")
        print(f"wrote {args.png}")


def cmd_view(args):
    from .gui import config_for, view

    if args.print_config:
        from ase.io import read
        radius = args.radius
        if radius is None:
            radius = read(args.files[0], index=0).info.get("radius", 500.0) if args.files \
                else 500.0
        path = config_for(radius)
        print(path)
        return
    if not args.files:
        raise SystemExit("vdwcomposite view: give a trajectory or structure file")
    from .gui import NoDisplayError
    try:
        view(args.files, radius=args.radius)
    except NoDisplayError as exc:
        raise SystemExit(f"vdwcomposite view: {exc}") from None


def parser():
    p = argparse.ArgumentParser(prog="vdwcomposite", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    b = sub.add_parser("build", help="build a structure of DLA aggregates placed by RSA",
                       description="Build DLA aggregates placed by random sequential adsorption "
                                   "and write them as an ASE structure file.")
    b.add_argument("--mixture", type=_mixture, default=[(25, 15), (25, 5)],
                   help="COUNTxSIZE,... aggregates (default: the paper's 25x15,25x5)")
    b.add_argument("--fraction", type=float, help="area (2D) / volume (3D) fraction, e.g. 0.30")
    b.add_argument("--cell", type=_lengths, help="cell lengths, Å, comma-separated")
    b.add_argument("--radius", type=float, default=500.0, help="particle radius, Å (500)")
    b.add_argument("--dim", type=int, choices=(2, 3), default=2)
    b.add_argument("--seed", type=int, default=None, help="random seed (default: drawn, stored)")
    b.add_argument("--min-gap", type=float, default=None,
                   help="smallest surface gap at placement, Å (default 0.01 R)")
    b.add_argument("--max-attempts", type=int, default=10000,
                   help="placement tries per aggregate (10000)")
    b.add_argument("--order", default="largest-first",
                   choices=("largest-first", "given", "shuffled"))
    b.add_argument("-o", "--output", default="structure.traj",
                   help="output file, any ASE format by extension (structure.traj)")
    b.add_argument("--png", help="also draw the structure to this picture (2D)")
    b.set_defaults(func=cmd_build)

    v = sub.add_parser("view", help="open ase gui with particles at true size",
                       description="Open ase gui on trajectory files, particles drawn at their "
                                   "radius and coloured by aggregate (tag).")
    v.add_argument("files", nargs="*")
    v.add_argument("--radius", type=float, default=None,
                   help="particle radius, Å (default: info['radius'] of the first frame)")
    v.add_argument("--print-config", action="store_true",
                   help="print the path of the ase gui config file (for ase gui --configfile) "
                        "and exit")
    v.set_defaults(func=cmd_view)

    from .analysis.cli import register as register_analyze
    from .experiments.cli import register as register_paper
    from .protocols.cli import register as register_strain
    register_analyze(sub)
    register_strain(sub)
    register_paper(sub)
    return p


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser().parse_args(argv)
    args.argv = argv  # for reports that quote the command that made them
    try:
        status = args.func(args)
    except (ValueError, RuntimeError, OSError) as err:
        print(f"vdwcomposite {args.command}: error: {err}", file=sys.stderr)
        return 2
    return status if isinstance(status, int) else 0


if __name__ == "__main__":
    sys.exit(main())
