"""Gather: Newton's flat state -> the per-env :class:`~corridorpush.state.SimArrays`.

One thread per env reads its bodies (``world * 14 + k``), hinge coordinates and the contact
sensor rows, and writes env-local positions (minus the env origin), world-frame velocities of the
body *origins* (``v_origin = v_com + w x (p_origin - p_com)``), foot sphere centres, contact
flags and the terrain height under the base and feet.
"""

from __future__ import annotations

import warp as wp

from corridorpush.terrain import terrain_height

FOOT_OFFSET = wp.constant(wp.vec3(-0.002, 0.0, -0.213))
"""Foot sphere centre in the calf frame [m] (robots/go2.xml)."""
CONTACT_THRESHOLD = wp.constant(1.0)
"""A shape counts as in contact above this force [N]."""


@wp.func
def origin_velocity(xf: wp.transform, qd: wp.spatial_vector, com_local: wp.vec3,
                    point_local: wp.vec3):
    """World velocity of a body-fixed point given the body's COM twist (linear first)."""
    v = wp.spatial_top(qd)
    w = wp.spatial_bottom(qd)
    com_w = wp.transform_point(xf, com_local)
    p_w = wp.transform_point(xf, point_local)
    return v + wp.cross(w, p_w - com_w)


@wp.kernel
def gather_state(
    # Model:
    bodies_per_world: int,
    coords_per_world: int,
    dofs_per_world: int,
    box_body: int,
    body_com: wp.array(dtype=wp.vec3),
    env_origin: wp.array(dtype=wp.vec3),
    heights: wp.array3d(dtype=wp.float32),
    env_variant: wp.array(dtype=wp.int32),
    half_size: float,
    sensed_rows: wp.array2d(dtype=wp.int32),
    # Data in:
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    joint_q: wp.array(dtype=wp.float32),
    joint_qd: wp.array(dtype=wp.float32),
    sensed_force: wp.array(dtype=wp.vec3),
    base_ground_force: wp.array2d(dtype=wp.vec3),
    # Data out:
    base_pos_out: wp.array(dtype=wp.vec3),
    base_quat_out: wp.array(dtype=wp.quat),
    base_lin_vel_out: wp.array(dtype=wp.vec3),
    base_ang_vel_out: wp.array(dtype=wp.vec3),
    joint_pos_out: wp.array2d(dtype=wp.float32),
    joint_vel_out: wp.array2d(dtype=wp.float32),
    box_pos_out: wp.array(dtype=wp.vec3),
    box_quat_out: wp.array(dtype=wp.quat),
    box_lin_vel_out: wp.array(dtype=wp.vec3),
    box_ang_vel_out: wp.array(dtype=wp.vec3),
    foot_pos_out: wp.array2d(dtype=wp.vec3),
    foot_vel_out: wp.array2d(dtype=wp.vec3),
    foot_contact_force_out: wp.array2d(dtype=wp.vec3),
    leg_contact_out: wp.array2d(dtype=wp.float32),
    base_contact_out: wp.array(dtype=wp.float32),
    terrain_height_out: wp.array(dtype=wp.float32),
    foot_terrain_height_out: wp.array2d(dtype=wp.float32),
):
    e = wp.tid()
    b0 = e * bodies_per_world
    org = env_origin[e]
    zero = wp.vec3(0.0, 0.0, 0.0)
    # ---- trunk
    xf = body_q[b0]
    base_pos_out[e] = wp.transform_get_translation(xf) - org
    base_quat_out[e] = wp.transform_get_rotation(xf)
    base_lin_vel_out[e] = origin_velocity(xf, body_qd[b0], body_com[b0], zero)
    base_ang_vel_out[e] = wp.spatial_bottom(body_qd[b0])
    # ---- hinges (after the 7 / 6 free-joint entries)
    for j in range(12):
        joint_pos_out[e, j] = joint_q[e * coords_per_world + 7 + j]
        joint_vel_out[e, j] = joint_qd[e * dofs_per_world + 6 + j]
    # ---- box
    bb = b0 + box_body
    xb = body_q[bb]
    box_pos_out[e] = wp.transform_get_translation(xb) - org
    box_quat_out[e] = wp.transform_get_rotation(xb)
    box_lin_vel_out[e] = origin_velocity(xb, body_qd[bb], body_com[bb], zero)
    box_ang_vel_out[e] = wp.spatial_bottom(body_qd[bb])
    # ---- legs: calf of leg l is body 3 l + 3; sensed rows: 3 trunk rows, then 4 per leg
    base_f = wp.length(base_ground_force[e * 3 + 0, 0]) + wp.length(base_ground_force[e * 3 + 1, 0])
    base_f = base_f + wp.length(base_ground_force[e * 3 + 2, 0])
    base_contact_out[e] = base_f
    var = env_variant[e]
    for leg in range(4):
        cb = b0 + 3 * leg + 3
        xc = body_q[cb]
        p = wp.transform_point(xc, FOOT_OFFSET) - org
        foot_pos_out[e, leg] = p
        foot_vel_out[e, leg] = origin_velocity(xc, body_qd[cb], body_com[cb], FOOT_OFFSET)
        f_thigh = sensed_force[sensed_rows[e, 3 + 4 * leg]]
        f_cu = sensed_force[sensed_rows[e, 4 + 4 * leg]]
        f_cl = sensed_force[sensed_rows[e, 5 + 4 * leg]]
        f_foot = sensed_force[sensed_rows[e, 6 + 4 * leg]]
        foot_contact_force_out[e, leg] = f_foot
        leg_contact_out[e, 3 * leg + 0] = wp.where(wp.length(f_thigh) > CONTACT_THRESHOLD, 1.0, 0.0)
        calf_f = wp.max(wp.length(f_cu), wp.length(f_cl))
        leg_contact_out[e, 3 * leg + 1] = wp.where(calf_f > CONTACT_THRESHOLD, 1.0, 0.0)
        leg_contact_out[e, 3 * leg + 2] = wp.where(wp.length(f_foot) > CONTACT_THRESHOLD, 1.0, 0.0)
        foot_terrain_height_out[e, leg] = terrain_height(heights, var, half_size, p[0], p[1])
    bp = base_pos_out[e]
    terrain_height_out[e] = terrain_height(heights, var, half_size, bp[0], bp[1])


@wp.kernel
def flag_obstacle_contacts(
    # Model:
    shape_kind: wp.array(dtype=wp.int32),
    shape_world: wp.array(dtype=wp.int32),
    # Data in:
    contact_count: wp.array(dtype=wp.int32),
    contact_shape0: wp.array(dtype=wp.int32),
    contact_shape1: wp.array(dtype=wp.int32),
    # Data out:
    obstacle_contact_out: wp.array(dtype=wp.float32),
):
    """``shape_kind``: 1 robot, 2 box, 4 obstacle, else 0. Sets 1 for the world of every contact
    between an obstacle and the robot or the box (the caller zeroes the array each step)."""
    c = wp.tid()
    if c >= contact_count[0]:
        return
    s0 = contact_shape0[c]
    s1 = contact_shape1[c]
    if s0 < 0 or s1 < 0:
        return
    k0 = shape_kind[s0]
    k1 = shape_kind[s1]
    hit = (k0 == 4 and (k1 == 1 or k1 == 2)) or (k1 == 4 and (k0 == 1 or k0 == 2))
    if hit:
        w = shape_world[s0]
        if w < 0:
            w = shape_world[s1]
        if w >= 0:
            obstacle_contact_out[w] = 1.0
