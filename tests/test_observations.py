"""kernels/observations.py against the NumPy reference, hand-worked frames and the layout
contract."""

import dataclasses
import math

import numpy as np
import pytest
import warp as wp

import reference_task as ref
from corridorpush.config import ACTOR_FRAME_DIM, ACTOR_TERMS, CRITIC_TERMS, SimConfig, noc
from corridorpush.kernels import observations as obs

TOL = 2e-5
"""Absolute and relative tolerance of float32 kernels against the float64 reference."""

DEVICES = ref.devices()
SEED = 7


def _cfg(**obs_kw) -> SimConfig:
    cfg = SimConfig(num_envs=8)
    return dataclasses.replace(cfg, obs=dataclasses.replace(cfg.obs, **obs_kw))


def _slices(terms):
    out, o = {}, 0
    for t in terms:
        out[t[0]] = slice(o, o + t[1])
        o += t[1]
    return out


A = _slices(ACTOR_TERMS)
C = _slices(CRITIC_TERMS)


def _run(x, cfg, device, seed=SEED):
    sim, task = ref.to_warp(x, cfg, device)
    obs.launch_observe(cfg, sim, task, seed)
    return sim, task


# ------------------------------------------------------------------------------ layout
def test_actor_layout_is_table_I():
    # Table I order, dims and scales; Table IX noise (the quaternion has no noise entry: 0)
    table = [("ang_vel", 3, 0.25, 0.2), ("orientation_x", 3, 2.0, 0.01),
             ("quat_sign_inv", 3, 2.0, 0.0), ("front_feet_pos", 4, 1.0, 0.0),
             ("projected_gravity", 3, 5.0, 0.05), ("joint_pos", 12, 1.0, 0.01),
             ("joint_vel", 12, 0.05, 1.5), ("last_action", 12, 0.25, 0.0),
             ("dist_robot_obj", 1, 2.0, 0.05), ("dist_robot_goal", 1, 1.0, 0.05),
             ("dist_obj_goal", 1, 1.0, 0.05), ("obj_pos", 2, 5.0, 0.05),
             ("goal_pos", 2, 5.0, 0.05), ("goal_pos_obj", 2, 5.0, 0.05),
             ("corridor_vertices", 8, 1.0, 0.05)]
    assert [tuple(t) for t in ACTOR_TERMS] == table
    assert ACTOR_FRAME_DIM == obs.FRAME == 69
    # the kernel's offsets are the cumulative dims of ACTOR_TERMS
    assert obs.A_VERTS == A["corridor_vertices"].start == 61
    assert obs.A_JOINT_VEL == A["joint_vel"].start == 28


def test_critic_layout_is_table_II():
    dims = [("base_lin_vel", 3), ("obj_lin_vel", 3), ("obj_ang_vel", 3), ("obj_orientation_x", 3),
            ("orientation_alignment", 1), ("contact_states", 12), ("obj_mass", 1), ("obj_com", 3),
            ("obj_dims", 3), ("edge_dist", 12), ("edge_normal", 24), ("base_height", 1)]
    assert [(t[0], t[1]) for t in CRITIC_TERMS] == dims
    assert obs.PRIV == 69 and obs.C_EDGE_NORMAL == C["edge_normal"].start == 44


# ------------------------------------------------------------------------------ reference
@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("noise,corridor_obs", [(False, True), (True, True), (True, False)])
def test_matches_reference(device, noise, corridor_obs):
    cfg = _cfg(noise=noise, corridor_obs=corridor_obs, noise_level=1.5)
    x = ref.random_inputs(24, seed=3)
    _, task = _run(x, cfg, device)
    actor, critic = ref.observe(x, cfg, SEED, obs.NOISE_SALT)
    np.testing.assert_allclose(task.actor_frame.numpy(), actor, rtol=TOL, atol=TOL)
    np.testing.assert_allclose(task.critic_obs.numpy(), critic, rtol=TOL, atol=TOL)
    hist = task.actor_obs.numpy()
    np.testing.assert_array_equal(hist[:, -69:], task.actor_frame.numpy())
    assert not hist[:, :-69].any()                       # first step after a zeroed history


def test_clip_matches_reference():
    cfg = _cfg(noise=True, clip=0.5)
    x = ref.random_inputs(16, seed=4)
    _, task = _run(x, cfg, "cpu")
    actor, critic = ref.observe(x, cfg, SEED, obs.NOISE_SALT)
    assert np.abs(task.actor_frame.numpy()).max() <= 0.5
    assert np.abs(task.critic_obs.numpy()).max() <= 0.5
    np.testing.assert_allclose(task.actor_frame.numpy(), actor, rtol=TOL, atol=TOL)
    np.testing.assert_allclose(task.critic_obs.numpy(), critic, rtol=TOL, atol=TOL)


# ------------------------------------------------------------------------------ hand-worked
def _hand_case():
    """Robot at (1, 2, 0.35) facing +y (yaw 90 deg), pitched nose-down by 0.2 rad; box at (1, 3),
    local goal (3, 2), corridor [0, 2] x [1, 4] (CCW from (0, 1))."""
    x = ref.neutral_inputs(1)
    th = 0.2
    qy = ref.quat_axis_angle([0, 0, 1], math.pi / 2)[None]
    qp = ref.quat_axis_angle([0, 1, 0], th)[None]
    q = ref.quat_mul(qy, qp)                             # R = Rz(90) Ry(0.2)
    x["base_quat"] = q
    x["base_pos"] = np.array([[1.0, 2.0, 0.35]])
    x["terrain_height"] = np.array([0.05])
    x["box_pos"] = np.array([[1.0, 3.0, 0.2]])
    x["local_goal"] = np.array([[3.0, 2.0]])
    x["corridor"] = np.array([[[0.0, 1.0], [2.0, 1.0], [2.0, 4.0], [0.0, 4.0]]])
    r = ref.quat_to_matrix(q)[0]
    x["foot_pos"][0, 0] = x["base_pos"][0] + r @ [0.2, 0.15, -0.3]    # FL
    x["foot_pos"][0, 1] = x["base_pos"][0] + r @ [0.2, -0.15, -0.3]   # FR
    x["base_ang_vel"] = np.array([[0.0, 0.0, 1.0]])      # pure world yaw rate
    x["base_lin_vel"] = np.array([[0.0, 1.0, 0.0]])      # 1 m/s along world +y (forward)
    x["box_lin_vel"] = np.array([[0.5, 0.0, 0.0]])
    x["joint_pos"] += 0.1
    x["actions"] += 0.4
    ref.set_geometry(x)
    return x


@pytest.mark.parametrize("device", DEVICES)
def test_hand_worked_actor_frame(device):
    _, task = _run(_hand_case(), _cfg(noise=False), device)
    f = task.actor_frame.numpy()[0]
    c, s = math.cos(0.2), math.sin(0.2)
    t = 1e-5
    # heading rotation Rz(-90): (x, y) -> (y, -x)
    # box - robot = (0, 1) -> (1, 0), scale 5
    np.testing.assert_allclose(f[A["obj_pos"]], [5.0, 0.0], atol=t)
    # goal - robot = (2, 0) -> (0, -2), scale 5
    np.testing.assert_allclose(f[A["goal_pos"]], [0.0, -10.0], atol=t)
    # goal - box = (2, -1) -> (-1, -2), scale 5
    np.testing.assert_allclose(f[A["goal_pos_obj"]], [-5.0, -10.0], atol=t)
    # |box - robot| = 1 (scale 2), |goal - robot| = 2, |goal - box| = sqrt 5
    d = [f[A[k]][0] for k in ("dist_robot_obj", "dist_robot_goal", "dist_obj_goal")]
    np.testing.assert_allclose(d, [2.0, 2.0, math.sqrt(5)], atol=t)
    # vertices - robot: (-1,-1), (1,-1), (1,2), (-1,2) -> (-1,1), (-1,-1), (2,-1), (2,1)
    np.testing.assert_allclose(f[A["corridor_vertices"]], [-1, 1, -1, -1, 2, -1, 2, 1], atol=t)
    # x-axis in heading frame = Ry(0.2) e_x = (cos .2, 0, -sin .2), scale 2
    np.testing.assert_allclose(f[A["orientation_x"]], [2 * c, 0.0, -2 * s], atol=t)
    # q_tilt = (0, sin .1, 0, cos .1): w * (x, y, z) = (0, sin(.2)/2, 0), scale 2
    np.testing.assert_allclose(f[A["quat_sign_inv"]], [0.0, s, 0.0], atol=t)
    # gravity in base: Ry(.2)^T (0, 0, -1) = (sin .2, 0, -cos .2), scale 5
    np.testing.assert_allclose(f[A["projected_gravity"]], [5 * s, 0.0, -5 * c], atol=t)
    # world yaw rate (0, 0, 1) in base: Ry^T e_z = (-sin .2, 0, cos .2), scale 0.25
    np.testing.assert_allclose(f[A["ang_vel"]], [-0.25 * s, 0.0, 0.25 * c], atol=t)
    # feet placed at R (0.2, +-0.15, -0.3) from the base: (x, y) in the base frame back
    np.testing.assert_allclose(f[A["front_feet_pos"]], [0.2, 0.15, 0.2, -0.15], atol=t)
    np.testing.assert_allclose(f[A["joint_pos"]], 0.1, atol=t)       # q - q0 = 0.1, scale 1
    np.testing.assert_allclose(f[A["joint_vel"]], 0.0, atol=t)
    np.testing.assert_allclose(f[A["last_action"]], 0.1, atol=t)     # 0.4 * 0.25


@pytest.mark.parametrize("device", DEVICES)
def test_hand_worked_critic(device):
    _, task = _run(_hand_case(), _cfg(noise=False), device)
    cr = task.critic_obs.numpy()[0]
    c, s = math.cos(0.2), math.sin(0.2)
    t = 1e-5
    # world (0, 1, 0) in base: Ry^T Rz^T e_y = Ry^T e_x = (cos .2, 0, sin .2), scale 2
    np.testing.assert_allclose(cr[C["base_lin_vel"]], [2 * c, 0.0, 2 * s], atol=t)
    # box velocity (0.5, 0, 0) -> heading (0, -0.5, 0), scale 2
    np.testing.assert_allclose(cr[C["obj_lin_vel"]], [0.0, -1.0, 0.0], atol=t)
    # box x-axis (1, 0, 0) -> heading (0, -1, 0), scale 2; robot x-axis (0, cos, -sin): dot 0
    np.testing.assert_allclose(cr[C["obj_orientation_x"]], [0.0, -2.0, 0.0], atol=t)
    np.testing.assert_allclose(cr[C["orientation_alignment"]], [0.0], atol=t)
    np.testing.assert_allclose(cr[C["obj_mass"]], [12.0], atol=t)    # 6 kg * 2
    # robot (1, 2) to edges y=1 (n=(0,-1)), x=2 (1,0), y=4 (0,1), x=0 (-1,0): -1, -1, -2, -1
    np.testing.assert_allclose(cr[C["edge_dist"]][:4], [-1, -1, -2, -1], atol=t)
    # box (1, 3): -2, -1, -1, -1; goal (3, 2): -1, 1, -2, -3
    np.testing.assert_allclose(cr[C["edge_dist"]][4:], [-2, -1, -1, -1, -1, 1, -2, -3], atol=t)
    # normals (0,-1), (1,0), (0,1), (-1,0) -> heading (-1,0), (0,-1), (1,0), (0,1), scale 5,
    # repeated for robot, box, goal
    n_h = 5 * np.array([-1, 0, 0, -1, 1, 0, 0, 1])
    np.testing.assert_allclose(cr[C["edge_normal"]], np.tile(n_h, 3), atol=t)
    np.testing.assert_allclose(cr[C["base_height"]], [0.6], atol=t)  # (0.35 - 0.05) * 2
    # second half: the actor frame without noise
    np.testing.assert_array_equal(cr[69:], task.actor_frame.numpy()[0])


def test_sign_and_yaw_invariance():
    # q -> -q leaves every term unchanged; so does rotating the whole world about z
    cfg = _cfg(noise=False)
    x = ref.random_inputs(16, seed=5)
    _, t0 = _run(x, cfg, "cpu")
    xn = dict(x, base_quat=-x["base_quat"], box_quat=-x["box_quat"])
    _, t1 = _run(xn, cfg, "cpu")
    np.testing.assert_allclose(t1.actor_frame.numpy(), t0.actor_frame.numpy(), atol=TOL)
    np.testing.assert_allclose(t1.critic_obs.numpy(), t0.critic_obs.numpy(), atol=TOL)
    b = 0.7
    qz = np.tile(ref.quat_axis_angle([0, 0, 1], b), (16, 1))
    rz = np.array([[math.cos(b), -math.sin(b), 0], [math.sin(b), math.cos(b), 0], [0, 0, 1]])
    xr = dict(x)
    for k in ("base_pos", "base_lin_vel", "base_ang_vel", "box_pos", "box_lin_vel", "box_ang_vel",
              "foot_pos", "foot_vel"):
        xr[k] = x[k] @ rz.T
    xr["corridor"] = x["corridor"] @ rz[:2, :2].T
    xr["local_goal"] = x["local_goal"] @ rz[:2, :2].T
    xr["base_quat"] = ref.quat_mul(qz, x["base_quat"])
    xr["box_quat"] = ref.quat_mul(qz, x["box_quat"])
    ref.set_geometry(xr)
    _, t2 = _run(xr, cfg, "cpu")
    np.testing.assert_allclose(t2.actor_frame.numpy(), t0.actor_frame.numpy(), atol=1e-4)
    np.testing.assert_allclose(t2.critic_obs.numpy(), t0.critic_obs.numpy(), atol=1e-4)


# ------------------------------------------------------------------------------ history, NoC, noise
@pytest.mark.parametrize("device", DEVICES)
def test_history_shift_and_clear(device):
    cfg = _cfg(history_length=3)
    sim, task = ref.to_warp(ref.random_inputs(4, seed=10), cfg, device)
    frames = []
    for step in range(4):
        ref.write(sim, task, ref.random_inputs(4, seed=11 + step))
        obs.launch_observe(cfg, sim, task, SEED)
        frames.append(task.actor_frame.numpy().copy())
        if step == 1:                                    # [0, F0, F1]
            h = task.actor_obs.numpy()
            assert not h[:, :69].any()
            np.testing.assert_array_equal(h[:, 69:138], frames[0])
            np.testing.assert_array_equal(h[:, 138:], frames[1])
    np.testing.assert_array_equal(task.actor_obs.numpy(), np.concatenate(frames[1:], 1))
    mask = wp.array(np.array([1, 0, 1, 0], np.int32), dtype=wp.int32, device=device)
    obs.launch_clear_history(task, mask)
    h = task.actor_obs.numpy()
    assert not h[[0, 2]].any()
    np.testing.assert_array_equal(h[[1, 3]], np.concatenate(frames[1:], 1)[[1, 3]])
    obs.launch_observe(cfg, sim, task, SEED)             # after reset: [0, 0, F4]
    h = task.actor_obs.numpy()
    assert not h[0, :138].any() and h[0, 138:].any()
    np.testing.assert_array_equal(h[1, :138], np.concatenate(frames[2:], 1)[1])


def test_noc_zeroes_exactly_the_vertex_values():
    x = ref.random_inputs(8, seed=6)
    full_cfg = _cfg(noise=True)
    noc_cfg = dataclasses.replace(noc(num_envs=8), obs=dataclasses.replace(full_cfg.obs,
                                                                           corridor_obs=False))
    _, tf = _run(x, full_cfg, "cpu")
    _, tn = _run(x, noc_cfg, "cpu")
    af, an = tf.actor_frame.numpy(), tn.actor_frame.numpy()
    v = A["corridor_vertices"]
    assert (an[:, v] == 0).all() and (af[:, v] != 0).all()
    keep = np.ones(69, bool)
    keep[v] = False
    np.testing.assert_array_equal(an[:, keep], af[:, keep])
    cf, cn = tf.critic_obs.numpy(), tn.critic_obs.numpy()
    assert (cn[:, 69:][:, v] == 0).all()                 # critic's copy is masked too
    np.testing.assert_array_equal(cn[:, 69:][:, keep], cf[:, 69:][:, keep])
    np.testing.assert_array_equal(cn[:, :69], cf[:, :69])


def test_noise_bounds_level_and_reproducibility():
    x = ref.random_inputs(64, seed=8)
    sim, task = _run(x, _cfg(noise=True), "cpu")
    noisy = task.actor_frame.numpy().copy()
    clean = task.critic_obs.numpy()[:, 69:]
    scale = np.concatenate([np.full(d, s) for _, d, s, _ in ACTOR_TERMS])
    half = np.concatenate([np.full(d, n) for _, d, _, n in ACTOR_TERMS]) * scale
    dev = noisy - clean
    assert (np.abs(dev) <= half + TOL).all()
    assert (dev[:, half == 0] == 0).all()                 # no noise where Table IX says 0
    used = np.abs(dev[:, half > 0]) / half[half > 0]
    assert used.max() > 0.95 and abs(np.mean(dev[:, half > 0] / half[half > 0])) < 0.05
    # same seed and counter: the same draws; doubled level: doubled deviation
    obs.launch_observe(_cfg(noise=True), sim, task, SEED)
    np.testing.assert_array_equal(task.actor_frame.numpy(), noisy)
    obs.launch_observe(_cfg(noise=True, noise_level=2.0), sim, task, SEED)
    np.testing.assert_allclose(task.actor_frame.numpy() - clean, 2 * dev, atol=TOL)
    # another counter or seed: other draws
    sim.rng_counter.assign(np.array([int(x["rng_counter"][0]) + 1], np.int32))
    obs.launch_observe(_cfg(noise=True), sim, task, SEED)
    assert (task.actor_frame.numpy() != noisy).mean() > 0.5
    # noise off: the actor frame equals the critic's clean copy
    obs.launch_observe(_cfg(noise=False), sim, task, SEED)
    np.testing.assert_array_equal(task.actor_frame.numpy(), task.critic_obs.numpy()[:, 69:])


def test_bad_input_raises():
    cfg = _cfg()
    sim, task = ref.to_warp(ref.random_inputs(2), cfg, "cpu")
    with pytest.raises(ValueError, match="seed"):
        obs.launch_observe(cfg, sim, task, -1)
    with pytest.raises(ValueError, match="history_length"):
        obs.launch_observe(_cfg(history_length=4), sim, task, 0)
    with pytest.raises(ValueError, match="env_mask"):
        obs.launch_clear_history(task, wp.zeros(2, dtype=wp.float32, device="cpu"))
    with pytest.raises(ValueError, match="obs.noise_level"):
        obs.prepare(_cfg(noise_level=-1.0), "cpu")
    from corridorpush.config import ObservationConfig
    with pytest.raises(ValueError, match="obs.corridor_order = 'first'.*allowed: 'push', 'given'"):
        ObservationConfig(corridor_order="first").validate()


def test_corridor_inset_shrinks_only_the_observed_vertices():
    """obs.corridor_inset moves each vertex inward along its two edges: the hand case's 2 x 3 m
    corridor seen 0.2 m smaller on every side; nothing else of the actor frame nor the critic's
    privileged part (true edge distances) changes."""
    x = _hand_case()
    _, t0 = _run(x, _cfg(noise=False), "cpu")
    _, t1 = _run(x, _cfg(noise=False, corridor_inset=0.2), "cpu")
    f0, f1 = t0.actor_frame.numpy()[0], t1.actor_frame.numpy()[0]
    v = A["corridor_vertices"]
    # vertices - robot: (-0.8,-0.8), (0.8,-0.8), (0.8,1.8), (-0.8,1.8); heading (x, y) -> (y, -x)
    np.testing.assert_allclose(f1[v], [-0.8, 0.8, -0.8, -0.8, 1.8, -0.8, 1.8, 0.8], atol=1e-5)
    keep = np.ones(69, bool)
    keep[v] = False
    np.testing.assert_array_equal(f1[keep], f0[keep])
    np.testing.assert_array_equal(t1.critic_obs.numpy()[0, :69], t0.critic_obs.numpy()[0, :69])
    with pytest.raises(ValueError, match=r"obs.corridor_inset = 0.5 is outside the allowed range "
                                         r"\[0.0, 0.2\]"):
        obs.prepare(_cfg(corridor_inset=0.5), "cpu")


@wp.kernel
def _inset_probe(c: wp.array2d(dtype=wp.vec2), inset: float, out: wp.array2d(dtype=wp.vec2)):
    i, k = wp.tid()
    out[i, k] = obs.inset_vertex(c[i, (k + 3) % 4], c[i, k], c[i, (k + 1) % 4], inset)


def test_inset_of_a_narrow_or_degenerate_corridor_never_turns_it_inside_out():
    corr = np.array([[[0, 0], [0.3, 0], [0.3, 2], [0, 2]],          # 0.3 m wide, 2 m long
                     [[1, 1], [1, 1], [1, 1], [1, 1]]], np.float32)   # a point
    c = wp.array(corr, dtype=wp.vec2, device="cpu")
    out = wp.zeros((2, 4), dtype=wp.vec2, device="cpu")
    wp.launch(_inset_probe, dim=(2, 4), inputs=[c, 0.2], outputs=[out], device="cpu")
    o = out.numpy()
    np.testing.assert_allclose(o[0], [[0.15, 0.2], [0.15, 0.2], [0.15, 1.8], [0.15, 1.8]],
                               atol=1e-6)                           # centre line, 0.2 in at ends
    np.testing.assert_array_equal(o[1], corr[1])
