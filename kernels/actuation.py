"""Actuation: the PD law that turns policy actions into joint torques (section III-B, Table VIII).

    target_j = q0_j + s_j * a_j + offset_j            s_j = action_scale (x hip_scale_reduction)
    tau_j    = clip(strength_j * (kp_j (target_j - q_j) - kd_j qdot_j), -tau_max_j, tau_max_j)

The PD law runs as *explicit torques* written to ``control.joint_f`` at every physics step (not
as Newton joint drives): the randomised gains, motor strength, motor offset and actuation lag are
then ours to draw per env and per reset without touching the solver's compiled model, the effort
limit is applied exactly as on the robot (drives would clip inside the solver where we cannot log
the torque), and it is what the cost ``c_torque_limit`` needs to read.

Actuation lag: the new target takes effect ``lag_steps`` physics steps into the policy step (0..3
at dt = 5 ms for lags of 0-15 ms); before that the previous action's target is held.
"""

from __future__ import annotations

import warp as wp


@wp.kernel
def compute_torques(
    # Model:
    coords_per_world: int,
    dofs_per_world: int,
    joint_coord_offset: int,
    joint_dof_offset: int,
    default_q: wp.array(dtype=wp.float32),
    action_scale: wp.array(dtype=wp.float32),
    torque_limit: wp.array(dtype=wp.float32),
    substep: int,
    # Data in:
    actions: wp.array2d(dtype=wp.float32),
    last_actions: wp.array2d(dtype=wp.float32),
    lag_steps: wp.array(dtype=wp.int32),
    kp: wp.array2d(dtype=wp.float32),
    kd: wp.array2d(dtype=wp.float32),
    strength: wp.array2d(dtype=wp.float32),
    offset: wp.array2d(dtype=wp.float32),
    joint_q: wp.array(dtype=wp.float32),
    joint_qd: wp.array(dtype=wp.float32),
    # Data out:
    joint_f_out: wp.array(dtype=wp.float32),
    joint_torque_out: wp.array2d(dtype=wp.float32),
):
    """One thread per (env, joint). ``joint_q``/``joint_qd``/``joint_f`` are Newton's flat
    arrays; the env's hinge j sits at ``world * per_world + offset + j``."""
    e, j = wp.tid()
    a = actions[e, j]
    if substep < lag_steps[e]:
        a = last_actions[e, j]
    target = default_q[j] + action_scale[j] * a + offset[e, j]
    q = joint_q[e * coords_per_world + joint_coord_offset + j]
    qd = joint_qd[e * dofs_per_world + joint_dof_offset + j]
    # tau = strength * (kp (target - q) - kd qdot), clipped at the effort limit
    tau = strength[e, j] * (kp[e, j] * (target - q) - kd[e, j] * qd)
    lim = torque_limit[j]
    tau = wp.clamp(tau, -lim, lim)
    joint_f_out[e * dofs_per_world + joint_dof_offset + j] = tau
    joint_torque_out[e, j] = tau


@wp.kernel
def shift_actions(
    # Data in:
    new_actions: wp.array2d(dtype=wp.float32),
    # Data out:
    actions_out: wp.array2d(dtype=wp.float32),
    last_actions_out: wp.array2d(dtype=wp.float32),
    last_last_actions_out: wp.array2d(dtype=wp.float32),
    bad_action_out: wp.array(dtype=wp.int32),
):
    """a_{t-2} <- a_{t-1} <- a_t <- new; flags non-finite actions (checked by the caller)."""
    e, j = wp.tid()
    last_last_actions_out[e, j] = last_actions_out[e, j]
    last_actions_out[e, j] = actions_out[e, j]
    a = new_actions[e, j]
    if not wp.isfinite(a):
        bad_action_out[0] = 1
        a = 0.0
    actions_out[e, j] = a


@wp.kernel
def draw_actuator_params(
    # Model:
    seed: int,
    kp_range: wp.vec2,
    kd_range: wp.vec2,
    strength_range: wp.vec2,
    offset_range: wp.vec2,
    lag_range: wp.vec2,
    dt: float,
    max_lag_steps: int,
    # Data in:
    env_mask: wp.array(dtype=wp.int32),
    rng_counter: wp.array(dtype=wp.int32),
    # Data out:
    kp_out: wp.array2d(dtype=wp.float32),
    kd_out: wp.array2d(dtype=wp.float32),
    strength_out: wp.array2d(dtype=wp.float32),
    offset_out: wp.array2d(dtype=wp.float32),
    lag_steps_out: wp.array(dtype=wp.int32),
):
    """Per (env, joint) uniform draws of kp, kd, motor strength and motor offset; per env the lag
    (rounded to physics steps, at most ``max_lag_steps``). Only masked envs are redrawn."""
    e, j = wp.tid()
    if env_mask[e] == 0:
        return
    rng = wp.rand_init(seed + 31, e * 1000003 + rng_counter[0] * 16 + j)
    kp_out[e, j] = kp_range[0] + (kp_range[1] - kp_range[0]) * wp.randf(rng)
    kd_out[e, j] = kd_range[0] + (kd_range[1] - kd_range[0]) * wp.randf(rng)
    strength_out[e, j] = strength_range[0] + (strength_range[1] - strength_range[0]) * wp.randf(rng)
    offset_out[e, j] = offset_range[0] + (offset_range[1] - offset_range[0]) * wp.randf(rng)
    if j == 0:
        lag = lag_range[0] + (lag_range[1] - lag_range[0]) * wp.randf(rng)
        lag_steps_out[e] = wp.min(int(wp.round(lag / dt)), max_lag_steps)
