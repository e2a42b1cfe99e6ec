"""The policy shipped in the package: it loads on CPU, fits the Sim's contract, the README's main
job (``corridorpush play`` with no policy argument) runs it end to end, and it pushes a box to the
goal inside the corridor on a fixed easy task and keeps it there.

It is a partly trained checkpoint (corridorpush/policies/full.json, docs/results.md): Table XI is
not at the paper's level yet, but on an easy straight push it arrives, stops at the goal and stays
inside the corridor for the whole episode."""

import json
from pathlib import Path

import numpy as np
import torch

import corridorpush
from corridorpush.cli import main
from corridorpush.evaluation import harness
from corridorpush.evaluation.missions import load_mission, mission_from_dict, run_mission
from corridorpush.learn.checkpoint import load_policy
from corridorpush.presets import AUX_REWARDS

POLICIES = Path(corridorpush.__file__).resolve().parent / "policies"


def test_shipped_policy_loads_and_fits_the_contract():
    meta = json.loads((POLICIES / "full.json").read_text())
    assert meta["iterations"] > 0 and meta["device"]
    # the file is what full.json says it is, and keeps both critics (a warm start reads them)
    ck = torch.load(POLICIES / "full.pt", map_location="cpu", weights_only=False)
    assert ck["iteration"] == meta["iterations"] and ck["policy_only"]
    assert ck["counters"]["env_steps"] == meta["env_steps"]
    assert any(k.startswith("critic.") for k in ck["policy"]) and ck["cost_critic"]
    policy = load_policy(POLICIES / "full.pt", "cpu")
    assert policy.dims["num_actor_obs"] == 690 and policy.dims["num_actions"] == 12
    with torch.no_grad():
        a = policy(torch.randn(3, 690))
    assert a.shape == (3, 12) and torch.isfinite(a).all()


def test_main_job_runs_the_shipped_policy(tmp_path):
    out = tmp_path / "demo"
    rc = main(["play", "--mission", "straight_gap", "--out", str(out), "--episode-s", "0.4"])
    assert rc == 0
    result = json.loads((out / "straight_gap_pretrained_result.json").read_text())
    assert result  # a real run's record
    png = out / "straight_gap_pretrained.png"
    assert png.exists() and png.stat().st_size > 10_000


# A straight push on flat ground: robot 0.7 m behind a 0.4 m, 4 kg cube, goal 2 m ahead, one
# 1.2 m wide corridor that reaches 0.8 m past the goal, a 10 s episode. Seed 0, four envs (four
# noise streams). The policy shipped since session 39 (half session 37's, half a goal-hold run's
# average) on seeds 0-9 x 4 envs (CPU): 40 of 40 runs met every condition below (arrival at
# 2.60-2.78 s, robot and box inside the corridor for all 10 s, the box 0.03-0.09 m from the goal
# at the end). Session 37's (half session 36's average, half a kappa-2 run's) passed at seed 0;
# session 36's weight average of fourteen snapshots: 40 of 40 (2.4-2.6 s, 0.02-0.07 m);
# session 35's average: 40 of 40, 2.5-2.7 s, 0.01-0.06 m;
# session 34's average: 40 of 40, 2.6-3.0 s, 0.03-0.08 m; session 32's: 40 of 40, 2.8-3.0 s,
# 0.00-0.04 m; iteration 3800: 40 of 40, 2.9-3.3 s, 0.02-0.07 m; 1594: 40 of 40, 2.4-2.6 s,
# 0.03-0.12 m; 4110: 40 of 40, 3.3-5.1 s, 0.003-0.07 m;
# 2231: 40 of 40, 3.7-5.3 s, 0.07-0.17 m), so the test asks 3 of 4 (a platform whose floating
# point differs still passes; a policy that does not push, overshoots or leaves the corridor
# fails).
EASY = {"name": "easy_push", "bounds": [-3, 5, -3, 3], "terrain": "flat", "episode_s": 10.0,
        "robot": {"pos": [-0.7, 0.0], "yaw": 0.0},
        "box": {"pos": [0.0, 0.0], "size": 0.4, "mass": 4.0}, "goal": [2.0, 0.0],
        "corridors": [{"vertices": [[-1.3, -0.6], [2.8, -0.6], [2.8, 0.6], [-1.3, 0.6]],
                       "local_goal": [2.0, 0.0]}]}


def test_shipped_policy_pushes_the_box_to_the_goal_inside_the_corridor():
    path = POLICIES / "full.pt"
    res = run_mission(mission_from_dict(EASY), harness.checkpoint_policy(path, "cpu"),
                      harness.checkpoint_config(path), device="cpu", seed=0, repeats=4)
    out, tr = res.outcomes, res.trajectories
    inside = (tr.robot_inside & tr.box_inside).all(axis=0)     # every recorded step, all 10 s
    good = (out.arrived & (out.first_arrival_time < 7.0) & ~out.fell & inside
            & (out.final_dist < 0.25))                         # still at the goal at the end
    assert good.sum() >= 3, (f"runs meeting the goal: {good.tolist()}; inside throughout "
                             f"{inside.tolist()}, fell {out.fell.tolist()}, box-to-goal distance "
                             f"at the end {out.final_dist}, arrival times {out.first_arrival_time}")
    # the box really travelled from its start towards the goal (not a scoring artefact)
    moved = np.linalg.norm(tr.box_xy[-1] - tr.box_xy0, axis=-1)
    assert (moved[good] > 1.5).all()


def test_shipped_policy_passes_the_perpendicular_turn_with_a_later_hand_off():
    """The corner mission (the paper's failure case, corridors from its file) with the next
    corridor handed over when the box is 0.15 m from the turn (corridor.goal_tolerance; default
    0.25 m): measured on seeds 0-4 x 4 envs with the policy shipped since session 39, 20 of 20 runs
    reached the goal at 9.20-9.64 s with no step outside a corridor; with session 37's, 20 of 20
    at 8.94-9.44 s; with session 36's, 20 of 20 runs
    reached the goal at 8.82-9.42 s with no step outside a corridor (with the default hand-off
    0 of 20, 3-15 steps outside; session 35's average: 20 of 20 at 9.00-9.82 s, and 0 of 20
    with 3-9 steps outside; session 34's average: 20 of 20 at 9.98-10.64 s, and 0 of 20
    with 2-10 steps outside; session 32's: 20 of 20 at 10.98-11.64 s, and 0 of 20 with 3-13
    steps outside, all right after the switch; docs/results.md, sessions 33-36).
    The test asks 3 of 4 on seed 1."""
    path = POLICIES / "full.pt"
    cfg = harness.checkpoint_config(path)
    cfg.corridor.goal_tolerance = 0.15
    res = run_mission(load_mission("corner"), harness.checkpoint_policy(path, "cpu"), cfg,
                      device="cpu", seed=1, repeats=4, episode_s=14.0)
    out = res.outcomes
    assert (out.max_seq_index == 1).all()            # every run turned into the second corridor
    assert out.success.sum() >= 3, (f"success {out.success.tolist()}, steps outside "
                                    f"{out.violation_steps.tolist()}, arrival "
                                    f"{out.first_arrival_time}")


def test_pretrained_api_runs_in_the_sim():
    policy, cfg = corridorpush.pretrained()
    assert cfg.terrain.resolution == 0.4 and cfg.solver_iterations == 10  # as trained
    assert cfg.obs.corridor_order == "push" and cfg.cost.fall_cost == 100.0
    cfg.terrain.kind = "flat"
    sim = corridorpush.Sim(cfg, num_envs=2, device="cpu", seed=0)
    obs = sim.reset()
    with torch.no_grad():
        for _ in range(5):
            out = sim.step(policy(obs.actor))
            obs = out.obs
    assert torch.isfinite(out.obs.actor).all() and out.reward.shape == (2,)
    import pytest
    with pytest.raises(ValueError, match="allowed: full, noc, noa"):
        corridorpush.pretrained("nope")


def test_shipped_ablations_are_the_paper_ablations():
    """NoC and NoA (Table XI's ablations) ship as actor-only files with their own configs: NoC
    trained with the corridor vertices masked, NoA without the auxiliary rewards r2, r4-r11."""
    for name in ("noc", "noa"):
        meta = json.loads((POLICIES / f"{name}.json").read_text())
        assert meta["preset"] == name and meta["iterations"] > 0 and meta["device"]
        policy, cfg = corridorpush.pretrained(name)
        assert policy.dims["num_actor_obs"] == 690 and policy.dims["num_actions"] == 12
        with torch.no_grad():
            assert torch.isfinite(policy(torch.randn(2, 690))).all()
        aux = [getattr(cfg.reward, n) for n in AUX_REWARDS]
        assert len(aux) == 9
        if name == "noc":
            assert not cfg.obs.corridor_obs and all(w != 0 for w in aux)
        else:
            assert cfg.obs.corridor_obs and all(w == 0 for w in aux)
