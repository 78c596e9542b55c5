"""Maps and their uses: the S-Map file, distance and segment queries, planner, figures.

Imports ``smap_core.robot`` and ``smap_core.arith`` only: a map is a value that the
engine produces and everything above consumes; using one never needs the engine.
"""
