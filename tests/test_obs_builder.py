"""corridorpush/deploy/obs_builder.py: the NumPy deployment observation builder.

Hand-made measurements with the arithmetic in comments, an independent NumPy reference on random
inputs, the leg FK against MuJoCo's own kinematics, and the equivalence with the Sim's actor
observation over an episode (noise off)."""

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from corridorpush.config import ACTOR_TERMS, SimConfig, noc
from corridorpush.deploy.obs_builder import (LegKinematics, ObservationBuilder, RawMeasurement,
                                             actor_term_slices, quat_mul, quat_to_matrix)
from corridorpush.robots import GO2_XML, JOINT_NAMES, MODEL_TO_SDK, SDK_TO_MODEL

M2S, S2M = np.array(MODEL_TO_SDK), np.array(SDK_TO_MODEL)

TOL = 1e-5
"""Absolute tolerance: float32 observations against float64 hand values / references."""

S = actor_term_slices()
CFG = SimConfig()
Q0 = np.asarray(CFG.default_joint_pos)


@pytest.fixture(scope="module")
def builder():
    return ObservationBuilder(CFG)


def _last(obs):
    return obs[-69:]


def _yawq(yaw):
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _raw(**kw):
    d = dict(imu_quat=np.array([1.0, 0, 0, 0]), imu_gyro=np.zeros(3), joint_pos=Q0[M2S],
             joint_vel=np.zeros(12), robot_pos=np.zeros(2), box_pos=np.array([1.0, 0.0]),
             corridor=np.array([[-1.0, -1.0], [3.0, -1.0], [3.0, 1.0], [-1.0, 1.0]]),
             goal=np.array([2.0, 0.0]))
    d.update(kw)
    return RawMeasurement(**d)


# ------------------------------------------------------------------------------ quaternion helpers
def test_quat_helpers_hand_worked():
    # 90 deg about z: (cos 45, 0, 0, sin 45) -> R = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    r = quat_to_matrix(_yawq(math.pi / 2))
    assert np.allclose(r, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    # two 45 deg yaws compose to one 90 deg yaw
    assert np.allclose(quat_mul(_yawq(math.pi / 4), _yawq(math.pi / 4)), _yawq(math.pi / 2))


# ------------------------------------------------------------------------------ leg kinematics
def test_fk_hand_worked():
    k = LegKinematics.from_mjcf(GO2_XML, JOINT_NAMES)
    # q = 0: FL foot = hip (0.1934, 0.0465, 0) + thigh (0, 0.0955, 0) + calf (0, 0, -0.213)
    #        + foot sphere (-0.002, 0, -0.213) = (0.1914, 0.142, -0.426); FR mirrors y
    f = k.foot_positions(np.zeros(12))
    assert np.allclose(f[0], [0.1914, 0.142, -0.426], atol=1e-12)
    assert np.allclose(f[1], [0.1914, -0.142, -0.426], atol=1e-12)
    # FL calf at -pi/2 (about +y): R_y(-90) (x, 0, z) = (-z, 0, x), so the foot offset
    # (-0.002, 0, -0.213) becomes (0.213, 0, -0.002): foot = (0.1934 + 0.213, 0.142, -0.213 - 0.002)
    q = np.zeros(12)
    q[2] = -math.pi / 2
    assert np.allclose(k.foot_positions(q)[0], [0.4064, 0.142, -0.215], atol=1e-12)
    # default pose: go2_facts.json "base_height_fk_derived" gives FL (0.1763, 0.1727, -0.3015),
    # RL (-0.2723, 0.1718, -0.2919) (4 decimals)
    f = k.foot_positions(Q0)
    assert np.allclose(f[0], [0.1763, 0.1727, -0.3015], atol=1e-4)
    assert np.allclose(f[2], [-0.2723, 0.1718, -0.2919], atol=1e-4)


def _mujoco_feet(xml_text_or_path, q, geoms):
    m = (mujoco.MjModel.from_xml_string(xml_text_or_path) if "<mujoco" in str(xml_text_or_path)
         else mujoco.MjModel.from_xml_path(str(xml_text_or_path)))
    d = mujoco.MjData(m)
    d.qpos[7:] = q
    d.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
    mujoco.mj_kinematics(m, d)
    return np.array([d.geom_xpos[m.geom(g).id] for g in geoms])


def test_fk_matches_mujoco_on_random_angles():
    k = LegKinematics.from_mjcf(GO2_XML, JOINT_NAMES)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-3, 3, 12)
        ref = _mujoco_feet(GO2_XML, q, [f"{leg}_foot" for leg in ("FL", "FR", "RL", "RR")])
        assert np.allclose(k.foot_positions(q), ref, atol=TOL)


# A leg-only model that exercises default classes (joint axis and foot pos inherited), a rotated
# body and a hinge away from the body origin: the parser must agree with MuJoCo's compiler.
_TOY = """<mujoco><default><default class="a"><joint axis="0 1 0"/>
<default class="f"><geom type="sphere" size="0.02" pos="0.01 0 -0.2"/></default></default></default>
<worldbody><body name="trunk" pos="0 0 1"><freejoint/><geom type="box" size=".1 .1 .1"/>
{legs}</body></worldbody></mujoco>"""
_LEG = """<body name="{l}_hip" pos="{x} {y} 0" quat="0.9659258 0.2588190 0 0" childclass="a">
<joint name="{l}_hip_joint" axis="1 0 0"/><geom type="sphere" size=".01"/>
<body name="{l}_thigh" pos="0 0.05 0"><joint name="{l}_thigh_joint" pos="0 0 0.03"/>
<geom type="sphere" size=".01"/><body name="{l}_calf" pos="0 0 -0.2">
<joint name="{l}_calf_joint"/><geom name="{l}_foot" class="f"/></body></body></body>"""


def test_fk_parser_resolves_defaults_and_rotations(tmp_path):
    legs = "".join(_LEG.format(l=leg, x=x, y=y) for leg, x, y in
                   (("FL", .2, .05), ("FR", .2, -.05), ("RL", -.2, .05), ("RR", -.2, -.05)))
    text = _TOY.format(legs=legs)
    path = tmp_path / "toy.xml"
    path.write_text(text)
    k = LegKinematics.from_mjcf(path, JOINT_NAMES)
    q = np.random.default_rng(1).uniform(-2, 2, 12)
    ref = _mujoco_feet(text, q, [f"{leg}_foot" for leg in ("FL", "FR", "RL", "RR")])
    assert np.allclose(k.foot_positions(q), ref, atol=TOL)
    # the dict form (what the contract carries) gives the same FK
    k2 = LegKinematics.from_dict(k.to_dict())
    assert np.allclose(k2.foot_positions(q), ref, atol=TOL)


def test_fk_bad_inputs():
    with pytest.raises(ValueError, match="12 names"):
        LegKinematics.from_mjcf(GO2_XML, JOINT_NAMES[:6])
    with pytest.raises(ValueError, match="not found"):
        LegKinematics.from_mjcf(GO2_XML, ("X_hip_joint",) + JOINT_NAMES[1:])
    d = LegKinematics.from_mjcf(GO2_XML, JOINT_NAMES).to_dict()
    d["legs"] = ["FR", "FL", "RR", "RL"]
    with pytest.raises(ValueError, match="legs"):
        LegKinematics.from_dict(d)


# ------------------------------------------------------------------------------ hand-made frames
def test_frame_hand_worked(builder):
    builder.reset()
    # robot at (1, 2), yaw 90 deg, level. Heading frame: Rz(-90) (x, y) = (y, -x).
    q_model = Q0 + 0.01 * np.arange(1, 13)           # q - q0 = 0.01 .. 0.12 in model order
    raw = _raw(imu_quat=_yawq(math.pi / 2), imu_gyro=np.array([0.4, -0.8, 1.2]),
               joint_pos=q_model[M2S], joint_vel=np.arange(12.0),  # SDK order 0..11
               robot_pos=np.array([1.0, 2.0]), box_pos=np.array([1.0, 3.0]),
               goal=np.array([3.0, 2.0]),
               corridor=np.array([[0.0, 1.0], [4.0, 1.0], [4.0, 4.0], [0.0, 4.0]]))
    f = _last(builder.build(raw))
    assert np.allclose(f[S["ang_vel"]], [0.1, -0.2, 0.3], atol=TOL)          # gyro * 0.25
    assert np.allclose(f[S["orientation_x"]], [2.0, 0, 0], atol=TOL)         # x-axis (1,0,0) * 2
    assert np.allclose(f[S["quat_sign_inv"]], 0.0, atol=TOL)                 # q_tilt = identity
    assert np.allclose(f[S["projected_gravity"]], [0, 0, -5.0], atol=TOL)    # (0,0,-1) * 5
    assert np.allclose(f[S["joint_pos"]], 0.01 * np.arange(1, 13), atol=TOL)
    # model joint 0 (FL hip) is SDK index 3 (FR, FL, RR, RL): qdot 3 * 0.05 = 0.15;
    # model joint 3 (FR hip) is SDK index 0: 0.0
    assert f[S["joint_vel"]][0] == pytest.approx(0.15, abs=TOL)
    assert f[S["joint_vel"]][3] == pytest.approx(0.0, abs=TOL)
    assert np.allclose(f[S["joint_vel"]], 0.05 * np.arange(12.0)[S2M], atol=TOL)
    assert np.allclose(f[S["last_action"]], 0.0)                             # after reset
    # box - robot = (0, 1) -> heading (1, 0); |.| = 1 -> * 2 = 2, * 5 = (5, 0)
    assert f[S["dist_robot_obj"]][0] == pytest.approx(2.0, abs=TOL)
    assert np.allclose(f[S["obj_pos"]], [5.0, 0.0], atol=TOL)
    # goal - robot = (2, 0) -> heading (0, -2); |.| = 2; * 5 = (0, -10)
    assert f[S["dist_robot_goal"]][0] == pytest.approx(2.0, abs=TOL)
    assert np.allclose(f[S["goal_pos"]], [0.0, -10.0], atol=TOL)
    # goal - box = (2, -1) -> heading (-1, -2); |.| = sqrt 5; * 5 = (-5, -10)
    assert f[S["dist_obj_goal"]][0] == pytest.approx(math.sqrt(5.0), abs=TOL)
    assert np.allclose(f[S["goal_pos_obj"]], [-5.0, -10.0], atol=TOL)
    # vertices - robot: (-1,-1), (3,-1), (3,2), (-1,2) -> (y, -x): (-1,1), (-1,-3), (2,-3), (2,1)
    assert np.allclose(f[S["corridor_vertices"]], [-1, 1, -1, -3, 2, -3, 2, 1], atol=TOL)


def test_tilted_base_hand_worked(builder):
    builder.reset()
    # roll phi = 0.2 about x after a yaw of 0.9: q = q_yaw * q_roll. Yaw is removed, so
    # q_tilt = (cos 0.1, sin 0.1, 0, 0) and w * x = sin(0.2) / 2 -> * 2 = sin 0.2 = 0.1986693
    # gravity in the base frame: Rx(phi)^T (0, 0, -1) = (0, -sin phi, -cos phi) -> * 5
    # x-axis: Rz(-yaw) R e_x = Rx(phi) e_x = (1, 0, 0) -> * 2
    q = quat_mul(_yawq(0.9), np.array([math.cos(0.1), math.sin(0.1), 0, 0]))
    f = _last(builder.build(_raw(imu_quat=q)))
    assert np.allclose(f[S["quat_sign_inv"]], [math.sin(0.2), 0, 0], atol=TOL)
    assert np.allclose(f[S["projected_gravity"]], 5 * np.array([0, -math.sin(0.2), -math.cos(0.2)]),
                       atol=TOL)
    assert np.allclose(f[S["orientation_x"]], [2.0, 0, 0], atol=TOL)
    # q -> -q and an unnormalised quaternion give the same frame
    builder.reset()
    assert np.allclose(_last(builder.build(_raw(imu_quat=-3.0 * q))), f, atol=TOL)


def test_front_feet_from_fk(builder):
    builder.reset()
    f = _last(builder.build(_raw()))
    # default pose, FL (0.1763, 0.1727), FR (0.1763, -0.1727) (test_fk_hand_worked)
    assert np.allclose(f[S["front_feet_pos"]], [0.1763, 0.1727, 0.1763, -0.1727], atol=1e-4)


def test_last_action_history_and_reset(builder):
    builder.reset()
    o1 = builder.build(_raw(box_pos=np.array([1.0, 0.0])))
    builder.record_action(np.full(12, 0.4))
    o2 = builder.build(_raw(box_pos=np.array([1.5, 0.0])))
    builder.record_action(np.full(12, -0.8))
    o3 = builder.build(_raw(box_pos=np.array([2.0, 0.0])))
    assert o3.shape == (690,) and o3.dtype == np.float32
    # newest last: frames of o3 are [0]*7, f1, f2, f3; dist_robot_obj * 2 = 2, 3, 4
    d = S["dist_robot_obj"].start
    assert [o3[69 * h + d] for h in (7, 8, 9)] == pytest.approx([2.0, 3.0, 4.0], abs=TOL)
    assert np.all(o3[:69 * 7] == 0.0)
    assert np.array_equal(o3[69 * 7:69 * 9], o2[69 * 8:])              # shifted by one frame
    assert np.array_equal(o2[69 * 8:69 * 9], o1[69 * 9:])
    la = S["last_action"]
    assert np.allclose(o2[69 * 9:][la], 0.1) and np.allclose(o3[69 * 9:][la], -0.2)  # a * 0.25
    builder.reset()
    o = builder.build(_raw())
    assert np.all(o[:69 * 9] == 0.0) and np.allclose(o[69 * 9:][la], 0.0)


def test_noc_masks_corridor_and_clip():
    b = ObservationBuilder(noc())
    b.reset()
    f = _last(b.build(_raw()))
    assert np.all(f[S["corridor_vertices"]] == 0.0)
    assert f[S["dist_robot_obj"]][0] == pytest.approx(2.0, abs=TOL)
    # box 100 m ahead: obj_pos x = 100 * 5 = 500 -> clipped to obs.clip = 100
    f = _last(b.build(_raw(box_pos=np.array([100.0, 0.0]))))
    assert f[S["obj_pos"]][0] == pytest.approx(CFG.obs.clip)


def test_history_length_from_config():
    cfg = dataclasses.replace(CFG, obs=dataclasses.replace(CFG.obs, history_length=3))
    b = ObservationBuilder(cfg)
    b.reset()
    assert b.build(_raw()).shape == (3 * 69,)


def test_optional_noise_is_table_ix():
    # (raw + U(-n, n)) * scale: per value |noisy - clean| <= n * scale; zero-noise terms exact
    clean = ObservationBuilder(CFG)
    noisy = ObservationBuilder(CFG, noise_rng=np.random.default_rng(0))
    bound = np.concatenate([np.full(d, n * s) for _, d, s, n in ACTOR_TERMS])
    diffs = []
    for _ in range(20):
        clean.reset(), noisy.reset()
        diffs.append(_last(noisy.build(_raw())) - _last(clean.build(_raw())))
    diffs = np.abs(np.array(diffs))
    assert np.all(diffs <= bound + TOL)
    assert np.all(diffs[:, bound == 0] <= TOL)              # front feet, quaternion, last action
    assert np.all(diffs.max(axis=0)[bound > 0] > 0.3 * bound[bound > 0])   # noise really drawn
    b = ObservationBuilder(noc(), noise_rng=np.random.default_rng(1))
    b.reset()
    assert np.all(_last(b.build(_raw()))[S["corridor_vertices"]] == 0.0)   # NoC mask after noise


# ------------------------------------------------------------------------------ random reference
def _reference_frame(yaw, pitch, roll, gyro, q_model, qd_model, a, p_r, p_o, p_g, verts, k):
    """Table I from the sampled angles directly (ZYX: R = Rz(yaw) Ry(pitch) Rx(roll)), an
    independent path: heading terms use Rz(-yaw), tilt terms Ry(pitch) Rx(roll)."""
    cy, sy, cp, sp, cr, sr = (math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch),
                              math.cos(roll), math.sin(roll))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    tilt = ry @ rx
    h = lambda v: np.stack([cy * v[..., 0] + sy * v[..., 1], -sy * v[..., 0] + cy * v[..., 1]], -1)
    # q_tilt = q_y(pitch) * q_x(roll) = (cp cr, cp sr, sp cr, -sp sr) with half angles
    c2p, s2p, c2r, s2r = math.cos(pitch / 2), math.sin(pitch / 2), math.cos(roll / 2), math.sin(roll / 2)
    qt = np.array([c2p * c2r, c2p * s2r, s2p * c2r, -s2p * s2r])
    raw = {"ang_vel": gyro, "orientation_x": tilt[:, 0], "quat_sign_inv": qt[0] * qt[1:],
           "front_feet_pos": k.foot_positions(q_model)[:2, :2].reshape(4),
           "projected_gravity": tilt.T @ np.array([0, 0, -1.0]), "joint_pos": q_model - Q0,
           "joint_vel": qd_model, "last_action": a,
           "dist_robot_obj": [np.linalg.norm(p_o - p_r)], "dist_robot_goal": [np.linalg.norm(p_g - p_r)],
           "dist_obj_goal": [np.linalg.norm(p_g - p_o)], "obj_pos": h(p_o - p_r),
           "goal_pos": h(p_g - p_r), "goal_pos_obj": h(p_g - p_o),
           "corridor_vertices": h(verts - p_r).reshape(8)}
    return np.concatenate([np.asarray(raw[n], float) * s for n, _, s, _ in ACTOR_TERMS])


def test_random_frames_match_reference(builder):
    rng = np.random.default_rng(3)
    k = LegKinematics.from_mjcf(GO2_XML, JOINT_NAMES)
    for _ in range(20):
        yaw, pitch, roll = rng.uniform(-3, 3), rng.uniform(-1.2, 1.2), rng.uniform(-1.5, 1.5)
        # q = q_z(yaw) q_y(pitch) q_x(roll)
        q = quat_mul(quat_mul(_yawq(yaw), [math.cos(pitch / 2), 0, math.sin(pitch / 2), 0]),
                     [math.cos(roll / 2), math.sin(roll / 2), 0, 0])
        gyro, qm, qd, a = rng.normal(size=3), Q0 + rng.normal(0, 0.3, 12), rng.normal(size=12), \
            rng.uniform(-1, 1, 12)
        p_r, p_o, p_g = rng.uniform(-3, 3, (3, 2))
        c, w, hgt, th = rng.uniform(-2, 2, 2), rng.uniform(0.5, 3), rng.uniform(0.5, 3), rng.uniform(-3, 3)
        u, v = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
        verts = c + np.array([-w * u - hgt * v, w * u - hgt * v, w * u + hgt * v, -w * u + hgt * v])
        builder.reset()
        builder.record_action(a)
        sign = rng.choice([-1.0, 1.0])                   # q and -q are the same orientation
        f = _last(builder.build(RawMeasurement(sign * q, gyro, qm[M2S], qd[M2S],
                                               p_r, p_o, verts, p_g)))
        # corridor_order "push": the edge whose outward normal (-v, u, v, -u for edges 0..3) is
        # closest to the right of d = unit(p_g - p_o) comes first
        d = (p_g - p_o) / np.linalg.norm(p_g - p_o)
        first = int(np.argmax(np.array([-v, u, v, -u]) @ np.array([d[1], -d[0]])))
        ordered = np.roll(verts, -first, axis=0)
        ref = np.clip(_reference_frame(yaw, pitch, roll, gyro, qm, qd, a, p_r, p_o, p_g, ordered,
                                       k),
                      -CFG.obs.clip, CFG.obs.clip)
        assert np.allclose(f, ref, atol=TOL * max(1.0, np.abs(ref).max()))


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("field,value,msg", [
    ("joint_pos", np.zeros(11), "joint_pos must have shape"),
    ("imu_gyro", np.array([0.0, np.nan, 0.0]), "imu_gyro must be finite"),
    ("imu_quat", np.zeros(4), "imu_quat has norm"),
    ("corridor", np.array([[-1.0, 1.0], [3.0, 1.0], [3.0, -1.0], [-1.0, -1.0]]), "clockwise"),
    ("corridor", np.zeros((3, 2)), "corridor must have shape"),
])
def test_bad_measurements_raise(builder, field, value, msg):
    with pytest.raises(ValueError, match=msg):
        builder.build(_raw(**{field: value}))


def test_bad_builder_args():
    with pytest.raises(ValueError, match="contract must be"):
        ObservationBuilder(42)
    with pytest.raises(ValueError, match="imu_yaw_offset"):
        ObservationBuilder(CFG, imu_yaw_offset=math.inf)
    b = ObservationBuilder(CFG)
    with pytest.raises(ValueError, match="12 finite"):
        b.record_action(np.zeros(11))


def test_imu_yaw_offset():
    # an IMU whose yaw reads 0.5 rad less than the UWB frame: offset 0.5 restores it
    b1, b2 = ObservationBuilder(CFG), ObservationBuilder(CFG, imu_yaw_offset=0.5)
    b1.reset(), b2.reset()
    f1 = b1.build(_raw(imu_quat=_yawq(1.2), box_pos=np.array([0.3, 1.1])))
    f2 = b2.build(_raw(imu_quat=_yawq(0.7), box_pos=np.array([0.3, 1.1])))
    assert np.allclose(f1, f2, atol=TOL)


# ------------------------------------------------------------------------------ Sim equivalence
@pytest.mark.slow
@pytest.mark.parametrize("inset", [0.0, 0.1])
def test_reproduces_sim_actor_obs_over_an_episode(inset):
    """The Sim's own raw state through the builder = the Sim's actor observation (noise off),
    with the corridor as given and shrunk by ``obs.corridor_inset``."""
    wp = pytest.importorskip("warp")
    wp.config.quiet = True
    try:
        import torch

        from corridorpush.sim import Sim
    except ImportError as e:
        pytest.skip(f"Sim not available: {e}")
    from corridorpush.config import RandomizationConfig
    cfg = SimConfig(num_envs=2)
    cfg.terrain = dataclasses.replace(cfg.terrain, kind="flat")
    cfg.rand = RandomizationConfig.off()
    cfg.obs = dataclasses.replace(cfg.obs, noise=False, corridor_inset=inset)
    # turned corridors, and the builder gets each corridor listed from a random vertex: its
    # push-direction order must relabel it exactly as the Sim does
    cfg.corridor = dataclasses.replace(cfg.corridor, random_axis_fraction=1.0)
    sim = Sim(cfg, device="cpu", seed=0)
    sim.reset()
    builders = [ObservationBuilder(cfg) for _ in range(2)]
    for b in builders:
        b.reset()
    rng = np.random.default_rng(0)
    for t in range(40):
        d = sim.numpy()
        for i, b in enumerate(builders):
            qx = d["base_quat"][i]                       # Sim (x, y, z, w) -> SDK (w, x, y, z)
            qw = np.array([qx[3], qx[0], qx[1], qx[2]], float)
            gyro = quat_to_matrix(qw).T @ d["base_ang_vel"][i]     # world -> base frame
            raw = RawMeasurement(qw, gyro, d["joint_pos"][i][M2S],
                                 d["joint_vel"][i][M2S], d["base_pos"][i][:2],
                                 d["box_pos"][i][:2],
                                 np.roll(d["corridor"][i], -int(rng.integers(4)), axis=0),
                                 d["local_goal"][i])
            assert np.allclose(b.build(raw), d["actor_obs"][i], atol=TOL), f"step {t} env {i}"
        a = rng.uniform(-0.5, 0.5, (2, 12)).astype(np.float32)
        out = sim.step(torch.from_numpy(a))
        assert not out.done.any()
        for i, b in enumerate(builders):
            b.record_action(a[i])
