"""Errors every layer raises (kept apart so that effects need not import the
calculator)."""


class LSMError(RuntimeError):
    """A run cannot continue (coincident particles, numerical blow-up, ...)."""
