"""Rigorous arithmetic: outward rounding, intervals, Taylor models, regularity tests.

The lowest layer: it imports nothing of smap_core but ``smap_core.errors``. All outward
rounding goes through ``rounding``; ``interval`` and ``taylor`` build on it; ``regularity``
holds the interval-matrix tests (eq. 15) and ``algebra`` the scalar-type dispatch that
lets the robot code run on floats, intervals and Taylor models alike.
"""
