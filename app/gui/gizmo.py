"""Drag the end effector: a transform gizmo that drives the joints by resolved-rate motion.

The gizmo ``/ee_target`` lives in the world frame.  Each of its updates sets the goal pose
and starts a *chase* on the session's worker (key ``"ik"``): steps of
``smap_core.robot.resolved_rate.resolved_rate_step`` from the current configuration, the
twist from the end effector's world pose to the goal limited per step (``max_linear``,
``max_angular``) and expressed in the spacecraft frame ``S``.  With "free-floating" on the
Jacobian is J* (eq. 8) and the spacecraft moves as zero momentum dictates (the explorer's
``integrate_base``, eq. 6); off, it is the fixed-base ``J_m`` (eq. 5) and the spacecraft
stays.  "keep clear of the map" passes each step through
``smap_core.maps.keep_clear.keep_clear_step`` (the planner's eq. 24-27): below beta* the
approach to the map is removed and the end point pushed out to Delta.  A chase runs
``steps_per_job`` steps per worker job, redraws, and queues itself again until the error is
below tolerance, it stops improving, or ``max_chase`` steps have run; near the singular
sheet the damped step falls short and the arm visibly lags the gizmo.  A redundant arm's
J* is 6x7: the damped least squares is the same formula (its minimum-norm step), "det of
J used" is "-", and the readout shows sigma_min J* where a square J* shows det J*.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from app.gui.path_panel import PathCertifier
from app.logic.configuration import joint_bounds
from app.logic.pose import BasePose, integrate_base, rotation_from_wxyz, wxyz_from_rotation
from smap_core.maps.keep_clear import keep_clear_step
from smap_core.robot.resolved_rate import pose_twist, resolved_rate_step


@dataclass
class DragStats:
    """What the last resolved-rate step did (shown in the gizmo's readout)."""

    amplification: float = float("nan")
    det: float = float("nan")
    sigma_min: float = float("nan")
    error_m: float = float("nan")
    error_rad: float = float("nan")
    kind: str = ""
    projected: bool = False
    push: float = 0.0
    steps: int = 0
    """Steps taken since the gizmo last moved."""
    slides: int = 0
    """Of those, steps that keep-clear projected or pushed."""


def ee_world(robot: Any, q: np.ndarray, base: BasePose) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), rotation (3, 3)) of the end effector in the world, the spacecraft at ``base``."""
    p_e, R_e = robot.end_effector_pose(q)
    R_b = rotation_from_wxyz(base.wxyz).as_matrix()
    return base.position + R_b @ p_e, R_b @ R_e


class GizmoPanel:
    """The gizmo, its options and its readout, for one session."""

    steps_per_job = 6
    max_chase = 400
    tolerance = (1e-4, 1e-3)
    """(m, rad): the chase stops once the end effector is this close to the gizmo."""

    def __init__(self, session: Any):
        self.s = session
        gui = session.client.gui
        self.goal: tuple[np.ndarray, np.ndarray] | None = None
        self.chasing = False
        self._left = 0
        self._lock = threading.Lock()
        self.stats = DragStats()
        self.shown = gui.add_checkbox("show gizmo", initial_value=True)
        self.shown.on_update(lambda e: setattr(self.handle, "visible", bool(e.target.value)))
        self.keep_clear = gui.add_checkbox("keep clear of the map", initial_value=False,
                                           hint="project each step as the planner does (eq. 24-27): slide along the map")
        self.damping = gui.add_number("damping lambda", initial_value=0.01, min=0.0, max=1.0, step=0.001,
                                      hint="qdot = J^T (J J^T + lambda^2 I)^-1 nu")
        self.beta_star = gui.add_number("keep-clear beta* [rad]", initial_value=0.15, min=0.0, step=0.01)
        self.delta = gui.add_number("keep-clear Delta [rad]", initial_value=0.01, min=0.0, step=0.005)
        self.max_linear = gui.add_number("max step [m]", initial_value=0.01, min=1e-4, max=0.2, step=0.001)
        self.max_angular = gui.add_number("max step [rad]", initial_value=0.03, min=1e-4, max=0.5, step=0.005)
        snap = gui.add_button("gizmo to end effector")
        snap.on_click(lambda _: self.snap())
        self.md = gui.add_markdown("drag the gizmo at the end effector")
        self.record = gui.add_checkbox("record the motion", initial_value=False,
                                       hint="keep the configurations the drag passes through, to certify them as a path")
        self.recorded: list[np.ndarray] = []
        forget = gui.add_button("clear the recording")
        forget.on_click(lambda _: self._forget())
        self.certifier = PathCertifier(session, "motion", self.motion, label="Certify path (recorded motion)")
        self.handle = session.client.scene.add_transform_controls("/ee_target", scale=0.22, line_width=2.0,
                                                                   depth_test=False)
        self.handle.on_update(self._on_update)

    # ------------------------------------------------------------------ events
    def _on_update(self, event: Any) -> None:
        if event.client is None:
            return
        self.move_to(np.array(event.target.position, dtype=float), np.array(event.target.wxyz, dtype=float))

    def move_to(self, position: np.ndarray, wxyz: np.ndarray) -> None:
        """The gizmo is at (position (3,), wxyz (4,)) in the world: chase it (the handler of its updates)."""
        with self._lock:
            self.goal = (np.asarray(position, dtype=float).copy(), np.asarray(wxyz, dtype=float).copy())
            self._left = self.max_chase
            self.chasing = True
            self.stats.steps = self.stats.slides = 0
        self.s.worker.submit("ik", self.chase)

    def snap(self) -> None:
        """Put the gizmo back on the end effector."""
        with self._lock:
            self.chasing = False
            self.goal = None
        with self.s.lock:
            q, base = self.s.q.copy(), self.s.base.copy()
        self.place(q, base)

    def place(self, q: np.ndarray, base: BasePose) -> None:
        """Draw the gizmo on the end effector (after a slider move; not while chasing)."""
        if self.chasing:
            return
        p_e, R_e = self.s.robot_view.end_effector(q)  # the pose the robot view drew
        R_b = rotation_from_wxyz(base.wxyz).as_matrix()
        p, R = base.position + R_b @ p_e, R_b @ R_e
        self.handle.position = p
        self.handle.wxyz = wxyz_from_rotation(Rotation.from_matrix(R))

    # ------------------------------------------------------------------ the chase (worker thread)
    def chase(self) -> None:
        s = self.s
        with self._lock:
            goal = self.goal
            if goal is None or not self.chasing:
                return
        p_goal, R_goal = goal[0], rotation_from_wxyz(goal[1]).as_matrix()
        with s.lock:
            q, base, floating, smap = s.q.copy(), s.base.copy(), s.floating, s.entry.smap
        lo, hi = joint_bounds(s.robot, smap)
        move = ~np.asarray(smap.held, dtype=bool)
        kind = "generalized" if floating else "fixed"
        keep, lam = bool(self.keep_clear.value), float(self.damping.value)
        lin, ang = float(self.max_linear.value), float(self.max_angular.value)
        err0 = self._error(q, base, p_goal, R_goal)
        stats = self.stats
        for _ in range(self.steps_per_job):
            p, R = ee_world(s.robot, q, base)
            nu_w = pose_twist(p, R, p_goal, R_goal, max_linear=lin, max_angular=ang)
            R_b = rotation_from_wxyz(base.wxyz).as_matrix()
            nu_s = np.concatenate([R_b.T @ nu_w[:3], R_b.T @ nu_w[3:]])  # world axes -> S axes
            step = resolved_rate_step(s.robot, q, nu_s, lam, kind=kind, mask=move, lower=lo, upper=hi)
            dq = step.dq
            big = float(np.max(np.abs(dq))) if dq.size else 0.0
            if big > 0.1:  # at most 0.1 rad per joint per step (the base integration and redraw stay smooth)
                dq = dq * (0.1 / big)
            projected, push = False, 0.0
            if keep and len(smap):  # after the cap, so that the push of eq. 26 is taken in full
                kc = keep_clear_step(smap, q, dq, beta_star=float(self.beta_star.value), delta=float(self.delta.value),
                                     mask=move)
                dq, projected, push = kc.dq, kc.projected, kc.push
            q_new = np.clip(q + dq, lo, hi)
            if floating:
                base = integrate_base(s.robot, q, q_new, base)
            q = q_new
            stats.amplification, stats.det, stats.sigma_min = step.amplification, step.det, step.sigma_min
            stats.kind, stats.projected, stats.push = kind, projected, push
            stats.steps += 1
            stats.slides += int(projected or push > 0)
        err = self._error(q, base, p_goal, R_goal)
        stats.error_m, stats.error_rad = err
        s.apply_drag(q, base)
        if self.record.value and (not self.recorded or np.max(np.abs(q - self.recorded[-1])) > 1e-4):
            self.recorded.append(q.copy())
        with self._lock:
            if self.goal is not goal:  # the gizmo moved meanwhile: its own chase is queued
                return
            self._left -= self.steps_per_job
            done = err[0] < self.tolerance[0] and err[1] < self.tolerance[1]
            stalled = (err0[0] - err[0]) < 1e-6 and (err0[1] - err[1]) < 1e-5
            if done or stalled or self._left <= 0:
                self.chasing = False
                return
        s.worker.submit("ik", self.chase)

    def motion(self) -> np.ndarray | None:
        """(m, n) the recorded configurations, or None with fewer than two."""
        rec = list(self.recorded)
        return np.array(rec) if len(rec) >= 2 else None

    def _forget(self) -> None:
        self.recorded = []
        self.certifier.clear()

    def _error(self, q: np.ndarray, base: BasePose, p_goal: np.ndarray, R_goal: np.ndarray) -> tuple[float, float]:
        p, R = ee_world(self.s.robot, q, base)
        nu = pose_twist(p, R, p_goal, R_goal)
        return float(np.linalg.norm(nu[:3])), float(np.linalg.norm(nu[3:]))

    def markdown(self, clearance: str, measure: tuple[str, float]) -> str:
        """The gizmo's readout: certified clearance, the measure at the configuration (``Readout.measure``:
        det J*, or sigma_min J* for a redundant arm), amplification, tracking error."""
        st = self.stats
        jac = {"generalized": "J* (free-floating, eq. 8)", "fixed": "J_m (fixed base, eq. 5)"}.get(st.kind, "-")
        amp = f"`{st.amplification:.2f}`" if np.isfinite(st.amplification) else "-"
        det = f"`{st.det:+.4e}`" if np.isfinite(st.det) else "-"
        err = (f"`{st.error_m * 1e3:.1f}` mm, `{np.degrees(st.error_rad):.2f}` deg"
               if np.isfinite(st.error_m) else "-")
        keep = "off" if not self.keep_clear.value else (
            ("**sliding along the map**" if st.projected else "clear") + (f", pushed {st.push:.4f} rad" if st.push else "")
            + f" ({st.slides} of {st.steps} steps held off)")
        state = "chasing the gizmo" if self.chasing else "at rest"
        return (f"| gizmo | {state} |\n| --- | --- |\n"
                f"| certified interval [r_lo, r_hi] | {clearance} |\n"
                f"| {measure[0]} | `{measure[1]:+.4e}` |\n"
                f"| det of J used | {det} |\n"
                f"| amplification \\|\\|qdot\\|\\| / \\|\\|nu\\|\\| | {amp} |\n"
                f"| smallest singular value | `{st.sigma_min:.4f}` |\n"
                f"| error to the gizmo | {err} |\n"
                f"| Jacobian in use | {jac} |\n"
                f"| keep clear | {keep} |\n"
                f"| steps since the gizmo moved | `{st.steps}` |\n")
