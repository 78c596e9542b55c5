"""Background computations: ``compute_map`` in a child process, with progress, streamed boxes
and cancel (``compute_job``).  No viser here.
"""
