"""The robot: URDF and spec parsing, the chain model, free-floating dynamics (eq. 3-13).

Imports only ``smap_core.arith`` (and ``smap_core.errors``). ``dynamics`` is written once
over floats, intervals and Taylor models; ``float_kernels`` and ``interval_tape`` are its
compiled float and interval forms; ``robot.Robot`` is the face users load.
"""
