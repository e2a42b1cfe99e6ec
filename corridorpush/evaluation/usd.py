"""USD recording of one episode (usd-core, ``pxr``): opens in any USD viewer (usdview, Omniverse,
Blender).

Stage: Z up, metres, ``timeCodesPerSecond = 1 / dt`` (50 Hz); time code ``k`` is the state after
``k`` policy steps (0 = after the reset). Animated prims: the robot trunk (box + head sphere) and
the box (translate + orient samples), each leg's thigh and calf as capsules placed by forward kinematics
of the recorded joint angles, and the feet as spheres. Static prims: obstacles (cubes), corridors
(closed linear curves slightly above the ground; a highlighted copy of each is visible only while
that corridor is active), local goals and the goal.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

# Go2 kinematics (shared/reference/go2_facts.json: unitree_ros URDF), trunk frame [m]
HIP_ORIGINS = np.array([[0.1934, 0.0465, 0.0], [0.1934, -0.0465, 0.0],    # FL, FR
                        [-0.1934, 0.0465, 0.0], [-0.1934, -0.0465, 0.0]])  # RL, RR
THIGH_OFFSET_Y = np.array([0.0955, -0.0955, 0.0955, -0.0955])  # hip joint -> thigh joint, y
THIGH_LENGTH = 0.213  # thigh joint -> knee (calf joint), -z of the thigh frame
CALF_LENGTH = 0.213   # knee -> foot centre, -z of the calf frame
TRUNK_EXTENTS = (0.3762, 0.0935, 0.114)
LEG_NAMES = ("FL", "FR", "RL", "RR")


def leg_points(joint_pos) -> np.ndarray:
    """(..., 4, 4, 3) per leg: hip joint, thigh joint, knee, foot in the trunk frame [m], from
    joint angles (..., 12) [rad] (hip about x, thigh and calf about y; order FL, FR, RL, RR).

    thigh joint = o_hip + Rx(q_hip) (0, s, 0)
    knee        = thigh joint + Rx(q_hip) Ry(q_thigh) (0, 0, -L_thigh)
    foot        = knee + Rx(q_hip) Ry(q_thigh + q_calf) (0, 0, -L_calf)
    with Ry(t) (0, 0, -L) = (-L sin t, 0, -L cos t), Rx(t) (x, y, z) = (x, c y - s z, s y + c z).
    """
    q = np.asarray(joint_pos, dtype=np.float64)
    q = q.reshape(*q.shape[:-1], 4, 3)
    qh, qt, qc = q[..., 0], q[..., 1], q[..., 2]

    def rx(t, v):  # rotate v (..., 3) about x by t (...)
        c, s = np.cos(t), np.sin(t)
        return np.stack([v[..., 0], c * v[..., 1] - s * v[..., 2], s * v[..., 1] + c * v[..., 2]],
                        axis=-1)

    def down(t, length):  # Ry(t) (0, 0, -L)
        return np.stack([-length * np.sin(t), np.zeros_like(t), -length * np.cos(t)], axis=-1)

    hip = np.broadcast_to(HIP_ORIGINS, qh.shape + (3,))
    side = np.broadcast_to(np.stack([np.zeros(4), THIGH_OFFSET_Y, np.zeros(4)], -1), hip.shape)
    thigh = hip + rx(qh, side)
    knee = thigh + rx(qh, down(qt, THIGH_LENGTH))
    foot = knee + rx(qh, down(qt + qc, CALF_LENGTH))
    return np.stack([hip, thigh, knee, foot], axis=-2)


def quat_rotate(q_xyzw, v) -> np.ndarray:
    """Rotate v (..., 3) by unit quaternions (..., 4) in (x, y, z, w) order:
    v' = v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    u, w = q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_z_to(d) -> np.ndarray:
    """(..., 4) xyzw unit quaternion rotating +z onto the unit direction d (..., 3):
    axis z x d, half-angle form q = (z x d, 1 + z.d) normalised (d = -z: a turn about x)."""
    d = np.asarray(d, dtype=np.float64)
    q = np.concatenate([np.stack([-d[..., 1], d[..., 0], np.zeros_like(d[..., 0])], -1),
                        1.0 + d[..., 2:3]], axis=-1)
    flip = q[..., 3] < 1e-9
    q[flip] = np.array([1.0, 0.0, 0.0, 0.0])
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _episode_rows(traj, j: int) -> int:
    """Rows of detail env j that belong to the first episode (start + steps before a done)."""
    env = int(traj.detail_ids[j])
    done = np.nonzero(traj.done[:, env])[0]
    return (int(done[0]) if done.size else traj.steps) + 1


def require_usd() -> None:
    """Raise a clear error (before any run) when usd-core, which provides ``pxr``, is missing."""
    try:
        import pxr  # noqa: F401
    except ImportError as e:
        raise ValueError("--usd needs usd-core (the pxr module): pip install "
                         "'corridorpush[usd]' or pip install usd-core") from e


def write_usd(path: str | Path, traj, j: int = 0, corridors=None, local_goals=None, goal=None,
              obstacles=(), box_size=0.4) -> Path:
    """Write detail env ``j`` of ``traj`` (a metrics.Trajectories with ``detail``) as a USD
    stage at ``path`` (``.usda`` text or ``.usd``/``.usdc`` binary). Returns the path."""
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    if not traj.detail:
        raise ValueError("write_usd needs trajectories recorded with detail_ids")
    if not (0 <= j < len(traj.detail_ids)):
        raise ValueError(f"j = {j} is outside the allowed range [0, {len(traj.detail_ids) - 1}]")
    rows = _episode_rows(traj, j)
    det = {k: v[:rows, j].astype(np.float64) for k, v in traj.detail.items()}
    env = int(traj.detail_ids[j])
    seq = np.concatenate([[0], traj.seq_index[:rows - 1, env]])
    bs = np.broadcast_to(np.asarray(box_size, dtype=np.float64), (3,))

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    fps = 1.0 / traj.dt
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(rows - 1)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())

    def color(g, rgb):
        g.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*rgb)]))

    def posed(prim_path):
        x = UsdGeom.Xform.Define(stage, prim_path)
        return x, x.AddTranslateOp(), x.AddOrientOp()

    # --- static scene
    ground = UsdGeom.Mesh.Define(stage, "/World/Ground")
    lo = np.concatenate([det["base_pos"][:, :2], det["box_pos"][:, :2]]).min(0) - 3.0
    hi = np.concatenate([det["base_pos"][:, :2], det["box_pos"][:, :2]]).max(0) + 3.0
    ground.CreatePointsAttr([Gf.Vec3f(lo[0], lo[1], 0), Gf.Vec3f(hi[0], lo[1], 0),
                             Gf.Vec3f(hi[0], hi[1], 0), Gf.Vec3f(lo[0], hi[1], 0)])
    ground.CreateFaceVertexCountsAttr([4])
    ground.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    color(ground, (0.8, 0.8, 0.78))
    for i, o in enumerate(np.asarray(obstacles, dtype=np.float64).reshape(-1, 6)):
        c = UsdGeom.Cube.Define(stage, f"/World/Obstacles/obstacle_{i}")
        c.CreateSizeAttr(1.0)
        c.AddTranslateOp().Set(Gf.Vec3d(o[0], o[1], o[4] / 2))
        c.AddRotateZOp().Set(math.degrees(o[5]))
        c.AddScaleOp().Set(Gf.Vec3f(o[2], o[3], o[4]))
        color(c, (0.35, 0.35, 0.35))
    palette = [(0.1, 0.6, 0.2), (0.5, 0.2, 0.7), (0.1, 0.6, 0.7), (0.6, 0.6, 0.1)]
    cors = np.zeros((0, 4, 2)) if corridors is None else np.asarray(corridors, float)
    for i, cv in enumerate(cors):
        pts = [Gf.Vec3f(float(p[0]), float(p[1]), 0.01) for p in list(cv) + [cv[0]]]
        for name, width, z in (("outline", 0.02, 0.01), ("active", 0.06, 0.02)):
            cur = UsdGeom.BasisCurves.Define(stage, f"/World/Corridors/corridor_{i}/{name}")
            cur.CreateTypeAttr(UsdGeom.Tokens.linear)
            cur.CreateCurveVertexCountsAttr([5])
            cur.CreatePointsAttr([Gf.Vec3f(p[0], p[1], z) for p in pts])
            cur.CreateWidthsAttr([width])
            color(cur, palette[i % len(palette)])
            if name == "active":  # visible only while corridor i is active (held samples)
                vis = cur.CreateVisibilityAttr()
                for k in [0] + [int(k) for k in np.nonzero(np.diff(seq))[0] + 1]:
                    vis.Set("inherited" if seq[k] == i else "invisible", k)
    marks = ([] if local_goals is None else [(f"local_goal_{i}", g, 0.05)
                                             for i, g in enumerate(np.asarray(local_goals))])
    if goal is not None:
        marks.append(("goal", np.asarray(goal), 0.1))
    for name, g, r in marks:
        s = UsdGeom.Sphere.Define(stage, f"/World/Goals/{name}")
        s.CreateRadiusAttr(r)
        s.AddTranslateOp().Set(Gf.Vec3d(float(g[0]), float(g[1]), r))
        color(s, (0.85, 0.1, 0.1))

    # --- animated prims
    _, trunk_t, trunk_o = posed("/World/Robot/Trunk")
    body = UsdGeom.Cube.Define(stage, "/World/Robot/Trunk/body")
    body.CreateSizeAttr(1.0)
    body.AddScaleOp().Set(Gf.Vec3f(*TRUNK_EXTENTS))
    color(body, (0.2, 0.3, 0.8))
    head = UsdGeom.Sphere.Define(stage, "/World/Robot/Trunk/head")
    head.CreateRadiusAttr(0.05)
    head.AddTranslateOp().Set(Gf.Vec3d(0.285, 0.0, 0.0))
    _, box_t, box_o = posed("/World/Box")
    cube = UsdGeom.Cube.Define(stage, "/World/Box/cube")
    cube.CreateSizeAttr(1.0)
    cube.AddScaleOp().Set(Gf.Vec3f(*bs))
    color(cube, (0.95, 0.55, 0.1))

    pts = leg_points(det["joint_pos"])                                  # (rows, 4, 4, 3) trunk
    world_pts = quat_rotate(det["base_quat"][:, None, None, :], pts) \
        + det["base_pos"][:, None, None, :]                             # (rows, 4, 4, 3) env
    segs = []
    for leg, ln in enumerate(LEG_NAMES):
        for part, a, b, r in (("thigh", 1, 2, 0.022), ("calf", 2, 3, 0.015)):
            cap = UsdGeom.Capsule.Define(stage, f"/World/Robot/Legs/{ln}_{part}")
            cap.CreateAxisAttr(UsdGeom.Tokens.z)
            cap.CreateRadiusAttr(r)
            cap.CreateHeightAttr(THIGH_LENGTH if part == "thigh" else CALF_LENGTH)
            color(cap, (0.15, 0.15, 0.2))
            segs.append((cap.AddTranslateOp(), cap.AddOrientOp(), world_pts[:, leg, a],
                         world_pts[:, leg, b]))
        foot = UsdGeom.Sphere.Define(stage, f"/World/Robot/Legs/{ln}_foot")
        foot.CreateRadiusAttr(0.022)
        segs.append((foot.AddTranslateOp(), None, world_pts[:, leg, 3], world_pts[:, leg, 3]))

    def gq(q):  # xyzw -> Gf.Quatf(w, x, y, z)
        return Gf.Quatf(float(q[3]), float(q[0]), float(q[1]), float(q[2]))

    with Sdf.ChangeBlock():
        for k in range(rows):
            trunk_t.Set(Gf.Vec3d(*det["base_pos"][k]), k)
            trunk_o.Set(gq(det["base_quat"][k]), k)
            box_t.Set(Gf.Vec3d(*det["box_pos"][k]), k)
            box_o.Set(gq(det["box_quat"][k]), k)
        for t_op, o_op, a, b in segs:
            mid = 0.5 * (a + b)
            rot = quat_z_to((b - a) / np.maximum(np.linalg.norm(b - a, axis=-1,
                                                                keepdims=True), 1e-9))
            for k in range(rows):
                t_op.Set(Gf.Vec3d(*mid[k]), k)
                if o_op is not None:
                    o_op.Set(gq(rot[k]), k)
    stage.GetRootLayer().Save()
    return path
