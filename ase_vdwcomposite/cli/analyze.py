"""``vdwcomposite analyze run.traj [more.traj ...]``: network measures of trajectories → CSV."""
import argparse
from pathlib import Path

from ..analysis.tunnelling import DEFAULT_THRESHOLD, Simmons, Threshold

EPILOG = """\
Lengths in Å, barriers in eV, areas in Å². Without --threshold/--simmons the paper's model is
used: g = 1 for surface gaps below 30 Å (3 nm). Each trajectory gives a CSV table (one row per
frame: frame, time, strain, stretch, energy, stress, and per model "<label>:<measure>" for
kbar [g], sigmabar [g·Å], rhobar [1/(g·Å)], n_components, largest_component, percolates_*,
conductance_* [g]); several trajectories also give an ensemble table (mean and standard error).

examples:
  vdwcomposite analyze run.traj                       # writes run.csv
  vdwcomposite analyze run.traj --threshold 6 30 100 1000 --simmons 1 4
  vdwcomposite analyze seed*.traj --ensemble ensemble.csv --plot rhobar.png
"""


def register(subparsers):
    """Add the ``analyze`` command to ``subparsers`` (from ``ArgumentParser.add_subparsers``);
    returns its parser.  The handler is set as the ``func`` default: call ``args.func(args)``."""
    p = subparsers.add_parser(
        "analyze", help="network measures of trajectories → CSV tables",
        description="Electrical-network analysis of trajectories (one row per frame).",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("trajectories", nargs="+", type=Path, help="trajectory files (.traj, ...)")
    p.add_argument("-o", "--output", type=Path,
                   help="CSV of a single trajectory (default: beside it, suffix .csv)")
    p.add_argument("--outdir", type=Path, help="directory for the per-trajectory CSV files")
    p.add_argument("--threshold", type=float, nargs="+", metavar="GAP",
                   help="constant-conductance models: tunnelling thresholds, Å")
    p.add_argument("--simmons", type=float, nargs="+", metavar="EV",
                   help="Simmons models: barriers ΔE, eV")
    p.add_argument("--area", type=float, default=100.0,
                   help="Simmons contact area, Å² (default 100 = 1 nm²)")
    p.add_argument("--simmons-threshold", type=float, default=DEFAULT_THRESHOLD,
                   help="largest gap of the Simmons models, Å (default 30)")
    p.add_argument("--radius", type=float, help="particle radius, Å (default info['radius'])")
    p.add_argument("--index", default=":", help="frames to read (ASE syntax, default ':')")
    p.add_argument("--ensemble", type=Path, help="CSV of the mean and standard error over "
                   "the trajectories")
    p.add_argument("--plot", type=Path, help="figure of --measure against time (PNG + PDF)")
    p.add_argument("--measure", default="rhobar", help="measure to plot (default rhobar)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)
    return p


def models_from_args(args):
    """Conduction models from the parsed options (default ``Threshold(30 Å)``)."""
    models = [Threshold(d) for d in args.threshold or ()]
    models += [Simmons(e, area=args.area, threshold=args.simmons_threshold)
               for e in args.simmons or ()]
    return models or [Threshold()]


def check(args):
    """Every option of ``analyze``, before any frame is read or file written: ValueError
    naming the option, its value and unit."""
    from ..analysis.measures import measure_names
    from ..protocols.schedule import check_number

    if args.output is not None and len(args.trajectories) > 1:
        raise ValueError("--output names the CSV of one trajectory; with several use --outdir "
                         "(and --ensemble)")
    for path in args.trajectories:
        if not path.is_file():
            raise FileNotFoundError(f"no trajectory {path}")
    for gap in args.threshold or ():
        check_number("--threshold", gap, "Å", "a tunnelling gap")
    for barrier in args.simmons or ():
        check_number("--simmons", barrier, "eV", "a barrier")
    check_number("--area", args.area, "Å²", "a contact area")
    check_number("--simmons-threshold", args.simmons_threshold, "Å", "a gap")
    if args.radius is not None:
        check_number("--radius", args.radius, "Å", "a particle radius")
    if not isinstance(args.index, int):
        from ase.io.formats import string2index
        try:
            ok = isinstance(string2index(args.index), (int, slice))
        except ValueError:
            ok = False
        if not ok:
            raise ValueError(f"--index {args.index!r}: not an ASE index (e.g. ':', '-1', "
                             "'0:10:2')")
    known = set(measure_names(3)) | {"inverse_kbar"}
    if args.measure not in known:
        raise ValueError(f"--measure {args.measure!r}: choose one of {', '.join(sorted(known))}")
    for option, path in (("-o/--output", args.output), ("--ensemble", args.ensemble),
                         ("--plot", args.plot)):
        if path is not None and path.is_dir():
            raise IsADirectoryError(f"{option} {path} is a folder, not a file")
        if path is not None and not path.absolute().parent.is_dir():
            raise FileNotFoundError(f"{option} {path}: no folder {path.parent}")
    if args.outdir is not None and args.outdir.exists() and not args.outdir.is_dir():
        raise NotADirectoryError(f"--outdir {args.outdir} is a file, not a folder")


def run(args):
    """Handler of ``analyze``: 0 when done (errors propagate to the command's one-line report).
    Every option and trajectory is checked before the first frame is analysed."""
    from ..analysis.trajectory import analyze_trajectory, ensemble_table

    check(args)
    models = models_from_args(args)
    tables = []
    for path in args.trajectories:
        out = args.output or (args.outdir or path.parent) / (path.stem + ".csv")
        if args.outdir is not None:
            args.outdir.mkdir(parents=True, exist_ok=True)
        table = analyze_trajectory(path, models, radius=args.radius, index=args.index,
                                   csv=out)
        tables.append(table)
        if not args.quiet:
            print(f"{path}: {len(table)} frames → {out}")
    plot_table = tables[0]
    if args.ensemble is not None or (args.plot is not None and len(tables) > 1):
        ens = ensemble_table(tables, names=[str(p) for p in args.trajectories])
        plot_table = ens
        if args.ensemble is not None:
            ens.write_csv(args.ensemble)
            if not args.quiet:
                print(f"ensemble of {len(tables)} runs → {args.ensemble}")
    if args.plot is not None:
        from ..plotting import measure_figure, save_figure

        paths = save_figure(measure_figure(plot_table, args.measure), args.plot)
        if not args.quiet:
            print("figure → " + ", ".join(str(p) for p in paths))
    return 0
