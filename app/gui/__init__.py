"""The panels of a session's GUI: the gizmo, the Planner, Compute and Map tabs, Refine here and
Export review, each built from viser handles and callbacks that hand heavy work on.
"""
