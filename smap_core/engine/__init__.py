"""The certified engine: criteria, branch and bound, pruning, checkpoints, backends.

Imports ``smap_core.maps`` (the map it produces), ``smap_core.robot`` and
``smap_core.arith``. ``compute.compute_map`` is its entry point; ``scenario`` reads the
scenario files that name a robot, a search box and an epsilon.
"""
