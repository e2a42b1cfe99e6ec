"""``corridorpush evaluate`` and ``corridorpush play`` through the real Sim (CPU Warp, flat terrain,
zero policy, 4 envs, half-second episodes). Skipped until corridorpush/sim.py exists.

Both runs use 4 envs so MuJoCo Warp compiles its per-world-count kernel once."""

import json

import numpy as np
import torch
import pytest

pytest.importorskip("corridorpush.sim")

from corridorpush.evaluation import cli, harness, missions, protocol, usd  # noqa: E402

N = 4  # 1 trial x 2 sizes x 2 levels, and 4 mission repeats
FOOT_TOL = 0.005  # [m]: the Go2 foot sphere sits 2 mm behind the calf axis (go2_facts.json)


def test_evaluate_real_sim(tmp_path):
    out = tmp_path / "eval"
    cli.main(["evaluate", "--policy", "zero", "--trials", "1", "--sizes", "0.3", "0.5",
              "--levels", "1", "2", "--terrain", "flat", "--override", "episode_length_s=0.5",
              "--out", str(out), "--plot", "--plot-per-cell", "1", "--compare-paper"])
    data = json.loads((out / "results.json").read_text())["models"]["full"]
    assert data["meta"]["steps"] == 25 and data["meta"]["num_envs"] == N
    trials = data["trials"]
    assert len(trials) == N and len(data["cells"]) == 4
    for t in trials:
        # standing still for 0.5 s: the box stays >= 1 m from its goal, robot and box stay in C0
        assert t["trial_steps"] == 25 and not t["arrived"] and not t["success"]
        assert t["final_dist"] > 0.75 and t["max_seq_index"] == 0
        assert t["violation_steps"] == 0 and not t["fell"]
        # the Sim placed robot and box where the trial put them (checked in harness too)
    assert "(93.0)" in (out / "table.md").read_text()
    assert len(list((out / "plots").glob("*.png"))) == 5


def test_play_real_sim(tmp_path):
    out = tmp_path / "play"
    cli.main(["play", "--mission", "straight_gap", "--policy", "zero", "--repeats", str(N),
              "--episode-s", "0.5", "--out", str(out), "--usd"])
    data = json.loads((out / "straight_gap_full_result.json").read_text())
    assert len(data["runs"]) == N
    for r in data["runs"]:
        assert r["trial_steps"] == 25 and not r["arrived"]
        assert r["obstacle_contact_steps"] == 0 and r["violation_steps"] == 0
    m = missions.load_mission("straight_gap")
    assert np.allclose(data["corridors"], m.plan().corridors)
    assert (out / "straight_gap_full.usda").stat().st_size > 10_000
    assert (out / "straight_gap_full.png").stat().st_size > 10_000


def test_real_sim_takes_the_task_and_legs_match_feet():
    """The Sim holds what protocol.task_groups handed it; the USD legs (usd.leg_points of the
    recorded joint angles) put the feet where the Sim has them."""
    cfg = harness.eval_config("full", "flat")
    sim = harness.make_sim(cfg, N, "cpu", 1)
    ts = protocol.make_trials((0.3, 0.5), (1, 2), 1, seed=4, inside_fraction={1: 1.0, 2: 0.0})
    for ids, cors, lgs in protocol.task_groups(ts):
        sim.set_task(ids, cors, ts.goal[ids], local_goals=lgs, robot_pose=ts.robot_pose[ids],
                     box_pos=ts.box_pos[ids])
    obs = sim.reset()
    tv = {k: v.cpu().numpy() for k, v in sim.task_view.items()}
    # the active corridor as handed over, its vertex order rotated to the push direction
    # (obs.corridor_order = "push"): the same CCW polygon
    for got, want in zip(tv["corridor"], ts.corridors[:, 0]):
        k = int(np.argmin(np.linalg.norm(want - got[0], axis=1)))
        np.testing.assert_allclose(got, np.roll(want, -k, axis=0), atol=1e-5)
    np.testing.assert_allclose(tv["final_goal"], ts.goal, atol=1e-5)
    np.testing.assert_allclose(tv["local_goal"], ts.local_goals[:, 0], atol=1e-5)
    np.testing.assert_array_equal(tv["seq_len"], ts.seq_len)
    assert (tv["robot_inside"] == 1).all() and (tv["box_inside"] == 1).all()
    harness.check_spawn(sim, ts.robot_pose[:, :2], ts.box_pos)
    traj = harness.rollout(sim, harness.random_policy(N, seed=1), 20, detail_ids=[0, 3], obs=obs)
    d = traj.detail
    fk = usd.quat_rotate(d["base_quat"][-1][:, None, :].astype(np.float64),
                         usd.leg_points(d["joint_pos"][-1])[:, :, 3]) + d["base_pos"][-1][:, None]
    feet = sim.state.foot_pos.numpy()[[0, 3]]
    assert np.abs(fk - feet).max() < FOOT_TOL
    assert traj.box_size0 is not None and (traj.box_size0 > 0).all()


def test_evaluate_an_export_beside_its_checkpoint(tmp_path):
    """`corridorpush evaluate --checkpoint <export>`: the exported files run through their own
    runtimes (TorchScript, ONNX Runtime) and act like the checkpoint they came from; the config
    comes from the contract. Also a play run of the export folder."""
    from corridorpush.deploy import export
    from corridorpush.learn.checkpoint import pretrained_path

    ckpt = pretrained_path("full")
    assert not export.is_export(ckpt)             # full.json beside it is notes, not a contract
    out = tmp_path / "export"
    export.export_checkpoint(ckpt, out)
    assert export.is_export(out) and export.is_export(out / "policy.onnx")
    cfg = harness.checkpoint_config(out)
    assert cfg.to_dict() == harness.checkpoint_config(ckpt).to_dict()
    kw = dict(sizes=(0.4,), levels=(1, 2), trials=2, episode_s=1.0)
    ecfg = harness.eval_config(cfg, "flat")
    ref = harness.evaluate(harness.checkpoint_policy(ckpt), ecfg, **kw).trajectories
    ts = harness.checkpoint_policy(out / "policy.pt")
    assert ts.backend == "torchscript"
    got = harness.evaluate(ts, ecfg, **kw).trajectories
    assert np.allclose(got.box_xy, ref.box_xy, atol=1e-5)         # bit-equal seen (CPU)
    assert np.allclose(got.base_xy, ref.base_xy, atol=1e-5)
    assert np.abs(ref.base_xy[-1] - ref.base_xy[0]).max() > 0.05     # the robot walked
    onnx = harness.checkpoint_policy(out / "policy.onnx")
    if onnx.backend == "onnx":                   # onnxruntime installed ([dev] has it)
        # ONNX Runtime sums in another order: actions agree to float32 rounding (1.7e-5 on
        # actions of up to 19 seen), and a rollout follows the checkpoint's until contact
        # dynamics amplify the difference (iteration 3800 on CPU: 8e-7 m after 0.6 s, 8e-4 m
        # after 0.9 s; iteration 1594: 1.5e-6 m after 1 s), so the rollout is compared over
        # its first half second
        x = torch.randn(64, 690, generator=torch.Generator().manual_seed(0)) * 2
        a_ref, a_onnx = harness.checkpoint_policy(ckpt)(x), onnx(x)
        assert (a_onnx - a_ref).abs().max() <= 1e-5 * max(1.0, float(a_ref.abs().max()))
        got = harness.evaluate(onnx, ecfg, **kw).trajectories
        assert np.allclose(got.base_xy[:25], ref.base_xy[:25], atol=1e-5)
    res = cli.main(["play", "--mission", "straight_gap", "--checkpoint", f"exp={out}",
                    "--episode-s", "1", "--out", str(tmp_path / "play")])
    assert (tmp_path / "play" / "straight_gap_exp.png").is_file() and res == 0


def test_cli_silences_warps_info_lines(tmp_path):
    # Warp 1.19 reads wp.config.log_level (its `quiet` flag is gone): the CLI sets it to
    # warnings, so the main job prints no banner and no "Module ... load" line per kernel module
    import warp as wp

    from corridorpush.cli import main

    before = wp.config.log_level
    try:
        wp.config.log_level = wp.LOG_INFO
        assert main(["play", "--mission", "straight_gap", "--policy", "zero", "--repeats", str(N),
                     "--episode-s", "0.1", "--out", str(tmp_path / "p")]) == 0
        assert wp.config.log_level == wp.LOG_WARNING
    finally:
        wp.config.log_level = before
