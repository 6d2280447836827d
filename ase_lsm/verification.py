"""The paper's verification test: P and S waves from a point source in a 2D lattice.

Abe, Place & Mora (2004), "Verification Tests": a regular triangular lattice (64 x 64,
spacing 1, m = 1, k = 1); the centre particle is displaced by

.. math::  d_x = a_x e^{-(t - t_{0x})^2 / b_x}, \\qquad d_y = a_y e^{-(t - t_{0y})^2 / b_y}

with a = 0.1, b = 3, t0x = 3, t0y = 4. Receivers on the +x axis record the displacement
u; the P arrival is the peak of |u_x| and the S arrival the peak of |u_y| (the source's
x motion radiates P along x, its y motion S); the speed is the least-squares slope of
distance against arrival time. Theory (lsm-physics.md 4.1): v_p = sqrt(9/8) a sqrt(k/m)
= 1.0607, v_s = sqrt(3/8) a sqrt(k/m) = 0.6124. The paper measured 1.04 +- 0.02 and
0.59 +- 0.02; ESyS-Particle 2.3.5 with receivers at 8, 12, 16, 20 and a 45-unit window
gives 1.0336 and 0.5984 (peak picking reads ~2.5% low: 2D Green's-function tail and
dispersion). The window must reach t ~ 42 for the S peak at 20 (it arrives at t ~ 38).
"""
import numpy as np

from .calculator import LatticeSolid
from .effects import ElasticBond
from .lattice import triangular
from .md import LSMVerlet

V_P = np.sqrt(9.0 / 8.0)
V_S = np.sqrt(3.0 / 8.0)


def source(t, a=0.1, b=3.0, t0=(3.0, 4.0)):
    """Displacement (dx, dy) and velocity (vx, vy) of the source at time t."""
    gx = a * np.exp(-(t - t0[0]) ** 2 / b)
    gy = a * np.exp(-(t - t0[1]) ** 2 / b)
    return (gx, gy), (-2 * (t - t0[0]) / b * gx, -2 * (t - t0[1]) / b * gy)


def _peak_time(t, u):
    """Time of max |u| refined by a parabola through the three samples around it."""
    a = np.abs(u)
    i = int(np.argmax(a))
    if 0 < i < len(a) - 1:
        y0, y1, y2 = a[i - 1], a[i], a[i + 1]
        den = y0 - 2 * y1 + y2
        if den != 0:
            return t[i] + 0.5 * (y0 - y2) / den * (t[1] - t[0])
    return t[i]


def wave_test(n=64, dt=0.05, t_end=45.0, receivers=(8, 12, 16, 20), k=1.0, mass=1.0,
              spacing=1.0, snapshot_time=29.0, calc_factory=None, dynamics=LSMVerlet,
              dyn_kwargs=None, distribute=None):
    """Run the paper's wave test; return a dict with speeds, traces and a snapshot.

    ``distribute``: None (serial) or a function Atoms -> ParallelAtoms, e.g.
    ``ase_lsm.parallel.distribute`` (run under ``mpiexec``; every rank calls
    wave_test). The source and receivers are then addressed by global id, the traces
    are summed over ranks (each receiver is recorded by its owner), and the snapshot,
    with ``snapshot["rank"]`` the owner of every particle, exists on rank 0 only.

    Returns
    -------
    dict with ``v_p``, ``v_s`` (measured), ``t_p``, ``t_s`` (arrival times),
    ``distances``, ``times`` and ``ux``, ``uy`` (receiver traces, (nt, nrec)),
    ``snapshot`` (positions and displacement at ``snapshot_time``), ``atoms``.
    """
    atoms = triangular(n, n, spacing=spacing, mass=mass)
    x0 = atoms.get_positions()          # global ids = row indices of the full lattice
    if distribute is not None:
        atoms = distribute(atoms)
    parallel = getattr(atoms, "parallel", False)
    if calc_factory is None:
        atoms.calc = LatticeSolid([ElasticBond(k=k)])
    else:
        atoms.calc = calc_factory()
    centre = x0[:, :2].mean(axis=0)
    src = int(np.argmin(((x0[:, :2] - centre) ** 2).sum(axis=1)))
    rec = []
    for d in receivers:
        target = x0[src, :2] + [d * spacing, 0.0]
        rec.append(int(np.argmin(((x0[:, :2] - target) ** 2).sum(axis=1))))
    rec = np.array(rec)
    dist = np.linalg.norm(x0[rec, :2] - x0[src, :2], axis=1)
    dyn = dynamics(atoms, timestep=dt, **(dyn_kwargs or {}))
    nsteps = int(round(t_end / dt))
    times = np.arange(nsteps + 1) * dt
    ux = np.zeros((nsteps + 1, len(rec)))
    uy = np.zeros_like(ux)
    snap = {}
    state = {"step": 0}

    def local(gid):
        # local row of a global id (-1: another rank owns it); rows follow migration
        if not parallel:
            return gid
        hit = np.flatnonzero(atoms.arrays["lsm_id"] == gid)
        return int(hit[0]) if len(hit) else -1

    def drive():
        # prescribed source displacement at the current time (after each step)
        t = state["step"] * dt
        (gx, gy), (vx, vy) = source(t)
        pos = atoms.arrays["positions"]
        s = local(src)
        if s >= 0:
            pos[s, 0] = x0[src, 0] + gx
            pos[s, 1] = x0[src, 1] + gy
            atoms.arrays["momenta"][s, :2] = [mass * vx, mass * vy]
        if parallel:
            for c, r in enumerate(rec):
                lr = local(r)
                if lr >= 0:
                    ux[state["step"], c] = pos[lr, 0] - x0[r, 0]
                    uy[state["step"], c] = pos[lr, 1] - x0[r, 1]
        else:
            u = pos[rec] - x0[rec]
            ux[state["step"]] = u[:, 0]
            uy[state["step"]] = u[:, 1]
        if abs(t - snapshot_time) < 0.5 * dt:
            if parallel:     # collective: every rank's observer runs at this step
                from .parallel.gather import gather_arrays, gather_owner
                g = gather_arrays(atoms, ["positions"])
                owner = gather_owner(atoms)
                if g is not None:
                    snap["positions"] = x0.copy()
                    snap["displacement"] = g["positions"] - x0
                    snap["rank"] = owner
                    snap["time"] = t
            else:
                snap["positions"] = x0.copy()
                snap["displacement"] = pos - x0
                snap["time"] = t
        state["step"] += 1

    atoms.set_momenta(np.zeros((len(atoms), 3)))
    dyn.attach(drive, interval=1)
    dyn.run(nsteps)
    if parallel:    # each trace was recorded by one rank, zeros elsewhere: exact sum
        ux = atoms.sum_over_ranks(ux)
        uy = atoms.sum_over_ranks(uy)
    t_p = np.array([_peak_time(times, ux[:, r]) for r in range(len(rec))])
    t_s = np.array([_peak_time(times, uy[:, r]) for r in range(len(rec))])
    v_p = np.polyfit(t_p, dist, 1)[0]
    v_s = np.polyfit(t_s, dist, 1)[0]
    theory = np.sqrt(k / mass) * spacing
    return {"v_p": v_p, "v_s": v_s, "v_p_theory": V_P * theory,
            "v_s_theory": V_S * theory, "t_p": t_p, "t_s": t_s, "distances": dist,
            "times": times, "ux": ux, "uy": uy, "snapshot": snap, "atoms": atoms,
            "source": src, "receivers": rec}


def print_report(r):
    """Receiver arrivals and wave speeds against theory (the examples' printout)."""
    print("receiver distance  P arrival  S arrival")
    for d, tp, ts in zip(r["distances"], r["t_p"], r["t_s"]):
        print(f"{d:17.1f}  {tp:9.2f}  {ts:9.2f}")
    for w in ("p", "s"):
        v, th = r[f"v_{w}"], r[f"v_{w}_theory"]
        print(f"v_{w} = {v:.4f}   theory {th:.4f}   ratio {v / th:.3f}")


def draw_displacement(fig, axes, r):
    """u_x and u_y at the snapshot time on two matplotlib axes, receivers marked."""
    import numpy as np
    snap = r["snapshot"]
    x, u = snap["positions"], snap["displacement"]
    for a, comp, name in ((axes[0], 0, "u_x (P along x)"),
                          (axes[1], 1, "u_y (S along x)")):
        lim = np.abs(u[:, comp]).max()
        sc = a.scatter(x[:, 0], x[:, 1], c=u[:, comp], s=6, cmap="seismic",
                       vmin=-lim, vmax=lim)
        a.plot(x[r["receivers"], 0], x[r["receivers"], 1], "k^", ms=6)
        a.set_aspect("equal")
        a.set_title(f"{name} at t = {snap['time']:.0f}")
        fig.colorbar(sc, ax=a, shrink=0.8)
