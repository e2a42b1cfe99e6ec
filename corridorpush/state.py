"""Per-env state as Warp arrays (leading dimension ``num_envs``) and their torch views.

:class:`SimArrays` is what the physics side hands to the task layer every policy step (written by
``kernels/gather.py`` from Newton's state inside the captured step). All float32; world frame
(x forward at yaw 0, y left, z up) unless a field says otherwise; positions are **env-local**
(relative to the env origin, which is also the centre of the env's terrain patch).
Leg order everywhere is the model tree order FL, FR, RL, RR; joint order is
(FL hip, thigh, calf, FR ..., RL ..., RR ...).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
import warp as wp


@dataclass
class SimArrays:
    base_pos: wp.array
    """(N,) vec3: trunk origin position, env-local [m]."""
    base_quat: wp.array
    """(N,) quat: trunk orientation, world, (x, y, z, w)."""
    base_lin_vel: wp.array
    """(N,) vec3: trunk linear velocity of the origin, world [m/s]."""
    base_ang_vel: wp.array
    """(N,) vec3: trunk angular velocity, world [rad/s]."""
    joint_pos: wp.array
    """(N, 12) float: joint angles [rad]."""
    joint_vel: wp.array
    """(N, 12) float: joint velocities [rad/s]."""
    joint_torque: wp.array
    """(N, 12) float: torque applied at the last physics step (after clipping) [N m]."""
    box_pos: wp.array
    """(N,) vec3: box centre, env-local [m]."""
    box_quat: wp.array
    """(N,) quat: box orientation, world (x, y, z, w)."""
    box_lin_vel: wp.array
    """(N,) vec3: box linear velocity, world [m/s]."""
    box_ang_vel: wp.array
    """(N,) vec3: box angular velocity, world [rad/s]."""
    foot_pos: wp.array
    """(N, 4) vec3: foot sphere centres, env-local [m]."""
    foot_vel: wp.array
    """(N, 4) vec3: foot sphere centre velocities, world [m/s]."""
    foot_contact_force: wp.array
    """(N, 4) vec3: total contact force on each foot, world [N]."""
    leg_contact: wp.array
    """(N, 12) float: 1 where (thigh, calf, foot) of each leg touches anything, else 0."""
    base_contact: wp.array
    """(N,) float: magnitude of the contact force on trunk and head [N]."""
    terrain_height: wp.array
    """(N,) float: terrain height under the base [m] (env-local z)."""
    foot_terrain_height: wp.array
    """(N, 4) float: terrain height under each foot [m]."""
    box_mass: wp.array
    """(N,) float: box mass [kg]."""
    box_com: wp.array
    """(N,) vec3: box CoM offset in the box frame [m]."""
    box_size: wp.array
    """(N,) vec3: box edge lengths [m]."""
    actions: wp.array
    """(N, 12) float: this step's action a_t (unscaled policy output)."""
    last_actions: wp.array
    """(N, 12) float: a_{t-1}."""
    last_last_actions: wp.array
    """(N, 12) float: a_{t-2}."""
    joint_lower: wp.array
    """(12,) float: joint position lower limits [rad]."""
    joint_upper: wp.array
    """(12,) float: joint position upper limits [rad]."""
    joint_vel_limit: wp.array
    """(12,) float: joint velocity limits [rad/s]."""
    joint_torque_limit: wp.array
    """(12,) float: joint effort limits [N m]."""
    default_joint_pos: wp.array
    """(12,) float: q0, the pose actions are offsets from [rad]."""
    episode_step: wp.array
    """(N,) int32: policy steps since this env's last reset."""
    rng_counter: wp.array
    """(1,) int32: global policy-step counter, advanced once per step inside the graph; kernels
    seed ``wp.rand_init(seed + salt, env * 1_000_003 + counter)`` so runs are reproducible."""


def warp_fields(obj) -> dict[str, wp.array]:
    """The Warp-array fields of a dataclass instance (SimArrays, TaskArrays), by name."""
    return {f.name: getattr(obj, f.name) for f in fields(obj)
            if isinstance(getattr(obj, f.name), wp.array)}


def torch_views(obj) -> dict[str, torch.Tensor]:
    """Zero-copy torch views of every Warp array field of a dataclass of arrays."""
    return {name: wp.to_torch(a) for name, a in warp_fields(obj).items()}


class TorchState:
    """Attribute access to torch views: ``sim.state.base_pos`` is an (N, 3) tensor sharing memory
    with the Warp array. Names and units are those of :class:`SimArrays`."""

    def __init__(self, arrays: SimArrays):
        self._views = torch_views(arrays)
        for k, v in self._views.items():
            setattr(self, k, v)

    def names(self) -> list[str]:
        return list(self._views)

    def as_dict(self) -> dict[str, torch.Tensor]:
        """Every view by name (a new dict of the same tensors: no copy of the data)."""
        return dict(self._views)


_VEC3 = ("base_pos", "base_lin_vel", "base_ang_vel", "box_pos", "box_lin_vel", "box_ang_vel",
         "box_com", "box_size")
_QUAT = ("base_quat", "box_quat")
_N12 = ("joint_pos", "joint_vel", "joint_torque", "leg_contact", "actions", "last_actions",
        "last_last_actions")
_N4V = ("foot_pos", "foot_vel", "foot_contact_force")
_N = ("base_contact", "terrain_height", "box_mass")
_J = ("joint_lower", "joint_upper", "joint_vel_limit", "joint_torque_limit", "default_joint_pos")


def allocate_sim_arrays(num_envs: int, device) -> SimArrays:
    """Zero-filled :class:`SimArrays` (quaternions set to identity)."""
    n = int(num_envs)
    kw = {}
    for k in _VEC3:
        kw[k] = wp.zeros(n, dtype=wp.vec3, device=device)
    for k in _QUAT:
        a = wp.zeros(n, dtype=wp.quat, device=device)
        wp.to_torch(a)[:, 3] = 1.0
        kw[k] = a
    for k in _N12:
        kw[k] = wp.zeros((n, 12), dtype=wp.float32, device=device)
    for k in _N4V:
        kw[k] = wp.zeros((n, 4), dtype=wp.vec3, device=device)
    for k in _N:
        kw[k] = wp.zeros(n, dtype=wp.float32, device=device)
    kw["foot_terrain_height"] = wp.zeros((n, 4), dtype=wp.float32, device=device)
    for k in _J:
        kw[k] = wp.zeros(12, dtype=wp.float32, device=device)
    kw["episode_step"] = wp.zeros(n, dtype=wp.int32, device=device)
    kw["rng_counter"] = wp.zeros(1, dtype=wp.int32, device=device)
    return SimArrays(**kw)
