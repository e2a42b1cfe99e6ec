"""The observation layout and the names of reward and cost terms: the deployment contract.

Re-exported by :mod:`corridorpush.config`.
"""

from __future__ import annotations

# --------------------------------------------------------------------------------------------------
# Observation layout (the deployment contract). Each entry: (name, dim, scale, noise).
# Order is Table I's order; one actor frame has 69 values. ``scale`` multiplies the raw quantity,
# ``noise`` is the half-width of the uniform noise of Table IX, added to the raw quantity *before*
# scaling (legged_gym convention: noise_vec = noise * scale, added to the scaled value).
# --------------------------------------------------------------------------------------------------
ACTOR_TERMS: tuple[tuple[str, int, float, float], ...] = (
    ("ang_vel", 3, 0.25, 0.2),            # base angular velocity, base frame [rad/s]
    ("orientation_x", 3, 2.0, 0.01),      # base x-axis in the heading frame (see observations.py)
    ("quat_sign_inv", 3, 2.0, 0.0),       # w * (x, y, z) of the base tilt quaternion
    ("front_feet_pos", 4, 1.0, 0.0),      # (x, y) of FL then FR foot in the base frame [m]
    ("projected_gravity", 3, 5.0, 0.05),  # gravity unit vector in the base frame
    ("joint_pos", 12, 1.0, 0.01),         # q - q0 [rad], model joint order
    ("joint_vel", 12, 0.05, 1.5),         # qdot [rad/s]
    ("last_action", 12, 0.25, 0.0),       # a_{t-1}
    ("dist_robot_obj", 1, 2.0, 0.05),     # |p_obj - p_r| (planar) [m]
    ("dist_robot_goal", 1, 1.0, 0.05),    # |p_goal - p_r| [m]
    ("dist_obj_goal", 1, 1.0, 0.05),      # |p_goal - p_obj| [m]
    ("obj_pos", 2, 5.0, 0.05),            # p_obj - p_r in the heading frame [m]
    ("goal_pos", 2, 5.0, 0.05),           # p_goal - p_r in the heading frame [m]
    ("goal_pos_obj", 2, 5.0, 0.05),       # p_goal - p_obj in the heading frame [m]
    ("corridor_vertices", 8, 1.0, 0.05),  # 4 vertices - p_r, heading frame, CCW [m]; *masked
)

CRITIC_TERMS: tuple[tuple[str, int, float], ...] = (
    ("base_lin_vel", 3, 2.0),          # base linear velocity, base frame [m/s]
    ("obj_lin_vel", 3, 2.0),           # box linear velocity, heading frame [m/s]
    ("obj_ang_vel", 3, 0.25),          # box angular velocity, heading frame [rad/s]
    ("obj_orientation_x", 3, 2.0),     # box x-axis in the heading frame
    ("orientation_alignment", 1, 2.0),  # dot of box and robot x-axes (world)
    ("contact_states", 12, 0.05),      # thigh, calf, foot contact per leg (0/1)
    ("obj_mass", 1, 2.0),              # [kg] (scaled as in Table II)
    ("obj_com", 3, 1.0),               # CoM offset in the box frame [m]
    ("obj_dims", 3, 1.0),              # box edge lengths [m]
    ("edge_dist", 12, 1.0),            # signed distance to each of 4 edges for robot, obj, goal [m]
    ("edge_normal", 24, 5.0),          # outward unit normal (x, y) per edge per point, heading frame
    ("base_height", 1, 2.0),           # base height above the terrain under it [m]
)

ACTOR_FRAME_DIM = sum(t[1] for t in ACTOR_TERMS)  # 69


def actor_term_slices() -> dict[str, slice]:
    """Slices of each ACTOR_TERMS entry inside one frame (69,)."""
    out, i = {}, 0
    for name, dim, _, _ in ACTOR_TERMS:
        out[name] = slice(i, i + dim)
        i += dim
    assert i == ACTOR_FRAME_DIM
    return out
CRITIC_PRIV_DIM = sum(t[1] for t in CRITIC_TERMS)  # 69

REWARD_NAMES: tuple[str, ...] = (
    # Table III, locomotion
    "stumble", "collision", "has_contact", "base_height", "action_rate", "action_smoothness",
    "upward", "foot_clearance",
    # Table IV, navigation
    "r1_nav_obj", "r2_motion_obj", "r3_nav_robot", "r4_motion_robot", "r5_motion1", "r6_motion2",
    "r7_motion3", "r8_pos1", "r9_pos2", "r10_pos3", "r11_pos4",
)
COST_NAMES: tuple[str, ...] = (
    "safe_corridor", "box_safe_corridor", "pos_limit", "vel_limit", "torque_limit",
)
