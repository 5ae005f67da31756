"""Figures of the analysis (matplotlib).

Figures are built as ``matplotlib.figure.Figure`` objects, without pyplot and without touching
``rcParams``: importing or using this module changes no global state.  :func:`save_figure`
writes PNG and PDF.

* :func:`measure_figure` — a measure against time, the strain protocol shaded (loading and
  unloading ramps), one panel per conduction model or per table (e.g. density), mean ± standard
  error bands for ensemble tables.
* :func:`structure_figure` — a 2D snapshot, particles coloured by electrical cluster.
* :func:`convergence_figure` — k̄ and ρ̄ against the minimiser's gradient tolerance (the paper's
  convergence figure).
"""
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from .trajectory import column_name

# mathtext, so that the bars of k̄, σ̄, ρ̄ render in every font
SYMBOLS = {"kbar": r"$\bar{k}$", "sigmabar": r"$\bar{\sigma}$", "rhobar": r"$\bar{\rho}$",
           "inverse_kbar": r"$1/\bar{k}$", "conductance_x": "$G_x$", "conductance_y": "$G_y$",
           "conductance_z": "$G_z$", "n_components": "components",
           "largest_component": "largest cluster"}
#: What the shaded bands of :func:`shade_protocol` mean (legend entries).
PHASE_NAMES = ("stretching (strain rising)", "releasing (strain falling)")


def model_title(label):
    """A panel title for a conduction-model label: ``threshold_3nm`` → "tunnelling threshold
    3 nm", ``simmons_1eV`` → "Simmons tunnelling, ΔE = 1 eV" (other labels as they are)."""
    if label.startswith("threshold_") and label.endswith("nm"):
        return f"tunnelling threshold {label[len('threshold_'):-2]} nm"
    if label.startswith("simmons_") and label.endswith("eV"):
        return f"Simmons tunnelling, ΔE = {label[len('simmons_'):-2]} eV"
    return label


def label_unit(label, measure):
    """Unit of ``measure`` for the model ``label``: conductances are counts ("1") for
    thresholds, S for Simmons; None when unknown."""
    from .measures import measure_units

    g = "S" if label and label.startswith("simmons_") else "1" if label else None
    if g is None or measure not in measure_units() and measure != "inverse_kbar":
        return None
    if measure == "inverse_kbar":
        return f"1/{g}" if g != "1" else "1"
    unit = measure_units(g)[measure]
    return unit.replace("1/(1·Å)", "1/Å").replace("1·Å", "Å")
LOADING, UNLOADING = "#f4d6b0", "#c9dff2"


def save_figure(fig, path, dpi=150):
    """Write ``fig`` as ``<path>.png`` and ``<path>.pdf`` (a suffix of ``path`` is dropped);
    returns the two paths."""
    path = Path(path)
    stem = path.with_suffix("") if path.suffix.lower() in (".png", ".pdf") else path
    out = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    for p in out:
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=dpi)
    return out


def shade_protocol(ax, t, strain, rtol=1e-9, legend=True):
    """Shade the intervals where ``strain`` rises (loading) and falls (unloading); with
    ``legend``, the first band of each kind carries its :data:`PHASE_NAMES` entry."""
    t = np.asarray(t, dtype=float)
    strain = np.asarray(strain, dtype=float)
    if t.size < 2 or not np.isfinite(strain).any():
        return
    step = np.diff(strain)
    tol = rtol * max(np.nanmax(np.abs(strain)), 1e-300)
    sign = np.where(step > tol, 1, np.where(step < -tol, -1, 0))
    start = 0
    named = set()
    for k in range(1, sign.size + 1):
        if k == sign.size or sign[k] != sign[start]:
            if sign[start] != 0:
                kind = 0 if sign[start] > 0 else 1
                label = PHASE_NAMES[kind] if legend and kind not in named else None
                named.add(kind)
                ax.axvspan(t[start], t[k], color=(LOADING, UNLOADING)[kind], lw=0, zorder=0,
                           label=label)
            start = k


def _values(table, measure, label):
    """(mean, sem or None) of a measure column in a run or an ensemble table."""
    if measure == "inverse_kbar":
        mean, sem = _values(table, "kbar", label)
        with np.errstate(divide="ignore"):
            inv = 1.0 / mean
        return inv, None if sem is None else sem / mean**2
    name = column_name(measure, label)
    if name in table:
        return table[name], None
    mean, sem = column_name(name, stat="mean"), column_name(name, stat="sem")
    if mean in table:
        return table[mean], table[sem] if sem in table else None
    raise KeyError(f"the table has no column {name!r} (nor {mean!r}); labels: "
                   f"{table.labels()}")


def plot_measure(ax, table, measure="rhobar", label=None, time="time", band=True,
                 **line_kw):
    """Draw one measure against ``time`` on ``ax`` (mean ± sem band for an ensemble table).

    ``label`` is the conduction model's label (default the table's first).  Returns the line.
    """
    label = label or table.labels()[0]
    t = table[time] if time in table else table["frame"]
    y, sem = _values(table, measure, label)
    (line,) = ax.plot(t, y, **line_kw)
    if band and sem is not None:
        ok = np.isfinite(sem)
        ax.fill_between(t[ok], (y - sem)[ok], (y + sem)[ok], color=line.get_color(),
                        alpha=0.25, lw=0)
    return line


def measure_figure(tables, measure="rhobar", labels=None, titles=None, logy=None,
                   unit=None, ncols=None, time="time", strain="strain", panel_size=(4.2, 3.0),
                   title=None):
    """One panel per conduction model (one table) or per table (several), protocol shaded.

    Parameters
    ----------
    tables : Table or dict {title: Table}
        A run or ensemble table (panels: its model labels, or ``labels``), or several
        (panels: the tables, e.g. densities; the model ``labels[0]`` or each table's first).
    measure : str
        Measure name (``"rhobar"``, ``"kbar"``, ``"inverse_kbar"``, ``"conductance_x"`` …).
    logy : bool, optional
        Logarithmic y axis (default for ρ̄, σ̄ and conductances).
    unit : str, optional
        Unit for the y label.
    titles : sequence of str, optional
        Panel titles (default the model labels or the dict keys); ``title`` the figure's.
    """
    if isinstance(tables, dict):
        panels = [(name, t, (labels or [None])[0]) for name, t in tables.items()]
    else:
        chosen = labels or tables.labels()
        panels = [(lab, tables, lab) for lab in chosen]
    if titles is not None:
        panels = [(name, t, lab) for name, (_, t, lab) in zip(titles, panels)]
    else:
        panels = [(model_title(name), t, lab) for name, t, lab in panels]
    n = len(panels)
    ncols = ncols or min(n, 3)
    nrows = -(-n // ncols)
    fig = Figure(figsize=(panel_size[0] * ncols, panel_size[1] * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    if logy is None:
        logy = measure in ("rhobar", "sigmabar") or measure.startswith("conductance")
    for k, (ax, (name, table, lab)) in enumerate(zip(axes.flat, panels)):
        u = unit if unit is not None else label_unit(lab, measure)
        ylab = SYMBOLS.get(measure, measure) + (f" ({u})" if u and u != "1" else "")
        tcol = time if time in table else "frame"
        if strain in table:
            shade_protocol(ax, table[tcol], table[strain])
        plot_measure(ax, table, measure, lab, time=tcol, color="k", lw=1.2)
        if logy:
            ax.set_yscale("log")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("time (s)" if tcol == "time" else "frame")
        ax.set_ylabel(ylab)
        if k == 0 and strain in table:
            ax.legend(fontsize=7)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def structure_figure(atoms, conduction=None, radius=None, ax=None, contacts=True,
                     cmap="tab10", size=6.0):
    """Snapshot of a 2D frame: particles coloured by electrical cluster.

    Clusters (connected components of aggregates under ``conduction``) get colours by size,
    largest first; aggregates without contacts are grey.  Contacts are drawn as black
    segments, the periodic cell as a dashed outline.  Positions are wrapped into the cell.
    Returns the Figure (``ax``'s when given).
    """
    from .network import electrical_network
    from .resistance import components

    net = electrical_network(atoms, conduction, radius)
    c = net.contacts
    if ax is None:
        fig = Figure(figsize=(size, size), layout="constrained")
        ax = fig.subplots()
    else:
        fig = ax.figure
    a, b, _ = net.aggregate_conductances()
    _, label = components(net.n_aggregates, a, b)
    sizes = np.bincount(label)
    rank = np.empty(sizes.size, dtype=np.int64)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(sizes.size)
    colours = colormaps[cmap]
    agg_rank = rank[label]
    agg_colour = [colours(r % colours.N) if sizes[label[k]] > 1 else (0.75, 0.75, 0.75, 1.0)
                  for k, r in enumerate(agg_rank)]
    pos = c.unwrapped_nd[:, :2]
    cell = c.cell[:2, :2]
    frac = pos @ np.linalg.inv(cell)
    frac[:, c.pbc[:2]] %= 1.0
    pos = frac @ cell
    circles = [Circle(p, c.radius) for p in pos]
    ax.add_collection(PatchCollection(circles, facecolor=[agg_colour[k] for k in c.aggregate_n],
                                      edgecolor="none"))
    if contacts and net.pair_p.size:
        i, j = c.i_p[net.pair_p], c.j_p[net.pair_p]
        vec = (c.unwrapped_nd[j] - c.unwrapped_nd[i] + c.winding_pd[net.pair_p] @ c.cell)[:, :2]
        seg = np.stack([pos[i], pos[i] + vec], axis=1)
        ax.add_collection(LineCollection(seg, colors="k", linewidths=0.8))
    corners = np.array([[0, 0], cell[0], cell[0] + cell[1], cell[1]])
    ax.add_patch(Polygon(corners, closed=True, fill=False, ls="--", lw=0.8, ec="0.4"))
    lo = corners.min(axis=0) - 2 * c.radius
    hi = corners.max(axis=0) + 2 * c.radius
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (Å)")
    ax.set_ylabel("y (Å)")
    n_clusters = int(np.sum(sizes > 1))
    ax.set_title(f"{net.model.label}: {n_clusters} clusters, largest {sizes.max()} of "
                 f"{net.n_aggregates} aggregates", fontsize=10)
    return fig


def convergence_figure(table, x="gtol", label=None, measures=("kbar", "rhobar"),
                       panel_size=(4.2, 3.2)):
    """Measures against the gradient tolerance (log x axis, decreasing to the right)."""
    label = label or table.labels()[0]
    fig = Figure(figsize=(panel_size[0] * len(measures), panel_size[1]), layout="constrained")
    axes = fig.subplots(1, len(measures), squeeze=False)[0]
    for ax, m in zip(axes, measures):
        y, sem = _values(table, m, label)
        xs = table[x] if x in table else table[column_name(x, stat="mean")]
        ax.plot(xs, y, "o-", color="k", ms=3)
        if sem is not None and np.isfinite(sem).any():
            ax.errorbar(xs, y, yerr=sem, fmt="none", ecolor="0.5")
        ax.set_xscale("log")
        ax.invert_xaxis()
        if m in ("rhobar", "sigmabar"):
            ax.set_yscale("log")
        ax.set_xlabel(x)
        ax.set_ylabel(SYMBOLS.get(m, m))
    fig.suptitle(label, fontsize=10)
    return fig
