"""Errors every layer raises (kept apart so that effects need not import the
calculator)."""


class LSMError(RuntimeError):
    """A run cannot continue (coincident particles, numerical blow-up, ...)."""


class HaltRequested(LSMError):
    """The stability guard asked the run to stop before a force evaluation (under MPI
    agreed by every rank in the calculator's first reduction, so all stop together)."""


class LSMPerformanceWarning(UserWarning):
    """A run will work, but slower than it could (e.g. particles in random order in
    memory); the message says what to change."""
