"""Bad input is refused at construction with a message naming the parameter, the value
and the fix (issue 11, item 2: tag selections, loaders, decomposition grid); numpy
scalars are accepted wherever a Python number is."""
import numpy as np
import pytest

import ase_lsm as lsm
from ase_lsm.effects.selection import as_tags, integer
from ase_lsm.loading import WallMover, WallServo

E = lsm.effects


# ------------------------------------------------------------------ tag selections
TAGGED = [
    ("Repulsion.tags", lambda t: E.Repulsion(k=1.0, tags=t)),
    ("Friction.tags", lambda t: E.Friction(k_n=1.0, k_s=0.5, mu_s=0.4, mu_d=0.3,
                                           tags=t)),
    ("Gravity.tags", lambda t: E.Gravity(tags=t)),
    ("ExternalForce.tags", lambda t: E.ExternalForce(tags=t)),
    ("ViscousDamping.tags", lambda t: E.ViscousDamping(nu=0.1, tags=t)),
    ("LocalDamping.tags", lambda t: E.LocalDamping(alpha=0.1, tags=t)),
    ("ElasticWall.tags", lambda t: E.ElasticWall("w", (0, 0, 0), (0, 1, 0), k=1.0,
                                                 tags=t)),
    ("BondedWall.tags", lambda t: E.BondedWall("w", (0, 0, 0), (0, 1, 0), k=1.0,
                                               tags=t)),
    ("ElasticBond.within", lambda t: E.ElasticBond(k=1.0, within=(t,))),
]


@pytest.mark.parametrize("name, make", TAGGED, ids=[n for n, _ in TAGGED])
@pytest.mark.parametrize("bad, error, shown", [
    (1.5, ValueError, "1.5"),
    (-1, ValueError, "-1"),
    ((1, -2), ValueError, "-2"),
    (float("nan"), ValueError, "nan"),
    (np.float64(2.5), ValueError, "2.5"),
    (True, TypeError, "True"),
    ("1", TypeError, "'1'"),
    ((1, None), TypeError, "None"),
])
def test_tag_selections_that_are_not_non_negative_integers_are_refused(
        name, make, bad, error, shown):
    with pytest.raises(error) as err:
        make(bad)
    msg = str(err.value)
    assert name in msg and shown in msg
    assert "non-negative integers" in msg        # the fix


@pytest.mark.parametrize("name, make", TAGGED, ids=[n for n, _ in TAGGED])
def test_tag_selections_accept_numpy_integers_and_integral_floats(name, make):
    eff = make((np.int64(2), np.int32(1), 3.0, np.float64(4.0)))
    sel = eff.within[0] if name.endswith("within") else eff.tags
    assert sel == (1, 2, 3, 4) and all(type(t) is int for t in sel)
    eff = make(np.int64(7))
    sel = eff.within[0] if name.endswith("within") else eff.tags
    assert sel == (7,)


def test_tag_selection_from_a_numpy_array_and_through_todict():
    assert as_tags(np.array([3, 1, 3]), "Repulsion.tags") == (1, 3)
    rep = E.Repulsion(k=1.0, tags=np.array([2, 5]))
    back = E.Repulsion.fromdict(rep.todict())
    assert back.tags == (2, 5) and back == rep


def test_integer_helper_names_the_parameter_value_and_fix():
    assert integer("n", np.int64(3), minimum=1) == 3
    with pytest.raises(ValueError, match=r"steps must be >= 0, got -2; use 0"):
        integer("steps", -2, minimum=0, fix="use 0")
    with pytest.raises(TypeError, match=r"steps must be an integer, got None"):
        integer("steps", None)


# --------------------------------------------------------------------------- loaders
def wall_scene(bonded=False):
    atoms = lsm.lattice.triangular(6, 6)
    y = atoms.positions[:, 1]
    atoms.set_tags(np.where(y < 0.1, 1, 0))
    top = y.max() + 0.5
    walls = [E.ElasticWall("top", (0, top, 0), (0, -1, 0), k=10.0)]
    if bonded:
        walls.append(E.BondedWall("bottom", (0, 0, 0), (0, 1, 0), k=10.0, tags=(1,)))
    atoms.calc = lsm.LatticeSolid([E.ElasticBond(k=1.0), E.Repulsion(k=1.0)] + walls)
    atoms.set_momenta(np.zeros((len(atoms), 3)))
    return lsm.md.LSMVerlet(atoms, timestep=0.05)


@pytest.mark.parametrize("Loader, kw", [
    (WallMover, dict(velocity=(0, -0.01, 0))),
    (WallServo, dict(target=1.0, gain=0.01)),
])
def test_unknown_wall_label_names_the_label_and_the_scene_walls(Loader, kw):
    dyn = wall_scene(bonded=True)
    with pytest.raises(ValueError) as err:
        Loader(dyn, "topp", **kw)
    msg = str(err.value)
    assert Loader.__name__ in msg and "'topp'" in msg
    assert "['bottom', 'top']" in msg


def test_loader_on_a_scene_without_walls_says_so():
    atoms = lsm.lattice.triangular(4, 4)
    atoms.calc = lsm.LatticeSolid([E.ElasticBond(k=1.0)])
    dyn = lsm.md.LSMVerlet(atoms, timestep=0.05)
    with pytest.raises(ValueError, match="the scene has no walls"):
        WallMover(dyn, "top", velocity=(0, 1, 0))


def test_loader_without_a_lattice_solid_is_refused():
    from ase.calculators.emt import EMT
    from ase.md.verlet import VelocityVerlet
    atoms = lsm.lattice.triangular(4, 4)
    atoms.calc = EMT()
    with pytest.raises(TypeError, match="no LatticeSolid with walls"):
        WallServo(VelocityVerlet(atoms, timestep=0.05), "top", target=1.0, gain=0.1)


@pytest.mark.parametrize("velocity, error, shown", [
    ((0, float("nan"), 0), ValueError, "nan"),
    ((0, float("inf"), 0), ValueError, "inf"),
    ((0, -0.01), ValueError, "shape (2,)"),
    (((0, 0, 1), (0, 0, 1)), ValueError, "shape (2, 3)"),
    (("a", 0, 0), TypeError, "'a'"),
    (None, TypeError, "None"),
])
def test_wall_mover_refuses_a_bad_velocity(velocity, error, shown):
    with pytest.raises(error) as err:
        WallMover(wall_scene(), "top", velocity=velocity)
    msg = str(err.value)
    assert "WallMover" in msg and "velocity" in msg and shown in msg


@pytest.mark.parametrize("speed", [0.01, np.float64(0.01), np.int64(1)])
def test_wall_mover_scalar_velocity_needs_along_normal(speed):
    dyn = wall_scene()
    with pytest.raises(ValueError) as err:
        WallMover(dyn, "top", velocity=speed)
    msg = str(err.value)
    assert "is a number" in msg and "along='normal'" in msg and "3-vector" in msg
    # with along="normal": that speed along the wall's normal (into the sample)
    m = WallMover(dyn, "top", velocity=speed, along="normal")
    assert np.array_equal(m.velocity, float(speed) * np.array([0.0, -1.0, 0.0]))
    dyn.attach(m, interval=1)
    y0 = dyn.atoms.calc.walls["top"].origin[1]
    dyn.run(4)
    assert m.calls == 5                 # ASE calls observers once before the steps too
    assert dyn.atoms.calc.walls["top"].origin[1] == pytest.approx(
        y0 - 5 * float(speed) * dyn.dt, rel=1e-12)


def test_wall_mover_along_other_than_normal_is_refused():
    with pytest.raises(ValueError, match=r"along='x'.*along='normal'"):
        WallMover(wall_scene(), "top", velocity=0.1, along="x")
    with pytest.raises(ValueError, match="velocity must be finite"):
        WallMover(wall_scene(), "top", velocity=np.nan, along="normal")


@pytest.mark.parametrize("ramp, error, shown", [
    (-5, ValueError, "-5"), (2.5, ValueError, "2.5"), (np.nan, ValueError, "nan"),
    ("10", TypeError, "'10'"),
])
def test_wall_mover_refuses_a_bad_ramp(ramp, error, shown):
    with pytest.raises(error) as err:
        WallMover(wall_scene(), "top", velocity=(0, -0.01, 0), ramp=ramp)
    msg = str(err.value)
    assert "WallMover: ramp" in msg and shown in msg and "number of steps" in msg


def test_wall_mover_accepts_numpy_numbers():
    m = WallMover(wall_scene(), "top", velocity=np.array([0, -0.01, 0]),
                  ramp=np.int64(10))
    assert m.ramp == 10 and type(m.ramp) is int
    assert WallMover(wall_scene(), "top", velocity=(np.float64(0), -0.01, 0),
                     ramp=10.0).ramp == 10


@pytest.mark.parametrize("kw, error, shown", [
    (dict(gain=0.0), ValueError, "gain must be positive"),
    (dict(gain=-0.01), ValueError, "-0.01"),
    (dict(gain=np.nan), ValueError, "gain must be positive and finite, got nan"),
    (dict(gain="fast"), TypeError, "'fast'"),
    (dict(max_speed=-1.0), ValueError, "max_speed must be > 0"),
    (dict(max_speed=0), ValueError, "max_speed must be > 0"),
    (dict(max_speed=np.nan), ValueError, "max_speed"),
    (dict(target=np.nan), ValueError, "target must be finite, got nan"),
    (dict(target=np.inf), ValueError, "target must be finite"),
    (dict(target=None), TypeError, "target must be a number, got None"),
    (dict(target=(1.0, 2.0)), TypeError, "target must be a number"),
])
def test_wall_servo_refuses_bad_parameters(kw, error, shown):
    args = dict(target=1.0, gain=0.01, max_speed=0.05)
    args.update(kw)
    with pytest.raises(error) as err:
        WallServo(wall_scene(), "top", **args)
    msg = str(err.value)
    assert "WallServo" in msg and shown in msg


def test_wall_servo_target_an_elastic_wall_cannot_reach_is_refused():
    dyn = wall_scene(bonded=True)
    with pytest.raises(ValueError) as err:
        WallServo(dyn, "top", target=-2.0, gain=0.01)
    msg = str(err.value)
    assert "target=-2.0" in msg and "ElasticWall 'top'" in msg and "BondedWall" in msg
    # a BondedWall pulls as well as pushes: a negative target is fine there
    s = WallServo(dyn, "bottom", target=-2.0, gain=0.01)
    assert s.target == -2.0
    # and zero is reachable by an elastic wall (no contact)
    assert WallServo(dyn, "top", target=0.0, gain=0.01).target == 0.0


def test_wall_servo_accepts_numpy_numbers():
    s = WallServo(wall_scene(), "top", target=np.float64(1.5), gain=np.float32(0.01),
                  max_speed=np.int64(1))
    assert (s.target, s.max_speed) == (1.5, 1.0)
    assert s.gain == pytest.approx(0.01) and type(s.gain) is float


def test_refused_loader_leaves_the_run_untouched():
    # the error comes before any step: the calculator has done nothing yet
    dyn = wall_scene()
    with pytest.raises(ValueError):
        WallServo(dyn, "top", target=1.0, gain=0.0)
    assert dyn.atoms.calc.nsteps == 0 and dyn.nsteps == 0
    assert not dyn.observers


# ------------------------------------------------------------- decomposition grid
@pytest.mark.parametrize("grid, error, shown", [
    ((0, 1, 1), ValueError, "grid[0]"),
    ((1, -1, 1), ValueError, "-1"),
    ((1.5, 1, 1), ValueError, "1.5"),
    ((1, 1, np.nan), ValueError, "nan"),
    ((1, 1), ValueError, "(1, 1)"),
    ((1, 1, 1, 1), ValueError, "4 values"),
    (1, TypeError, "got 1"),
    ("111", TypeError, "'111'"),
    ((1, None, 1), TypeError, "None"),
    ((True, 1, 1), TypeError, "True"),
])
def test_distribute_refuses_a_grid_that_is_not_three_positive_integers(
        grid, error, shown):
    atoms = lsm.lattice.triangular(6, 6)
    with pytest.raises(error) as err:
        lsm.parallel.distribute(atoms, grid=grid)
    msg = str(err.value)
    assert "grid" in msg and shown in msg and "positive integers" in msg


def test_distribute_accepts_a_numpy_grid():
    atoms = lsm.lattice.triangular(6, 6)
    pa = lsm.parallel.distribute(atoms, grid=np.array([1, 1, 1]))
    assert pa.domain.grid.tolist() == [1, 1, 1]
    pa = lsm.parallel.distribute(lsm.lattice.triangular(6, 6),
                                 grid=(np.int64(1), 1.0, np.int32(1)))
    assert len(pa) == 36


def test_distribute_grid_product_must_match_the_rank_count():
    with pytest.raises(ValueError, match=r"grid \(2, 1, 1\) has 2 subdomains but the "
                                         r"job has 1 ranks"):
        lsm.parallel.distribute(lsm.lattice.triangular(6, 6), grid=(2, 1, 1))


@pytest.mark.parametrize("root, error, shown", [
    (1, ValueError, "root=1 but the job has 1 ranks"),
    (-1, ValueError, "-1"),
    (0.5, ValueError, "0.5"),
    ("0", TypeError, "'0'"),
])
def test_distribute_refuses_a_root_that_is_not_a_rank(root, error, shown):
    with pytest.raises(error) as err:
        lsm.parallel.distribute(lsm.lattice.triangular(6, 6), root=root)
    assert "root" in str(err.value) and shown in str(err.value)


def test_decomposition_and_choose_grid_validate_too():
    from ase_lsm.parallel.decomposition import Decomposition, choose_grid
    with pytest.raises(ValueError, match=r"grid\[2\].*must be >= 1, got 0"):
        Decomposition((1, 1, 0), lo=[0, 0, 0], hi=[1, 1, 1], per=[False] * 3, rank=0)
    d = Decomposition(np.array([2, 1, 1]), lo=[0, 0, 0], hi=[2, 1, 1],
                      per=[False] * 3, rank=np.int64(1))
    assert d.rank == 1 and d.size == 2
    assert choose_grid(np.int64(4), [10.0, 10.0, 1.0], dim=2) == (2, 2, 1)
    with pytest.raises(ValueError, match=r"choose_grid: size .* must be >= 1, got 0"):
        choose_grid(0, [1.0, 1.0, 1.0])
