"""Tests of robots/go2.xml and corridorpush.robots (CPU, a few seconds).

The file is checked against ../shared/reference/go2_facts.json (the numbers it was written from)
through MuJoCo C, against hand-worked numbers, and loaded into Newton. A standing check with
explicit PD torques in MuJoCo C gives the standing height the base-height reward needs.
"""

from __future__ import annotations

import json
import os
import pathlib

import mujoco
import numpy as np
import pytest

from corridorpush import robots
from corridorpush.robots import (
    FOOT_GEOMS,
    GO2_XML,
    JOINT_NAMES,
    LEGS,
    MODEL_TO_SDK,
    SDK_JOINT_NAMES,
    SDK_TO_MODEL,
    joint_limits,
    total_mass,
)

TOL = 1e-6
"""Tolerance of this module for numbers read back from the file (m, kg, kg m^2, rad)."""

_REPO = pathlib.Path(__file__).resolve().parents[1]
# the shared reference beside the checkout, else the copy kept with the tests (tests/data)
_SHARED_FACTS = _REPO.parent / "shared" / "reference" / "go2_facts.json"
_FACTS_PATH = pathlib.Path(os.environ.get(
    "CORRIDORPUSH_GO2_FACTS",
    _SHARED_FACTS if _SHARED_FACTS.exists() else _REPO / "tests" / "data" / "go2_facts.json"))
_FACT_LINK = {"trunk": "base"}  # our body name -> facts link name (others are equal)

# Default standing pose (config.SimConfig.default_joint_pos), model order FL, FR, RL, RR.
Q_STAND = np.array([0.1, 0.8, -1.5, -0.1, 0.8, -1.5, 0.1, 1.0, -1.5, -0.1, 1.0, -1.5])


@pytest.fixture(scope="module")
def facts() -> dict:
    if not _FACTS_PATH.is_file():
        pytest.skip(f"facts file not found at {_FACTS_PATH} (set CORRIDORPUSH_GO2_FACTS)")
    return json.loads(_FACTS_PATH.read_text())


@pytest.fixture(scope="module")
def mjm() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(GO2_XML))


def _id(m, kind, name):
    i = mujoco.mj_name2id(m, kind, name)
    assert i >= 0, f"{name} missing"
    return i


def _rotmat(quat_wxyz) -> np.ndarray:
    mat = np.zeros(9)
    q = np.asarray(quat_wxyz, dtype=np.float64)
    mujoco.mju_quat2Mat(mat, q / np.linalg.norm(q))
    return mat.reshape(3, 3)


# ------------------------------------------------------------------------------------ masses
def test_total_mass_hand_worked(mjm):
    # trunk 6.921 + 4 legs x (hip 0.678 + thigh 1.152 + calf 0.241352 = 2.071352)
    # = 6.921 + 8.285408 = 15.206408 kg
    assert total_mass() == pytest.approx(15.206408, abs=TOL)
    assert mujoco.mj_getTotalmass(mjm) == pytest.approx(15.206408, abs=TOL)


def test_mass_com_inertia_match_facts(mjm, facts):
    assert mujoco.mj_getTotalmass(mjm) == pytest.approx(
        facts["total_mass"]["menagerie_and_unitree_mujoco"], abs=1e-4)
    parsed = robots.body_masses()
    assert tuple(parsed) == robots.BODY_NAMES
    for name in robots.BODY_NAMES:
        ref = facts["links"][_FACT_LINK.get(name, name)]["menagerie"]
        b = _id(mjm, mujoco.mjtObj.mjOBJ_BODY, name)
        assert mjm.body_mass[b] == pytest.approx(ref["mass"], abs=TOL), name
        assert parsed[name] == pytest.approx(ref["mass"], abs=TOL), name
        np.testing.assert_allclose(mjm.body_ipos[b], ref["com"], atol=TOL, err_msg=name)
        np.testing.assert_allclose(mjm.body_pos[b], ref["body_pos_in_parent"], atol=TOL, err_msg=name)
        # Full inertia tensor about the CoM in the body frame: I = R diag(d) R^T, both from MuJoCo
        # and from the facts' principal values; compared against the facts' derived tensor too.
        i_mj = _rotmat(mjm.body_iquat[b]) @ np.diag(mjm.body_inertia[b]) @ _rotmat(mjm.body_iquat[b]).T
        r_ref = _rotmat(ref["inertia_mjcf"]["quat_wxyz"])
        i_ref = r_ref @ np.diag(ref["inertia_mjcf"]["diaginertia"]) @ r_ref.T
        np.testing.assert_allclose(i_mj, i_ref, atol=TOL, err_msg=name)
        full = ref["inertia_full_about_com_body_frame_derived"]
        i_full = np.array([[full["ixx"], full["ixy"], full["ixz"]],
                           [full["ixy"], full["iyy"], full["iyz"]],
                           [full["ixz"], full["iyz"], full["izz"]]])
        # the derived tensor is printed to 6 significant digits: compare relative to its size
        np.testing.assert_allclose(i_mj, i_full, atol=1e-4 * np.abs(i_full).max(), err_msg=name)


# ------------------------------------------------------------------------------------ joints
def test_joint_kinematics_match_facts(mjm, facts):
    assert mjm.njnt == 13 and mjm.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    for name in JOINT_NAMES:
        ref = facts["joints"][name]
        j = _id(mjm, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert mjm.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE, name
        assert mjm.jnt_limited[j], name
        np.testing.assert_allclose(mjm.jnt_range[j], ref["range"], atol=TOL, err_msg=name)
        np.testing.assert_allclose(mjm.jnt_axis[j], ref["axis"], atol=TOL, err_msg=name)
        np.testing.assert_allclose(mjm.jnt_pos[j], 0.0, atol=TOL, err_msg=name)  # joint at body origin
        child = _id(mjm, mujoco.mjtObj.mjOBJ_BODY, ref["child"])
        assert mjm.jnt_bodyid[j] == child, name
        np.testing.assert_allclose(mjm.body_pos[child], ref["origin_xyz"], atol=TOL, err_msg=name)
        np.testing.assert_allclose(mjm.body_quat[child], [1, 0, 0, 0], atol=TOL, err_msg=name)
        parent = mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_BODY, mjm.body_parentid[child])
        assert _FACT_LINK.get(parent, parent) == ref["parent"], name


def test_joint_dynamics(mjm):
    # armature 0.01, damping 0.1, frictionloss 0 on the 12 hinge dofs; nothing on the free joint
    np.testing.assert_allclose(mjm.dof_armature[6:], 0.01, atol=TOL)
    np.testing.assert_allclose(mjm.dof_damping[6:], 0.1, atol=TOL)
    np.testing.assert_allclose(mjm.dof_frictionloss, 0.0, atol=TOL)
    np.testing.assert_allclose(mjm.dof_damping[:6], 0.0, atol=TOL)
    assert mjm.nu == 0, "the model must have no actuators (explicit PD through joint_f)"


def test_joint_limits_parsed(mjm, facts):
    lim = joint_limits()
    for arr in (lim.lower, lim.upper, lim.effort, lim.velocity):
        assert arr.shape == (12,) and arr.dtype == np.float64
    # hip, thigh, calf per leg: 23.7 / 23.7 / 45.43 N m and 30.1 / 30.1 / 15.7 rad/s
    np.testing.assert_allclose(lim.effort, np.tile([23.7, 23.7, 45.43], 4), atol=TOL)
    np.testing.assert_allclose(lim.velocity, np.tile([30.1, 30.1, 15.7], 4), atol=TOL)
    for i, name in enumerate(JOINT_NAMES):
        ref = facts["joints"][name]
        assert lim.effort[i] == pytest.approx(ref["effort_limit"]["unitree_ros_urdf_current"], abs=TOL)
        assert lim.effort[i] == pytest.approx(ref["effort_limit"]["menagerie_ctrlrange"], abs=TOL)
        assert lim.velocity[i] == pytest.approx(ref["velocity_limit"]["unitree_ros_urdf_current"], abs=TOL)
        np.testing.assert_allclose([lim.lower[i], lim.upper[i]], ref["range"], atol=TOL)
        j = _id(mjm, mujoco.mjtObj.mjOBJ_JOINT, name)
        np.testing.assert_allclose(mjm.jnt_actfrcrange[j], [-lim.effort[i], lim.effort[i]], atol=TOL)
        np.testing.assert_allclose(mjm.jnt_range[j], [lim.lower[i], lim.upper[i]], atol=TOL)
        # the <custom><numeric> entries MuJoCo itself reads agree with the parser
        for kind, arr in (("effort", lim.effort), ("velocity", lim.velocity)):
            k = _id(mjm, mujoco.mjtObj.mjOBJ_NUMERIC, f"{name}_{kind}_limit")
            assert mjm.numeric_size[k] == 1
            assert mjm.numeric_data[mjm.numeric_adr[k]] == pytest.approx(arr[i], abs=TOL)


def test_joint_limits_bad_input(tmp_path):
    with pytest.raises(ValueError, match="path"):
        joint_limits(tmp_path / "missing.xml")
    text = GO2_XML.read_text()
    bad = tmp_path / "bad_frc.xml"  # actuatorfrcrange of FL_calf disagrees with its numeric entry
    frc = 'range="-2.7227 -0.83776"\n                   actuatorfrcrange="-45.43 45.43"'
    bad.write_text(text.replace(frc, frc.replace("45.43", "35.55"), 1))
    assert bad.read_text() != text
    with pytest.raises(ValueError, match="FL_calf_joint"):
        joint_limits(bad)
    missing = tmp_path / "no_vel.xml"
    missing.write_text(text.replace('<numeric name="RR_calf_joint_velocity_limit" data="15.7"/>', ""))
    with pytest.raises(ValueError, match="RR_calf_joint_velocity_limit"):
        joint_limits(missing)
    urdf = tmp_path / "robot.urdf"
    urdf.write_text("<robot name='x'/>")
    with pytest.raises(ValueError, match="mujoco"):
        total_mass(urdf)


# ------------------------------------------------------------------------------------ orders
def test_sdk_order_hand_worked():
    # SDK joint 0 is FR_hip, which is model joint 3 (after FL hip/thigh/calf); SDK joint 3 is
    # FL_hip = model joint 0; SDK joint 6 is RR_hip = model joint 9.
    assert MODEL_TO_SDK[0] == 3 and MODEL_TO_SDK[3] == 0 and MODEL_TO_SDK[6] == 9
    assert SDK_TO_MODEL == (3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8)
    q_model = np.arange(12.0)
    q_sdk = q_model[list(MODEL_TO_SDK)]
    assert [SDK_JOINT_NAMES[i] for i in range(12)] == [JOINT_NAMES[int(v)] for v in q_sdk]
    np.testing.assert_array_equal(q_sdk[list(SDK_TO_MODEL)], q_model)  # round trip
    assert sorted(SDK_TO_MODEL) == list(range(12))
    assert robots.SDK_ORDER == ("FR", "FL", "RR", "RL") and LEGS == ("FL", "FR", "RL", "RR")


# ------------------------------------------------------------------------------------ geometry
def test_collision_geoms_match_facts(mjm, facts):
    names = [mujoco.mj_id2name(mjm, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(mjm.ngeom)]
    assert tuple(names) == robots.COLLISION_GEOMS
    g = _id(mjm, mujoco.mjtObj.mjOBJ_GEOM, "trunk_collision")
    np.testing.assert_allclose(mjm.geom_size[g], [0.1881, 0.04675, 0.057], atol=TOL)
    base = facts["links"]["base"]["menagerie"]["collision"]
    for gname, ref in (("head_upper", base[1]), ("head_lower", base[2])):
        g = _id(mjm, mujoco.mjtObj.mjOBJ_GEOM, gname)
        np.testing.assert_allclose(mjm.geom_pos[g], ref["pos"], atol=TOL)
        np.testing.assert_allclose(mjm.geom_size[g][:len(ref["size_mjcf"])], ref["size_mjcf"], atol=TOL)
    for leg in LEGS:
        links = facts["links"]
        for gname, ref in ((f"{leg}_hip_collision", links[f"{leg}_hip"]["menagerie"]["collision"][0]),
                           (f"{leg}_thigh_collision", links[f"{leg}_thigh"]["menagerie"]["collision"][0])):
            g = _id(mjm, mujoco.mjtObj.mjOBJ_GEOM, gname)
            np.testing.assert_allclose(mjm.geom_pos[g], ref["pos"], atol=TOL, err_msg=gname)
            np.testing.assert_allclose(mjm.geom_size[g][:len(ref["size_mjcf"])], ref["size_mjcf"], atol=TOL)
            np.testing.assert_allclose(_rotmat(mjm.geom_quat[g]), _rotmat(ref["quat_wxyz"]), atol=TOL)
        calf = links[f"{leg}_calf"]["menagerie"]["collision"]
        for gname, ref in ((f"{leg}_calf_upper", calf[0]), (f"{leg}_calf_lower", calf[1])):
            g = _id(mjm, mujoco.mjtObj.mjOBJ_GEOM, gname)
            assert mjm.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE, gname
            # capsule with the cylinder's radius and tip-to-tip length: half = h_cyl - r
            expected = [ref["radius"], ref["half_length"] - ref["radius"]]
            np.testing.assert_allclose(mjm.geom_size[g][:2], expected, atol=TOL, err_msg=gname)
            np.testing.assert_allclose(mjm.geom_pos[g], ref["pos"], atol=TOL, err_msg=gname)
            np.testing.assert_allclose(_rotmat(mjm.geom_quat[g]), _rotmat(ref["quat_wxyz"]), atol=TOL)
        g = _id(mjm, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot")
        assert mjm.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        assert mjm.geom_bodyid[g] == _id(mjm, mujoco.mjtObj.mjOBJ_BODY, f"{leg}_calf")
        np.testing.assert_allclose(mjm.geom_size[g][0], calf[2]["radius"], atol=TOL)
        np.testing.assert_allclose(mjm.geom_pos[g], calf[2]["pos"], atol=TOL)
    s = _id(mjm, mujoco.mjtObj.mjOBJ_SITE, robots.IMU_SITE)
    np.testing.assert_allclose(mjm.site_pos[s], facts["links"]["base"]["imu_site_pos"]["value"], atol=TOL)
    # friction: feet 0.8, every other geom 0.6
    for gi, gname in enumerate(names):
        assert mjm.geom_friction[gi][0] == pytest.approx(0.8 if gname in FOOT_GEOMS else 0.6), gname


def test_foot_fk_hand_worked_and_facts(mjm, facts):
    d = mujoco.MjData(mjm)
    d.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]  # trunk frame = world frame
    mujoco.mj_kinematics(mjm, d)
    # all joints 0: FL foot = hip (0.1934, 0.0465, 0) + thigh (0, 0.0955, 0) + calf (0, 0, -0.213)
    # + sphere (-0.002, 0, -0.213) = (0.1914, 0.142, -0.426) m
    g = _id(mjm, mujoco.mjtObj.mjOBJ_GEOM, "FL_foot")
    np.testing.assert_allclose(d.geom_xpos[g], [0.1914, 0.142, -0.426], atol=TOL)
    # standing pose against the facts' FK table (printed to 0.1 mm)
    d.qpos[7:] = Q_STAND
    mujoco.mj_kinematics(mjm, d)
    fk = facts["defaults"]["base_height_fk_derived"]["results"]
    ref = fk["rl_gym/np3o default"]["foot_centers_base_frame"]
    for leg in LEGS:
        g = _id(mjm, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot")
        np.testing.assert_allclose(d.geom_xpos[g], ref[leg], atol=1e-4, err_msg=leg)


def _robot_robot_contacts(m: mujoco.MjModel, rng: np.random.Generator, n: int) -> int:
    """Robot-robot contacts over ``n`` random in-range poses (trunk fixed high above the floor)."""
    d = mujoco.MjData(m)
    lo, hi = m.jnt_range[1:, 0], m.jnt_range[1:, 1]
    count = 0
    for _ in range(n):
        d.qpos[:7] = [0, 0, 1.0, 1, 0, 0, 0]
        d.qpos[7:] = rng.uniform(lo, hi)
        mujoco.mj_forward(m, d)
        count += sum(1 for c in d.contact[:d.ncon]
                     if m.geom_bodyid[c.geom1] > 0 and m.geom_bodyid[c.geom2] > 0)
    return count


def test_no_self_collision_mujoco():
    spec = mujoco.MjSpec.from_file(str(GO2_XML))
    m = spec.compile()
    assert _robot_robot_contacts(m, np.random.default_rng(0), 200) == 0
    # the same poses with every geom colliding (contype = conaffinity = 1) do give self contacts,
    # so the check above can fail
    for g in spec.geoms:
        g.contype, g.conaffinity = 1, 1
    assert _robot_robot_contacts(spec.compile(), np.random.default_rng(0), 200) > 0


# ------------------------------------------------------------------------------------ Newton
def test_loads_in_newton():
    import warp as wp
    wp.config.quiet = True
    wp.init()
    import newton

    b = newton.ModelBuilder()
    b.add_mjcf(str(GO2_XML), floating=True)
    assert b.body_count == 13
    n_robot_shapes = b.shape_count
    box = b.add_body(label="box")
    b.add_shape_box(box, hx=0.2, hy=0.2, hz=0.2)
    b.add_ground_plane()
    model = b.finalize(device="cpu")

    assert model.body_count == 14  # 13 robot bodies + the box
    jt = model.joint_type.numpy()
    assert jt[0] == int(newton.JointType.FREE)
    assert list(jt[1:13]) == [int(newton.JointType.REVOLUTE)] * 12
    assert [lbl.rsplit("/", 1)[-1] for lbl in model.joint_label[1:13]] == list(JOINT_NAMES)
    assert model.joint_dof_count == 6 + 12 + 6  # robot free joint + 12 hinges, box free joint
    np.testing.assert_allclose(model.body_mass.numpy()[:13].sum(), 15.206408, atol=1e-4)

    lim = joint_limits()
    eff = model.joint_effort_limit.numpy()
    vel = model.joint_velocity_limit.numpy()
    lower, upper = model.joint_limit_lower.numpy(), model.joint_limit_upper.numpy()
    print("\nNewton joint_effort_limit  ", eff[6:18])
    print("Newton joint_velocity_limit", vel[6:18], "(MJCF importer does not read velocity limits)")
    print("Newton joint_limit_lower   ", lower[6:18])
    print("Newton joint_limit_upper   ", upper[6:18])
    np.testing.assert_allclose(eff[6:18], lim.effort, rtol=1e-6)
    np.testing.assert_allclose(lower[6:18], lim.lower, atol=TOL)
    np.testing.assert_allclose(upper[6:18], lim.upper, atol=TOL)
    np.testing.assert_allclose(model.joint_armature.numpy()[6:18], 0.01, atol=TOL)
    np.testing.assert_allclose(model.joint_damping.numpy()[6:18], 0.1, atol=TOL)
    np.testing.assert_allclose(model.joint_friction.numpy()[6:18], 0.0, atol=TOL)

    short = [lbl.rsplit("/", 1)[-1] for lbl in model.shape_label]
    for gname in robots.COLLISION_GEOMS:
        assert gname in short, gname
    mu = model.shape_material_mu.numpy()
    for gname in FOOT_GEOMS:
        assert mu[short.index(gname)] == pytest.approx(0.8)
    assert mu[short.index("FL_thigh_collision")] == pytest.approx(0.6)

    # Newton's candidate contact pairs: every robot collision geom meets the ground and the box,
    # no two robot geoms meet (contype 2 / conaffinity 1 became one negative collision group).
    robot_geoms = {short.index(g) for g in robots.COLLISION_GEOMS}
    assert max(robot_geoms) < n_robot_shapes
    pairs = {tuple(sorted(map(int, p))) for p in model.shape_contact_pairs.numpy()}
    assert not [p for p in pairs if p[0] in robot_geoms and p[1] in robot_geoms]
    ground, box_shape = short.index("ground_plane"), n_robot_shapes
    for s in robot_geoms:
        assert tuple(sorted((s, ground))) in pairs and tuple(sorted((s, box_shape))) in pairs


# ------------------------------------------------------------------------------------ standing
def _stand(cone: int, impratio: float, seconds: float = 3.0, dt: float = 0.005):
    """Explicit PD stand on a plane in MuJoCo C: base heights [m], trunk z·z_world, final data."""
    spec = mujoco.MjSpec.from_file(str(GO2_XML))
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
    spec.option.timestep = dt
    spec.option.cone = cone
    spec.option.impratio = impratio
    m = spec.compile()
    d = mujoco.MjData(m)
    effort = joint_limits().effort
    d.qpos[:7] = [0, 0, 0.36, 1, 0, 0, 0]
    d.qpos[7:] = Q_STAND
    trunk = _id(m, mujoco.mjtObj.mjOBJ_BODY, "trunk")
    n = int(round(seconds / dt))
    height, up = np.zeros(n), np.zeros(n)
    for k in range(n):
        # tau = clip(kp (q0 - q) - kd qdot, -effort, effort), kp = 40 N m/rad, kd = 1 N m s/rad
        d.qfrc_applied[6:] = np.clip(40.0 * (Q_STAND - d.qpos[7:]) - 1.0 * d.qvel[6:], -effort, effort)
        mujoco.mj_step(m, d)
        height[k] = d.qpos[2]
        up[k] = d.xmat[trunk][8]  # R[2, 2]: trunk z-axis dotted with world z
    return m, d, height, up


@pytest.mark.parametrize("cone, impratio", [(mujoco.mjtCone.mjCONE_PYRAMIDAL, 1.0),
                                            (mujoco.mjtCone.mjCONE_ELLIPTIC, 100.0)],
                         ids=["pyramidal-impratio1", "elliptic-impratio100"])
def test_stands_with_explicit_pd(cone, impratio):
    m, d, height, up = _stand(cone, impratio)
    last = height[-200:]  # last second at dt 0.005
    name = "elliptic" if cone == mujoco.mjtCone.mjCONE_ELLIPTIC else "pyramidal"
    print(f"\nstanding height after 3 s ({name} cone, impratio {impratio}): "
          f"{height[-1]:.4f} m, last second {last.min():.4f}..{last.max():.4f} m")
    assert np.all(np.abs(last - height[-1]) < 0.03)
    assert up.min() > 0.95
    # only the four feet touch the floor
    touching = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
                for c in d.contact[:d.ncon] for g in (c.geom1, c.geom2)} - {"floor"}
    assert touching == set(FOOT_GEOMS)
    assert 0.25 < height[-1] < 0.33  # between crouched (0.17 m) and the rigid FK value 0.319 m
    if cone == mujoco.mjtCone.mjCONE_ELLIPTIC:
        # no foot creep: the hips hold their targets (the pyramidal/impratio 1 case drifts ~0.12 rad)
        np.testing.assert_allclose(d.qpos[7:][[0, 3, 6, 9]], Q_STAND[[0, 3, 6, 9]], atol=0.02)
