"""Mission files (missions.py): format, validation, packaged copies, run_mission and
``corridorpush play`` against the Sim-shaped stand-in."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from corridorpush.evaluation import cli, harness, missions
from eval_stub_sim import factory

TOL = 1e-6  # missions tolerance [s] / [m]
EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "missions"
NAMES = ("straight_gap", "dogleg", "corner")


def _base():
    return json.loads((EXAMPLES / "straight_gap.json").read_text())


def test_examples_load_roundtrip_and_packaged_copies():
    shipped = missions.packaged_missions()
    assert set(NAMES) <= set(shipped)
    for name in NAMES:
        text = (EXAMPLES / f"{name}.json").read_text()
        assert shipped[name].read_text() == text          # package data = examples
        m = missions.load_mission(EXAMPLES / f"{name}.json")
        assert m.name == name and m.box_size == 0.6 and m.box_mass == 6.0
        assert missions.dumps_mission(m) + "\n" == text     # the file is its canonical form
        assert missions.load_mission(name).name == name     # by packaged name
        assert len(m.obstacles) >= 2
    corner = missions.load_mission("corner")
    # hand-given corridors: +x hallway, then +y: the perpendicular turn
    d0 = corner.corridors[0][1] - corner.corridors[0][0]
    d1 = corner.corridors[1][2] - corner.corridors[1][1]
    assert abs(d0 @ d1) < TOL


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.update(colour="red"), "unknown keys"),
    (lambda d: d.update(name="a b"), "name"),
    (lambda d: d.update(format="other/2"), "format"),
    (lambda d: d.update(bounds=[1, 0, 0, 1]), "bounds"),
    (lambda d: d.pop("goal"), "goal is missing"),
    (lambda d: d["box"].update(size=3.0), r"box.size = 3.0 is outside the allowed range"),
    (lambda d: d["box"].update(mass=0.0), "box.mass"),
    (lambda d: d["obstacles"][0].update(size=[0, 1]), r"obstacles\[0\].size"),
    (lambda d: d.update(terrain="lava"), "terrain"),
    (lambda d: d.update(episode_s=0.0), "episode_s"),
    (lambda d: d.update(planner={"clearance": 0.0}), "planner.clearance"),
    (lambda d: d.update(corridors=[]), "corridors"),
])
def test_validation_errors(edit, match):
    d = _base()
    edit(d)
    with pytest.raises(ValueError, match=match):
        missions.mission_from_dict(d)


def test_plan_time_errors(tmp_path):
    d = _base()
    d["goal"] = [0.5, 1.8]                                  # inside an obstacle
    with pytest.raises(ValueError, match="goal"):
        missions.mission_from_dict(d).plan()
    c = json.loads((EXAMPLES / "corner.json").read_text())
    c["corridors"][0]["vertices"] = c["corridors"][0]["vertices"][::-1]   # clockwise
    with pytest.raises(ValueError, match="corridor 0 is not a counter-clockwise"):
        missions.mission_from_dict(c).plan()
    c = json.loads((EXAMPLES / "corner.json").read_text())
    c["corridors"][1]["vertices"] = [[0.5, -2.5], [2.6, -2.5], [2.6, 3.0], [0.5, 3.0]]
    with pytest.raises(ValueError, match="corridor 1 is .* from an obstacle"):
        missions.mission_from_dict(c).plan()
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        missions.load_mission(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="neither a file nor a packaged"):
        missions.load_mission("atlantis")


def test_mission_config():
    m = missions.load_mission("dogleg")
    cfg = missions.mission_config(m, num_envs=2, num_corridors=3)
    assert cfg.obstacles == tuple(tuple(o) for o in m.obstacles.tolist())
    assert cfg.rand.box_size == (0.6, 0.6) and cfg.rand.box_mass == (6.0, 6.0)
    assert cfg.rand.push_velocity == (0.0, 0.0) and cfg.terrain.kind == "flat"
    assert cfg.num_envs == 2 and cfg.max_corridors >= 3
    assert cfg.episode_length_s > m.episode_s
    m.terrain, m.bounds = "rough", (-7.0, 7.0, -3.0, 3.0)      # the rough patch is 12 m wide
    with pytest.raises(ValueError, match="terrain patch"):
        missions.mission_config(m)


def _follower(stance):
    """Box along box start -> local goals at 0.05 m per step; robot ``stance`` behind it along
    the direction of motion; obstacle contact flagged on episode steps 5 and 6."""

    def script(sim, k):
        n = sim.num_envs
        box, rob = np.zeros((n, 2)), np.zeros((n, 2))
        for e in range(n):
            sl = int(sim.task_view["seq_len"][e])
            way = np.concatenate([sim.spawn_box[e][None], sim.goals[e, :sl]])
            s, d = 0.05 * k[e], way[1] - way[0]
            box[e] = way[-1]
            for a, b in zip(way[:-1], way[1:]):
                seg = np.linalg.norm(b - a)
                if s <= seg:
                    box[e], d = a + (b - a) * s / seg, b - a
                    break
                s -= seg
            rob[e] = box[e] - stance * d / np.linalg.norm(d)
        contact = ((k == 5) | (k == 6)).astype(float)
        return rob, box, np.zeros(n, bool), contact

    return script


def test_run_mission_with_stub():
    m = missions.load_mission("straight_gap")
    held = []
    res = missions.run_mission(m, harness.zero_policy(2), device="cpu", repeats=2,
                               sim_factory=factory(_follower(0.0), held))
    sim = held[0]
    assert sim.num_envs == 2 and sim.cfg.obstacles and len(sim.set_task_calls) == 1
    # box from (-1.5, 0) to (3, 0) at 0.05 m per 0.02 s step: within 0.25 m after 4.25 m,
    # k = 85 -> 1.70 s; robot on the box, inside the corridor throughout
    np.testing.assert_allclose(res.outcomes.first_arrival_time, [1.70, 1.70], atol=TOL)
    assert res.outcomes.success.all()
    np.testing.assert_array_equal(res.outcomes.obstacle_contact_steps, [2, 2])
    s = res.summary
    assert s["corridors"] == 1 and s["arrival_rate"] == 100.0 and s["obstacle_contact_rate"] == 100
    assert res.trajectories.steps == int(round(m.episode_s / 0.02))
    row = res.to_dict()
    assert row["mission"] == "straight_gap" and len(row["runs"]) == 2
    built = []        # bad tolerances and horizons are refused before any Sim is built
    with pytest.raises(ValueError, match="arrival_tolerance = -0.5"):
        missions.run_mission(m, harness.zero_policy(2), repeats=2, arrival_tolerance=-0.5,
                             sim_factory=factory(_follower(0.0), built))
    with pytest.raises(ValueError, match=r"episode_s = 0.0 is outside the allowed range"):
        missions.run_mission(m, harness.zero_policy(2), repeats=2, episode_s=0.0,
                             sim_factory=factory(_follower(0.0), built))
    assert built == []


def test_perpendicular_turn_costs_corridor_time():
    """The paper's failure case: a pusher that stays 0.6 m behind the box leaves the second
    corridor of the L turn around the switch."""
    m = missions.load_mission("corner")
    res = missions.run_mission(m, harness.zero_policy(1), sim_factory=factory(_follower(0.6)))
    assert res.outcomes.arrived[0] and not res.outcomes.success[0]
    # leg 1: (-2, -1.8) -> (2, -2), length sqrt(16 + 0.04) = 4.005, d = (0.99875, -0.04994).
    # The box is within 0.25 of (2, -2) from k = 76 (s = 3.80, 0.205 left): C1 (x >= 1.35) is
    # active. Robot x = -2 + 0.99875 (0.05 k - 0.6) = 1.196, 1.246, 1.296, 1.346 for k = 76..79
    # (outside), 1.396 at k = 80 (inside). Leg 2 starts at k = 81 (s = 4.05): box y = -2 + 0.045,
    # robot 0.6 below it at y = -2.555 < -2.55 (C1's lower edge): outside; k = 82: -2.505 inside.
    assert res.outcomes.violation_steps[0] == 5
    ok = missions.run_mission(m, harness.zero_policy(1), sim_factory=factory(_follower(0.0)))
    assert ok.outcomes.success[0]


def test_cli_play_writes_outputs(tmp_path, monkeypatch):
    monkeypatch.setattr(harness, "make_sim", factory(_follower(0.0)))
    out = tmp_path / "play"
    cli.main(["play", "--mission", "straight_gap", str(EXAMPLES / "corner.json"), "--policy",
              "zero", "--out", str(out), "--usd", "--video", "--episode-s", "0.6"])
    for tag in ("straight_gap_full", "corner_full"):
        data = json.loads((out / f"{tag}_result.json").read_text())
        assert data["model"] == "full" and len(data["runs"]) == 1
        assert (out / f"{tag}.png").stat().st_size > 10_000
        assert (out / f"{tag}.usda").stat().st_size > 10_000
        assert (out / f"{tag}.gif").read_bytes()[:3] == b"GIF"
    table = (out / "missions.md").read_text()
    assert "| straight_gap | full | 1 |" in table and "| corner | full | 2 |" in table
    assert (out / "missions_summary.png").stat().st_size > 10_000


@pytest.mark.parametrize("argv, msg", [
    (["play", "--mission", "dogleg", "--episode-s", "-1"], "episode_s = -1.0 is outside"),
    (["play", "--mission", "dogleg", "--repeats", "0"], "repeats = 0 is outside"),
    (["play", "--mission", "dogleg", "--arrival-tolerance", "0"], "arrival_tolerance = 0.0"),
    (["evaluate", "--policy", "zero", "--trials", "2", "--episode-s", "0"], "episode_s = 0.0"),
    (["play", "--mission", "moon"], "mission = 'moon' is neither a file nor a packaged"),
    (["play", "--mission", "dogleg", "--checkpoint", "/no/such.pt"], "'/no/such.pt' does not"),
])
def test_cli_refuses_bad_horizons_before_it_runs(argv, msg, tmp_path, capsys):
    # refused first: no policy loaded, no "mission ... with ..." line, no output folder
    from corridorpush.cli import main

    out = tmp_path / "out"
    assert main(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert msg in err and re.search(r"mission \S+ with ", err) is None and "evaluating" not in err
    assert not out.exists()
