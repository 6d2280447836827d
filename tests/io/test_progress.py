"""Progress lines: steps/s and ETA from a clock; silent off rank 0."""
import io

from ase_lsm.io import Progress


class Clock:
    def __init__(self, dt):
        self.t, self.dt = 0.0, dt

    def __call__(self):
        self.t += self.dt
        return self.t


class FakeComm:
    rank = 1
    size = 2


def test_progress_reports_rate_and_eta(lattice_run):
    # Given 100 steps at a fake 0.5 s per 10-step call
    atoms, dyn = lattice_run()
    out = io.StringIO()
    prog = Progress(total=100, dyn=dyn, stream=out, clock=Clock(0.5))
    dyn.attach(prog, interval=10)
    dyn.run(100)
    lines = out.getvalue().splitlines()
    # Then one line per call after the first: 20 steps/s, ETA (100 - step) / 20 s
    assert len(lines) == 10
    assert lines[0] == "step 10/100 (10.0%)  20.0 steps/s  ETA 0:04"
    assert lines[-1] == "step 100/100 (100.0%)  20.0 steps/s  ETA 0:00"


def test_progress_is_silent_on_other_ranks(lattice_run):
    atoms, dyn = lattice_run()
    out = io.StringIO()
    dyn.attach(Progress(50, dyn=dyn, stream=out, comm=FakeComm()), interval=5)
    dyn.run(20)
    assert out.getvalue() == ""


def test_progress_bar_with_tqdm(lattice_run):
    atoms, dyn = lattice_run()
    out = io.StringIO()
    prog = Progress(20, dyn=dyn, stream=out, bar=True)
    dyn.attach(prog, interval=5)
    dyn.run(20)
    assert prog._bar.n == 20
    assert "20/20" in out.getvalue()
