"""bench/walkround_losses.py: the walk-round trials a policy lost, sorted by what the box did,
on hand-made trials (each category, the angle cut, NaN and inf distances) and on a saved
evaluation of the shipped policy; how the robot moved, on hand-made paths; the path room round
the box, on hand-made corridors and the saved evaluation; bad input is refused by name."""

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from bench_module import load_bench

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "docs" / "sample_eval" / "results_s39.json.gz"


def _bench():
    return load_bench("walkround_losses")


def _model(goal_angle_deg, arrived, final_dist):
    """Robot at the origin facing the box at (1, 0); goals 2 m from the box at the given angles."""
    a = np.radians(np.asarray(goal_angle_deg, float))
    n = len(a)
    box = np.tile([1.0, 0.0], (n, 1))
    goal = box + 2.0 * np.stack([np.cos(a), np.sin(a)], axis=1)
    return SimpleNamespace(
        trials=SimpleNamespace(robot_pose=np.zeros((n, 3)), box_pos=box, goal=goal),
        outcomes=SimpleNamespace(arrived=np.asarray(arrived, bool),
                                 final_dist=None if final_dist is None
                                 else np.asarray(final_dist, float)))


def test_categories_and_angle_cut():
    wl = _bench()
    m = _model([170, 150, 140, 136, 160, 90, 10],
               [True, False, False, False, False, False, False],
               [0.1, 2.05, 2.6, 1.2, np.nan, 5.0, 5.0])
    out = wl.walkround_losses(m)
    # the last two are not walk rounds (90 and 10 degrees), whatever the box did
    assert out == {"trials": 5, "arrived": 1, "never_moved": 2, "pushed_farther": 1,
                   "closer_short": 1}
    # a wider cut takes the 90-degree trial in (pushed 3 m farther); a larger "moved" makes the
    # 0.6 m and 0.8 m changes count as not moved
    assert wl.walkround_losses(m, min_angle=80.0)["pushed_farther"] == 2
    assert wl.walkround_losses(m, moved=1.0)["never_moved"] == 4


def test_shipped_policy_saved_evaluation():
    wl = _bench()
    out = wl.walkround_losses(wl.load_results(SHIPPED)["full"])
    assert out == {"trials": 267, "arrived": 244, "never_moved": 13, "pushed_farther": 2,
                   "closer_short": 8}


def test_bad_input_is_refused_by_name(tmp_path, capsys):
    wl = _bench()
    m = _model([170], [False], [2.0])
    with pytest.raises(ValueError, match=r"min_angle = 180.0 is outside the allowed range"):
        wl.walkround_losses(m, min_angle=180.0)
    with pytest.raises(ValueError, match=r"moved = 0.0 is outside the allowed range"):
        wl.walkround_losses(m, moved=0.0)
    with pytest.raises(ValueError, match="no final_dist"):
        wl.walkround_losses(_model([170], [False], None))
    assert wl.main([f"x={SHIPPED}:nope"]) == 2
    assert "has no model 'nope'; it has" in capsys.readouterr().err
    assert wl.main([f"{SHIPPED}"]) == 2
    assert "must look like label=path" in capsys.readouterr().err
    assert wl.main([f"s={SHIPPED}:full", "--out", str(tmp_path)]) == 0
    assert "| s | 267 | 244 | 13 | 2 | 8 |" in (tmp_path / "walkround.md").read_text()


def test_approach_on_hand_made_paths():
    """Two walk rounds: robot at the origin, box at (1, 0), goal at (-1, 0) (180 degrees), so the
    pushing stance is on the box's far side at (1.4, 0) (half size 0.25 + 0.15 from its centre).
    One is won, its base walking round to the stance; one is lost with the box where it was, its
    base pacing at x 0-0.5 with its corridor cost on in 2 of its 4 steps."""
    wl = _bench()
    m = _model([180, 180], [True, False], [0.1, 2.0])
    m.trials.local_goals = m.trials.goal[:, None, :]          # one corridor: g0 is the goal
    won = np.array([[0.0, 0.0], [1.0, 0.6], [1.5, 0.05], [1.45, 0.0]])
    lost = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.0], [0.5, 0.0]])
    traj = SimpleNamespace(base_xy=np.stack([won, lost], axis=1),
                           box_xy=np.tile([1.0, 0.0], (4, 2, 1)),
                           box_xy0=np.tile([1.0, 0.0], (2, 1)),
                           box_size0=np.tile([0.5, 0.3, 0.3], (2, 1)),
                           robot_cost_out=np.array([[0, 0], [0, 1], [0, 1], [0, 0]], bool))
    out = wl.approach(m.trials, m.outcomes, traj)
    a, s = out["arrived"], out["never_moved"]
    assert a["n"] == s["n"] == 1
    assert a["near_stance"] == 1 and abs(a["stance_m"] - 0.05) < 1e-9
    assert s["near_stance"] == 0 and abs(s["stance_m"] - 0.9) < 1e-9
    assert abs(s["box_m"] - 0.5) < 1e-9 and abs(s["path_m"] - 1.5) < 1e-9
    assert s["cost_out_pct"] == 50.0 and a["cost_out_pct"] == 0.0
    # a fresh evaluation marks a trial with no valid step by inf: not moved, as NaN in a file
    m2 = _model([170], [False], [np.inf])
    assert wl.walkround_losses(m2)["never_moved"] == 1


def test_command_line_refusals(capsys):
    wl = _bench()
    assert wl.main([]) == 2
    assert "give results files" in capsys.readouterr().err
    assert wl.main(["--checkpoint", "x=/nonexistent.pt"]) == 2
    assert "--checkpoint x=/nonexistent.pt: no such file" in capsys.readouterr().err
    assert wl.main(["--checkpoint", "x=/nonexistent.pt", "--trials", "0"]) == 2
    assert "--trials = 0 is outside the allowed range [1, 1000]" in capsys.readouterr().err


def test_path_room_on_hand_made_corridors():
    """A box of half size 0.15 m at the origin, its stance at (-0.3, 0) on the far side from a
    robot at (1, 0); the base keeps 0.3 m from the box's centre, so it passes at y = +-0.3. In
    a corridor from y = -0.5 to 0.45 the best way round is below, 0.2 m from the edge (above:
    0.15); in one from -0.25 to 0.25 there is no way round; with the stance beside the robot the
    room is the depth along the straight line."""
    wl = _bench()

    def rect(y0, y1):
        return np.array([[-2.0, y0], [2.0, y0], [2.0, y1], [-2.0, y1]])      # CCW

    start, box, stance = np.array([1.0, 0.0]), np.zeros(2), np.array([-0.3, 0.0])
    room = wl.path_room(start, box, 0.15, stance, rect(-0.5, 0.45))
    assert abs(room - 0.2) < 0.03
    assert wl.path_room(start, box, 0.15, stance, rect(-0.25, 0.25)) == -np.inf
    assert abs(wl.path_room(start, box, 0.15, np.array([1.5, 0.1]), rect(-0.5, 0.45)) - 0.35) \
        < 0.03
    with pytest.raises(ValueError, match=r"res = 0.0 is outside the allowed range"):
        wl.path_room(start, box, 0.15, stance, rect(-0.5, 0.45), res=0.0)


def test_path_rooms_of_the_shipped_policy(tmp_path):
    """The saved evaluation's 267 walk rounds, each in one bin; the unmoved and arrived counts
    add up to walkround_losses'; the table is in walkround.md and the rooms in walkround.json."""
    wl = _bench()
    model = wl.load_results(SHIPPED)["full"]
    out = wl.path_rooms(model)
    counts = wl.walkround_losses(model)
    assert sum(out["trials"]) == len(out["rooms"]) == 267
    assert sum(out["never_moved"]) == counts["never_moved"] == 13
    assert sum(out["arrived"]) == counts["arrived"] == 244
    assert all(a + b <= n for a, b, n in zip(out["never_moved"], out["arrived"], out["trials"]))
    assert np.all(out["rooms"][np.isfinite(out["rooms"])] < 2.0)
    no_sizes = SimpleNamespace(trials=model.trials, outcomes=model.outcomes,
                               trajectories=SimpleNamespace(box_size0=None))
    assert wl.path_rooms(no_sizes) is None
    assert wl.main([f"s={SHIPPED}:full", "--out", str(tmp_path)]) == 0
    md = (tmp_path / "walkround.md").read_text()
    assert "| model | < 0.05 | 0.05-0.1 | 0.1-0.2 | 0.2-0.3 | >= 0.3 |" in md
    row = "| s | " + " | ".join(f"{a} / {b} / {n}" for a, b, n in
                                zip(out["never_moved"], out["arrived"], out["trials"])) + " |"
    assert row in md
    assert len(json.loads((tmp_path / "walkround.json").read_text())["path_rooms"]["s"]
               ["rooms"]) == 267
