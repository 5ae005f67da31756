"""How long ``ase gui`` takes to show a strain frame with the shipped configuration, and with
the unit-cell outline that configuration leaves off.

Opens the gui on the first frames of a trajectory (default: a 500-particle System 1 structure
built on the spot), draws once (window open + first draw) and five times more (redraw), with
the aggregate colours of ``vdwcomposite view``.  Needs a display; on a machine without one:

    xvfb-run -a python benchmarks/bench_gui.py [run.traj]
"""
import sys
import tempfile
import time
from pathlib import Path

from ase.io import read, write

from ase_vdwcomposite import units
from ase_vdwcomposite.build import composite
from ase_vdwcomposite.gui import config_for, gui_images, read_config, tag_colours


def timed_gui(path, config):
    from ase.gui.gui import GUI

    first = read(path, index=0)
    t0 = time.perf_counter()
    gui = GUI(gui_images([f"{path}@0:3"], config), config=read_config(config))
    tags = first.get_tags()
    gui.colormode = "tag"
    gui.colormode_data = tag_colours(int(tags.max()) - int(tags.min()) + 1), int(tags.min()), \
        int(tags.max()) + 1
    gui.draw()
    gui.window.win.update()
    t1 = time.perf_counter()
    for _ in range(5):
        gui.draw()
        gui.window.win.update()
    t2 = time.perf_counter()
    gui.exit()
    return t1 - t0, (t2 - t1) / 5, len(first)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    tmp = Path(tempfile.mkdtemp())
    if argv:
        path = argv[0]
    else:
        path = str(tmp / "system1.traj")
        write(path, composite([(25, 15), (25, 5)], radius=units.PAPER_RADIUS, fraction=0.30,
                              seed=1))
    radius = read(path, index=0).info.get("radius", units.PAPER_RADIUS)
    shipped = config_for(radius)
    outline = tmp / "with-cell.ini"
    outline.write_text(Path(shipped).read_text().replace("show_unit_cell = False",
                                                         "show_unit_cell = True"))
    print("| configuration | particles | open + first draw (s) | redraw (ms) |\n|---|---|---|---|")
    for name, config in (("shipped (no cell outline)", shipped), ("with the cell outline",
                                                                    outline)):
        first, redraw, n = timed_gui(path, config)
        print(f"| {name} | {n} | {first:.2f} | {1e3 * redraw:.0f} |", flush=True)


if __name__ == "__main__":
    main()
