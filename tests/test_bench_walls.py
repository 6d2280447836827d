"""``python -m ase_lsm.bench walls`` runs and counts what it claims (figures are not
asserted: they are the benchmark's to print)."""
from ase_lsm.bench import walls


def test_a_driven_step_is_one_full_evaluation(capsys):
    driven = walls.run_one(12, 30, True)
    full = walls.run_one(12, 30, True, keep=False)
    rest = walls.run_one(12, 30, False)
    # a wall moved every step: one full evaluation per step and one walls-only;
    # without keeping the bond and pair forces, two full ones
    assert driven["full"] == 1.0 and driven["kept"] == 1.0
    assert full["full"] == 2.0 and full["kept"] == 0.0
    assert rest["full"] == 1.0 and rest["kept"] == 0.0
    walls.run(__import__("argparse").Namespace(size=12, steps=10, rounds=2, out=None))
    out = capsys.readouterr().out
    assert "| driven, full | " in out and "driven / driven, full: " in out
    assert " | 1.00 | 1.00 | " in out and " | 2.00 | 0.00 | " in out
