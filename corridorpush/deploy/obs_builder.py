"""Deployment-side actor observation in plain NumPy (no Warp, no Newton, no torch).

:class:`ObservationBuilder` turns the robot's raw measurements (:class:`RawMeasurement`: IMU, joint
encoders, UWB positions, the planner's corridor and local goal) into the exact 690-value vector the
policy was trained on: the 69-value frame of ``config.ACTOR_TERMS`` (Table I, scaled, no noise),
stacked over ``history_length`` frames time-major, **oldest first, newest last**, as
``kernels/observations.py`` writes ``TaskArrays.actor_obs``.

Frames
------
* world: the UWB frame, z up; the robot's IMU yaw must be expressed in it (``imu_yaw_offset``).
* base: the trunk frame (x forward, y left, z up), origin at the trunk origin.
* heading: world rotated by the base yaw only, origin at the robot base; every planar actor term
  (object, goal, corridor) is in this frame, so the observation is invariant to the robot's yaw.

The front-feet term needs forward kinematics: :class:`~.kinematics.LegKinematics` reads the leg
chains (body origins, hinge axes, foot sphere centre) from the robot MJCF (``robots/go2.xml``) once,
or from the ``kinematics`` entry of an exported policy contract, and evaluates them in NumPy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..layout import actor_term_slices  # noqa: F401  (re-exported: the frame's slices)
from .kinematics import LEGS, LegKinematics, heading_yaw, quat_mul, quat_to_matrix  # noqa: F401


# ----------------------------------------------------------------------------- measurements
@dataclass
class RawMeasurement:
    """One control tick of raw robot measurements (what the Unitree SDK and a UWB system give).

    All arrays are float; lengths in m, angles in rad, velocities in rad/s.
    """

    imu_quat: np.ndarray
    """(4,) base orientation **(w, x, y, z)**, as the Unitree SDK's ``imu_state.quaternion`` gives
    it (MuJoCo's order too; the Sim stores (x, y, z, w)). Need not be normalised; q and -q agree.
    Its yaw must be in the UWB frame (see ``ObservationBuilder(imu_yaw_offset=...)``)."""
    imu_gyro: np.ndarray
    """(3,) base angular velocity in the **base frame** [rad/s] (``imu_state.gyroscope``)."""
    joint_pos: np.ndarray
    """(12,) joint angles [rad] in **Unitree SDK order** (FR, FL, RR, RL x hip, thigh, calf)."""
    joint_vel: np.ndarray
    """(12,) joint velocities [rad/s], SDK order."""
    robot_pos: np.ndarray
    """(2,) planar position of the trunk origin in the UWB/world frame [m] (tag offset removed)."""
    box_pos: np.ndarray
    """(2,) planar position of the box centre in the UWB/world frame [m]."""
    corridor: np.ndarray
    """(4, 2) active corridor vertices, world frame, counter-clockwise [m]."""
    goal: np.ndarray
    """(2,) the local goal of the active corridor, world frame [m]."""


_SHAPES = {"imu_quat": (4,), "imu_gyro": (3,), "joint_pos": (12,), "joint_vel": (12,),
           "robot_pos": (2,), "box_pos": (2,), "corridor": (4, 2), "goal": (2,)}


def check_measurement(raw: RawMeasurement) -> dict[str, np.ndarray]:
    """Float64 copies of every field; ValueError naming the field for a wrong shape, a NaN/inf, a
    zero quaternion or a corridor that is not counter-clockwise."""
    out = {}
    for name, shape in _SHAPES.items():
        a = np.asarray(getattr(raw, name), dtype=np.float64)
        if a.shape != shape:
            raise ValueError(f"RawMeasurement.{name} must have shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"RawMeasurement.{name} must be finite, got {a.tolist()}")
        out[name] = a
    if np.linalg.norm(out["imu_quat"]) < 1e-6:
        raise ValueError("RawMeasurement.imu_quat has norm ~0; need a unit (w, x, y, z) quaternion")
    v = out["corridor"]
    # shoelace: 2A = sum_i (x_i y_{i+1} - x_{i+1} y_i); > 0 for counter-clockwise
    area2 = float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
    if area2 <= 0.0:
        raise ValueError(f"RawMeasurement.corridor must be counter-clockwise with non-zero area "
                         f"(signed area {0.5 * area2:.4g} m^2); reverse the vertex order if it "
                         "is clockwise")
    return out


# ----------------------------------------------------------------------------- builder
def _rot2_heading(yaw: float, v: np.ndarray) -> np.ndarray:
    """World planar vector(s) (..., 2) into the heading frame: Rz(-yaw) v = (c x + s y, -s x + c y)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)


_SQUARE_NORMALS = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])


def _edge_normals(v: np.ndarray) -> np.ndarray:
    """(4, 2) outward unit normals of a CCW corridor (4, 2), with kernels/corridor.py's fallbacks
    for zero-length edges (previous edge's direction, else minus the next's, else a square's)."""
    e = np.roll(v, -1, axis=0) - v                      # e_i = v_{i+1} - v_i
    out = np.empty((4, 2))
    for i in range(4):
        le, lp, ln = (np.linalg.norm(e[i]), np.linalg.norm(e[i - 1]),
                      np.linalg.norm(e[(i + 1) % 4]))
        if le > 1e-6:
            out[i] = (e[i][1] / le, -e[i][0] / le)
        elif lp > 1e-6:
            out[i] = e[i - 1] / lp
        elif ln > 1e-6:
            out[i] = -e[(i + 1) % 4] / ln
        else:
            out[i] = _SQUARE_NORMALS[i]
    return out


def inset_corridor(corridor: np.ndarray, inset: float) -> np.ndarray:
    """The rectangle (4, 2) shrunk by ``inset`` [m] on every side: each vertex moved along its
    two edges by ``min(inset, edge / 2)`` (``ObservationConfig.corridor_inset``, as
    kernels/observations.py insets it; a corridor narrower than twice the inset collapses onto
    its centre line)."""
    c = np.asarray(corridor, float)
    out = c.copy()
    for k in range(4):
        for j in ((k + 1) % 4, (k + 3) % 4):
            e = c[j] - c[k]
            n = float(np.linalg.norm(e))
            if n > 1e-6:
                out[k] += e * (min(inset, 0.5 * n) / n)
    return out


def push_order(corridor: np.ndarray, p_r: np.ndarray, p_o: np.ndarray,
               p_g: np.ndarray) -> np.ndarray:
    """The corridor (4, 2) with its CCW order rotated so that edge 0 is the edge whose outward
    normal is closest to the right of the push direction d = unit(p_g - p_o) (unit(p_o - p_r) if
    the box is at the goal, +x if the robot is there too), first such edge on ties:
    ``ObservationConfig.corridor_order = "push"``, as kernels/corridor.py orders it."""
    d = p_g - p_o
    if np.linalg.norm(d) <= 1e-6:
        d = p_o - p_r
    d = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-6 else np.array([1.0, 0.0])
    right = np.array([d[1], -d[0]])
    dots = _edge_normals(corridor) @ right
    k, best = 0, -2.0
    for i in range(4):
        if dots[i] > best + 1e-6:
            k, best = i, dots[i]
    return np.roll(corridor, -k, axis=0)


class ObservationBuilder:
    """Keeps the actor history and returns the policy input from raw measurements.

    ``contract`` is a :class:`~corridorpush.deploy.export.PolicyContract`, its JSON path or dict,
    or a :class:`~corridorpush.config.SimConfig` (then the kinematics come from ``robots/go2.xml``).
    Use::

        builder.reset()                     # episode start: history and last action zeroed
        obs = builder.build(raw)            # (690,) float32, newest frame last
        a = policy(obs); builder.record_action(a)   # a_t becomes the next frame's last action
    """

    def __init__(self, contract, imu_yaw_offset: float = 0.0,
                 noise_rng: np.random.Generator | None = None, noise_level: float = 1.0):
        from .contract import PolicyContract, contract_from_config
        from ..config import SimConfig
        if isinstance(contract, SimConfig):
            contract = contract_from_config(contract)
        elif isinstance(contract, (str, Path)):
            contract = PolicyContract.load(contract)
        elif isinstance(contract, dict):
            contract = PolicyContract.from_dict(contract)
        if not isinstance(contract, PolicyContract):
            raise ValueError(f"contract must be a PolicyContract, its JSON path/dict or a SimConfig, "
                             f"got {type(contract).__name__}")
        contract.validate()
        if not math.isfinite(imu_yaw_offset):
            raise ValueError(f"imu_yaw_offset = {imu_yaw_offset}; must be a finite angle [rad]")
        if not (0.0 <= noise_level <= 10.0):
            raise ValueError(f"noise_level = {noise_level} is outside the allowed range [0, 10]")
        self.contract = contract
        self.kinematics = LegKinematics.from_dict(contract.kinematics)
        self.imu_yaw_offset = float(imu_yaw_offset)
        self.history_length = contract.history_length
        self.frame_dim = contract.frame_dim
        self.obs_dim = contract.obs_dim
        self.scale = np.concatenate([np.full(t["dim"], t["scale"], dtype=np.float64)
                                     for t in contract.terms])
        self.slices = {t["name"]: slice(t["start"], t["start"] + t["dim"]) for t in contract.terms}
        # sim-to-sim only: Table IX noise U(-n, n) on the raw value, n = noise * level
        self.noise_rng = noise_rng
        self.noise = noise_level * np.concatenate([np.full(t["dim"], t["noise"], dtype=np.float64)
                                                   for t in contract.terms])
        self.sdk_to_model = np.asarray(contract.sdk_to_model, dtype=np.int64)
        self.q0 = np.asarray(contract.default_joint_pos, dtype=np.float64)
        self.history = np.zeros((self.history_length, self.frame_dim), dtype=np.float32)
        self.last_action = np.zeros(contract.action_dim, dtype=np.float64)

    def reset(self) -> None:
        """Start of an episode: history cleared (zeros) and last action 0, as the Sim's reset."""
        self.history[:] = 0.0
        self.last_action[:] = 0.0

    def record_action(self, action: np.ndarray) -> None:
        """Remember a_t (12,) (unscaled policy output, model order) for the next frame."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != self.last_action.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {self.last_action.shape[0]} finite values, got "
                             f"shape {a.shape}")
        self.last_action[:] = a

    def raw_terms(self, raw: RawMeasurement) -> dict[str, np.ndarray]:
        """Every Table I quantity before scaling, by ACTOR_TERMS name (float64)."""
        m = check_measurement(raw)
        q = m["imu_quat"] / np.linalg.norm(m["imu_quat"])
        if self.imu_yaw_offset != 0.0:
            # q_world = q_z(offset) * q_imu
            h = 0.5 * self.imu_yaw_offset
            q = quat_mul(np.array([math.cos(h), 0.0, 0.0, math.sin(h)]), q)
        rot = quat_to_matrix(q)
        yaw = heading_yaw(rot)
        # base tilt: q_tilt = conj(q_yaw) * q, yaw removed; w * (x, y, z) is invariant to q -> -q
        q_tilt = quat_mul(np.array([math.cos(0.5 * yaw), 0.0, 0.0, -math.sin(0.5 * yaw)]), q)
        c, s = math.cos(yaw), math.sin(yaw)
        rz_t = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # Rz(yaw)^T
        q_model = m["joint_pos"][self.sdk_to_model]
        qd_model = m["joint_vel"][self.sdk_to_model]
        feet = self.kinematics.foot_positions(q_model, ("FL", "FR"))
        p_r, p_o, p_g = m["robot_pos"], m["box_pos"], m["goal"]
        corridor = m["corridor"]
        if self.contract.corridor_order == "push":
            corridor = push_order(corridor, p_r, p_o, p_g)
        if self.contract.corridor_inset > 0.0:
            corridor = inset_corridor(corridor, self.contract.corridor_inset)
        t = {
            "ang_vel": m["imu_gyro"],
            "orientation_x": rz_t @ rot[:, 0],               # base x-axis in the heading frame
            "quat_sign_inv": q_tilt[0] * q_tilt[1:],
            "front_feet_pos": feet[:2, :2].reshape(4),        # (x, y) FL then FR, base frame
            "projected_gravity": rot.T @ np.array([0.0, 0.0, -1.0]),
            "joint_pos": q_model - self.q0,
            "joint_vel": qd_model,
            "last_action": self.last_action.copy(),
            "dist_robot_obj": np.array([np.linalg.norm(p_o - p_r)]),
            "dist_robot_goal": np.array([np.linalg.norm(p_g - p_r)]),
            "dist_obj_goal": np.array([np.linalg.norm(p_g - p_o)]),
            "obj_pos": _rot2_heading(yaw, p_o - p_r),
            "goal_pos": _rot2_heading(yaw, p_g - p_r),
            "goal_pos_obj": _rot2_heading(yaw, p_g - p_o),
            "corridor_vertices": _rot2_heading(yaw, corridor - p_r).reshape(8),
        }
        if not self.contract.corridor_obs:
            t["corridor_vertices"] = np.zeros(8)
        return t

    def frame(self, raw: RawMeasurement) -> np.ndarray:
        """The current frame (69,) float32: scaled, clipped to +-obs_clip; history untouched.
        With ``noise_rng`` (sim-to-sim tests only) the Sim's training noise is added first:
        (raw + U(-n, n)) * scale, the NoC corridor values staying 0."""
        terms = self.raw_terms(raw)
        f = np.zeros(self.frame_dim, dtype=np.float64)
        for name, sl in self.slices.items():
            f[sl] = terms[name]
        if self.noise_rng is not None:
            f += self.noise_rng.uniform(-1.0, 1.0, self.frame_dim) * self.noise
            if not self.contract.corridor_obs:
                f[self.slices["corridor_vertices"]] = 0.0
        clip = self.contract.obs_clip
        return np.clip(f * self.scale, -clip, clip).astype(np.float32)

    def build(self, raw: RawMeasurement) -> np.ndarray:
        """Shift the history by one frame, append the current one, return a (obs_dim,) float32
        copy (time-major, oldest first, newest last)."""
        f = self.frame(raw)
        self.history[:-1] = self.history[1:]
        self.history[-1] = f
        return self.history.reshape(-1).copy()
