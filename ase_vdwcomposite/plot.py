"""Pictures of 2D frames with matplotlib: particles as discs of true radius, coloured by aggregate
(or by any per-atom label), periodic images where discs cross the cell edge, cell outline.

No global matplotlib state is changed; every function draws on the axes it is given.
"""
import numpy as np

from .geometry import Scene, particle_radius


def label_colours(labels, cmap="tab20"):
    """RGBA colours (N, 4) for integer labels (e.g. tags): a qualitative colormap cycled, labels
    numbered in order of first appearance so neighbouring ids differ."""
    import matplotlib

    labels = np.asarray(labels)
    _, inv = np.unique(labels, return_inverse=True)
    cm = matplotlib.colormaps[cmap]
    n = getattr(cm, "N", 20)
    return cm(inv.reshape(-1) % n)


def plot_structure(atoms, ax=None, radius=None, labels=None, colours=None, images=True,
                   cell=True, edgecolour="k", linewidth=0.2, title=None, length_unit="nm"):
    """Draw a 2D frame: discs of radius ``radius`` (Å; default ``atoms.info['radius']``).

    Parameters
    ----------
    atoms : ase.Atoms
        A 2D scene (z = 0, pbc[2] False); 3D frames raise ``ValueError``.
    ax : matplotlib Axes, optional
        Drawn on; a new figure is made when omitted.
    labels : (N,) int, optional
        Colour classes (default: tags, i.e. aggregates); e.g. electrical clusters.
    colours : (N, 3|4) array, optional
        Explicit per-atom colours instead of ``labels``.
    images : bool
        Also draw the periodic images of discs that cross the cell edge, clipped to the cell.
    cell : bool
        Draw the cell outline.
    length_unit : {"nm", "Å"}
        Unit of the axes.

    Returns the axes.
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle, Polygon

    scene = Scene.from_atoms(atoms)
    if scene.dim != 2:
        raise ValueError("plot_structure draws 2D frames (z = 0, pbc[2] False); for 3D use "
                         "ase.visualize.plot.plot_atoms(atoms, radii=...)")
    radius = particle_radius(atoms, radius)
    scale = {"nm": 0.1, "Å": 1.0}[length_unit]
    if colours is None:
        colours = label_colours(atoms.get_tags() if labels is None else labels)
    colours = np.asarray(colours)
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 6))
    pos, lattice = scene.positions, scene.cell
    frac = pos @ np.linalg.inv(lattice)
    frac -= np.floor(frac)
    shifts = [(0, 0)]
    if images:
        shifts = [(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1) if scene.pbc[0] or i == 0
                  if scene.pbc[1] or j == 0]
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]]) @ lattice * scale
    clip = Polygon(corners, closed=True, facecolor="none", edgecolor="none")
    ax.add_patch(clip)
    width = np.linalg.norm(lattice, axis=1)
    margin = radius / width
    for s in shifts:
        f = frac + s
        keep = np.all((f > -margin) & (f < 1 + margin), axis=1) if s != (0, 0) else slice(None)
        centres = (f[keep] @ lattice) * scale
        discs = [Circle(c, radius * scale) for c in centres]
        coll = PatchCollection(discs, facecolors=colours[keep], edgecolors=edgecolour,
                               linewidths=linewidth)
        if images:
            coll.set_clip_path(clip)
        ax.add_collection(coll)
    if cell:
        ax.add_patch(Polygon(corners, closed=True, fill=False, edgecolor="0.3", lw=0.8))
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    pad = 0.0 if images else radius * scale
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x ({length_unit})")
    ax.set_ylabel(f"y ({length_unit})")
    if title is not None:
        ax.set_title(title)
    return ax


def save_structure(atoms, path, dpi=150, **kwargs):
    """Draw ``atoms`` with :func:`plot_structure` and save to ``path`` (PNG, PDF, ...)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    plot_structure(atoms, ax=ax, **kwargs)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
