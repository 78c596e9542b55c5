"""The explorer's logic without viser: slicing a map, the readout, the spacecraft's pose, a
client's slice and configuration, the planner against its baseline, the per-client worker
and the maps the server holds.  Tested without a browser; imports only ``smap_core`` and itself.
"""
