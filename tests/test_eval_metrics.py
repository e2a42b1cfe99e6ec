"""Recording and scoring (corridorpush/evaluation/metrics.py): hand-made arrays and hand-made
trajectories fed through the Sim-shaped stand-in, the recorder and ``score`` (the real path)."""

import dataclasses

import numpy as np
import pytest
import torch

from corridorpush.config import SimConfig
from corridorpush.evaluation import harness, metrics
from corridorpush.evaluation.planner import rect_from_extents
from eval_stub_sim import StubSim

TOL = 1e-6  # metrics tolerance [s] / [m]: float32 positions, float64 scoring
DT = 0.02


def _traj(T, N, **kw):
    base = dict(dt=DT, base_xy=np.zeros((T, N, 2)), box_xy=np.zeros((T, N, 2)),
                robot_inside=np.ones((T, N), bool), box_inside=np.ones((T, N), bool),
                seq_index=np.zeros((T, N), int), fall=np.zeros((T, N), bool),
                done=np.zeros((T, N), bool), obstacle_contact=np.zeros((T, N), bool),
                robot_cost_out=np.zeros((T, N), bool), box_cost_out=np.zeros((T, N), bool),
                base_xy0=np.zeros((N, 2)), box_xy0=np.zeros((N, 2)))
    base.update(kw)
    return metrics.Trajectories(**base)


def test_score_hand_made_arrays():
    T, N = 5, 5
    tr = _traj(T, N)
    # box x per step for every env: distances to the goal (1, 0) are 0.8, 0.5, 0.2, 0.1, 0.0
    tr.box_xy[:, :, 0] = np.array([0.2, 0.5, 0.8, 0.9, 1.0])[:, None]
    tr.robot_inside[3, 1] = False           # env 1: robot outside at step 3
    tr.done[2, 2] = tr.fall[2, 2] = True    # env 2: falls at step 2 (its position there is reset)
    tr.done[1, 3] = tr.fall[1, 3] = True    # env 3: falls at step 1 with the box outside then
    tr.box_cost_out[1, 3] = True
    tr.box_inside[1:, 3] = False            # post-reset views: must not count twice
    tr.done[0, 4] = True                    # env 4: done at step 0; later rows at the goal
    tr.box_xy[1:, 4] = [1.0, 0.0]
    tr.obstacle_contact[[0, 4], 0] = True   # env 0 touches an obstacle at steps 0 and 4
    out = metrics.score(tr, np.tile([1.0, 0.0], (N, 1)), arrival_tolerance=0.25)
    # env 0: first step with dist <= 0.25 is t = 2 -> time (2 + 1) * 0.02 = 0.06 s, always inside
    # env 1: same arrival, one step outside -> 0.02 s, no success
    # env 2: states valid at t = 0, 1 only (dist 0.8, 0.5): no arrival; trial 3 steps; fell
    # env 3: valid at t = 0 only; the done step is outside by its cost -> 1 violation step
    # env 4: no valid state; trial of 1 step
    np.testing.assert_array_equal(out.arrived, [True, True, False, False, False])
    np.testing.assert_allclose(out.first_arrival_time[:2], [0.06, 0.06], atol=TOL)
    assert np.isnan(out.first_arrival_time[2:]).all()
    np.testing.assert_array_equal(out.success, [True, False, False, False, False])
    np.testing.assert_array_equal(out.violation_steps, [0, 1, 0, 1, 0])
    np.testing.assert_allclose(out.violation_time, [0, 0.02, 0, 0.02, 0], atol=TOL)
    np.testing.assert_array_equal(out.fell, [False, False, True, True, False])
    np.testing.assert_array_equal(out.trial_steps, [5, 5, 3, 2, 1])
    np.testing.assert_array_equal(out.obstacle_contact_steps, [2, 0, 0, 0, 0])
    np.testing.assert_allclose(out.final_dist[:4], [0.0, 0.0, 0.5, 0.8], atol=TOL)
    assert np.isinf(out.final_dist[4])
    s = metrics.summarize(out)
    # arrival 2/5 = 40 %, success 1/5 = 20 %, time mean 0.06, violation (0.02 + 0.02) / 5
    assert s["n"] == 5 and s["falls"] == 2
    assert abs(s["arrival_rate"] - 40.0) < TOL and abs(s["success_rate"] - 20.0) < TOL
    assert abs(s["time_mean"] - 0.06) < TOL and abs(s["violation_time_mean"] - 0.008) < TOL
    assert abs(s["obstacle_contact_rate"] - 20.0) < TOL
    assert metrics.summarize(out, [False, False, True, True, True])["time_mean"] is None
    assert out.row(2)["first_arrival_time"] is None  # JSON-ready


def test_score_bad_input():
    tr = _traj(3, 2)
    with pytest.raises(ValueError, match="arrival_tolerance"):
        metrics.score(tr, np.zeros((2, 2)), arrival_tolerance=0.0)
    with pytest.raises(ValueError, match="final_goal"):
        metrics.score(tr, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="mask"):
        metrics.summarize(metrics.score(tr, np.zeros((2, 2))), [False, False])
    with pytest.raises(ValueError, match="steps"):
        metrics.TrajectoryRecorder(2, 0, DT)
    with pytest.raises(ValueError, match="detail_ids"):
        metrics.TrajectoryRecorder(2, 5, DT, detail_ids=[2])


# ------------------------------------------------------------------ stand-in Sim, real code path
C_WIDE = rect_from_extents((1, 0), -1.0, 3.0, -0.5, 0.5)
C0 = rect_from_extents((1, 0), -1.0, 1.2, -0.5, 0.5)
C1_OK = rect_from_extents((1, 0), 0.2, 1.5, -0.5, 3.0)
C1_TIGHT = rect_from_extents((1, 0), 0.6, 1.5, -0.5, 3.0)


def _script(sim, k):
    """State after episode step k (1-based) of envs 0..4 (see test_rollout_through_stub)."""
    n = sim.num_envs
    box, rob = np.zeros((n, 2)), np.zeros((n, 2))
    fall = np.zeros(n, bool)
    # envs 0-2: box along +x at 0.05 m per step to x = 2, robot 0.5 m behind
    x = np.minimum(0.05 * k, 2.0)
    box[:3, 0], rob[:3, 0] = x[:3], x[:3] - 0.5
    rob[1, 1] = 0.7 if 10 <= k[1] <= 12 else 0.0   # env 1 steps out for k = 10, 11, 12
    fall[2] = k[2] == 20                             # env 2 falls at k = 20
    # envs 3-4: +x to (1, 0) by k = 20, then +y at 0.05 m per step, robot 0.5 m behind
    for e in (3, 4):
        if k[e] <= 20:
            box[e], rob[e] = (0.05 * k[e], 0.0), (0.05 * k[e] - 0.5, 0.0)
        else:
            y = min(0.05 * (k[e] - 20), 2.0)
            box[e], rob[e] = (1.0, y), (1.0, y - 0.5)
    return rob, box, fall, np.zeros(n)


def test_rollout_through_stub():
    cfg = dataclasses.replace(SimConfig(), episode_length_s=10.0)
    sim = StubSim(cfg, 5, script=_script)
    goals = np.array([[2.0, 0.0]] * 3 + [[1.0, 2.0]] * 2)
    for e in range(3):
        sim.set_task([e], C_WIDE[None], goals[[e]], robot_pose=[[-0.5, 0, 0]], box_pos=[[0, 0]])
    for e, c1 in ((3, C1_OK), (4, C1_TIGHT)):
        sim.set_task([e], np.stack([C0, c1])[None], goals[[e]],
                     local_goals=np.array([[[1.0, 0.0], [1.0, 2.0]]]), robot_pose=[[-0.5, 0, 0]],
                     box_pos=[[0, 0]])
    traj = harness.rollout(sim, harness.zero_policy(5), 70)
    out = metrics.score(traj, goals, 0.25)
    # envs 0, 1: |0.05 k - 2| <= 0.25 first at k = 35 -> 35 * 0.02 = 0.70 s
    # envs 3, 4: +y leg, |0.05 (k - 20) - 2| <= 0.25 first at k = 55 -> 1.10 s
    np.testing.assert_array_equal(out.arrived, [True, True, False, True, True])
    np.testing.assert_allclose(out.first_arrival_time[[0, 1, 3, 4]], [0.7, 0.7, 1.1, 1.1],
                               atol=TOL)
    # env 1: 3 steps out; env 4: the switch happens at k = 15 (box at 0.75, within 0.25 of
    # (1, 0)); from then C1_TIGHT (x >= 0.6) counts and the robot at 0.05 k - 0.5 is outside for
    # k = 15..20 -> 6 steps = 0.12 s; env 3's wider C1 holds the robot (x >= 0.2)
    np.testing.assert_array_equal(out.violation_steps, [0, 3, 0, 0, 6])
    np.testing.assert_array_equal(out.success, [True, False, False, True, False])
    np.testing.assert_array_equal(out.fell, [False, False, True, False, False])
    assert out.trial_steps[2] == 20 and out.trial_steps[0] == 70
    np.testing.assert_array_equal(out.max_seq_index, [0, 0, 0, 1, 1])
    # the recorder saw the switch at recorded step 14 (k = 15)
    np.testing.assert_array_equal(traj.seq_index[13:16, 3], [0, 1, 1])
    np.testing.assert_allclose(traj.box_xy0[:, 0], 0.0, atol=TOL)
    s = metrics.summarize(out)
    # arrival 4/5 = 80 %, success 2/5 = 40 %, time (0.7 + 0.7 + 1.1 + 1.1) / 4 = 0.9 s,
    # violation (0.06 + 0.12) / 5 = 0.036 s
    assert abs(s["arrival_rate"] - 80) < TOL and abs(s["success_rate"] - 40) < TOL
    assert abs(s["time_mean"] - 0.9) < TOL and abs(s["violation_time_mean"] - 0.036) < TOL


def test_recorder_detail_and_flags():
    cfg = dataclasses.replace(SimConfig(), episode_length_s=10.0)
    sim = StubSim(cfg, 5, script=_script)
    sim.set_task(np.arange(5), np.repeat(C_WIDE[None], 5, 0), np.tile([2.0, 0.0], (5, 1)),
                 robot_pose=np.tile([-0.5, 0, 0], (5, 1)), box_pos=np.zeros((5, 2)))
    traj = harness.rollout(sim, harness.zero_policy(5), 25, detail_ids=[1, 2])
    assert traj.detail["base_pos"].shape == (26, 2, 3)
    assert traj.detail["joint_pos"].shape == (26, 2, 12)
    # detail row k + 1 is recorded step k: env 1 at k = 10 (recorded 9) is at y = 0.7
    assert abs(traj.detail["base_pos"][10, 0, 1] - 0.7) < TOL
    np.testing.assert_allclose(traj.detail["base_pos"][1:, 0, :2], traj.base_xy[:, 1], atol=TOL)
    # env 1 outside for k = 10..12: cost flag and inside view agree on non-done steps
    np.testing.assert_array_equal(np.nonzero(~traj.robot_inside[:, 1])[0], [9, 10, 11])
    np.testing.assert_array_equal(traj.robot_cost_out[:, 1], ~traj.robot_inside[:, 1])
    assert traj.done[19, 2] and traj.fall[19, 2] and traj.done.sum() == 1
    assert traj.robot_inside.dtype == bool and traj.seq_index.dtype == np.int32


def test_policies_shapes_and_determinism():
    obs = torch.zeros((3, 690))
    assert torch.equal(harness.zero_policy(3)(obs), torch.zeros(3, 12))
    a1 = harness.random_policy(3, seed=1)(obs).clone()
    a2 = harness.random_policy(3, seed=1)(obs).clone()
    assert torch.equal(a1, a2) and a1.abs().max() <= 1.0 and a1.std() > 0.1
    sp = harness.scripted_policy(3, dt=0.02, period_s=0.5, amplitude=0.6)
    rows = torch.stack([sp(obs).clone() for _ in range(25)])
    # one period is 25 steps; at step 0 sin(0) = 0, at step 6 (phase 2 pi 6 / 25) the FL thigh is
    # 0.6 sin(1.508) = 0.5981 and the FR thigh its negative
    assert rows[0].abs().max() < TOL
    assert abs(rows[6, 0, 1].item() - 0.6 * np.sin(2 * np.pi * 6 / 25)) < 1e-5
    assert abs(rows[6, 0, 4].item() + rows[6, 0, 1].item()) < 1e-6
    with pytest.raises(ValueError, match="policy"):
        harness.make_policy("clever", 3)
    with pytest.raises(ValueError, match="checkpoint"):
        harness.checkpoint_policy("/nonexistent/model_1.pt")


class _Stream:
    def __init__(self, tty: bool):
        self.tty, self.text = tty, ""

    def isatty(self) -> bool:
        return self.tty

    def write(self, s: str) -> None:
        self.text += s

    def flush(self) -> None:
        pass


def test_progress_printer_terminal_and_log():
    from corridorpush.evaluation.report import progress_printer

    log = _Stream(tty=False)                  # a log: one line at each tenth, no carriage returns
    p = progress_printer("dogleg", log)
    for t in range(50, 1001, 50):
        p(t, 1000)
    lines = log.text.splitlines()
    assert "\r" not in log.text and len(lines) == 10
    assert lines[0] == "  dogleg: step 100/1000" and lines[-1] == "  dogleg: step 1000/1000"
    term = _Stream(tty=True)                  # a terminal: one line rewritten, ended at the end
    p = progress_printer("", term)
    p(50, 120)
    p(100, 120)
    p.finish()                                # a rollout that stopped early ends its line
    assert term.text == "\r  step 50/120\r  step 100/120\n"
    p(120, 120)
    assert term.text.endswith("\r  step 120/120\n")


def test_write_result_files_json_ready_and_markdown(tmp_path):
    import json
    import math

    from corridorpush.evaluation.report import write_result_files

    data = {"rows": [{"envs": np.int64(4), "full": np.float32(2.5), "spread": float("nan"),
                      "ms": np.array([1.0, math.inf])}], "device": "cpu"}
    paths = write_result_files(tmp_path / "new" / "dir", "bench", data, ["| a |", "|---|"])
    assert json.loads(paths["json"].read_text()) == {           # strict JSON: no NaN tokens
        "rows": [{"envs": 4, "full": 2.5, "spread": None, "ms": [1.0, None]}], "device": "cpu"}
    assert paths["md"].read_text() == "| a |\n|---|\n"
    only = write_result_files(tmp_path, "x", [1, 2])              # no markdown: JSON only
    assert set(only) == {"json"} and not (tmp_path / "x.md").exists()
    assert write_result_files(None, "x", {"a": 1}) == {}           # no --out: nothing written
