"""``python -m ase_lsm.bench walls`` runs and counts what it claims (figures are not
asserted: they are the benchmark's to print)."""
from ase_lsm.bench import walls


def test_a_driven_step_is_one_full_evaluation(capsys):
    driven = walls.run_one(12, 30, True)
    rest = walls.run_one(12, 30, False)
    # a wall moved every step: one full evaluation per step and one walls-only
    assert driven["full"] == 1.0 and driven["kept"] == 1.0
    assert rest["full"] == 1.0 and rest["kept"] == 0.0
    walls.run(__import__("argparse").Namespace(size=12, steps=10, rounds=2, out=None))
    out = capsys.readouterr().out
    assert "| driven / at rest |" in out and "1.00, 1.00 | 1.00 |" in out
