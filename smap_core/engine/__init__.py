"""The certified engine: criteria, branch and bound, pruning, checkpoints, backends.

Imports ``smap_core.maps`` (the map it produces), ``smap_core.robot`` and
``smap_core.arith``. ``compute.compute_map(request, backend=...)`` is its entry point:
``request.MapRequest`` says what is computed (every option and default), ``backend.Backend``
where it runs; ``schedule.drive`` is the one driver of the work units on every backend;
``scenario`` reads the scenario files that name a robot, a search box and an epsilon.
"""
