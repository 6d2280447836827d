"""Benchmarks that print measured figures: ``python -m ase_lsm.bench <command>``.

Commands: ``throughput`` (particle-steps per second and bytes per particle),
``accuracy`` (error against cost: time step, skin, effects, scale).
"""
