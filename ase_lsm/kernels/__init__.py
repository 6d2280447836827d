"""numba kernels. This package imports only numpy and numba.

Every kernel is a module-level ``@njit(cache=True)`` function of arrays and scalars that
writes into buffers its caller supplies: no objects, no allocation in the hot loops.
``reference.py`` holds plain-numpy twins used only by the tests.
"""
