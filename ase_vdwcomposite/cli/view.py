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
    """Handler of ``view``: errors (no file, an unreadable file, no display) propagate to the
    command's one-line report (exit status 2)."""
    from ..gui import config_for, first_frame, view

    if args.print_config:
        radius = args.radius
        if radius is None:
            radius = first_frame(args.files[0]).info.get("radius", 500.0) if args.files \
                else 500.0
        print(config_for(radius))
        return 0
    if not args.files:
        raise ValueError("give a trajectory or structure file")
    view(args.files, radius=args.radius)
    return 0


