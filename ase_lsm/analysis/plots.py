"""matplotlib figures of the analyses (imported lazily; Agg works headless)."""
import numpy as np


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt
        _, ax = plt.subplots()
    return ax


def plot_fracture(results, ax=None, s=4, cmap="viridis", extent=None, axes=(0, 1)):
    """Break midpoints projected on the plane of ``axes`` (horizontal, vertical),
    coloured by break time; returns the Axes.

    ``extent = (hmin, hmax, vmin, vmax)`` frames the sample (default: the breaks).
    """
    ax = _axes(ax)
    h, v = axes
    ok = results.break_frame >= 0
    m = results.midpoint[ok]
    sc = ax.scatter(m[:, h], m[:, v], c=results.break_time[ok], s=s, cmap=cmap)
    if extent is not None:
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_aspect("equal", adjustable="box")
    else:
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("xyz"[h])
    ax.set_ylabel("xyz"[v])
    ax.set_title(f"{int(ok.sum())} broken bonds")
    ax.figure.colorbar(sc, ax=ax, label="break time")
    return ax


def plot_kinetic_energy(ke, ax=None, threshold=None):
    """Kinetic energy against time with slip events shaded; returns the Axes."""
    ax = _axes(ax)
    t, e = ke.results.times, ke.results.kinetic_energy
    ax.plot(t, e, lw=1)
    ev = ke.slip_events(threshold=threshold)
    for a, b in zip(ev["t_start"], ev["t_end"]):
        ax.axvspan(a, b, color="C1", alpha=0.3)
    ax.axhline(ev["threshold"], color="C1", ls=":", lw=1)
    ax.set_xlabel("time")
    ax.set_ylabel("kinetic energy")
    return ax


def plot_traces(waves, ax=None, distance=None):
    """Receiver traces offset by distance, with onset and peak picks; returns Axes."""
    ax = _axes(ax)
    r = waves.results
    nrec = len(r.traces)
    off = np.arange(nrec, dtype=float) if distance is None else np.asarray(distance)
    amp = np.abs(r.traces).max() or 1.0
    gap = np.min(np.diff(np.sort(off))) if nrec > 1 else 1.0
    for k in range(nrec):
        ax.plot(r.times, off[k] + 0.8 * gap * r.traces[k] / amp, "k", lw=0.8)
    ax.plot(r.onset, off, "b|", ms=12, label="onset")
    ax.plot(r.peak, off, "r|", ms=12, label="peak")
    ax.set_xlabel("time")
    ax.set_ylabel("receiver distance" if distance is not None else "receiver")
    ax.legend()
    return ax


def plot_strain_map(x, value, axes=(0, 1), ax=None, s=4, cmap="magma",
                    label="shear strain"):
    """Particles projected on the plane of ``axes`` coloured by ``value`` (NaN:
    particles whose strain is undefined, drawn grey); returns the Axes."""
    ax = _axes(ax)
    h, v = axes
    bad = ~np.isfinite(value)
    if bad.any():
        ax.scatter(x[bad, h], x[bad, v], s=s, c="0.75", label="undefined")
    sc = ax.scatter(x[~bad, h], x[~bad, v], c=value[~bad], s=s, cmap=cmap)
    ax.figure.colorbar(sc, ax=ax, label=label)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("xyz"[h])
    ax.set_ylabel("xyz"[v])
    if bad.any():
        ax.legend(loc="upper right", fontsize="small")
    return ax
