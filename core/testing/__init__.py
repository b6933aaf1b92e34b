"""Oracles for the tests and the bench, never imported by production code (issue 12 item 5).

``core.testing.reference`` is the readable pure-Python world step the compiled kernels are tested against.  Its
sources are left out of the numba cache key (core.jit), since no kernel depends on them.
"""
