"""Episode terminations, time-outs and divergence as one Warp kernel.

Per env, this step:

* fall: ``z_base - h_terrain < fall_height``, or ``|roll| > fall_tilt``, or ``|pitch| > fall_tilt``
  (ZYX Euler angles of the base quaternion, legged_gym's ``get_euler_xyz``:
  ``roll = atan2(2 (w x + y z), 1 - 2 (x^2 + y^2))``, ``pitch = asin(2 (w y - z x))``).
* base contact: ``base_contact > 1 N``, only if ``cfg.terminate_on_base_contact``.
* divergence: any non-finite value (NaN or inf) in the base or box position, orientation, linear or
  angular velocity, or a base speed ``|v_base| > max_base_speed``. A diverged env is terminated
  and also flagged in ``diverged``.
* time-out: ``episode_step >= max_episode_steps`` **and not terminated** (a true termination is
  never bootstrapped as a time-out).

``terminated = fall or base contact or diverged``; ``done = terminated or time_out``.
"""

from __future__ import annotations

import math

import warp as wp

from corridorpush.config import SimConfig
from corridorpush.state import SimArrays
from corridorpush.task_state import TaskArrays

BASE_CONTACT_FORCE = 1.0
"""Trunk/head contact force [N] above which the episode ends (terminate_on_base_contact)."""


@wp.func
def roll_angle(q: wp.quat) -> float:
    """ZYX roll [rad] in [-pi, pi]: atan2(2 (w x + y z), 1 - 2 (x^2 + y^2))."""
    x = q[0]
    y = q[1]
    z = q[2]
    w = q[3]
    return wp.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))


@wp.func
def pitch_angle(q: wp.quat) -> float:
    """ZYX pitch [rad] in [-pi/2, pi/2]: asin(clamp(2 (w y - z x), -1, 1))."""
    x = q[0]
    y = q[1]
    z = q[2]
    w = q[3]
    return wp.asin(wp.clamp(2.0 * (w * y - z * x), -1.0, 1.0))


@wp.func
def body_finite(p: wp.vec3, q: wp.quat, v: wp.vec3, w: wp.vec3) -> int:
    """1 if position, orientation and velocities of one body are all finite, else 0."""
    if wp.isfinite(p) and wp.isfinite(q) and wp.isfinite(v) and wp.isfinite(w):
        return 1
    return 0


@wp.kernel
def compute_terminations(
    # Model:
    fall_height: float,
    fall_tilt: float,
    use_base_contact: int,
    max_base_speed: float,
    max_episode_steps: int,
    # Data in:
    base_pos_in: wp.array(dtype=wp.vec3),
    base_quat_in: wp.array(dtype=wp.quat),
    base_lin_vel_in: wp.array(dtype=wp.vec3),
    base_ang_vel_in: wp.array(dtype=wp.vec3),
    box_pos_in: wp.array(dtype=wp.vec3),
    box_quat_in: wp.array(dtype=wp.quat),
    box_lin_vel_in: wp.array(dtype=wp.vec3),
    box_ang_vel_in: wp.array(dtype=wp.vec3),
    base_contact_in: wp.array(dtype=float),
    terrain_height_in: wp.array(dtype=float),
    episode_step_in: wp.array(dtype=wp.int32),
    # Data out:
    terminated_out: wp.array(dtype=wp.int32),
    time_out_out: wp.array(dtype=wp.int32),
    done_out: wp.array(dtype=wp.int32),
    diverged_out: wp.array(dtype=wp.int32),
):
    """(N,) int32 flags: terminated, time_out, done, diverged."""
    i = wp.tid()
    pb = base_pos_in[i]
    q = base_quat_in[i]
    vb = base_lin_vel_in[i]

    finite = body_finite(pb, q, vb, base_ang_vel_in[i]) * body_finite(
        box_pos_in[i], box_quat_in[i], box_lin_vel_in[i], box_ang_vel_in[i])
    diverged = int(0)
    if finite == 0 or wp.length(vb) > max_base_speed:
        diverged = 1

    term = diverged
    if pb[2] - terrain_height_in[i] < fall_height:
        term = 1
    if wp.abs(roll_angle(q)) > fall_tilt or wp.abs(pitch_angle(q)) > fall_tilt:
        term = 1
    if use_base_contact != 0 and base_contact_in[i] > BASE_CONTACT_FORCE:
        term = 1

    tout = int(0)
    if episode_step_in[i] >= max_episode_steps and term == 0:
        tout = 1

    terminated_out[i] = term
    time_out_out[i] = tout
    done_out[i] = wp.max(term, tout)
    diverged_out[i] = diverged


def _check(cfg: SimConfig):
    if not (math.isfinite(cfg.fall_height) and 0.0 <= cfg.fall_height <= 2.0):
        raise ValueError(f"sim.fall_height = {cfg.fall_height} is outside the allowed range [0, 2]")
    if not (math.isfinite(cfg.fall_tilt) and 0.0 < cfg.fall_tilt <= math.pi):
        raise ValueError(f"sim.fall_tilt = {cfg.fall_tilt} is outside the allowed range (0, pi]")
    if not (math.isfinite(cfg.max_base_speed) and 0.0 < cfg.max_base_speed <= 1e4):
        raise ValueError(f"sim.max_base_speed = {cfg.max_base_speed} is outside the allowed range "
                         "(0, 10000]")


def launch_terminations(cfg: SimConfig, sim: SimArrays, task: TaskArrays):
    """Fill ``task.terminated``, ``task.time_out``, ``task.done`` and ``task.diverged`` (N,)."""
    _check(cfg)
    n = sim.base_pos.shape[0]
    if task.done.shape != (n,):
        raise ValueError(f"task.done has shape {task.done.shape}; needs ({n},)")
    s = sim
    wp.launch(compute_terminations, dim=n, device=s.base_pos.device,
              inputs=[float(cfg.fall_height), float(cfg.fall_tilt),
                      int(bool(cfg.terminate_on_base_contact)), float(cfg.max_base_speed),
                      int(cfg.max_episode_steps), s.base_pos, s.base_quat, s.base_lin_vel,
                      s.base_ang_vel, s.box_pos, s.box_quat, s.box_lin_vel, s.box_ang_vel,
                      s.base_contact, s.terrain_height, s.episode_step],
              outputs=[task.terminated, task.time_out, task.done, task.diverged])
