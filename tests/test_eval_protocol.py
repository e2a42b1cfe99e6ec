"""Table XI trial generation (protocol.py) and the batch evaluation (harness.py, cli evaluate)
against the Sim-shaped stand-in."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from corridorpush.evaluation import cli, harness, protocol
from corridorpush.evaluation.planner import edge_distances, is_ccw_convex, points_inside
from eval_stub_sim import factory

TOL = 1e-9  # protocol tolerance [m]: float64 geometry throughout


def test_trial_geometry_holds_for_every_trial():
    ts = protocol.make_trials((0.3, 0.5), (1, 2), 60, seed=3)
    assert len(ts) == 240 and ts.cells == [(0.3, 1), (0.3, 2), (0.5, 1), (0.5, 2)]
    np.testing.assert_array_equal(np.bincount(ts.cell), [60] * 4)
    robot, box, goal = ts.robot_pose[:, :2], ts.box_pos, ts.goal
    np.testing.assert_allclose(np.linalg.norm(box - robot, axis=1), 1.5, atol=TOL)
    d = np.linalg.norm(goal - box, axis=1)
    assert d.min() >= 1.0 - TOL and d.max() <= 4.0 + TOL
    # centred: the middle of the bounding box of robot, box and goal is the env origin
    pts = np.stack([robot, box, goal], 1)
    np.testing.assert_allclose(pts.min(1) + pts.max(1), 0.0, atol=1e-9)
    for i in range(len(ts)):
        c0, size = ts.corridors[i, 0], ts.size[i]
        assert is_ccw_convex(c0) and is_ccw_convex(ts.corridors[i, 1])
        # robot and box at least Size inside every edge of C0
        assert edge_distances(robot[i], c0).max() <= -size + 1e-9
        assert edge_distances(box[i], c0).max() <= -size + 1e-9
        assert bool(points_inside(goal[i], c0)) == bool(ts.goal_inside[i])
        if ts.goal_inside[i]:
            assert ts.seq_len[i] == 1 and np.allclose(ts.local_goals[i, 0], goal[i])
            continue
        assert ts.seq_len[i] == 2
        g0, c1 = ts.local_goals[i, 0], ts.corridors[i, 1]
        # g0 is box_half = 0.3 m inside C0 (C0 is >= 2 Size + 1.5 m wide along one axis, but its
        # narrow side may be < 0.6 m: then g0 sits on that side's middle line)
        assert edge_distances(g0, c0).max() <= -min(0.3, size) + 1e-9
        # g0 and the goal are at least Size inside C1: the chain overlaps around g0
        assert edge_distances(g0, c1).max() <= -size + 1e-9
        assert edge_distances(goal[i], c1).max() <= -size + 1e-9
        np.testing.assert_allclose(ts.local_goals[i, 1], goal[i], atol=TOL)


def test_nearest_inside_hand_cases():
    ext = (0.0, 4.0, 0.0, 2.0)  # [0, 4] x [0, 2] in the x-axis frame
    # (6, 1): clamp x to [0.3, 3.7] -> 3.7, y 1 stays
    np.testing.assert_allclose(protocol.nearest_inside(ext, (1, 0), np.array([6.0, 1.0]), 0.3),
                               [3.7, 1.0], atol=TOL)
    np.testing.assert_allclose(protocol.nearest_inside(ext, (1, 0), np.array([-1.0, -1.0]), 0.3),
                               [0.3, 0.3], atol=TOL)
    # the y side is 2 m; an inset of 1.5 leaves [1.5, 0.5]: empty, so the middle 1.0
    np.testing.assert_allclose(protocol.nearest_inside(ext, (1, 0), np.array([2.0, 5.0]), 1.5),
                               [2.0, 1.0], atol=TOL)
    # frame rotated by 90 deg: axis d = +y, n = -x; point (-1, 6) -> a = 6, b = 1
    # clamp a to [0.3, 3.7] = 3.7, b stays 1 -> 3.7 d + 1 n = (-1, 3.7)
    np.testing.assert_allclose(protocol.nearest_inside(ext, (0, 1), np.array([-1.0, 6.0]), 0.3),
                               [-1.0, 3.7], atol=TOL)


def test_level_goal_ratio_within_sampling_error():
    n = 1500
    ts = protocol.make_trials((0.4,), (1, 2), n, seed=11)
    for level, p in ((1, 0.95), (2, 0.10)):
        share = ts.goal_inside[ts.level == level].mean()
        # 4 standard errors of a binomial share: p = 0.95 -> 0.0225, p = 0.10 -> 0.031
        assert abs(share - p) <= 4 * math.sqrt(p * (1 - p) / n), (level, share)


def test_seeded_and_bad_input():
    a = protocol.make_trials((0.3,), (1,), 10, seed=5)
    b = protocol.make_trials((0.3,), (1,), 10, seed=5)
    c = protocol.make_trials((0.3,), (1,), 10, seed=6)
    np.testing.assert_array_equal(a.corridors, b.corridors)
    assert not np.allclose(a.goal, c.goal)
    with pytest.raises(ValueError, match="levels"):
        protocol.make_trials((0.3,), (3,), 10)
    with pytest.raises(ValueError, match="trials"):
        protocol.make_trials((0.3,), (1,), 0)
    for bad in (1.5, True, "3"):   # refused, not truncated to an int
        with pytest.raises(ValueError, match=r"trials must be an integer in \[1, 100000\]"):
            protocol.check_trials(bad)
    with pytest.raises(ValueError, match=r"sizes\[\]"):
        protocol.make_trials((-0.1,), (1,), 3)
    with pytest.raises(ValueError, match="goal_distance"):
        protocol.make_trials((0.3,), (1,), 3, goal_distance=(2.0, 1.0))
    with pytest.raises(ValueError, match=r"seed = -5 is outside the allowed range \[0, 2\*\*31\)"):
        protocol.make_trials((0.3,), (1,), 3, seed=-5)
    groups = protocol.task_groups(protocol.make_trials((0.3,), (2,), 30, seed=1))
    assert [g[1].shape[1] for g in groups] == sorted(g[1].shape[1] for g in groups)
    assert sum(len(g[0]) for g in groups) == 30 and all(g[1].shape[2:] == (4, 2) for g in groups)


def _oracle(sim, k):
    """Push the box along box spawn -> local goals at 0.05 m per step; robot on the box."""
    n = sim.num_envs
    out = np.zeros((n, 2))
    for e in range(n):
        sl = int(sim.task_view["seq_len"][e])
        way = np.concatenate([sim.spawn_box[e][None], sim.goals[e, :sl]])
        s = 0.05 * k[e]
        for a, b in zip(way[:-1], way[1:]):
            seg = np.linalg.norm(b - a)
            if s <= seg:
                out[e] = a + (b - a) * s / max(seg, 1e-12)
                break
            s -= seg
        else:
            out[e] = way[-1]
    return out, out, np.zeros(n, bool), np.zeros(n)


def test_evaluate_one_batch_and_oracle_succeeds():
    """An oracle that follows the corridor sequence succeeds in every trial: the protocol's
    corridors and local goals are consistent with the Sim's switching rule."""
    held = []
    cfg = harness.eval_config("full", "flat")
    res = harness.evaluate(harness.zero_policy(40), cfg, (0.3, 0.5), (1, 2), 10, seed=2,
                           episode_s=4.0, sim_factory=factory(_oracle, held))
    sim = held[0]
    assert sim.num_envs == 40 and len(held) == 1           # one batch for all cells
    assert sim.cfg.episode_length_s > 4.0                  # no time-out inside the horizon
    assert sorted(np.concatenate(sim.set_task_calls).tolist()) == list(range(40))
    assert res.trajectories.steps == 200                    # 4 s / 0.02 s
    assert [(c["size"], c["level"], c["n"]) for c in res.cells] == \
        [(0.3, 1, 10), (0.3, 2, 10), (0.5, 1, 10), (0.5, 2, 10)]
    assert res.outcomes.success.all() and res.outcomes.violation_steps.sum() == 0
    two = res.trials.seq_len == 2
    assert two.any() and (res.outcomes.max_seq_index[two] == 1).all()
    # time: path length / (0.05 m per 0.02 s) up to the tolerance, so below length / 2.5 m/s
    length = np.linalg.norm(res.trials.local_goals[:, 0] - res.trials.box_pos, axis=1) + \
        np.where(two, np.linalg.norm(res.trials.goal - res.trials.local_goals[:, 0], axis=1), 0)
    assert (res.outcomes.first_arrival_time <= length / 2.5 + 1e-6).all()
    # a still robot and box: no arrival (goals are >= 1 m away), spawn inside: no violation
    res0 = harness.evaluate(harness.zero_policy(40), cfg, (0.3, 0.5), (1, 2), 10, seed=2,
                            episode_s=1.0, sim_factory=factory(None))
    assert not res0.outcomes.arrived.any() and res0.outcomes.violation_steps.sum() == 0
    with pytest.raises(ValueError, match="episode_s"):
        harness.evaluate(harness.zero_policy(4), cfg, (0.3,), (1,), 4, episode_s=0.0,
                         sim_factory=factory(None))
    # a bad tolerance is refused before any Sim is built, not after the rollout
    built = []
    for tol in (-1.0, 0.0, 6.0):
        with pytest.raises(ValueError, match=r"arrival_tolerance = .* allowed range \(0, 5\] m"):
            harness.evaluate(harness.zero_policy(4), cfg, (0.3,), (1,), 4, episode_s=1.0,
                             arrival_tolerance=tol, sim_factory=factory(None, built))
    assert built == []


def test_cli_evaluate_writes_table_json_plots(tmp_path, monkeypatch):
    monkeypatch.setattr(harness, "make_sim", factory(_oracle))
    out = tmp_path / "eval"
    cli.main(["evaluate", "--policy", "zero", "--preset", "full", "noc", "--trials", "3",
              "--sizes", "0.3", "0.4", "--levels", "1", "2", "--episode-s", "4", "--out",
              str(out), "--plot", "--plot-per-cell", "1", "--compare-paper", "--terrain", "flat"])
    table = (out / "table.md").read_text()
    assert "| Arrival (%) | 0.3 | 100.0 (93.0) | 100.0 (78.7) |" in table
    assert "Level 2 noc" in table and "Success (%)" in table and "Falls (%)" in table
    data = json.loads((out / "results.json").read_text())
    assert set(data["models"]) == {"full", "noc"}
    trials = data["models"]["full"]["trials"]
    assert len(trials) == 12 and all(t["success"] for t in trials)
    assert {t["cell"] for t in trials} == {0, 1, 2, 3}
    pngs = sorted((out / "plots").glob("*.png"))
    assert len(pngs) == 2 * 4 + 1 and all(p.stat().st_size > 10_000 for p in pngs)
    # the goal-angle breakdown follows Table XI: the oracle arrives in every bin it has trials in
    assert "**By goal angle**" in table and "| Angle (deg) | full | noc |" in table
    rows = [ln for ln in table.splitlines() if ln.startswith("| 0-45 ") or ln.startswith("| 135-")]
    assert len(rows) == 2 and all("100.0 / 100.0" in r or "| - |" in r for r in rows)


def test_goal_angles_and_angle_table_hand_worked():
    import types

    from corridorpush.evaluation import report
    # robot at the origin, box 1.5 m along +x; goals ahead, to the side, behind, 30 deg off
    goal = np.array([[3.5, 0.0], [1.5, 2.0], [-1.0, 0.0], [1.5 + math.cos(math.pi / 6),
                                                            math.sin(math.pi / 6)]])
    trials = types.SimpleNamespace(robot_pose=np.zeros((4, 3)), box_pos=np.tile([1.5, 0.0], (4, 1)),
                                   goal=goal)
    np.testing.assert_allclose(report.goal_angles(trials), [0.0, 90.0, 180.0, 30.0], atol=1e-9)
    out = types.SimpleNamespace(arrived=np.array([True, True, False, False]),
                                success=np.array([True, False, False, False]),
                                first_arrival_time=np.array([4.0, 6.0, np.nan, np.nan]))
    table = report.angle_table({"m": types.SimpleNamespace(trials=trials, outcomes=out)})
    # 0-45: the trials at 0 and 30 deg, one arrived (4 s) with success; 90-135: the one at 90
    # deg, arrived without success; 135-180 holds 180 deg itself; 45-90 is empty
    assert "| 0-45 | 50.0 / 50.0 / 4.00 (2) |" in table
    assert "| 45-90 | - |" in table
    assert "| 90-135 | 100.0 / 0.0 / 6.00 (1) |" in table
    assert "| 135-180 | 0.0 / 0.0 / - (1) |" in table
    with pytest.raises(ValueError, match="bins"):
        report.angle_table({"m": types.SimpleNamespace(trials=trials, outcomes=out)},
                           bins=(0, 90, 45))


def saved_results(trials, arrived, success, first_arrival, box_sizes):
    """One model's results as the breakdown tables read them (report.load_results' shape)."""
    import types
    out = types.SimpleNamespace(arrived=np.array(arrived), success=np.array(success),
                                first_arrival_time=np.array(first_arrival, float))
    return types.SimpleNamespace(trials=trials, outcomes=out,
                                 trajectories=types.SimpleNamespace(box_size0=box_sizes))


def test_distance_and_box_size_tables_hand_worked():
    import types

    from corridorpush.evaluation import report
    # box at the origin; goals 1.5, 2.5, 4.0 (the last bin holds its upper edge) and 3.2 m away
    goal = np.array([[1.5, 0.0], [0.0, 2.5], [-4.0, 0.0], [0.0, -3.2]])
    trials = types.SimpleNamespace(robot_pose=np.tile([-1.5, 0.0, 0.0], (4, 1)),
                                   box_pos=np.zeros((4, 2)), goal=goal)
    np.testing.assert_allclose(report.goal_distances(trials), [1.5, 2.5, 4.0, 3.2], atol=1e-12)
    sizes = np.array([[0.25] * 3, [0.5] * 3, [0.55] * 3, [0.6] * 3])
    res = saved_results(trials, [True, True, True, False], [True, True, False, False],
                        [3.0, 5.0, 9.0, np.nan], sizes)
    out = res.outcomes
    dist = report.distance_table({"m": res})
    assert "**By goal distance**" in dist and "| Box->goal (m) | m |" in dist
    assert "| 1.0-2.0 | 100.0 / 100.0 / 3.00 (1) |" in dist
    assert "| 2.0-3.0 | 100.0 / 100.0 / 5.00 (1) |" in dist
    assert "| 3.0-4.0 | 50.0 / 0.0 / 9.00 (2) |" in dist
    box = report.box_size_table({"m": res})
    assert "| 0.20-0.33 | 100.0 / 100.0 / 3.00 (1) |" in box
    assert "| 0.33-0.47 | - |" in box
    assert "| 0.47-0.60 | 66.7 / 33.3 / 7.00 (3) |" in box
    # no box sizes recorded: no box-size table, the others still written
    bare = types.SimpleNamespace(trials=trials, outcomes=out,
                                 trajectories=types.SimpleNamespace(box_size0=None))
    assert report.box_size_table({"m": bare}) is None
    text = report.breakdowns({"m": bare})
    assert "**By goal angle**" in text and "**By goal distance**" in text \
        and "box size" not in text
    with pytest.raises(ValueError, match="bins"):
        report.breakdown_table({"m": res}, {"m": [1.0] * 4}, (2.0,), "x", "X")


def test_stance_room_and_table_hand_worked():
    """The pushing stance (box - (half + 0.15 m) towards the local goal) in a 4 x 2 m corridor:
    deep inside, near the rear edge, outside the far edge behind the box, near the lower edge."""
    import types

    from corridorpush.evaluation import report
    c0 = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0]])        # CCW
    box = np.array([[2.0, 1.0], [0.55, 1.0], [3.7, 1.0], [2.0, 0.4]])
    g0 = np.array([[3.5, 1.0], [3.0, 1.0], [1.0, 1.0], [2.0, 1.8]])
    trials = types.SimpleNamespace(robot_pose=np.zeros((4, 3)), box_pos=box, goal=g0,
                                   corridors=np.tile(c0, (4, 2, 1, 1)),
                                   local_goals=np.stack([g0, g0], axis=1))
    sizes = np.full((4, 3), 0.4)                                             # half 0.2 m
    # stances at x = 1.65 (1.0 m from the edges y = 0 and 2), x = 0.2, x = 4.05, y = 0.05
    np.testing.assert_allclose(report.stance_room(trials, sizes), [1.0, 0.2, -0.05, 0.05],
                               atol=1e-12)
    np.testing.assert_allclose(report.stance_room(trials, sizes, offset=0.3)[:2], [1.0, 0.05],
                               atol=1e-12)
    res = saved_results(trials, [True, True, False, True], [True, False, False, False],
                        [4.0, 8.0, np.nan, 6.0], sizes)
    out = res.outcomes
    lines = report.stance_table({"m": res}).splitlines()
    assert lines[0].startswith("**By push-stance room**") and lines[2] == "| Room (m) | m |"
    assert lines[4:] == ["| < 0.0 | 0.0 / 0.0 / - (1) |", "| 0.0-0.1 | 100.0 / 0.0 / 6.00 (1) |",
                         "| 0.1-0.3 | 100.0 / 0.0 / 8.00 (1) |",
                         "| >= 0.3 | 100.0 / 100.0 / 4.00 (1) |"]
    # results without corridors (older files) have no such table; the others are still written
    bare = types.SimpleNamespace(trials=types.SimpleNamespace(
        robot_pose=trials.robot_pose, box_pos=box, goal=g0), outcomes=out,
        trajectories=types.SimpleNamespace(box_size0=sizes))
    assert report.stance_table({"m": bare}) is None
    assert "push-stance" not in report.breakdowns({"m": bare})


def test_paired_table_counts_gains_and_losses_on_the_same_trials():
    """Two models on the same four trials: the second gains one success and loses none, gains
    an arrival and loses one; the exact sign test of 9 gained / 1 lost is 2 * 11 / 1024."""
    import types

    from corridorpush.evaluation import report
    trials = types.SimpleNamespace(robot_pose=np.zeros((4, 3)), box_pos=np.ones((4, 2)),
                                   goal=np.tile([3.0, 1.0], (4, 1)))
    a = saved_results(trials, [True, True, False, True], [True, False, False, False],
                      [4.0, 6.0, np.nan, 9.0], None)
    b = saved_results(trials, [True, True, True, False], [True, True, False, False],
                      [4.5, 5.0, 7.0, np.nan], None)
    lines = report.paired_table({"old": a, "new": b}).splitlines()
    assert lines[0].startswith("**Paired against old** (the same 4 trials")
    assert lines[4] == "| old | 25.0 | - | - | 75.0 | - | - |"
    assert lines[5] == "| new | 50.0 | 1 / 0 | 1 | 75.0 | 1 / 1 | 1 |"
    assert report.sign_test_p(9, 1) == pytest.approx(22 / 1024)
    assert report.sign_test_p(1, 9) == report.sign_test_p(9, 1)
    assert report.sign_test_p(0, 0) == 1.0 and report.sign_test_p(0, 12) < 0.001
    # more discordant trials than a float's exponent holds (2 ** 1100): still exact
    assert report.sign_test_p(550, 550) == 1.0 and 0 <= report.sign_test_p(1, 1099) < 1e-300
    with pytest.raises(ValueError, match="gained = -1"):
        report.sign_test_p(-1, 3)
    # one model, or models on other trials: no paired table (and none in the breakdowns)
    assert report.paired_table({"old": a}) is None
    moved = types.SimpleNamespace(robot_pose=trials.robot_pose, box_pos=trials.box_pos + 0.5,
                                  goal=trials.goal)
    c = saved_results(moved, [True] * 4, [True] * 4, [4.0] * 4, None)
    assert report.paired_table({"old": a, "other": c}) is None
    assert "**Paired against old**" in report.breakdowns({"old": a, "new": b})


def test_report_command_sets_saved_evaluations_side_by_side(tmp_path):
    """`corridorpush report a.json b.json`: the models of both files, paired against the first
    (a copy of the same evaluation: no trial gained or lost); --models picks and orders them."""
    import gzip
    import json

    from corridorpush.cli import run
    sample = Path(__file__).resolve().parents[1] / "docs" / "sample_eval"
    with gzip.open(sample / "results_s29.json.gz", "rt") as f:
        data = json.load(f)
    (model,) = data["models"].values()
    for name in ("a", "b"):
        (tmp_path / f"{name}.json").write_text(json.dumps({"meta": {}, "models": {name: model}}))
    a, b, out = str(tmp_path / "a.json"), str(tmp_path / "b.json"), tmp_path / "t.md"

    def report(*args):
        assert run(["report", *args, "--out", str(out)]) == 0
        return out.read_text()

    text = report(a, b)
    assert "| Metric | Size | Level 1 a | Level 1 b | Level 2 a | Level 2 b |" in text
    paired = text.split("**Paired against a** (the same 1296 trials")[1].splitlines()
    assert paired[4].startswith("| a | 74.8 | - | - |")
    assert paired[5].startswith("| b | 74.8 | ") and paired[5].count("| 0 / 0 | 1 |") == 2
    assert "**Paired against b**" in report(a, b, "--models", "b", "a")
    assert "**Paired" not in report(a, b, "--models", "b")
    with pytest.raises(ValueError, match="model 'a' is in both"):
        run(["report", a, a])
    with pytest.raises(ValueError, match=r"--models = \['c'\]: each name once"):
        run(["report", a, b, "--models", "c"])


def _fake_checkpoint(path, cfg):
    """A checkpoint in the learner's format (learn/checkpoint.py REQUIRED_KEYS), fresh weights."""
    import torch

    from corridorpush.config import TrainConfig
    from corridorpush.learn import checkpoint as ck
    from corridorpush.learn.modules import ActorCritic

    torch.manual_seed(0)
    d = {k: None for k in ck.REQUIRED_KEYS}
    d.update(format=ck.FORMAT, version=ck.VERSION, iteration=3,
             policy=ActorCritic(690, 138, 12).state_dict(),
             configs={"train": TrainConfig().to_dict(), "sim": cfg.to_dict(), "extra": {}},
             dims={"num_actor_obs": 690, "num_critic_obs": 138, "num_actions": 12,
                   "num_costs": 5})
    torch.save(d, path)


def test_checkpoint_model_uses_its_config(tmp_path, monkeypatch):
    import torch

    from corridorpush.config import noc

    ckpt = tmp_path / "run" / "model_3.pt"
    ckpt.parent.mkdir()
    _fake_checkpoint(ckpt, noc())
    with pytest.raises(ValueError, match="model_latest"):
        harness.checkpoint_policy(ckpt.parent)             # a run folder needs model_latest.pt
    act = harness.checkpoint_policy(ckpt)
    a = act(torch.zeros(3, 690))
    assert a.shape == (3, 12) and torch.isfinite(a).all() and not a.requires_grad
    assert harness.checkpoint_config(ckpt).obs.corridor_obs is False
    monkeypatch.setattr(harness, "make_sim", factory(None))
    out = tmp_path / "eval"
    cli.main(["evaluate", "--checkpoint", f"NoC={ckpt}", "--trials", "2", "--sizes", "0.3",
              "--levels", "2", "--episode-s", "0.2", "--out", str(out), "--compare-paper"])
    model = json.loads((out / "results.json").read_text())["models"]["NoC"]
    cfg = model["meta"]["sim_config"]
    # the checkpoint's NoC config, with the evaluation's terrain and no pushes
    assert cfg["obs"]["corridor_obs"] is False and cfg["terrain"]["kind"] == "mixed"
    assert cfg["rand"]["push_velocity"] == [0.0, 0.0]
    assert "| Success (%) | 0.3 | 0.0 (19.0) |" in (out / "table.md").read_text()


def test_protocol_knobs_change_one_thing_at_a_time():
    """goal_bearing and corridor_axis (bench/protocol_probe.py) keep every other draw: robot,
    box and yaw are the same; goal_bearing bounds the box->goal direction about robot->box;
    corridor_axis='push' turns C0 onto the box->goal line; the defaults are the paper's."""
    import math

    base = protocol.make_trials((0.4,), (1,), 64, seed=5, inside_fraction={1: 1.0})
    again = protocol.make_trials((0.4,), (1,), 64, seed=5, inside_fraction={1: 1.0},
                                 goal_bearing=math.pi, corridor_axis="random")
    np.testing.assert_array_equal(base.corridors, again.corridors)
    near = protocol.make_trials((0.4,), (1,), 64, seed=5, inside_fraction={1: 1.0},
                                goal_bearing=math.pi / 4)
    push = protocol.make_trials((0.4,), (1,), 64, seed=5, inside_fraction={1: 1.0},
                                corridor_axis="push")
    for ts in (near, push):
        np.testing.assert_allclose(ts.robot_pose[:, 2], base.robot_pose[:, 2])
    rel = lambda ts: ts.box_pos - ts.robot_pose[:, :2]  # noqa: E731
    np.testing.assert_allclose(rel(near), rel(base), atol=1e-9)
    a = rel(near)
    g = near.goal - near.box_pos
    ang = np.arctan2(a[:, 0] * g[:, 1] - a[:, 1] * g[:, 0], (a * g).sum(1))
    assert np.abs(ang).max() <= math.pi / 4 + 1e-9
    assert np.abs(np.arctan2(*(base.goal - base.box_pos).T[::-1]) -
                  np.arctan2(*a.T[::-1])).max() > math.pi / 2   # the paper's: any direction
    e0 = push.corridors[:, 0, 1] - push.corridors[:, 0, 0]        # C0's first edge = its axis
    d = push.goal - push.box_pos
    cross = e0[:, 0] * d[:, 1] - e0[:, 1] * d[:, 0]
    np.testing.assert_allclose(cross / (np.linalg.norm(e0, axis=1) * np.linalg.norm(d, axis=1)),
                               0.0, atol=1e-6)
    with pytest.raises(ValueError, match="corridor_axis"):
        protocol.make_trials((0.4,), (1,), 4, corridor_axis="diagonal")
    with pytest.raises(ValueError, match="goal_bearing"):
        protocol.make_trials((0.4,), (1,), 4, goal_bearing=4.0)


def test_report_command_tabulates_a_saved_evaluation_again(tmp_path):
    """`corridorpush report` on session 29's saved evaluation (1 296 trials) writes the table that
    `evaluate` wrote then, word for word, followed by the distance and box-size breakdowns, whose
    bins hold every trial once; the folder `evaluate --out` wrote reads as its results.json."""
    import gzip
    import re

    from corridorpush.cli import run
    sample = Path(__file__).resolve().parents[1] / "docs" / "sample_eval"
    out = tmp_path / "again.md"
    assert run(["report", str(sample / "results_s29.json.gz"), "--compare-paper",
                "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith((sample / "table_s29.md").read_text())
    for head, bins in (("**By goal distance**", 3), ("**By box size**", 3),
                       ("**By push-stance room**", 4)):
        part = text.split(head)[1].split("**By")[0]
        counts = [int(c) for c in re.findall(r"\((\d+)\) \|", part)]
        assert len(counts) == bins and sum(counts) == 1296
    with pytest.raises(ValueError, match="results = .*no such file"):
        run(["report", str(tmp_path / "missing.json")])
    folder = tmp_path / "evaluated"          # what `evaluate --out evaluated` leaves
    folder.mkdir()
    with pytest.raises(ValueError, match="evaluated/results.json': no such file"):
        run(["report", str(folder)])
    (folder / "results.json").write_bytes(gzip.decompress((sample / "results_s29.json.gz")
                                                          .read_bytes()))
    assert run(["report", str(folder), "--compare-paper", "--out", str(out)]) == 0
    assert out.read_text() == text
    bad = tmp_path / "bad.json"
    bad.write_text('{"cells": []}')
    with pytest.raises(ValueError, match="not a results file"):
        run(["report", str(bad)])


def test_compare_paper_column_follows_the_models_config():
    """--compare-paper puts the paper's Full / NoC / NoA beside a model whatever its name, read
    from the config its results carry; a config that is none of the paper's models gets "-"."""
    import dataclasses
    from types import SimpleNamespace

    from corridorpush.evaluation import report
    from corridorpush.presets import full, noa, noc, variant_of

    assert [variant_of(c()) for c in (full, noc, noa)] == ["full", "noc", "noa"]
    both = noa()
    both = dataclasses.replace(both, obs=dataclasses.replace(both.obs, corridor_obs=False))
    some = dataclasses.replace(full(), reward=dataclasses.replace(full().reward,
                                                                 r2_motion_obj=0.0))
    assert variant_of(both) is None and variant_of(some) is None
    cell = {"size": 0.3, "level": 2, "n": 10, "success_rate": 50.0, "arrival_rate": 60.0,
            "time_mean": 5.0, "violation_time_mean": 0.0, "fall_rate": 0.0}
    models = {name: SimpleNamespace(cells=[cell], meta={"sim_config": cfg.to_dict()})
              for name, cfg in (("mine", noc()), ("odd", some), ("full", noc()))}
    models["bare"] = SimpleNamespace(cells=[cell], meta={})
    old_layout = {**full().to_dict(), "field_of_an_older_version": 1}
    paper = report.paper_models_of({**models, "old": SimpleNamespace(
        cells=[cell], meta={"sim_config": old_layout})})
    assert paper.pop("old") is None          # still tabulated, without the paper's numbers
    assert paper == {"mine": "noc", "odd": None, "full": "full", "bare": None}
    row = [ln for ln in report.markdown_table({k: m.cells for k, m in models.items()}, True,
                                              paper_models=paper).splitlines()
           if ln.startswith("| Success")][0]
    # the paper's Level-2 success at 0.3 m: NoC 19.0 %, Full 81.9 % (a name full/noc/noa wins)
    assert row.split(" | ")[2:] == ["50.0 (19.0)", "50.0 (-)", "50.0 (81.9)", "50.0 (-) |"]


def test_a_box_starting_at_its_local_goal_hands_over_with_the_robot_inside():
    """A two-corridor trial whose box starts within the switch tolerance of g0 switches to C1 at
    its first step, with the robot at its spawn: C1 then holds the spawn too, else no policy
    could win it. Only those trials change (same draws: robot, box, goal and C0 equal), and
    switch_tolerance=0 gives the trials of sessions 28-36 back."""
    old = protocol.make_trials((0.3, 0.4), (2,), 120, seed=0, switch_tolerance=0.0)
    new = protocol.make_trials((0.3, 0.4), (2,), 120, seed=0)
    for k in ("robot_pose", "box_pos", "goal", "seq_len", "local_goals"):
        np.testing.assert_array_equal(getattr(old, k), getattr(new, k))
    np.testing.assert_array_equal(old.corridors[:, 0], new.corridors[:, 0])
    two = new.seq_len == 2
    near = two & (np.linalg.norm(new.local_goals[:, 0] - new.box_pos, axis=1) <= 0.25)
    assert 0 < near.sum() < two.sum()        # such trials occur (12 of 195 at 0.3 m, seed 0)
    changed = np.any(np.abs(old.corridors[:, 1] - new.corridors[:, 1]) > 1e-12, axis=(1, 2))
    assert not changed[~near].any()
    robot = new.robot_pose[:, :2]
    for i in np.flatnonzero(near):
        assert points_inside(robot[i], new.corridors[i, 1])
        assert points_inside(new.local_goals[i, 0], new.corridors[i, 1])
    assert not all(points_inside(robot[i], old.corridors[i, 1])
                   for i in np.flatnonzero(near))
    with pytest.raises(ValueError, match="switch_tolerance"):
        protocol.make_trials((0.3,), (2,), 3, switch_tolerance=-0.1)
