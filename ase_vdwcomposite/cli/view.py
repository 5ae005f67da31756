"""``vdwcomposite view``: ase gui with particles at true size, coloured by aggregate."""


def register(sub):
    """Add ``view`` to the sub-parsers ``sub``."""
    v = sub.add_parser("view", help="open ase gui with particles at true size",
                       description="Open ase gui on trajectory files, particles drawn at their "
                                   "radius and coloured by aggregate (tag).")
    v.add_argument("files", nargs="*")
    v.add_argument("--radius", type=float, default=None,
                   help="particle radius, Å (default: info['radius'] of the first frame)")
    v.add_argument("--print-config", action="store_true",
                   help="print the path of the ase gui config file (for ase gui --configfile) "
                        "and exit")
    v.set_defaults(func=run)
    return v



def run(args):
    from ..gui import config_for, view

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
    from ..gui import NoDisplayError
    try:
        view(args.files, radius=args.radius)
    except NoDisplayError as exc:
        raise SystemExit(f"vdwcomposite view: {exc}") from None


