"""``Robot``: the public face of a free-floating robot model (``load_robot``).

Public methods validate their input (shape ``(*batch, n)``, finite values) and call the
generic kernels of ``smap_core.robot.dynamics``; the certified engine calls those kernels
directly on intervals and Taylor models.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from smap_core.robot import dynamics, float_kernels
from smap_core.errors import SmapError
from smap_core.robot.model import ChainModel, build_model


_CHUNK = 4096
"""Configurations per call of the numpy float paths (measured best on 2 cores)."""


class Robot:
    """A free-floating robot: spacecraft plus a serial arm, reduced to its free joints."""

    def __init__(self, model: ChainModel):
        self.model = model

    # --- description ---------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.model.name

    @property
    def source(self) -> str:
        """Preset name or spec path, as given to ``load_robot``."""
        return self.model.source

    @property
    def joint_names(self) -> tuple[str, ...]:
        """URDF names of the free joints, in map-coordinate order."""
        return self.model.joint_names

    @property
    def n(self) -> int:
        return self.model.n

    @property
    def task_dim(self) -> int:
        """6 for a spatial robot, 3 for a planar one (``(v_x, v_z, w_y)``)."""
        return self.model.task_dim

    @property
    def singularity(self) -> str:
        """The singularity notion of this robot's maps: ``"det"`` (``det J* = 0``, a square
        J*) or ``"rank"`` (``rank J* < task_dim``, a redundant arm: more free joints than task
        coordinates)."""
        return "det" if self.n == self.task_dim else "rank"

    @property
    def lower(self) -> np.ndarray:
        return self.model.lower.copy()

    @property
    def upper(self) -> np.ndarray:
        return self.model.upper.copy()

    @property
    def neutral(self) -> np.ndarray:
        """Mid-range of every free joint's limits. Shape: (n,)."""
        return 0.5 * (self.model.lower + self.model.upper)

    @property
    def digest(self) -> str:
        """sha256 of the canonical robot description (masses, frames, joints, to
        ``model.DIGEST_DECIMALS`` decimals: the same on every machine)."""
        return self.model.digest

    def matches_digest(self, digest: str) -> bool:
        """Whether a map's ``robot_digest`` names this robot: its digest, or the exact
        float64 digest that maps written before the digest rounded carry."""
        return digest in (self.model.digest, self.model.exact_digest)

    @property
    def urdf_path(self) -> Path:
        return self.model.urdf_path

    @property
    def total_mass(self) -> float:
        return float(np.sum(self.model.masses))

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, joints={list(self.joint_names)})"

    # --- validation ----------------------------------------------------------------
    def check_q(self, q: Any, what: str = "q") -> np.ndarray:
        """``q`` as a float array of shape (*batch, n); raises ``SmapError`` otherwise."""
        try:
            arr = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            raise SmapError(f"{what} must be numbers, got {q!r}") from None
        if arr.ndim == 0 or arr.shape[-1] != self.n:
            raise SmapError(f"{what} must have shape (..., {self.n}) for joints {', '.join(self.joint_names)}; got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise SmapError(f"{what} contains NaN or infinite values")
        return arr

    # --- float kinematics and dynamics (batched) -----------------------------------
    def system_matrices(self, q: Any) -> dynamics.SystemMatrices:
        """``M_b, M_bm, J_b, J_m`` (eq. 3-5); ``q`` may be floats, an Interval or a TaylorModel."""
        return dynamics.system_matrices(self.model, self._maybe_check(q))

    def inverse_chain_matrices(self, q: Any) -> tuple[Any, Any]:
        """``(M_ee, M_em)`` of the inverse chain (eq. 9-11), generic over the scalar type."""
        return dynamics.inverse_chain_matrices(self.model, self._maybe_check(q))

    def a_matrix(self, q: Any) -> Any:
        """``[[M_b, M_bm], [J_b, J_m]]``, regular exactly where J* is (generic scalar type)."""
        return dynamics.a_matrix(self.model, self._maybe_check(q))

    def generalized_jacobian(self, q: Any, *, method: str = "eq8") -> np.ndarray:
        """J* by eq. 8 (default), eq. 11 (``method="eq11"``), or eq. 8 on the generic numpy code.

        ``"eq8"`` runs the compiled float kernel (``smap_core.robot.float_kernels``);
        ``"generic"`` the scalar-generic ``dynamics.generalized_jacobian`` that the certified
        criteria evaluate on boxes; ``"eq11"`` the inverse chain. Shape: (*batch, m, n).
        """
        q = self.check_q(q)
        if method == "eq8":
            return float_kernels.generalized_jacobian(self.model, q)
        kernels = {"generic": dynamics.generalized_jacobian, "eq11": dynamics.generalized_jacobian_eq11}
        if method not in kernels:
            raise SmapError(f"method must be 'eq8', 'eq11' or 'generic', got {method!r}")
        kernel = kernels[method]
        flat = q.reshape(-1, self.n)
        if len(flat) <= _CHUNK:
            return kernel(self.model, q)
        # Chunks that stay in cache: about twice as fast as one pass over a large batch.
        out = np.concatenate([kernel(self.model, flat[i : i + _CHUNK]) for i in range(0, len(flat), _CHUNK)])
        return out.reshape(q.shape[:-1] + out.shape[-2:])

    def det_generalized_jacobian(self, q: Any) -> np.ndarray:
        """det J* (compiled float kernel). Shape: (*batch,)."""
        return float_kernels.det_generalized_jacobian(self.model, self.check_q(q))

    def manipulability(self, q: Any) -> np.ndarray:
        """|det J*|, the paper's m(q); for a redundant arm Yoshikawa's ``sqrt(det(J* J*^T))``
        (the product of the singular values, which is |det J*| when J* is square). Shape: (*batch,)."""
        if self.singularity == "det":
            return np.abs(self.det_generalized_jacobian(q))
        return np.prod(self.singular_values(q), axis=-1)

    def singular_values(self, q: Any) -> np.ndarray:
        """Singular values of J*, largest first. Shape: (*batch, min(m, n))."""
        return np.linalg.svd(self.generalized_jacobian(q), compute_uv=False)

    def sigma_min(self, q: Any) -> np.ndarray:
        """Smallest singular value of J*: 0 exactly where J* loses rank. Shape: (*batch,)."""
        return self.singular_values(q)[..., -1]

    def base_twist(self, q: Any, qdot: Any) -> np.ndarray:
        """Spacecraft twist ``(v, w)`` in ``S`` induced by joint rates (eq. 6). Shape: (*batch, 6)."""
        q = self.check_q(q)
        qdot = self.check_q(qdot, "qdot")
        return dynamics.base_twist(self.model, *np.broadcast_arrays(q, qdot))

    def end_effector_pose(self, q: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(p_S_ee, R_S_ee)`` with the spacecraft at identity. Shapes: (*batch, 3), (*batch, 3, 3)."""
        kin = dynamics.chain_kinematics(self.model, self.check_q(q), inertias=False)
        return kin.p_ee, kin.R_ee

    def urdf_configuration(self, q: Any) -> dict[str, float]:
        """URDF joint name -> value for one configuration, locked joints included."""
        q = self.check_q(q)
        if q.ndim != 1:
            raise SmapError(f"q must be one configuration of shape ({self.n},), got {q.shape}")
        config = dict(self.model.locked)
        config.update({name: float(v) for name, v in zip(self.joint_names, q)})
        return config

    def _maybe_check(self, q: Any) -> Any:
        if isinstance(q, (np.ndarray, list, tuple, float, int)):
            return self.check_q(q)
        if tuple(q.shape)[-1:] != (self.n,):
            raise SmapError(f"q must have shape (..., {self.n}); got shape {tuple(q.shape)}")
        return q


@lru_cache(maxsize=32)
def _load_cached(key: str, mtime: float) -> Robot:
    return Robot(build_model(key))


def load_robot(name_or_spec_path: str | Path) -> Robot:
    """Load a preset (``"spatial6"``, ``"planar3"``) or a robot spec TOML file."""
    key = str(name_or_spec_path)
    path = Path(key)
    mtime = path.stat().st_mtime if path.is_file() else 0.0
    return _load_cached(key, mtime)
