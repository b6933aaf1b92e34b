"""Oracles and toy problems for the tests and the bench, never imported by production code (issue 12 item 5).

``lanechange.core.testing.reference`` is the readable pure-Python world step the compiled kernels are tested against;
``core.testing.toy`` holds the chain MDP and the tiger POMDP the planners are checked on through ``make_planner``.
Their sources are left out of the numba cache key and their model types out of the cache itself (core.jit), since no
production kernel depends on them.
"""
