"""The names of the certificates and the defaults, without the certificates themselves.

``smap_core.engine.certificates`` defines one function per name listed here (it checks
so on import); this module imports nothing, so the command line can offer the names
without loading the compiled kernels (``smap info`` starts in a fraction of a second).
"""

from __future__ import annotations

NAMES = ("ia", "tm", "cf", "pa1", "pa2", "pa3", "pj1", "pj2", "pj3", "pj2r", "pc2", "pc2r", "pcs2", "pcs3", "pcs3r", "pr1", "pr2", "pr3", "pr2r", "pr3r", "fr")
"""Every criterion of ``certificates.CRITERIA``, in its order."""

DEFAULT_CRITERION = "pc2r"
"""The default for a square J* (``det J* = 0``)."""
DEFAULT_RANK_CRITERION = "pr2r"
"""The default for a redundant arm (``rank J* < m``)."""
