"""On-demand certificates: the certified clearance at a configuration and certified paths,
over the whole robot, without a fine map (a map, when loaded, is a cache).

A layer between the engine (whose criteria prove boxes) and the command line: it imports
the engine's certificates and probes and the maps' values, and hands the planner of
``smap_core.maps`` its path certificate (``planning``). docs/certify.md.
"""

from smap_core.certify.ball import certify_clearance
from smap_core.certify.tube import certify_path
from smap_core.certify.planning import plan
from smap_core.maps.clearance import ClearanceCertificate, PathCertificate

__all__ = ["ClearanceCertificate", "PathCertificate", "certify_clearance", "certify_path", "plan"]
