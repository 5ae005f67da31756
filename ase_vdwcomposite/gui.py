"""``ase gui`` at true particle size, coloured by aggregate.

ASE draws atoms at covalent radii (carbon: 0.76 Å), so 500 Å particles show as dots.  The package
ships an ``ase gui`` configuration (:data:`CONFIG`, ``data/gui.ini``) that draws carbon at 500 Å;
:func:`config_for` writes one for any radius, and :func:`view` opens ``ase gui`` with it and with
ASE's colouring by tag (= aggregate).
"""
import tempfile
from importlib.resources import files
from pathlib import Path

import numpy as np

from .errors import plain


class NoDisplayError(RuntimeError):
    """``ase gui`` cannot open a window (no display)."""


#: Path of the shipped ``ase gui`` configuration (carbon drawn at R = 500 Å).
CONFIG = Path(str(files("ase_vdwcomposite") / "data" / "gui.ini"))


def config_for(radius, directory=None):
    """Path of an ``ase gui`` configuration that draws carbon at ``radius`` (Å): the shipped
    file when ``radius`` is 500 Å, otherwise a copy written to ``directory`` (default: a fresh
    temporary directory)."""
    radius = float(radius)
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a positive length in Å, got {plain(radius)}")
    if radius == 500.0:
        return CONFIG
    text = CONFIG.read_text().replace('{"C": 500.0}', f'{{"C": {radius!r}}}')
    directory = Path(tempfile.mkdtemp(prefix="vdwcomposite-gui-") if directory is None
                     else directory)
    path = directory / f"gui-R{radius:g}.ini"
    path.write_text(text)
    return path


#: The oldest ASE whose gui takes a configuration file (``Config.read(path)``,
#: ``Images(config=...)``); the rest of the package needs only the ``ase`` bound of pyproject.
GUI_ASE = (3, 30)


def read_config(path):
    """``ase.config.Config`` of the configuration file ``path``."""
    import ase
    from ase.config import Config

    if tuple(int(x) for x in ase.__version__.split(".")[:2]) < GUI_ASE:
        raise RuntimeError(f"ase gui with a configuration file needs ase >= "
                           f"{'.'.join(map(str, GUI_ASE))} (found {ase.__version__}): "
                           "pip install -U ase")
    return Config.read(Path(path))


def gui_images(filenames, config):
    """``ase.gui.images.Images`` read from ``filenames`` with the configuration file ``config``."""
    from ase.gui.images import Images

    images = Images(config=read_config(config))
    images.read([str(f) for f in filenames])
    return images


def tag_colours(ntags, cmap="tab20"):
    """ASE gui ``colormode_data`` colour list: ``ntags`` colours cycling through a qualitative
    matplotlib colormap, so neighbouring aggregate ids differ."""
    import matplotlib
    from matplotlib.colors import rgb2hex

    cm = matplotlib.colormaps[cmap]
    n = getattr(cm, "N", 20)
    return [rgb2hex(cm(i % n)[:3]) for i in range(max(int(ntags), 1))]


def first_frame(filename):
    """Frame 0 of ``filename`` (``ase gui`` syntax, ``file@index`` allowed), after checking
    that every frame of a ``.traj`` reads (``ValueError`` naming a truncated or foreign
    file)."""
    from ase.io.formats import parse_filename

    from . import frames

    path, _ = parse_filename(str(filename), None)
    if str(path).endswith(".traj"):
        frames.check_trajectory(path)
    return frames.read_frames(path, 0, rigid=False)[0]


def view(filenames, radius=None):
    """Open ``ase gui`` on trajectory/structure files with particles at true size, coloured by
    aggregate.  ``radius`` (Å) defaults to ``info['radius']`` of the first frame.  Raises
    ``ValueError`` naming a file that does not read, :class:`NoDisplayError` without a
    display."""
    filenames = [str(f) for f in filenames]
    first = first_frame(filenames[0])
    for name in filenames[1:]:
        first_frame(name)
    if radius is None:
        radius = first.info.get("radius", 500.0)
    config = config_for(radius)
    images = gui_images(filenames, config)

    from ase.gui.gui import GUI

    try:
        gui = GUI(images, config=read_config(config))
    except Exception as exc:  # tkinter.TclError and friends: no display to open a window on
        if "display" not in str(exc).lower():
            raise
        raise NoDisplayError(f"cannot open a window: {exc}.  On a machine without a screen, "
                             "`vdwcomposite build --png` or `ase_vdwcomposite.plotting` draws "
                             "pictures") from exc
    images.notify_new_images = gui.obs.new_images.notify
    tags = first.get_tags()
    if len(tags):
        lo, hi = int(tags.min()), int(tags.max())
        gui.colormode = "tag"
        gui.colormode_data = tag_colours(hi - lo + 1), lo, hi + 1
        gui.draw()
    gui.run()
