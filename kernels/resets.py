"""Resets and perturbations: placing reset envs at their spawn, FK masks, pushes, disturbances.

Placement (env-local spawn from the task layer, terrain height from the env's patch):
  robot: (x, y, h(x, y) + spawn_height), yaw about z, hinges at the default pose, at rest;
  box:   (x, y, h(x, y) + size_z / 2 + 0.005), yawed to face the robot, at rest.
"""

from __future__ import annotations

import warp as wp

from corridorpush.terrain import terrain_height


@wp.kernel
def write_reset_state(
    # Model:
    coords_per_world: int,
    dofs_per_world: int,
    spawn_height: float,
    default_q: wp.array(dtype=wp.float32),
    env_origin: wp.array(dtype=wp.vec3),
    heights: wp.array3d(dtype=wp.float32),
    env_variant: wp.array(dtype=wp.int32),
    half_size: float,
    box_size: wp.array(dtype=wp.vec3),
    # Data in:
    env_mask: wp.array(dtype=wp.int32),
    spawn_robot: wp.array(dtype=wp.vec3),
    spawn_box: wp.array(dtype=wp.vec2),
    # Data out:
    joint_q_out: wp.array(dtype=wp.float32),
    joint_qd_out: wp.array(dtype=wp.float32),
    episode_step_out: wp.array(dtype=wp.int32),
):
    e = wp.tid()
    if env_mask[e] == 0:
        return
    var = env_variant[e]
    org = env_origin[e]
    sr = spawn_robot[e]
    q0 = e * coords_per_world
    hz = terrain_height(heights, var, half_size, sr[0], sr[1])
    rq = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), sr[2])
    joint_q_out[q0 + 0] = org[0] + sr[0]
    joint_q_out[q0 + 1] = org[1] + sr[1]
    joint_q_out[q0 + 2] = org[2] + hz + spawn_height
    joint_q_out[q0 + 3] = rq[0]
    joint_q_out[q0 + 4] = rq[1]
    joint_q_out[q0 + 5] = rq[2]
    joint_q_out[q0 + 6] = rq[3]
    for j in range(12):
        joint_q_out[q0 + 7 + j] = default_q[j]
    sb = spawn_box[e]
    bz = terrain_height(heights, var, half_size, sb[0], sb[1])
    face = wp.atan2(sr[1] - sb[1], sr[0] - sb[0])
    bq = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), face)
    joint_q_out[q0 + 19] = org[0] + sb[0]
    joint_q_out[q0 + 20] = org[1] + sb[1]
    joint_q_out[q0 + 21] = org[2] + bz + 0.5 * box_size[e][2] + 0.005
    joint_q_out[q0 + 22] = bq[0]
    joint_q_out[q0 + 23] = bq[1]
    joint_q_out[q0 + 24] = bq[2]
    joint_q_out[q0 + 25] = bq[3]
    for k in range(dofs_per_world):
        joint_qd_out[e * dofs_per_world + k] = 0.0
    episode_step_out[e] = 0


@wp.kernel
def make_reset_masks(
    # Data in:
    done: wp.array(dtype=wp.int32),
    # Data out:
    env_mask_out: wp.array(dtype=wp.int32),
    articulation_mask_out: wp.array(dtype=wp.bool),
    world_mask_out: wp.array(dtype=wp.bool),
):
    """env mask -> per-articulation mask (robot 2e, box 2e + 1) and per-world mask (N + 1)."""
    e = wp.tid()
    d = done[e] != 0
    env_mask_out[e] = wp.where(d, 1, 0)
    articulation_mask_out[2 * e] = d
    articulation_mask_out[2 * e + 1] = d
    world_mask_out[e] = d


@wp.kernel
def advance_counters(
    # Data out:
    episode_step_out: wp.array(dtype=wp.int32),
    rng_counter_out: wp.array(dtype=wp.int32),
):
    e = wp.tid()
    episode_step_out[e] = episode_step_out[e] + 1
    if e == 0:
        rng_counter_out[0] = rng_counter_out[0] + 1


@wp.kernel
def apply_pushes(
    # Model:
    seed: int,
    push_interval: int,
    push_range: wp.vec2,
    dofs_per_world: int,
    # Data in:
    episode_step: wp.array(dtype=wp.int32),
    rng_counter: wp.array(dtype=wp.int32),
    # Data out:
    joint_qd_out: wp.array(dtype=wp.float32),
):
    """Every ``push_interval`` policy steps set the base's planar velocity to a random direction
    with speed ~ U[push_range] (the free joint's linear dofs of the live state)."""
    e = wp.tid()
    s = episode_step[e]
    if push_interval <= 0 or s == 0 or s % push_interval != 0:
        return
    rng = wp.rand_init(seed + 41, e * 1000003 + rng_counter[0])
    speed = push_range[0] + (push_range[1] - push_range[0]) * wp.randf(rng)
    th = 6.283185307 * wp.randf(rng)
    joint_qd_out[e * dofs_per_world + 0] = speed * wp.cos(th)
    joint_qd_out[e * dofs_per_world + 1] = speed * wp.sin(th)


@wp.kernel
def update_disturbance(
    # Model:
    seed: int,
    interval: int,
    force_range: wp.vec2,
    # Data in:
    episode_step: wp.array(dtype=wp.int32),
    rng_counter: wp.array(dtype=wp.int32),
    # Data out:
    force_out: wp.array(dtype=wp.vec3),
):
    """Every ``interval`` policy steps (and at episode start) draw a horizontal force on the trunk
    with magnitude ~ U[force_range] in a random direction; it is held until the next draw."""
    e = wp.tid()
    s = episode_step[e]
    if interval <= 0 or s % interval != 0:
        return
    rng = wp.rand_init(seed + 43, e * 1000003 + rng_counter[0])
    mag = force_range[0] + (force_range[1] - force_range[0]) * wp.randf(rng)
    th = 6.283185307 * wp.randf(rng)
    force_out[e] = wp.vec3(mag * wp.cos(th), mag * wp.sin(th), 0.0)


@wp.kernel
def apply_disturbance(
    # Model:
    bodies_per_world: int,
    # Data in:
    force: wp.array(dtype=wp.vec3),
    # Data out:
    body_f_out: wp.array(dtype=wp.spatial_vector),
):
    e = wp.tid()
    body_f_out[e * bodies_per_world] = wp.spatial_vector(force[e], wp.vec3(0.0, 0.0, 0.0))
