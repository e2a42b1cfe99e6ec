"""Reward terms (Tables III-V) as Warp kernels, one ``wp.func`` per term.

Every term is written as the paper writes it (penalties carry their minus sign) into its column of
``task.reward_terms`` (config.REWARD_NAMES order); then
``task.reward = policy_dt * sum_k scale_k * term_k`` (clipped at 0 if ``cfg.reward.only_positive``).

Definitions the paper leaves open (Table III gives no details), fixed here:

* stumble: ``-I(any foot with |F_xy| > 2 |F_z| and |F_xy| > 1 N)`` (F = total foot contact force).
* collision: ``-(number of thigh and calf entries of leg_contact > 0.5)`` (a count, 0..8).
* has_contact: number of feet whose foot entry of leg_contact is > 0.5 (0..4).
* base_height: ``-(z_base - h_terrain - h_target)^2`` [m^2], terrain under the base.
* action_rate: ``-|a_t - a_{t-1}|^2``; action_smoothness: ``-|a_t - 2 a_{t-1} + a_{t-2}|^2``.
* upward: ``z_base . z_world = R(q)[2, 2] = 1 - 2 (x^2 + y^2)``.
* foot_clearance: ``-sum_{feet not in contact} (z_foot - z_base - h_target)^2 * |v_foot,xy|``:
  the NP3O-style weighting by horizontal foot speed, so standing (and contact) feet do not count.

Navigation (Table IV) with planar (x, y) vectors: p_r = base, p_obj = box centre, p_goal =
``task.local_goal``, v_r / v_obj planar world velocities, phi = the base x-axis projected on the
plane and normalised. A cosine whose vector has norm < ``min_speed`` (velocities) or < 1e-6
(positions and phi) is 0, and the term is the exp of that (r9-r11 give exp(-2), r8 gives 1).
The *motion* terms r2, r4, r5, r6, r7 are gated: they are 0 while a velocity they are built on is
below ``min_speed`` (``moving``). Without the gate a robot standing still beside a resting box
would collect the maximum of r5 and r6 (exp(0) = 1, "perpendicular" to a zero velocity) and
exp(-2) of r2, r4, r7: standing still would pay more than walking, a local optimum the paper's
formulas leave open. r5, r6, r8 are exp(-2 |cos|): largest when perpendicular (the paper pushes
with the body side).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from corridorpush.config import REWARD_NAMES, SimConfig
from corridorpush.state import SimArrays
from corridorpush.task_state import TaskArrays

NUM_REWARDS = len(REWARD_NAMES)
_R = {n: k for k, n in enumerate(REWARD_NAMES)}
R_STUMBLE = _R["stumble"]
R_COLLISION = _R["collision"]
R_HAS_CONTACT = _R["has_contact"]
R_BASE_HEIGHT = _R["base_height"]
R_ACTION_RATE = _R["action_rate"]
R_ACTION_SMOOTH = _R["action_smoothness"]
R_UPWARD = _R["upward"]
R_FOOT_CLEAR = _R["foot_clearance"]
R_1 = _R["r1_nav_obj"]
R_2 = _R["r2_motion_obj"]
R_3 = _R["r3_nav_robot"]
R_4 = _R["r4_motion_robot"]
R_5 = _R["r5_motion1"]
R_6 = _R["r6_motion2"]
R_7 = _R["r7_motion3"]
R_8 = _R["r8_pos1"]
R_9 = _R["r9_pos2"]
R_10 = _R["r10_pos3"]
R_11 = _R["r11_pos4"]

POS_EPS = 1e-6
"""Below this norm [m] a position difference (or the projected x-axis) has no direction."""
STUMBLE_MIN_FORCE = 1.0
"""Horizontal foot force [N] below which no stumble is counted."""


# ------------------------------------------------------------------------------ helpers
@wp.func
def safe_cos(a: wp.vec2, b: wp.vec2, min_a: float, min_b: float) -> float:
    """a.b / (|a| |b|) in [-1, 1]; 0 when |a| < min_a or |b| < min_b."""
    la = wp.length(a)
    lb = wp.length(b)
    if la < min_a or lb < min_b:
        return 0.0
    return wp.clamp(wp.dot(a, b) / (la * lb), -1.0, 1.0)


@wp.func
def moving(v: wp.vec2, min_speed: float) -> float:
    """1 if |v| >= min_speed else 0: gates the motion rewards (see the module docstring)."""
    return wp.where(wp.length(v) >= min_speed, 1.0, 0.0)


@wp.func
def align_reward(c: float) -> float:
    """exp(2 c - 2) in [exp(-4), 1]: 1 when aligned (c = 1)."""
    return wp.exp(2.0 * c - 2.0)


@wp.func
def perp_reward(c: float) -> float:
    """exp(-2 |c|) in [exp(-2), 1]: 1 when perpendicular (c = 0)."""
    return wp.exp(-2.0 * wp.abs(c))


# ------------------------------------------------------------------------------ Table III terms
@wp.func
def stumble_term(forces: wp.array2d(dtype=wp.vec3), i: int) -> float:
    """-I(any foot: |F_xy| > 2 |F_z| and |F_xy| > 1 N) [-]."""
    hit = float(0.0)
    for f in range(4):
        F = forces[i, f]
        h = wp.sqrt(F[0] * F[0] + F[1] * F[1])
        if h > 2.0 * wp.abs(F[2]) and h > STUMBLE_MIN_FORCE:
            hit = 1.0
    return -hit


@wp.func
def collision_term(leg_contact: wp.array2d(dtype=float), i: int) -> float:
    """-(count of thigh and calf contacts) [-]; leg_contact row is (thigh, calf, foot) x 4 legs."""
    n = float(0.0)
    for leg in range(4):
        for part in range(2):
            if leg_contact[i, 3 * leg + part] > 0.5:
                n += 1.0
    return -n


@wp.func
def has_contact_term(leg_contact: wp.array2d(dtype=float), i: int) -> float:
    """Number of feet in contact (foot entry of each leg) [-]."""
    n = float(0.0)
    for leg in range(4):
        if leg_contact[i, 3 * leg + 2] > 0.5:
            n += 1.0
    return n


@wp.func
def base_height_term(z_base: float, h_terrain: float, target: float) -> float:
    """-(z_base - h_terrain - target)^2 [m^2]."""
    e = z_base - h_terrain - target
    return -e * e


@wp.func
def action_rate_term(a: wp.array2d(dtype=float), a1: wp.array2d(dtype=float), i: int) -> float:
    """-sum_j (a_t - a_{t-1})_j^2."""
    s = float(0.0)
    for j in range(12):
        d = a[i, j] - a1[i, j]
        s += d * d
    return -s


@wp.func
def action_smoothness_term(a: wp.array2d(dtype=float), a1: wp.array2d(dtype=float),
                           a2: wp.array2d(dtype=float), i: int) -> float:
    """-sum_j (a_t - 2 a_{t-1} + a_{t-2})_j^2."""
    s = float(0.0)
    for j in range(12):
        d = a[i, j] - 2.0 * a1[i, j] + a2[i, j]
        s += d * d
    return -s


@wp.func
def upward_term(q: wp.quat) -> float:
    """z_base . z_world = (R(q) e_z)_z [-]."""
    return wp.quat_rotate(q, wp.vec3(0.0, 0.0, 1.0))[2]


@wp.func
def foot_clearance_term(foot_pos: wp.array2d(dtype=wp.vec3), foot_vel: wp.array2d(dtype=wp.vec3),
                        leg_contact: wp.array2d(dtype=float), z_base: float, target: float,
                        i: int) -> float:
    """-sum_{feet not in contact} (z_foot - z_base - target)^2 |v_foot,xy| [m^3/s]."""
    s = float(0.0)
    for f in range(4):
        if leg_contact[i, 3 * f + 2] <= 0.5:
            e = foot_pos[i, f][2] - z_base - target
            v = foot_vel[i, f]
            s += e * e * wp.sqrt(v[0] * v[0] + v[1] * v[1])
    return -s


# ------------------------------------------------------------------------------ kernels
@wp.kernel
def compute_reward_terms(
    # Model:
    base_height_target: float,
    foot_clearance_target: float,
    min_speed: float,
    goal_hold_radius: float,
    # Data in:
    base_pos_in: wp.array(dtype=wp.vec3),
    base_quat_in: wp.array(dtype=wp.quat),
    base_lin_vel_in: wp.array(dtype=wp.vec3),
    foot_pos_in: wp.array2d(dtype=wp.vec3),
    foot_vel_in: wp.array2d(dtype=wp.vec3),
    foot_contact_force_in: wp.array2d(dtype=wp.vec3),
    leg_contact_in: wp.array2d(dtype=float),
    terrain_height_in: wp.array(dtype=float),
    actions_in: wp.array2d(dtype=float),
    last_actions_in: wp.array2d(dtype=float),
    last_last_actions_in: wp.array2d(dtype=float),
    box_pos_in: wp.array(dtype=wp.vec3),
    box_lin_vel_in: wp.array(dtype=wp.vec3),
    local_goal_in: wp.array(dtype=wp.vec2),
    # Data out:
    reward_terms_out: wp.array2d(dtype=float),
):
    """Every reward term (N, R), unscaled, column per config.REWARD_NAMES."""
    i = wp.tid()
    q = base_quat_in[i]
    pb = base_pos_in[i]
    out = reward_terms_out

    out[i, R_STUMBLE] = stumble_term(foot_contact_force_in, i)
    out[i, R_COLLISION] = collision_term(leg_contact_in, i)
    out[i, R_HAS_CONTACT] = has_contact_term(leg_contact_in, i)
    out[i, R_BASE_HEIGHT] = base_height_term(pb[2], terrain_height_in[i], base_height_target)
    out[i, R_ACTION_RATE] = action_rate_term(actions_in, last_actions_in, i)
    out[i, R_ACTION_SMOOTH] = action_smoothness_term(actions_in, last_actions_in,
                                                     last_last_actions_in, i)
    out[i, R_UPWARD] = upward_term(q)
    out[i, R_FOOT_CLEAR] = foot_clearance_term(foot_pos_in, foot_vel_in, leg_contact_in, pb[2],
                                               foot_clearance_target, i)

    # planar navigation quantities
    bp = box_pos_in[i]
    bv = box_lin_vel_in[i]
    bl = base_lin_vel_in[i]
    p_r = wp.vec2(pb[0], pb[1])
    p_o = wp.vec2(bp[0], bp[1])
    p_g = local_goal_in[i]
    v_r = wp.vec2(bl[0], bl[1])
    v_o = wp.vec2(bv[0], bv[1])
    ex = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    phi = wp.vec2(ex[0], ex[1])          # normalised inside safe_cos
    g_o = p_g - p_o                      # object -> goal
    o_r = p_o - p_r                      # robot -> object
    g_r = p_g - p_r                      # robot -> goal

    d_go = wp.length(g_o)
    out[i, R_1] = wp.exp(-d_go)                                         # exp(-|p_g - p_o|)
    m_o = moving(v_o, min_speed)
    m_r = moving(v_r, min_speed)
    out[i, R_2] = m_o * align_reward(safe_cos(g_o, v_o, POS_EPS, min_speed))
    out[i, R_3] = wp.exp(-wp.length(o_r))                               # exp(-|p_o - p_r|)
    out[i, R_4] = m_r * align_reward(safe_cos(g_o, v_r, POS_EPS, min_speed))
    out[i, R_5] = m_o * perp_reward(safe_cos(phi, v_o, POS_EPS, min_speed))
    out[i, R_6] = m_r * perp_reward(safe_cos(phi, v_r, POS_EPS, min_speed))
    out[i, R_7] = m_o * m_r * align_reward(safe_cos(v_o, v_r, min_speed, min_speed))
    if d_go < goal_hold_radius:
        # the box rests on its goal: no direction from p_goal - p_obj to align with
        out[i, R_8] = 1.0
        out[i, R_9] = 1.0
        out[i, R_10] = 1.0
    else:
        out[i, R_8] = perp_reward(safe_cos(phi, g_o, POS_EPS, POS_EPS))
        out[i, R_9] = align_reward(safe_cos(g_r, g_o, POS_EPS, POS_EPS))
        out[i, R_10] = align_reward(safe_cos(o_r, g_o, POS_EPS, POS_EPS))
    out[i, R_11] = align_reward(safe_cos(o_r, g_r, POS_EPS, POS_EPS))


@wp.kernel
def sum_rewards(
    # Model:
    scales: wp.array(dtype=float),
    policy_dt: float,
    only_positive: int,
    # Data in:
    reward_terms_in: wp.array2d(dtype=float),
    # Data out:
    reward_out: wp.array(dtype=float),
):
    """reward = policy_dt * sum_k scale_k * term_k, (N,); max(reward, 0) if only_positive."""
    i = wp.tid()
    s = float(0.0)
    for k in range(NUM_REWARDS):
        s += scales[k] * reward_terms_in[i, k]
    r = policy_dt * s
    if only_positive != 0:
        r = wp.max(r, 0.0)
    reward_out[i] = r


# ------------------------------------------------------------------------------ launchers
_CACHE: dict[tuple, wp.array] = {}


def prepare(cfg: SimConfig, device) -> wp.array:
    """The (R,) reward scale array of ``cfg.reward`` on ``device`` (built once, then cached)."""
    r = cfg.reward
    scales = tuple(r.scales())
    # the scalars are in the key only so that a changed config is validated again
    key = (str(wp.get_device(device)), scales, float(r.base_height_target), float(r.min_speed),
           float(r.goal_hold_radius))
    a = _CACHE.get(key)
    if a is None:
        r.validate()
        a = wp.array(np.asarray(scales, dtype=np.float32), dtype=wp.float32, device=device)
        _CACHE[key] = a
    return a


def launch_rewards(cfg: SimConfig, sim: SimArrays, task: TaskArrays):
    """Fill ``task.reward_terms`` (N, R) and ``task.reward`` (N,)."""
    n = sim.base_pos.shape[0]
    if task.reward_terms.shape != (n, NUM_REWARDS):
        raise ValueError(f"task.reward_terms has shape {task.reward_terms.shape}; needs "
                         f"({n}, {NUM_REWARDS}) (config.REWARD_NAMES)")
    dev = sim.base_pos.device
    scales = prepare(cfg, dev)
    r, s = cfg.reward, sim
    wp.launch(compute_reward_terms, dim=n, device=dev,
              inputs=[float(r.base_height_target), float(r.foot_clearance_target),
                      float(r.min_speed), float(r.goal_hold_radius), s.base_pos, s.base_quat,
                      s.base_lin_vel, s.foot_pos, s.foot_vel, s.foot_contact_force,
                      s.leg_contact, s.terrain_height, s.actions, s.last_actions,
                      s.last_last_actions, s.box_pos, s.box_lin_vel, task.local_goal],
              outputs=[task.reward_terms])
    wp.launch(sum_rewards, dim=n, device=dev,
              inputs=[scales, float(cfg.policy_dt), int(bool(r.only_positive)), task.reward_terms],
              outputs=[task.reward])
