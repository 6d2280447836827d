"""``python -m ase_lsm.bench rock`` builds the rows it claims, one effect added per
row (figures are not asserted: they are the benchmark's to print)."""
import argparse

from ase_lsm.bench import rock


def test_each_row_adds_one_effect(capsys):
    names = []
    for level in range(len(rock.RUNS)):
        atoms, lo, hi = rock.scene(6.0, level)
        names.append(sorted(type(e).__name__ for e in atoms.calc.scene.effects))
    assert names[0] == ["RotationalBond"]
    assert names[1] == ["RotationalBond", "RotationalFriction"]
    assert names[2] == sorted(names[1] + ["ElasticWall"] * 6)
    assert sorted(names[3]) == sorted(names[2] + ["ViscousDamping"])
    assert names[4] == names[3]            # (the last row adds observers only)
    # a bonds-only scene has no Verlet list; the full test moves its walls
    bare = rock.run_one(6.0, 5, 0)
    full = rock.run_one(6.0, 5, 4)
    assert bare["rebuilds"] == 0 and bare["n"] == full["n"] > 100
    rock.run(argparse.Namespace(size=6.0, steps=5, rounds=1, out=None))
    out = capsys.readouterr().out
    for name in rock.RUNS:
        assert f"| {name} | " in out
