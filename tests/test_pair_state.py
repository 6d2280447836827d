"""A calculator state keeps the positions its Verlet list was built at, not the list:
a load builds the list again there. Its touching pairs then come in the canonical
order by id of the list saved, so the contact sums, and the run after the load,
are the straight run's bit for bit; a state of an earlier version (which kept the
list) loads as before, and so does a state loaded into a calculator with another
skin (other pairs that do not touch, another rebuild schedule: the same forces).
"""
import numpy as np
import pytest

import ase_lsm as lsm

E = lsm.effects


def effects():
    return [E.ElasticBond(k=1.0, r_cut=1.02),
            E.Friction(k_n=1.0, k_s=0.4, mu_s=0.5, mu_d=0.4)]


def shaken_lattice():
    """A 2D lattice whose bonds break within the run, so that frictional contacts
    with history exist when the state is taken."""
    atoms = lsm.lattice.triangular(14, 12)
    rng = np.random.default_rng(2)
    p = np.zeros((len(atoms), 3))
    p[:, :2] = rng.normal(0.0, 0.04, (len(atoms), 2))
    atoms.set_momenta(p)
    atoms.calc = lsm.LatticeSolid(effects())
    return atoms


@pytest.mark.parametrize("variant", ["now", "earlier_format", "other_skin"])
def test_a_loaded_state_continues_the_run_bit_for_bit(variant, monkeypatch):
    atoms = shaken_lattice()
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05, guard=False)
    dyn.run(40)
    d = atoms.calc.state_dict()
    nl = atoms.calc.nlist
    assert "pair_i" not in d["pairs"] and nl.npairs > 0
    # (the list was built some steps before: its positions are not the current ones)
    assert not np.array_equal(nl.x_build, atoms.positions)
    assert atoms.calc.runtimes[0].n_broken > 0          # contacts with history
    assert atoms.calc.runtimes[1].table.n_active > 0
    if variant == "earlier_format":
        # a format-2 state, as ase_lsm wrote before: the list itself, put back
        ids = atoms.arrays["lsm_id"]
        d["format"] = 2
        d["pairs"]["pair_i"] = ids[nl.pi[:nl.npairs]].copy()
        d["pairs"]["pair_j"] = ids[nl.pj[:nl.npairs]].copy()
    installed = []
    real_install = lsm.state.NeighborList.install
    monkeypatch.setattr(lsm.state.NeighborList, "install",
                        lambda self, *a: installed.append(1) or real_install(self, *a))
    b = atoms.copy()
    b.calc = lsm.LatticeSolid(effects(), skin=0.21 if variant == "other_skin"
                              else None)
    b.calc.load_state_dict(d, b)
    assert len(installed) == (variant == "earlier_format")
    if variant == "now":
        # the list built again is the list saved
        assert b.calc.nlist.npairs == nl.npairs
        assert np.array_equal(b.calc.nlist.pi[:nl.npairs], nl.pi[:nl.npairs])
        assert np.array_equal(b.calc.nlist.pj[:nl.npairs], nl.pj[:nl.npairs])
        assert b.calc.nlist.nbuilds == nl.nbuilds
    elif variant == "other_skin":
        assert b.calc.nlist.npairs != nl.npairs          # other, non-touching pairs
    # a fresh evaluation over the list built again gives the run's forces (the
    # load puts back the forces the integrator held: compare an evaluation)
    b.calc.results = {}
    assert np.array_equal(b.calc.peek(b, ["forces"])["forces"], atoms.get_forces())
    dyn2 = lsm.md.LSMVerlet(b, timestep=0.05, guard=False)
    dyn.run(40)
    dyn2.run(40)
    assert np.array_equal(b.positions, atoms.positions)
    assert np.array_equal(b.get_momenta(), atoms.get_momenta())
    assert (b.calc.runtimes[1].energy_dissipated
            == atoms.calc.runtimes[1].energy_dissipated)


def test_the_state_holds_no_pair_list():
    # 16 B per pair less in every checkpoint and in the guard's snapshot
    atoms = shaken_lattice()
    atoms.get_forces()
    pairs = atoms.calc.state_dict()["pairs"]
    assert set(pairs) == {"x_build", "nbuilds"}
    assert pairs["x_build"].shape == (len(atoms), 3)
