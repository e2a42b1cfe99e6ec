"""Pictures (plots.py) and the USD recording (usd.py): files written and non-empty, the stage
re-opened and its samples checked against the recorded arrays, leg kinematics against a
rotation-matrix reference and hand-worked poses."""

import math

import numpy as np
import pytest
from PIL import Image

from corridorpush.evaluation import metrics, plots, usd
from corridorpush.evaluation.planner import rect_from_extents

TOL = 1e-6  # plots/USD tolerance [m]: USD stores float32 orientations, float64 translations


def _rx(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def test_leg_points_against_rotation_matrices():
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.5, 1.5, size=(7, 12))
    got = usd.leg_points(q)
    for n in range(7):
        for leg in range(4):
            qh, qt, qc = q[n, 3 * leg: 3 * leg + 3]
            hip = usd.HIP_ORIGINS[leg]
            thigh = hip + _rx(qh) @ [0, usd.THIGH_OFFSET_Y[leg], 0]
            knee = thigh + _rx(qh) @ _ry(qt) @ [0, 0, -usd.THIGH_LENGTH]
            foot = knee + _rx(qh) @ _ry(qt) @ _ry(qc) @ [0, 0, -usd.CALF_LENGTH]
            np.testing.assert_allclose(got[n, leg], [hip, thigh, knee, foot], atol=1e-12)


def test_leg_points_hand_cases():
    z = usd.leg_points(np.zeros(12))
    # all zero: FL foot straight below the thigh joint, (0.1934, 0.0465 + 0.0955, -0.213 * 2)
    np.testing.assert_allclose(z[0, 3], [0.1934, 0.142, -0.426], atol=1e-12)
    np.testing.assert_allclose(z[3, 3], [-0.1934, -0.142, -0.426], atol=1e-12)   # RR mirrored
    q = np.zeros(12)
    q[1] = math.pi / 2          # FL thigh +90 deg: Ry(90) (0, 0, -L) = (-L, 0, 0), leg backwards
    p = usd.leg_points(q)[0]
    np.testing.assert_allclose(p[3] - p[1], [-0.426, 0, 0], atol=1e-12)
    q = np.zeros(12)
    q[0] = math.pi / 2          # FL hip roll +90 deg: Rx(90) (0, 0, -L) = (0, L, 0), sideways
    p = usd.leg_points(q)[0]
    np.testing.assert_allclose(p[1] - p[0], [0, 0, 0.0955], atol=1e-12)
    np.testing.assert_allclose(p[3] - p[1], [0, 0.426, 0], atol=1e-12)


def test_quaternion_helpers():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = rng.normal(size=(20, 3))
    for i in range(20):
        x, y, zz, w = q[i]
        R = np.array([[1 - 2 * (y * y + zz * zz), 2 * (x * y - zz * w), 2 * (x * zz + y * w)],
                      [2 * (x * y + zz * w), 1 - 2 * (x * x + zz * zz), 2 * (y * zz - x * w)],
                      [2 * (x * zz - y * w), 2 * (y * zz + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(usd.quat_rotate(q[i], v[i]), R @ v[i], atol=1e-12)
    d = rng.normal(size=(20, 3))
    d = np.concatenate([d / np.linalg.norm(d, axis=1, keepdims=True), [[0, 0, -1.0]]])
    np.testing.assert_allclose(usd.quat_rotate(usd.quat_z_to(d), np.tile([0, 0, 1.0], (21, 1))),
                               d, atol=1e-12)


def _traj(T=30, done_at=None):
    k = np.arange(T + 1)
    yaw = 0.05 * k
    quat = np.stack([np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)], 1)
    base = np.stack([0.02 * k, np.zeros_like(yaw), np.full_like(yaw, 0.3)], 1)
    box = base + [0.5, 0, -0.1]
    joints = np.tile([0.1, 0.8, -1.5] * 4, (T + 1, 1)) + 0.3 * np.sin(0.3 * k)[:, None]
    seq = (k[1:] >= 12).astype(int)
    done = np.zeros((T, 1), bool)
    if done_at is not None:
        done[done_at] = True
    return metrics.Trajectories(
        dt=0.02, base_xy=base[1:, None, :2], box_xy=box[1:, None, :2],
        robot_inside=np.ones((T, 1), bool), box_inside=np.ones((T, 1), bool),
        seq_index=seq[:, None], fall=np.zeros((T, 1), bool), done=done,
        obstacle_contact=np.zeros((T, 1), bool), robot_cost_out=np.zeros((T, 1), bool),
        box_cost_out=np.zeros((T, 1), bool), base_xy0=base[:1, :2], box_xy0=box[:1, :2],
        detail_ids=np.array([0]),
        detail={"base_pos": base[:, None], "base_quat": quat[:, None], "box_pos": box[:, None],
                "box_quat": quat[:, None], "joint_pos": joints[:, None]})


CORRS = np.stack([rect_from_extents((1, 0), -1, 1, -0.5, 0.5),
                  rect_from_extents((0, 1), -0.5, 2, -1.5, -0.5)])
OBST = np.array([[0.5, 1.5, 0.6, 0.4, 0.5, 0.3]])


def test_usd_stage_round_trip(tmp_path):
    from pxr import Usd, UsdGeom

    tr = _traj()
    path = usd.write_usd(tmp_path / "ep.usda", tr, 0, CORRS, CORRS[:, 2], [1.0, 1.0], OBST, 0.4)
    assert path.stat().st_size > 10_000
    stage = Usd.Stage.Open(str(path))
    assert stage.GetTimeCodesPerSecond() == 50 and stage.GetEndTimeCode() == 30
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    trunk = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Robot/Trunk"))
    ops = trunk.GetOrderedXformOps()
    assert len(ops[0].GetTimeSamples()) == 31
    t7 = ops[0].Get(7)
    np.testing.assert_allclose([t7[0], t7[1], t7[2]], tr.detail["base_pos"][7, 0], atol=TOL)
    o7 = ops[1].Get(7)   # (w, x, y, z) = (cos 0.175, 0, 0, sin 0.175)
    np.testing.assert_allclose([o7.GetReal(), *o7.GetImaginary()],
                               [math.cos(0.175), 0, 0, math.sin(0.175)], atol=TOL)
    # FL foot sphere at time 9 = base + R(yaw) FK(q)
    foot = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Robot/Legs/FL_foot"))
    f9 = foot.GetOrderedXformOps()[0].Get(9)
    ref = usd.quat_rotate(tr.detail["base_quat"][9, 0],
                          usd.leg_points(tr.detail["joint_pos"][9, 0])[0, 3]) + \
        tr.detail["base_pos"][9, 0]
    np.testing.assert_allclose([f9[0], f9[1], f9[2]], ref, atol=TOL)
    for ln in usd.LEG_NAMES:
        for part in ("thigh", "calf"):
            assert stage.GetPrimAtPath(f"/World/Robot/Legs/{ln}_{part}").IsA(UsdGeom.Capsule)
    assert stage.GetPrimAtPath("/World/Obstacles/obstacle_0").IsA(UsdGeom.Cube)
    # the highlight of corridor 1 is hidden before the switch (recorded step 12 = time 13)
    vis = UsdGeom.Imageable(stage.GetPrimAtPath("/World/Corridors/corridor_1/active"))
    assert vis.ComputeVisibility(5) == "invisible" and vis.ComputeVisibility(20) == "inherited"
    vis0 = UsdGeom.Imageable(stage.GetPrimAtPath("/World/Corridors/corridor_0/active"))
    assert vis0.ComputeVisibility(5) == "inherited" and vis0.ComputeVisibility(20) == "invisible"
    # binary crate, and an episode cut at its done step (rows after it are a reset episode)
    b = usd.write_usd(tmp_path / "ep.usdc", _traj(done_at=9), 0, CORRS, CORRS[:, 2])
    assert Usd.Stage.Open(str(b)).GetEndTimeCode() == 9
    with pytest.raises(ValueError, match="detail_ids"):
        t = _traj()
        t.detail = {}
        usd.write_usd(tmp_path / "x.usda", t)


def _scene(tr):
    r, b, s = plots.trial_path(tr, 0)
    return plots.Scene(corridors=CORRS, local_goals=CORRS[:, 2], goal=np.array([1.0, 1.0]),
                       robot_xy=r, box_xy=b, seq_index=s, obstacles=OBST, title="t")


def _is_png(p):
    return p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


def test_plots_written(tmp_path):
    tr = _traj(done_at=20)
    r, b, s = plots.trial_path(tr, 0)
    # start row + recorded steps 0..19 (the done step 20 shows the reset state)
    assert len(r) == 21 and np.allclose(r[0], tr.base_xy0[0]) and s[-1] == 1
    sc = _scene(tr)
    assert _is_png(plots.plot_mission(sc, tmp_path / "m.png"))
    assert _is_png(plots.plot_trial(sc, tmp_path / "t.png"))
    assert _is_png(plots.plot_grid([sc, sc, sc, sc], tmp_path / "g.png", ncols=3))
    gif = plots.animate_topdown(sc, tmp_path / "a.gif", max_frames=8)
    with Image.open(gif) as im:
        # 21 rows, stride ceil(21 / 8) = 3 -> rows 0, 3, ..., 18 and the last row 20: 8 frames
        assert im.format == "GIF" and im.n_frames == 8
    with pytest.raises(ValueError, match="scenes"):
        plots.plot_grid([], tmp_path / "e.png")


def test_play_usd_without_usd_core_fails_before_running(tmp_path, monkeypatch, capsys):
    import sys

    from corridorpush.cli import main
    monkeypatch.setitem(sys.modules, "pxr", None)   # import pxr -> ImportError
    rc = main(["play", "--mission", "straight_gap", "--out", str(tmp_path / "p"), "--usd"])
    assert rc == 2
    assert "usd-core" in capsys.readouterr().err
    assert not (tmp_path / "p" / "straight_gap_pretrained_result.json").exists()


def test_learning_curve_from_progress_csv(tmp_path):
    from corridorpush.cli import main
    csv_path = tmp_path / "progress.csv"
    lines = ["iteration,wall_time,Episode/arrival,Episode/success"]
    lines += [f"{i},{6.0 * i},{'' if i % 5 == 0 else min(1.0, i / 50)},{i / 100}"
              for i in range(1, 60)]
    csv_path.write_text("\n".join(lines) + "\n")
    assert main(["curve", str(tmp_path)]) == 0
    png = tmp_path / "learning_curve.png"
    assert png.stat().st_size > 10_000 and Image.open(png).size[0] > 300
    (tmp_path / "bad.csv").write_text("iteration,wall_time\n1,2\n")
    assert main(["curve", str(tmp_path / "bad.csv")]) == 2
    with pytest.raises(ValueError, match="window"):
        plots.plot_learning_curve(csv_path, tmp_path / "x.png", window=0)
    # a run that logged falls gets a third curve
    fall_csv = tmp_path / "fall" / "progress.csv"
    fall_csv.parent.mkdir()
    fall_lines = [lines[0] + ",Episode/fall"] + [f"{ln},{0.5}" for ln in lines[1:]]
    fall_csv.write_text("\n".join(fall_lines) + "\n")
    with_fall = plots.plot_learning_curve(fall_csv, tmp_path / "fall.png")
    a = np.asarray(Image.open(png).convert("RGB"), dtype=np.int32)
    b = np.asarray(Image.open(with_fall).convert("RGB"), dtype=np.int32)
    assert a.shape == b.shape and np.abs(a - b).sum() > 1000
