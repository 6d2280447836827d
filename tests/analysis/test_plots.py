"""Plots are produced (Agg) and carry the analysed data."""
import matplotlib
import numpy as np

matplotlib.use("Agg")

from ase_lsm.analysis import BrokenBonds, KineticEnergy, WaveArrivals, universe  # noqa
from ase_lsm.io import H5MDWriter  # noqa: E402


def test_plots_render_to_png(lattice_run, tmp_path):
    import matplotlib.pyplot as plt
    atoms, dyn = lattice_run()
    w = H5MDWriter(tmp_path / "r.h5md", atoms, dyn=dyn)
    dyn.attach(w, interval=5)
    dyn.run(40)
    w.close()
    u = universe(tmp_path / "r.h5md")
    fig, axes = plt.subplots(1, 3, figsize=(12, 4))
    bb = BrokenBonds(u).run()
    ax = bb.plot(ax=axes[0])
    assert len(ax.collections[0].get_offsets()) == atoms.calc.bonds.n_broken
    KineticEnergy(u.atoms).run().plot(ax=axes[1])
    assert np.allclose(axes[1].lines[0].get_xdata(), np.arange(9) * 0.5)
    WaveArrivals(u, [0, 8, 15], component=None).run().plot(ax=axes[2])
    fig.savefig(tmp_path / "fig.png")
    plt.close(fig)
    assert (tmp_path / "fig.png").stat().st_size > 10_000
