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



def check(args):
    """Every option of ``build``, before the build: ValueError naming the option, its value
    and unit."""
    from pathlib import Path

    from ase.io.formats import UnknownFileTypeError, filetype, ioformats

    from ..protocols.schedule import check_number

    for count, size in args.mixture:
        if count < 1 or size < 1:
            raise ValueError(f"--mixture {count}x{size}: counts and sizes must be >= 1")
    if args.fraction is not None:
        check_number("--fraction", args.fraction, "", "an area/volume fraction", maximum=1.0)
    if args.cell is not None:
        if len(args.cell) != args.dim:
            raise ValueError(f"--cell needs {args.dim} lengths for --dim {args.dim}, got "
                             f"{len(args.cell)}")
        for x in args.cell:
            check_number("--cell", x, "Å", "a cell length")
    check_number("--radius", args.radius, "Å", "a particle radius")
    if args.seed is not None:
        check_number("--seed", args.seed, "", "a whole number", inclusive=True, whole=True)
    if args.min_gap is not None:
        check_number("--min-gap", args.min_gap, "Å", "a gap", inclusive=True)
    check_number("--max-attempts", args.max_attempts, "", "a whole number of tries",
                 minimum=1, inclusive=True, whole=True)
    try:
        fmt = filetype(args.output, read=False)
        writable = ioformats[fmt].can_write
    except (UnknownFileTypeError, KeyError):
        fmt, writable = None, False
    if not writable:
        raise ValueError(f"-o/--output {args.output}: ASE cannot write "
                         f"{'this format' if fmt is None else repr(fmt)}; use e.g. .traj, "
                         ".extxyz or .cif")
    for option, path in (("-o/--output", args.output), ("--png", args.png)):
        if path is None:
            continue
        path = Path(path)
        if path.is_dir():
            raise IsADirectoryError(f"{option} {path} is a folder, not a file")
        if not path.absolute().parent.is_dir():
            raise FileNotFoundError(f"{option} {path}: no folder {path.parent}")
    if args.png is not None:
        from matplotlib.figure import Figure
        kinds = Figure().canvas.get_supported_filetypes()
        if Path(args.png).suffix.lstrip(".").lower() not in kinds:
            raise ValueError(f"--png {args.png}: not a picture format matplotlib writes "
                             f"({', '.join(sorted(kinds))})")


def run(args):
    import sys

    from ase.io import write

    from ..build import composite

    if (args.fraction is None) == (args.cell is None):
        text = "vdwcomposite build: give exactly one of --fraction and --cell"
        print(text.replace("build:", "build: error:"), file=sys.stderr)
        refusal = SystemExit(text)
        refusal.code = 2  # the command's status for bad input
        raise refusal
    check(args)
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


