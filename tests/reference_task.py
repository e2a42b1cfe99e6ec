"""NumPy (float64) reference of the task layer's observations, rewards, costs and terminations.

Written independently of the kernels (rotation matrices instead of quaternion algebra where it
can), from the same inputs: a dict of NumPy arrays named like the fields of ``SimArrays`` and
``TaskArrays`` (vec3 -> (N, 3), quat (x, y, z, w) -> (N, 4), (N, 4) vec3 -> (N, 4, 3),
corridor (N, 4, 2), edge_dist (N, 3, 4), edge_normal (N, 4, 2)). Also builds random inputs and
copies them into Warp arrays for the tests.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from corridorpush.config import ACTOR_TERMS, COST_NAMES, CRITIC_TERMS, REWARD_NAMES, SimConfig
from corridorpush.state import SimArrays, allocate_sim_arrays
from corridorpush.task_state import TaskArrays, allocate_task_arrays

wp.config.quiet = True
wp.init()


def devices() -> list[str]:
    """CPU always, plus the first CUDA device where one exists."""
    return ["cpu"] + (["cuda:0"] if wp.get_cuda_device_count() > 0 else [])


# ------------------------------------------------------------------------------ rotations
def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (x, y, z, w) -> (N, 3, 3) rotation matrices (body -> world)."""
    x, y, z, w = (q[:, k] for k in range(4))
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (N, 4) (x, y, z, w) quaternions."""
    ax, ay, az, aw = (a[:, k] for k in range(4))
    bx, by, bz, bw = (b[:, k] for k in range(4))
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], -1)


def yaw_of(q: np.ndarray) -> np.ndarray:
    """Heading yaw (N,) [rad] = atan2(R[1,0], R[0,0])."""
    r = quat_to_matrix(q)
    return np.arctan2(r[:, 1, 0], r[:, 0, 0])


def to_heading(yaw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rz(-yaw) applied to (N, 2) or (N, 3) vectors (or (N, M, 2) / (N, M, 3))."""
    c, s = np.cos(yaw), np.sin(yaw)
    if v.ndim == 3:
        c, s = c[:, None], s[:, None]
    x = c * v[..., 0] + s * v[..., 1]
    y = -s * v[..., 0] + c * v[..., 1]
    return np.concatenate([np.stack([x, y], -1), v[..., 2:]], -1)


# ------------------------------------------------------------------------------ corridor geometry
def corridor_geometry(verts: np.ndarray, points: np.ndarray):
    """verts (N, 4, 2) CCW, points (N, P, 2) -> outward unit normals (N, 4, 2), signed distances
    (N, P, 4) (negative inside), inside flags (N, P) (max distance <= 0)."""
    e = np.roll(verts, -1, axis=1) - verts                      # edge i: v_i -> v_{i+1}
    n = np.stack([e[..., 1], -e[..., 0]], -1)                   # right of a CCW edge = outward
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    d = np.einsum("npk,nek->npe", points, n) - np.einsum("nek,nek->ne", verts, n)[:, None, :]
    return n, d, (d.max(-1) <= 0).astype(np.float64)


def rect_corridor(center, yaw, half_x, half_y) -> np.ndarray:
    """(4, 2) CCW vertices of a rectangle rotated by yaw about its centre."""
    local = np.array([[-half_x, -half_y], [half_x, -half_y], [half_x, half_y], [-half_x, half_y]])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.asarray(center) + local @ np.array([[c, s], [-s, c]])


# ------------------------------------------------------------------------------ observations
def actor_terms(x: dict) -> dict:
    """Raw (unscaled, noise-free) actor terms by ACTOR_TERMS name, each (N, dim)."""
    q = x["base_quat"]
    r = quat_to_matrix(q)
    yaw = yaw_of(q)
    pr, po, pg = x["base_pos"][:, :2], x["box_pos"][:, :2], x["local_goal"]
    qy = np.stack([0 * yaw, 0 * yaw, np.sin(yaw / 2), np.cos(yaw / 2)], -1)
    qy[:, :3] *= -1                                             # conjugate = inverse
    tilt = quat_mul(qy, q)
    rel_feet = x["foot_pos"][:, :2] - x["base_pos"][:, None]    # FL, FR
    feet = np.einsum("nji,nfj->nfi", r, rel_feet)[..., :2]      # R^T (p_f - p_b)
    return {
        "ang_vel": np.einsum("nji,nj->ni", r, x["base_ang_vel"]),
        "orientation_x": to_heading(yaw, r[:, :, 0]),
        "quat_sign_inv": tilt[:, 3:4] * tilt[:, :3],
        "front_feet_pos": feet.reshape(-1, 4),
        "projected_gravity": -r[:, 2, :],                       # R^T (0, 0, -1)
        "joint_pos": x["joint_pos"] - x["default_joint_pos"][None],
        "joint_vel": x["joint_vel"],
        "last_action": x["actions"],
        "dist_robot_obj": np.linalg.norm(po - pr, axis=1, keepdims=True),
        "dist_robot_goal": np.linalg.norm(pg - pr, axis=1, keepdims=True),
        "dist_obj_goal": np.linalg.norm(pg - po, axis=1, keepdims=True),
        "obj_pos": to_heading(yaw, po - pr),
        "goal_pos": to_heading(yaw, pg - pr),
        "goal_pos_obj": to_heading(yaw, pg - po),
        "corridor_vertices": to_heading(yaw, x["corridor"] - pr[:, None]).reshape(-1, 8),
    }


def critic_terms(x: dict) -> dict:
    """Raw privileged critic terms by CRITIC_TERMS name, each (N, dim)."""
    r = quat_to_matrix(x["base_quat"])
    rb = quat_to_matrix(x["box_quat"])
    yaw = yaw_of(x["base_quat"])
    n_h = to_heading(yaw, x["edge_normal"])                      # (N, 4, 2)
    return {
        "base_lin_vel": np.einsum("nji,nj->ni", r, x["base_lin_vel"]),
        "obj_lin_vel": to_heading(yaw, x["box_lin_vel"]),
        "obj_ang_vel": to_heading(yaw, x["box_ang_vel"]),
        "obj_orientation_x": to_heading(yaw, rb[:, :, 0]),
        "orientation_alignment": np.sum(rb[:, :, 0] * r[:, :, 0], 1, keepdims=True),
        "contact_states": (x["leg_contact"] > 0.5).astype(np.float64),
        "obj_mass": x["box_mass"][:, None],
        "obj_com": x["box_com"],
        "obj_dims": x["box_size"],
        "edge_dist": x["edge_dist"].reshape(-1, 12),
        "edge_normal": np.tile(n_h.reshape(-1, 8), (1, 3)),
        "base_height": (x["base_pos"][:, 2] - x["terrain_height"])[:, None],
    }


def assemble(terms: dict, layout) -> np.ndarray:
    """Concatenate named terms in layout order, checking each term's dim."""
    parts = []
    for t in layout:
        v = terms[t[0]]
        assert v.shape[1] == t[1], (t[0], v.shape)
        parts.append(v)
    return np.concatenate(parts, 1)


_M32 = np.uint64(0xFFFFFFFF)


def pcg(state: np.ndarray) -> np.ndarray:
    """Warp's rand_pcg on uint32 values (held in uint64)."""
    s = state.astype(np.uint64) & _M32
    b = (s * np.uint64(747796405) + np.uint64(2891336453)) & _M32
    c = (((b >> ((b >> np.uint64(28)) + np.uint64(4))) ^ b) * np.uint64(277803737)) & _M32
    return (c >> np.uint64(22)) ^ c


def warp_uniform(seed: int, offsets: np.ndarray, count: int) -> np.ndarray:
    """(N, count) float32 draws of wp.randf(state, -1, 1) after wp.rand_init(seed, offset)."""
    offs = np.asarray(offsets, dtype=np.int64).astype(np.uint64) & _M32
    state = pcg((np.uint64(seed) + pcg(offs)) & _M32)
    out = np.empty((len(offs), count), dtype=np.float32)
    for k in range(count):
        state = pcg(state)
        u = (state >> np.uint64(8)).astype(np.float32) * np.float32(1.0 / 16777216.0)
        out[:, k] = np.float32(2.0) * u + np.float32(-1.0)
    return out


def observe(x: dict, cfg: SimConfig, seed: int, salt: int):
    """Actor frame (N, 69) and critic obs (N, 138) as launch_observe computes them."""
    o = cfg.obs
    scale = np.concatenate([np.full(d, s) for _, d, s, _ in ACTOR_TERMS])
    noise = np.concatenate([np.full(d, n) for _, d, _, n in ACTOR_TERMS])
    noise = noise * o.noise_level if o.noise else 0 * noise
    mask = np.ones(len(scale))
    if not o.corridor_obs:
        names = [t[0] for t in ACTOR_TERMS for _ in range(t[1])]
        mask[[k for k, nm in enumerate(names) if nm == "corridor_vertices"]] = 0.0
    raw = assemble(actor_terms(x), ACTOR_TERMS)
    n = raw.shape[0]
    offsets = np.arange(n) * 1_000_003 + int(x["rng_counter"][0])
    u = warp_uniform((seed + salt) % 2**31, offsets, raw.shape[1]).astype(np.float64)
    actor = np.clip((raw + u * noise) * scale * mask, -o.clip, o.clip)
    clean = np.clip(raw * scale * mask, -o.clip, o.clip)
    cscale = np.concatenate([np.full(d, s) for _, d, s in CRITIC_TERMS])
    priv = np.clip(assemble(critic_terms(x), CRITIC_TERMS) * cscale, -o.clip, o.clip)
    return actor, np.concatenate([priv, clean], 1)


# ------------------------------------------------------------------------------ rewards
def _cos(a, b, min_a, min_b):
    la, lb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    ok = (la >= min_a) & (lb >= min_b)
    c = np.sum(a * b, 1) / np.where(ok, la * lb, 1.0)
    return np.where(ok, np.clip(c, -1, 1), 0.0)


def reward_terms(x: dict, cfg: SimConfig) -> dict:
    """Every reward term (N,) by REWARD_NAMES name, unscaled."""
    rc = cfg.reward
    r = quat_to_matrix(x["base_quat"])
    f = x["foot_contact_force"]
    fh = np.linalg.norm(f[..., :2], axis=-1)
    lc = x["leg_contact"].reshape(-1, 4, 3) > 0.5               # (leg, thigh/calf/foot)
    a, a1, a2 = x["actions"], x["last_actions"], x["last_last_actions"]
    zb = x["base_pos"][:, 2]
    swing = ~lc[:, :, 2]
    clear = (x["foot_pos"][:, :, 2] - zb[:, None] - rc.foot_clearance_target) ** 2
    clear *= np.linalg.norm(x["foot_vel"][..., :2], axis=-1)
    pr, po, pg = x["base_pos"][:, :2], x["box_pos"][:, :2], x["local_goal"]
    vr, vo = x["base_lin_vel"][:, :2], x["box_lin_vel"][:, :2]
    phi = r[:, :2, 0]
    ms, pe = rc.min_speed, 1e-6
    al = lambda c: np.exp(2 * c - 2)  # noqa: E731
    pp = lambda c: np.exp(-2 * np.abs(c))  # noqa: E731
    # motion terms are 0 while the velocity they use is below min_speed
    mo = (np.linalg.norm(vo, axis=1) >= ms).astype(float)
    mr = (np.linalg.norm(vr, axis=1) >= ms).astype(float)
    t = {
        "stumble": -np.any((fh > 2 * np.abs(f[..., 2])) & (fh > 1.0), 1).astype(float),
        "collision": -lc[:, :, :2].sum((1, 2)).astype(float),
        "has_contact": lc[:, :, 2].sum(1).astype(float),
        "base_height": -(zb - x["terrain_height"] - rc.base_height_target) ** 2,
        "action_rate": -np.sum((a - a1) ** 2, 1),
        "action_smoothness": -np.sum((a - 2 * a1 + a2) ** 2, 1),
        "upward": r[:, 2, 2],
        "foot_clearance": -np.sum(clear * swing, 1),
        "r1_nav_obj": np.exp(-np.linalg.norm(pg - po, axis=1)),
        "r2_motion_obj": mo * al(_cos(pg - po, vo, pe, ms)),
        "r3_nav_robot": np.exp(-np.linalg.norm(po - pr, axis=1)),
        "r4_motion_robot": mr * al(_cos(pg - po, vr, pe, ms)),
        "r5_motion1": mo * pp(_cos(phi, vo, pe, ms)),
        "r6_motion2": mr * pp(_cos(phi, vr, pe, ms)),
        "r7_motion3": mo * mr * al(_cos(vo, vr, ms, ms)),
        "r8_pos1": pp(_cos(phi, pg - po, pe, pe)),
        "r9_pos2": al(_cos(pg - pr, pg - po, pe, pe)),
        "r10_pos3": al(_cos(po - pr, pg - po, pe, pe)),
        "r11_pos4": al(_cos(po - pr, pg - pr, pe, pe)),
    }
    hold = np.linalg.norm(pg - po, axis=1) < rc.goal_hold_radius    # box resting on its goal
    for name in ("r8_pos1", "r9_pos2", "r10_pos3"):
        t[name] = np.where(hold, 1.0, t[name])
    assert tuple(t) == REWARD_NAMES
    return t


def reward_total(terms: dict, cfg: SimConfig) -> np.ndarray:
    """policy_dt * sum_k scale_k * term_k (N,), clipped at 0 if only_positive."""
    s = cfg.policy_dt * sum(sc * terms[nm] for nm, sc in zip(REWARD_NAMES, cfg.reward.scales()))
    return np.maximum(s, 0.0) if cfg.reward.only_positive else s


# ------------------------------------------------------------------------------ costs
def cost_terms(x: dict, cfg: SimConfig) -> np.ndarray:
    """(N, K) scaled costs, COST_NAMES order."""
    c = cfg.cost
    lo, hi = x["joint_lower"], x["joint_upper"]
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    q = x["joint_pos"]
    pos = ((q < mid - c.pos_limit_target * half) | (q > mid + c.pos_limit_target * half)).sum(1)
    vel = (np.abs(x["joint_vel"]) > c.vel_limit_target * x["joint_vel_limit"]).sum(1)
    tau = (np.abs(x["joint_torque"]) > c.torque_limit_target * x["joint_torque_limit"]).sum(1)
    # the corridor buffer: closer than b to an edge (signed distance > -b) costs too
    near = (x["edge_dist"][:, :2] > -c.corridor_buffer).any(2) if c.corridor_buffer > 0 else 0
    out = np.maximum(1 - np.stack([x["robot_inside"], x["box_inside"]], 1), near)
    raw = np.stack([out[:, 0], out[:, 1], pos, vel, tau], 1)
    assert raw.shape[1] == len(COST_NAMES)
    return raw * np.asarray(c.scales)[None]


# ------------------------------------------------------------------------------ terminations
def terminations(x: dict, cfg: SimConfig) -> dict:
    """(N,) int flags terminated, time_out, done, diverged."""
    r = quat_to_matrix(x["base_quat"])
    roll = np.arctan2(r[:, 2, 1], r[:, 2, 2])
    pitch = -np.arcsin(np.clip(r[:, 2, 0], -1, 1))
    keys = ("base_pos", "base_quat", "base_lin_vel", "base_ang_vel", "box_pos", "box_quat",
            "box_lin_vel", "box_ang_vel")
    with np.errstate(invalid="ignore"):
        finite = np.all(np.concatenate([np.isfinite(x[k]) for k in keys], 1), 1)
        div = ~finite | (np.linalg.norm(x["base_lin_vel"], axis=1) > cfg.max_base_speed)
        fall = (x["base_pos"][:, 2] - x["terrain_height"] < cfg.fall_height) | \
            (np.abs(roll) > cfg.fall_tilt) | (np.abs(pitch) > cfg.fall_tilt)
    contact = (x["base_contact"] > 1.0) & bool(cfg.terminate_on_base_contact)
    term = div | fall | contact
    tout = (x["episode_step"] >= cfg.max_episode_steps) & ~term
    return {"terminated": term.astype(int), "time_out": tout.astype(int),
            "done": (term | tout).astype(int), "diverged": div.astype(int)}


# ------------------------------------------------------------------------------ inputs
def random_quats(rng: np.random.Generator, n: int, max_tilt: float | None = None) -> np.ndarray:
    """(n, 4) unit quaternions: uniform on SO(3), or random yaw with tilt below max_tilt [rad]."""
    if max_tilt is None:
        q = rng.normal(size=(n, 4))
        return q / np.linalg.norm(q, axis=1, keepdims=True)
    yaw = rng.uniform(-np.pi, np.pi, n)
    axis = np.concatenate([rng.normal(size=(n, 2)), np.zeros((n, 1))], 1)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    ang = rng.uniform(0, max_tilt, n)
    qt = np.concatenate([axis * np.sin(ang / 2)[:, None], np.cos(ang / 2)[:, None]], 1)
    qy = np.stack([0 * yaw, 0 * yaw, np.sin(yaw / 2), np.cos(yaw / 2)], 1)
    return quat_mul(qy, qt)


def random_inputs(n: int, seed: int = 0) -> dict:
    """Random but plausible inputs for every field the task kernels read (float32-representable)."""
    rng = np.random.default_rng(seed)
    half = n // 2
    x = {
        "base_pos": np.c_[rng.uniform(-3, 3, (n, 2)), rng.uniform(0.05, 0.5, n)],
        "base_quat": np.r_[random_quats(rng, half), random_quats(rng, n - half, 0.6)],
        "base_lin_vel": rng.normal(0, 1.0, (n, 3)),
        "base_ang_vel": rng.normal(0, 2.0, (n, 3)),
        "joint_vel": rng.normal(0, 20.0, (n, 12)),
        "joint_torque": rng.normal(0, 20.0, (n, 12)),
        "box_pos": np.c_[rng.uniform(-3, 3, (n, 2)), rng.uniform(0.1, 0.3, n)],
        "box_quat": random_quats(rng, n),
        "box_lin_vel": rng.normal(0, 0.5, (n, 3)),
        "box_ang_vel": rng.normal(0, 1.0, (n, 3)),
        "foot_vel": rng.normal(0, 1.0, (n, 4, 3)),
        "foot_contact_force": rng.normal(0, 15.0, (n, 4, 3)),
        "leg_contact": rng.integers(0, 2, (n, 12)).astype(float),
        "base_contact": rng.uniform(0, 3, n),
        "terrain_height": rng.uniform(-0.1, 0.1, n),
        "foot_terrain_height": rng.uniform(-0.1, 0.1, (n, 4)),
        "box_mass": rng.uniform(2, 10, n),
        "box_com": rng.uniform(-0.05, 0.05, (n, 3)),
        "box_size": rng.uniform(0.2, 0.6, (n, 3)),
        "actions": rng.normal(0, 1, (n, 12)),
        "last_actions": rng.normal(0, 1, (n, 12)),
        "last_last_actions": rng.normal(0, 1, (n, 12)),
        "joint_lower": rng.uniform(-2.5, -0.5, 12),
        "joint_upper": rng.uniform(0.5, 2.5, 12),
        "joint_vel_limit": rng.uniform(20, 35, 12),
        "joint_torque_limit": rng.uniform(20, 45, 12),
        "default_joint_pos": rng.uniform(-1, 1, 12),
        "episode_step": rng.integers(0, 1100, n),
        "rng_counter": np.array([int(rng.integers(0, 100000))]),
        "local_goal": rng.uniform(-4, 4, (n, 2)),
    }
    x["joint_pos"] = rng.uniform(x["joint_lower"] - 0.3, x["joint_upper"] + 0.3, (n, 12))
    x["foot_pos"] = x["base_pos"][:, None] + np.c_[rng.uniform(-0.4, 0.4, (n, 4, 2)),
                                                   rng.uniform(-0.4, 0.0, (n, 4, 1))]
    # a few slow velocities (below min_speed) and coincident points: the cosine guards
    x["box_lin_vel"][::5, :2] *= 0.01
    x["base_lin_vel"][1::7, :2] *= 0.01
    x["local_goal"][2::9] = x["box_pos"][2::9, :2]
    x["corridor"] = np.stack([rect_corridor(rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi),
                                            rng.uniform(0.5, 3), rng.uniform(0.3, 2))
                              for _ in range(n)])
    x = {k: (v.astype(np.float32).astype(np.float64) if v.dtype.kind == "f" else v)
         for k, v in x.items()}
    set_geometry(x)
    return x


def set_geometry(x: dict) -> None:
    """Fill edge_normal, edge_dist, robot_inside, box_inside of x from its corridor."""
    pts = np.stack([x["base_pos"][:, :2], x["box_pos"][:, :2], x["local_goal"]], 1)
    nrm, d, inside = corridor_geometry(x["corridor"], pts)
    x["edge_normal"], x["edge_dist"] = nrm, d
    x["robot_inside"], x["box_inside"] = inside[:, 0], inside[:, 1]


def to_warp(x: dict, cfg: SimConfig, device) -> tuple[SimArrays, TaskArrays]:
    """Allocate SimArrays and TaskArrays on device and copy every field present in x."""
    n = x["base_pos"].shape[0]
    sim = allocate_sim_arrays(n, device)
    task = allocate_task_arrays(n, cfg.max_corridors, cfg.obs.history_length, len(REWARD_NAMES),
                                len(COST_NAMES), device)
    write(sim, task, x)
    return sim, task


def write(sim: SimArrays, task: TaskArrays, x: dict) -> None:
    """Copy the fields of x into the matching Warp arrays (float32 / int32)."""
    for k, v in x.items():
        dst = getattr(sim, k) if hasattr(sim, k) else getattr(task, k)
        kind = np.int32 if dst.dtype == wp.int32 else np.float32
        dst.assign(np.ascontiguousarray(v, dtype=kind))


def neutral_inputs(n: int) -> dict:
    """n identical calm envs for hand-worked cases: upright robot at (0, 0, 0.35), identity
    orientations, nothing moving, no contacts, box at (1, 0), goal at (2, 0), joints at 0 with
    limits [-1, 1] rad, 30 rad/s, 23.7 N m, corridor [-1, 3] x [-1, 1]. Call set_geometry after
    changing positions or the corridor."""
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    z3, z12 = np.zeros((n, 3)), np.zeros((n, 12))
    x = {
        "base_pos": np.tile([0.0, 0.0, 0.35], (n, 1)), "base_quat": quat.copy(),
        "base_lin_vel": z3.copy(), "base_ang_vel": z3.copy(),
        "joint_pos": z12.copy(), "joint_vel": z12.copy(), "joint_torque": z12.copy(),
        "box_pos": np.tile([1.0, 0.0, 0.2], (n, 1)), "box_quat": quat.copy(),
        "box_lin_vel": z3.copy(), "box_ang_vel": z3.copy(),
        "foot_pos": np.tile([0.0, 0.0, 0.05], (n, 4, 1)), "foot_vel": np.zeros((n, 4, 3)),
        "foot_contact_force": np.zeros((n, 4, 3)), "leg_contact": z12.copy(),
        "base_contact": np.zeros(n), "terrain_height": np.zeros(n),
        "foot_terrain_height": np.zeros((n, 4)), "box_mass": np.full(n, 6.0),
        "box_com": z3.copy(), "box_size": np.full((n, 3), 0.4),
        "actions": z12.copy(), "last_actions": z12.copy(), "last_last_actions": z12.copy(),
        "joint_lower": np.full(12, -1.0), "joint_upper": np.full(12, 1.0),
        "joint_vel_limit": np.full(12, 30.0), "joint_torque_limit": np.full(12, 23.7),
        "default_joint_pos": np.zeros(12), "episode_step": np.zeros(n, dtype=np.int64),
        "rng_counter": np.array([0]), "local_goal": np.tile([2.0, 0.0], (n, 1)),
        "corridor": np.tile(rect_corridor([1.0, 0.0], 0.0, 2.0, 1.0), (n, 1, 1)),
    }
    set_geometry(x)
    return x


def quat_axis_angle(axis, angle: float) -> np.ndarray:
    """(4,) quaternion (x, y, z, w) of a rotation by angle [rad] about a unit axis."""
    return np.r_[np.asarray(axis, float) * np.sin(angle / 2), np.cos(angle / 2)]
