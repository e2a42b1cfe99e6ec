"""Actor and critic observations (Tables I, II, IX) as Warp kernels.

Three launches per policy step, all on device, no host synchronisation:

1. :func:`compute_obs_terms` (one thread per env) writes the **raw** (unscaled, noise-free) actor
   terms into ``task.actor_frame`` and the raw privileged terms into ``task.critic_obs[:, :69]``,
   in ``config.ACTOR_TERMS`` / ``config.CRITIC_TERMS`` order.
2. :func:`finish_obs_frame` (one thread per env) turns them in place into the final values:
   ``critic[:, 69 + k] = clip(raw_k * scale_k * mask_k)`` (the actor frame without noise) and
   ``actor[:, k] = clip((raw_k + U(-n_k, n_k)) * scale_k * mask_k)``, ``n_k = noise_k * level``;
   the privileged part is ``clip(raw * scale)``.
3. :func:`shift_history` (one thread per env and frame column) moves ``task.actor_obs`` one frame
   towards the oldest end and writes the new frame last (time-major, oldest first, newest last).

Frames (resolutions of the paper's ambiguities, the deployment contract):

* Heading frame: yaw-only rotation of the world frame, origin at the robot base. The yaw is that of
  the base x-axis projected on the ground plane, ``psi = atan2(R[1,0], R[0,0])`` (the ZYX yaw);
  ``v_heading = Rz(-psi) v_world``. A vertical x-axis gives ``atan2(0, 0) = 0``.
* "Robot Orientation (x-axis)" ``phi_{x,r}``: the base x-axis unit vector expressed in the heading
  frame, ``Rz(-psi) R(q) e_x``: carries pitch/roll, invariant to yaw like every other actor term.
* "Sign-Invariant Quaternion w*(x y z)": ``q_tilt = q_yaw(psi)^-1 * q`` (the base orientation
  relative to the heading frame, yaw removed); the term is ``w * (x, y, z)`` of ``q_tilt``, which is
  unchanged by ``q -> -q``.
* "Front Feet Positions (L, R)": ``(x, y)`` of the FL foot then the FR foot, in the base frame,
  relative to the base origin: ``R(q)^T (p_foot - p_base)``.
* Distances are planar ``(x, y)`` norms; the "goal" of every goal term is ``task.local_goal``.
* Object / goal positions: planar differences rotated into the heading frame; "Goal Position (Obj
  frame)" is ``p_goal - p_obj`` in the robot's heading frame (config.ACTOR_TERMS).
* Corridor vertices: the 4 active vertices minus the robot position, in the heading frame, vertex
  0..3 in CCW order, ``(x, y)`` each; zeroed (after noise) when ``cfg.obs.corridor_obs`` is False;
  with ``cfg.obs.corridor_inset`` > 0 the vertices of the corridor shrunk by it (``inset_vertex``).
* "Last Action": the action applied in the step just taken (``SimArrays.actions``), i.e.
  ``a_{t-1}`` from the point of view of the policy query this observation feeds.
* Critic (Table II): velocities of the box and its x-axis in the heading frame (3-D, z kept); the
  base linear velocity in the base frame; contact states are ``I(leg_contact > 0.5)``; edge
  distances ``(robot 4, box 4, goal 4)`` copied from ``task.edge_dist``; edge normals: for each of
  robot, box and goal the 4 outward unit normals in the heading frame (the same 4 normals repeated
  per point, as Table II lists 24 values), ``(x, y)`` each; base height above the terrain under it.
  The privileged part is clipped to ``+-cfg.obs.clip`` like the actor part. The critic's copy of the
  actor frame is the actor frame without noise, **including** the NoC mask.

Noise uses ``wp.rand_init(seed + NOISE_SALT, env * 1_000_003 + rng_counter[0])`` and one
``wp.randf(state, -1, 1)`` per frame value in frame order (values with zero noise draw too, so the
stream does not depend on the noise table).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from corridorpush.config import (ACTOR_FRAME_DIM, ACTOR_TERMS, CRITIC_PRIV_DIM, CRITIC_TERMS,
                                 SimConfig)
from corridorpush.state import SimArrays
from corridorpush.task_state import TaskArrays

NOISE_SALT = 9001
"""Salt of the observation-noise random stream (distinct from every other use of the seed)."""


def _offsets(terms) -> dict[str, int]:
    out, o = {}, 0
    for t in terms:
        out[t[0]] = o
        o += t[1]
    return out


_A = _offsets(ACTOR_TERMS)
_C = _offsets(CRITIC_TERMS)
FRAME = ACTOR_FRAME_DIM                   # 69 values per actor frame
PRIV = CRITIC_PRIV_DIM                    # 69 privileged critic values
A_ANG_VEL = _A["ang_vel"]
A_ORIENT_X = _A["orientation_x"]
A_QUAT = _A["quat_sign_inv"]
A_FEET = _A["front_feet_pos"]
A_GRAVITY = _A["projected_gravity"]
A_JOINT_POS = _A["joint_pos"]
A_JOINT_VEL = _A["joint_vel"]
A_LAST_ACTION = _A["last_action"]
A_D_RO = _A["dist_robot_obj"]
A_D_RG = _A["dist_robot_goal"]
A_D_OG = _A["dist_obj_goal"]
A_OBJ = _A["obj_pos"]
A_GOAL = _A["goal_pos"]
A_GOAL_OBJ = _A["goal_pos_obj"]
A_VERTS = _A["corridor_vertices"]
C_BASE_VEL = _C["base_lin_vel"]
C_OBJ_VEL = _C["obj_lin_vel"]
C_OBJ_ANG = _C["obj_ang_vel"]
C_OBJ_X = _C["obj_orientation_x"]
C_ALIGN = _C["orientation_alignment"]
C_CONTACT = _C["contact_states"]
C_MASS = _C["obj_mass"]
C_COM = _C["obj_com"]
C_DIMS = _C["obj_dims"]
C_EDGE_DIST = _C["edge_dist"]
C_EDGE_NORMAL = _C["edge_normal"]
C_HEIGHT = _C["base_height"]


# ------------------------------------------------------------------------------ quantities
@wp.func
def heading_yaw(q: wp.quat) -> float:
    """Yaw of the base x-axis projected on the ground [rad]: atan2(R[1,0], R[0,0])."""
    ex = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    return wp.atan2(ex[1], ex[0])


@wp.func
def world_to_heading(yaw: float, v: wp.vec3) -> wp.vec3:
    """Rz(-yaw) v: a world vector (3,) in the heading frame (same unit as v)."""
    c = wp.cos(yaw)
    s = wp.sin(yaw)
    # [c s 0; -s c 0; 0 0 1] v
    return wp.vec3(c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])


@wp.func
def planar_to_heading(yaw: float, v: wp.vec2) -> wp.vec2:
    """Rz(-yaw) v for a planar world vector (2,) (same unit as v)."""
    c = wp.cos(yaw)
    s = wp.sin(yaw)
    return wp.vec2(c * v[0] + s * v[1], -s * v[0] + c * v[1])


@wp.func
def orientation_x_heading(q: wp.quat, yaw: float) -> wp.vec3:
    """Body x-axis unit vector (3,) in the heading frame: Rz(-yaw) R(q) e_x [-]."""
    return world_to_heading(yaw, wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0)))


@wp.func
def tilt_quat(q: wp.quat, yaw: float) -> wp.quat:
    """q_tilt = q_yaw^-1 * q: orientation relative to the heading frame (yaw removed)."""
    q_yaw = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), yaw)
    return wp.mul(wp.quat_inverse(q_yaw), q)


@wp.func
def sign_invariant_quat(q: wp.quat, yaw: float) -> wp.vec3:
    """w * (x, y, z) of q_tilt (3,) [-]: unchanged by q -> -q."""
    t = tilt_quat(q, yaw)
    return t[3] * wp.vec3(t[0], t[1], t[2])


@wp.func
def projected_gravity(q: wp.quat) -> wp.vec3:
    """Gravity direction (0, 0, -1) in the base frame (3,) [-]: R(q)^T (-e_z)."""
    return wp.quat_rotate_inv(q, wp.vec3(0.0, 0.0, -1.0))


@wp.func
def point_in_base(q: wp.quat, p_base: wp.vec3, p: wp.vec3) -> wp.vec3:
    """R(q)^T (p - p_base): a point (3,) in the base frame, relative to the base origin [m]."""
    return wp.quat_rotate_inv(q, p - p_base)


@wp.func
def planar(v: wp.vec3) -> wp.vec2:
    """(x, y) of a 3-vector."""
    return wp.vec2(v[0], v[1])


@wp.func
def store3(out: wp.array2d(dtype=float), i: int, off: int, v: wp.vec3):
    out[i, off + 0] = v[0]
    out[i, off + 1] = v[1]
    out[i, off + 2] = v[2]


@wp.func
def store2(out: wp.array2d(dtype=float), i: int, off: int, v: wp.vec2):
    out[i, off + 0] = v[0]
    out[i, off + 1] = v[1]


# ------------------------------------------------------------------------------ kernels
@wp.func
def edge_step(e: wp.vec2, inset: float) -> wp.vec2:
    """``min(inset, |e| / 2)`` along edge vector ``e`` (zero for a zero-length edge)."""
    n = wp.length(e)
    if n > 1.0e-6:
        return e * (wp.min(inset, 0.5 * n) / n)
    return wp.vec2(0.0, 0.0)


@wp.func
def inset_vertex(prev: wp.vec2, v: wp.vec2, nxt: wp.vec2, inset: float) -> wp.vec2:
    """Vertex ``v`` of a rectangle moved inward by ``inset`` [m] along each of its two edges
    (to ``prev`` and to ``nxt``), by at most half that edge: the rectangle shrunk by ``inset``
    on every side, or collapsed onto its centre line where it is narrower than twice that."""
    return v + edge_step(nxt - v, inset) + edge_step(prev - v, inset)


@wp.kernel
def compute_obs_terms(
    # Data in:
    base_pos_in: wp.array(dtype=wp.vec3),
    base_quat_in: wp.array(dtype=wp.quat),
    base_lin_vel_in: wp.array(dtype=wp.vec3),
    base_ang_vel_in: wp.array(dtype=wp.vec3),
    joint_pos_in: wp.array2d(dtype=float),
    joint_vel_in: wp.array2d(dtype=float),
    default_joint_pos_in: wp.array(dtype=float),
    actions_in: wp.array2d(dtype=float),
    foot_pos_in: wp.array2d(dtype=wp.vec3),
    box_pos_in: wp.array(dtype=wp.vec3),
    box_quat_in: wp.array(dtype=wp.quat),
    box_lin_vel_in: wp.array(dtype=wp.vec3),
    box_ang_vel_in: wp.array(dtype=wp.vec3),
    leg_contact_in: wp.array2d(dtype=float),
    box_mass_in: wp.array(dtype=float),
    box_com_in: wp.array(dtype=wp.vec3),
    box_size_in: wp.array(dtype=wp.vec3),
    terrain_height_in: wp.array(dtype=float),
    corridor_in: wp.array2d(dtype=wp.vec2),
    local_goal_in: wp.array(dtype=wp.vec2),
    edge_dist_in: wp.array3d(dtype=float),
    edge_normal_in: wp.array2d(dtype=wp.vec2),
    corridor_inset: float,
    # Data out:
    actor_raw_out: wp.array2d(dtype=float),
    critic_raw_out: wp.array2d(dtype=float),
):
    """Raw actor terms (N, 69) and raw privileged critic terms (N, 69 of the (N, 138) buffer)."""
    i = wp.tid()
    q = base_quat_in[i]
    pb = base_pos_in[i]
    yaw = heading_yaw(q)
    p_r = planar(pb)
    p_o = planar(box_pos_in[i])
    p_g = local_goal_in[i]

    # ---- actor (Table I)
    store3(actor_raw_out, i, A_ANG_VEL, wp.quat_rotate_inv(q, base_ang_vel_in[i]))
    store3(actor_raw_out, i, A_ORIENT_X, orientation_x_heading(q, yaw))
    store3(actor_raw_out, i, A_QUAT, sign_invariant_quat(q, yaw))
    store2(actor_raw_out, i, A_FEET, planar(point_in_base(q, pb, foot_pos_in[i, 0])))      # FL
    store2(actor_raw_out, i, A_FEET + 2, planar(point_in_base(q, pb, foot_pos_in[i, 1])))  # FR
    store3(actor_raw_out, i, A_GRAVITY, projected_gravity(q))
    for j in range(12):
        actor_raw_out[i, A_JOINT_POS + j] = joint_pos_in[i, j] - default_joint_pos_in[j]
        actor_raw_out[i, A_JOINT_VEL + j] = joint_vel_in[i, j]
        actor_raw_out[i, A_LAST_ACTION + j] = actions_in[i, j]
    actor_raw_out[i, A_D_RO] = wp.length(p_o - p_r)
    actor_raw_out[i, A_D_RG] = wp.length(p_g - p_r)
    actor_raw_out[i, A_D_OG] = wp.length(p_g - p_o)
    store2(actor_raw_out, i, A_OBJ, planar_to_heading(yaw, p_o - p_r))
    store2(actor_raw_out, i, A_GOAL, planar_to_heading(yaw, p_g - p_r))
    store2(actor_raw_out, i, A_GOAL_OBJ, planar_to_heading(yaw, p_g - p_o))
    for v in range(4):
        c_v = inset_vertex(corridor_in[i, (v + 3) % 4], corridor_in[i, v],
                           corridor_in[i, (v + 1) % 4], corridor_inset)
        store2(actor_raw_out, i, A_VERTS + 2 * v, planar_to_heading(yaw, c_v - p_r))

    # ---- critic privileged (Table II)
    qb = box_quat_in[i]
    ex_r = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    ex_o = wp.quat_rotate(qb, wp.vec3(1.0, 0.0, 0.0))
    store3(critic_raw_out, i, C_BASE_VEL, wp.quat_rotate_inv(q, base_lin_vel_in[i]))
    store3(critic_raw_out, i, C_OBJ_VEL, world_to_heading(yaw, box_lin_vel_in[i]))
    store3(critic_raw_out, i, C_OBJ_ANG, world_to_heading(yaw, box_ang_vel_in[i]))
    store3(critic_raw_out, i, C_OBJ_X, world_to_heading(yaw, ex_o))
    critic_raw_out[i, C_ALIGN] = wp.dot(ex_o, ex_r)   # phi_{x,obj}^T phi_{x,r} (world)
    for k in range(12):
        c = float(0.0)
        if leg_contact_in[i, k] > 0.5:
            c = 1.0
        critic_raw_out[i, C_CONTACT + k] = c
    critic_raw_out[i, C_MASS] = box_mass_in[i]
    store3(critic_raw_out, i, C_COM, box_com_in[i])
    store3(critic_raw_out, i, C_DIMS, box_size_in[i])
    for p in range(3):
        for e in range(4):
            critic_raw_out[i, C_EDGE_DIST + 4 * p + e] = edge_dist_in[i, p, e]
            n_h = planar_to_heading(yaw, edge_normal_in[i, e])
            store2(critic_raw_out, i, C_EDGE_NORMAL + 8 * p + 2 * e, n_h)
    critic_raw_out[i, C_HEIGHT] = pb[2] - terrain_height_in[i]


@wp.kernel
def finish_obs_frame(
    # Model:
    actor_scale: wp.array(dtype=float),
    actor_noise: wp.array(dtype=float),
    actor_mask: wp.array(dtype=float),
    critic_scale: wp.array(dtype=float),
    clip: float,
    seed: int,
    # Data in:
    rng_counter_in: wp.array(dtype=wp.int32),
    # Data out:
    actor_frame_out: wp.array2d(dtype=float),
    critic_obs_out: wp.array2d(dtype=float),
):
    """In place: raw -> scaled, noised, masked, clipped (N, 69) actor frame; (N, 138) critic."""
    i = wp.tid()
    rng = wp.rand_init(seed, i * 1000003 + rng_counter_in[0])
    for k in range(PRIV):
        critic_obs_out[i, k] = wp.clamp(critic_obs_out[i, k] * critic_scale[k], -clip, clip)
    for k in range(FRAME):
        raw = actor_frame_out[i, k]
        u = wp.randf(rng, -1.0, 1.0)                  # U(-1, 1), one draw per value
        sm = actor_scale[k] * actor_mask[k]
        critic_obs_out[i, PRIV + k] = wp.clamp(raw * sm, -clip, clip)
        # (raw + U(-n, n)) * scale, n = Table IX noise * level (0 when noise is off)
        actor_frame_out[i, k] = wp.clamp((raw + u * actor_noise[k]) * sm, -clip, clip)


@wp.kernel
def shift_history(
    # Model:
    history: int,
    # Data in:
    actor_frame_in: wp.array2d(dtype=float),
    # Data out:
    actor_obs_out: wp.array2d(dtype=float),
):
    """(N, H*69) history: frame h <- frame h+1 for h < H-1, newest frame last. One thread owns
    column k of every frame of one env, so the in-place shift has no race."""
    i, k = wp.tid()
    for h in range(history - 1):
        actor_obs_out[i, h * FRAME + k] = actor_obs_out[i, (h + 1) * FRAME + k]
    actor_obs_out[i, (history - 1) * FRAME + k] = actor_frame_in[i, k]


@wp.kernel
def clear_history(
    # Data in:
    env_mask_in: wp.array(dtype=wp.int32),
    # Data out:
    actor_obs_out: wp.array2d(dtype=float),
):
    """Zero the (N, H*69) history row of every env with env_mask = 1."""
    i, k = wp.tid()
    if env_mask_in[i] != 0:
        actor_obs_out[i, k] = 0.0


# ------------------------------------------------------------------------------ launchers
@dataclass
class ObsParams:
    """Constant per-value tables of one observation config, on one device (built once)."""

    actor_scale: wp.array
    """(69,) Table I scale of each actor value."""
    actor_noise: wp.array
    """(69,) half-width of the uniform noise added to the raw value (Table IX * noise_level; 0
    everywhere when noise is off)."""
    actor_mask: wp.array
    """(69,) 1, or 0 for the corridor vertices under NoC."""
    critic_scale: wp.array
    """(69,) Table II scale of each privileged value."""


_CACHE: dict[tuple, ObsParams] = {}


def prepare(cfg: SimConfig, device) -> ObsParams:
    """Build (or fetch from the cache) the constant tables of ``cfg.obs`` on ``device``. Call it
    once before capturing a CUDA graph; later calls with an equal config allocate nothing."""
    o = cfg.obs
    key = (str(wp.get_device(device)), bool(o.noise), float(o.noise_level), bool(o.corridor_obs),
           float(o.clip), int(o.history_length), float(o.corridor_inset))  # so a change is validated
    p = _CACHE.get(key)
    if p is not None:
        return p
    o.validate()
    scale = np.concatenate([np.full(d, s) for _, d, s, _ in ACTOR_TERMS])
    level = float(o.noise_level) if o.noise else 0.0
    noise = np.concatenate([np.full(d, n * level) for _, d, _, n in ACTOR_TERMS])
    mask = np.ones(FRAME)
    if not o.corridor_obs:
        mask[A_VERTS:A_VERTS + 8] = 0.0
    cscale = np.concatenate([np.full(d, s) for _, d, s in CRITIC_TERMS])
    f = lambda a: wp.array(a.astype(np.float32), dtype=wp.float32, device=device)  # noqa: E731
    p = ObsParams(f(scale), f(noise), f(mask), f(cscale))
    _CACHE[key] = p
    return p


def _check_task(cfg: SimConfig, sim: SimArrays, task: TaskArrays):
    n = sim.base_pos.shape[0]
    h = int(cfg.obs.history_length)
    if task.actor_frame.shape != (n, FRAME):
        raise ValueError(f"task.actor_frame has shape {task.actor_frame.shape}; needs "
                         f"({n}, {FRAME})")
    if task.actor_obs.shape != (n, h * FRAME):
        raise ValueError(f"task.actor_obs has shape {task.actor_obs.shape}; needs "
                         f"({n}, {h * FRAME}) for obs.history_length = {h}")
    if task.critic_obs.shape != (n, PRIV + FRAME):
        raise ValueError(f"task.critic_obs has shape {task.critic_obs.shape}; needs "
                         f"({n}, {PRIV + FRAME})")


def launch_observe(cfg: SimConfig, sim: SimArrays, task: TaskArrays, seed: int):
    """Actor frame, history shift and critic obs for every env (reads task geometry as is)."""
    if not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**31:
        raise ValueError(f"seed = {seed!r} must be an integer in [0, 2**31)")
    _check_task(cfg, sim, task)
    dev = sim.base_pos.device
    p = prepare(cfg, dev)
    n = sim.base_pos.shape[0]
    s = sim
    wp.launch(compute_obs_terms, dim=n, device=dev,
              inputs=[s.base_pos, s.base_quat, s.base_lin_vel, s.base_ang_vel, s.joint_pos,
                      s.joint_vel, s.default_joint_pos, s.actions, s.foot_pos, s.box_pos,
                      s.box_quat, s.box_lin_vel, s.box_ang_vel, s.leg_contact, s.box_mass,
                      s.box_com, s.box_size, s.terrain_height, task.corridor, task.local_goal,
                      task.edge_dist, task.edge_normal, float(cfg.obs.corridor_inset)],
              outputs=[task.actor_frame, task.critic_obs])
    wp.launch(finish_obs_frame, dim=n, device=dev,
              inputs=[p.actor_scale, p.actor_noise, p.actor_mask, p.critic_scale,
                      float(cfg.obs.clip), (int(seed) + NOISE_SALT) % 2**31, s.rng_counter],
              outputs=[task.actor_frame, task.critic_obs])
    wp.launch(shift_history, dim=(n, FRAME), device=dev,
              inputs=[int(cfg.obs.history_length), task.actor_frame], outputs=[task.actor_obs])


def launch_clear_history(task: TaskArrays, env_mask: wp.array):
    """Zero ``task.actor_obs`` rows where ``env_mask`` (N,) int32 is 1."""
    n = task.actor_obs.shape[0]
    if env_mask.shape != (n,) or env_mask.dtype != wp.int32:
        raise ValueError(f"env_mask must be a ({n},) int32 array, got shape {env_mask.shape} "
                         f"dtype {env_mask.dtype}")
    wp.launch(clear_history, dim=task.actor_obs.shape, device=task.actor_obs.device,
              inputs=[env_mask], outputs=[task.actor_obs])
