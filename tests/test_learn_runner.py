"""Runner: exact resume, checkpoints, bad input, inference policy, logs and the train CLI."""

import argparse
import csv
import json
import math
import warnings
from pathlib import Path

import pytest
import torch

from corridorpush.config import TrainConfig
from corridorpush.learn import checkpoint as ckpt_io
from corridorpush.learn.cli import _configs, add_train_parser, main
from corridorpush.learn.runner import MAX_BAD_ROLLOUTS, OnPolicyRunner
from corridorpush.learn.toy import TOY_CAT_P_MAX, PointMassCorridor, ToyConfig

TOL = 1e-6  # one tolerance for this module (same-process float32 recomputation)
SMALL = dict(actor_hidden_dims=(16, 16), critic_hidden_dims=(16, 16), cat_p_max=TOY_CAT_P_MAX,
             num_steps_per_env=8)
NET = ["--set", "train.actor_hidden_dims=[16,16]", "--set", "train.critic_hidden_dims=[16,16]",
       "--set", "train.num_steps_per_env=8", "--device", "cpu", "--num-envs", "16"]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def make_runner(method="both", seed=0, env_seed=None, num_envs=16, **kw):
    env = PointMassCorridor(ToyConfig(), num_envs=num_envs, seed=seed if env_seed is None
                            else env_seed)
    cfg = TrainConfig(**{**SMALL, "constraint_method": method, "seed": seed, **kw})
    return OnPolicyRunner(env, cfg, verbose=False, tensorboard=False)


def full_state(r: OnPolicyRunner) -> dict:
    sd = {f"policy.{k}": v for k, v in r.policy.state_dict().items()}
    sd.update({f"cost.{k}": v for k, v in r.cost_critic.state_dict().items()})
    sd.update({f"anorm.{k}": v for k, v in r.actor_normalizer.state_dict().items()})
    sd.update({f"cnorm.{k}": v for k, v in r.critic_normalizer.state_dict().items()})
    opt = r.alg.optimizer.state_dict()["state"]
    for i, s in opt.items():
        sd[f"adam.{i}.exp_avg"] = s["exp_avg"]
        sd[f"adam.{i}.exp_avg_sq"] = s["exp_avg_sq"]
    sd["cat.running_max"] = r.alg.cat.running_max
    sd["env.pos"] = r.env.pos
    return sd


@pytest.mark.parametrize("method", ["both"])
def test_resume_equals_uninterrupted(tmp_path, method):
    straight = make_runner(method)
    straight.learn(4)
    first = make_runner(method)
    first.learn(2)
    path = first.save(tmp_path / "ckpt.pt")
    # a fresh process-like start: other seeds everywhere, then the checkpoint restores them
    resumed = make_runner(method, seed=123, env_seed=77)
    torch.manual_seed(999)
    resumed.load(path)
    assert resumed.iteration == 2
    resumed.learn(2)
    a, b = full_state(straight), full_state(resumed)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), f"{k} differs after resume"
    assert straight.alg.learning_rate == resumed.alg.learning_rate
    assert straight.iteration == resumed.iteration == 4
    # the logged statistics continue too (episode returns in progress were saved)
    keys = ("mean_reward", "mean_episode_length", "violation", "episode", "terms",
            "surrogate", "cost_violation_k", "env_steps")
    for h_a, h_b in zip(straight.history[2:], resumed.history):
        assert repr([h_a[k] for k in keys]) == repr([h_b[k] for k in keys])


def test_warm_start_from_a_policy_checkpoint(tmp_path):
    """A shipped-style policy file restores the networks, normalisers and counters with a fresh
    optimizer and trains on; an actor-only snapshot is refused."""
    first = make_runner()
    first.learn(3)
    full = first.state_dict()
    torch.save(ckpt_io.policy_checkpoint(full), tmp_path / "policy.pt")
    torch.save(ckpt_io.actor_snapshot(full), tmp_path / "actor.pt")
    warm = make_runner(seed=5, env_seed=9)
    with pytest.warns(UserWarning, match="policy-only.*fresh optimizer at train.learning_rate"):
        warm.load(tmp_path / "policy.pt")
    assert warm.iteration == 3 and warm.env_steps == first.env_steps
    for key, value in first.policy.state_dict().items():
        assert torch.equal(warm.policy.state_dict()[key], value), key
    for key, value in first.actor_normalizer.state_dict().items():
        assert torch.equal(warm.actor_normalizer.state_dict()[key], value), key
    assert warm.alg.optimizer.state_dict()["state"] == {}      # Adam starts fresh
    assert warm.alg.learning_rate == pytest.approx(TrainConfig(**SMALL).learning_rate)
    warm.learn(2)
    assert warm.iteration == 5
    assert all(torch.isfinite(v).all() for v in warm.policy.state_dict().values())
    with pytest.raises(ValueError, match="actor only"):
        make_runner().load(tmp_path / "actor.pt")
    with pytest.raises(ValueError, match="actor-only"):
        ckpt_io.policy_checkpoint(ckpt_io.actor_snapshot(full))


def test_portable_learner_resumes_at_another_env_count(tmp_path):
    """A learner without its per-env state (what the GPU script brings back) restores the
    optimiser and counters into a run of another size, says so, and trains on; a policy file
    has no optimiser to carry and is refused."""
    first = make_runner()
    first.learn(3)
    full = first.state_dict()
    portable = ckpt_io.portable_learner(full)
    assert portable["counters"]["num_envs"] == 0 and portable["obs"] is None
    assert full["counters"]["num_envs"] == 16                   # the original is untouched
    torch.save(portable, tmp_path / "learner.pt")
    other = make_runner(num_envs=8, seed=5, env_seed=9)
    with pytest.warns(UserWarning, match="portable learner.*the 8 envs restart from reset"):
        other.load(tmp_path / "learner.pt")
    assert other.iteration == 3 and other.env_steps == first.env_steps
    saved = first.alg.optimizer.state_dict()["state"]
    loaded = other.alg.optimizer.state_dict()["state"]
    assert saved.keys() == loaded.keys()
    for i in saved:
        assert torch.equal(saved[i]["exp_avg_sq"], loaded[i]["exp_avg_sq"]), i
    other.learn(2)
    assert other.iteration == 5
    with pytest.raises(ValueError, match="no optimiser state"):
        ckpt_io.portable_learner(ckpt_io.policy_checkpoint(full))


def test_checkpoint_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        ckpt_io.read_checkpoint(tmp_path / "nope.pt")
    with pytest.raises(FileNotFoundError, match="model_latest.pt"):
        ckpt_io.read_checkpoint(tmp_path)                     # run folder without checkpoint
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x00not a checkpoint\xff" * 10)
    with pytest.raises(ValueError, match="corrupt"):
        ckpt_io.read_checkpoint(junk)
    r = make_runner()
    good = r.save(tmp_path / "good.pt")
    data = good.read_bytes()
    cut = tmp_path / "cut.pt"
    cut.write_bytes(data[: len(data) // 2])                   # a killed non-atomic write
    with pytest.raises(ValueError, match="corrupt"):
        r.load(cut)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(ValueError, match="not a corridorpush learner checkpoint"):
        r.load(other)
    # atomic writes leave no temporary files behind
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.pt", "good.pt", "junk.pt",
                                                         "other.pt"]


def test_checkpoint_that_does_not_fit(tmp_path):
    r = make_runner()
    path = r.save(tmp_path / "m.pt")
    ck = torch.load(path, weights_only=False)
    ck["dims"]["num_actor_obs"] = 12
    torch.save(ck, tmp_path / "dims.pt")
    with pytest.raises(ValueError, match="num_actor_obs = 12 but the env has 9"):
        make_runner().load(tmp_path / "dims.pt")
    with pytest.raises(ValueError, match="does not fit this network"):
        make_runner(actor_hidden_dims=(8,)).load(path)


def test_config_that_does_not_fit_env():
    env = PointMassCorridor(ToyConfig(), num_envs=4)
    with pytest.raises(ValueError, match=r"cat_p_max has 5 values but the env has 2 costs"):
        OnPolicyRunner(env, TrainConfig(), verbose=False)
    with pytest.raises(ValueError, match="cost thresholds"):
        OnPolicyRunner(env, TrainConfig(**SMALL), cost_thresholds=[0.0], verbose=False)

    wrong = PointMassCorridor(ToyConfig(), num_envs=4)
    wrong.num_actor_obs = 10                     # declares 10, returns 9
    r = OnPolicyRunner(wrong, TrainConfig(**SMALL), verbose=False, tensorboard=False)
    with pytest.raises(ValueError, match=r"obs.actor \(4, 9\).*\(4, 10\)"):
        r.learn(1)
    with pytest.raises(ValueError, match="VecEnv contract: missing"):
        OnPolicyRunner(object(), TrainConfig(**SMALL))


def test_nonfinite_rollouts_skip_then_stop():
    class NaNEnv(PointMassCorridor):
        def step(self, actions):
            out = super().step(actions)
            out.obs.actor[0, 0] = float("nan")
            return out

    env = NaNEnv(ToyConfig(), num_envs=4)
    r = OnPolicyRunner(env, TrainConfig(**SMALL), verbose=False, tensorboard=False)
    before = [p.detach().clone() for p in r.alg.params]
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        with pytest.raises(FloatingPointError, match="consecutive rollouts"):
            r.learn(MAX_BAD_ROLLOUTS + 3)
    assert r.iteration == MAX_BAD_ROLLOUTS
    assert sum("update skipped" in str(x.message) for x in w) == MAX_BAD_ROLLOUTS
    assert all(torch.equal(a, b) for a, b in zip(before, r.alg.params))
    # the normaliser ignored the NaN rows
    assert torch.isfinite(r.actor_normalizer.mean).all()


def test_inference_policy_and_load_policy(tmp_path):
    r = make_runner("np3o")
    r.learn(1)
    path = r.save(tmp_path / "m.pt")
    obs = torch.randn(5, 9)
    a = r.act_inference(obs)
    b = r.get_inference_policy()(obs)
    pol = ckpt_io.load_policy(path, "cpu")
    c = pol(obs)
    assert a.shape == (5, 2)
    assert torch.allclose(a, b, atol=TOL) and torch.allclose(a, c, atol=TOL)
    # the normaliser is applied: the raw actor MLP gives something else
    assert not torch.allclose(a, r.policy.actor(obs), atol=1e-3)
    assert pol.dims["num_actor_obs"] == 9 and not pol.training


def test_cli_train_resume_logs(tmp_path, capsys):
    run = tmp_path / "run"
    rc = main(["train", "--task", "toy", "--max-iterations", "2", "--run-dir", str(run),
               "--set", "train.save_interval=2", *NET])
    assert rc == 0
    out = capsys.readouterr().out
    assert "[it 1/2]" in out and "steps/s" in out and "corridor" in out and "speed" in out
    names = {p.name for p in run.iterdir()}
    assert {"config.json", "model_2.pt", "model_latest.pt", "progress.csv"} <= names
    assert any(n.startswith("events.out.tfevents") for n in names)
    conf = json.loads((run / "config.json").read_text())
    assert conf["task"] == "toy" and conf["train"]["actor_hidden_dims"] == [16, 16]
    # resume the run folder up to 3 iterations in total
    rc = main(["train", "--resume", str(run), "--max-iterations", "3", "--no-tensorboard"])
    assert rc == 0 and "resumed" in capsys.readouterr().out
    with open(run / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(x["iteration"]) for x in rows] == [1, 2, 3]
    assert int(rows[-1]["env_steps"]) == 3 * 16 * 8
    for col in ("wall_time", "mean_reward", "collection_time", "learn_time",
                "corridor_violation", "speed_violation", "Episode/reach", "noise_std",
                "steps_per_s", "Loss/approx_kl", "Loss/learning_rate", "Loss/kappa",
                "Loss/entropy_coef"):
        assert col in rows[0]
    assert all(float(r["Loss/learning_rate"]) > 0 and float(r["noise_std"]) > 0 for r in rows)
    assert 0.0 <= float(rows[-1]["corridor_violation"]) <= 1.0
    assert torch.load(run / "model_latest.pt", weights_only=False)["iteration"] == 3
    # TensorBoard: every reward and cost term by name plus the usual losses
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    ea = EventAccumulator(str(run))
    ea.Reload()
    tags = set(ea.Tags()["scalars"])
    for tag in ("Episode/reach", "Episode/corridor", "Episode/speed", "Terms/reach",
                "Costs/corridor_violation", "Costs/speed_violation", "Loss/surrogate",
                "Loss/value_function", "Loss/cost_value_function", "Loss/cost_violation",
                "Loss/approx_kl", "Loss/learning_rate", "Policy/mean_noise_std",
                "NP3O/kappa", "Perf/total_fps"):
        assert tag in tags, tag


def test_cli_time_limit_and_bad_input(tmp_path, capsys):
    run = tmp_path / "t"
    rc = main(["train", "--task", "toy", "--max-iterations", "50", "--run-dir", str(run),
               "--time-limit-s", "0.01", "--no-tensorboard", *NET])
    assert rc == 0 and "time limit" in capsys.readouterr().out
    assert torch.load(run / "model_latest.pt", weights_only=False)["iteration"] == 1
    rc = main(["train", "--task", "toy", "--set", "foo.bar=1", *NET])
    assert rc == 2 and "sim., train. or toy." in capsys.readouterr().err
    rc = main(["train", "--task", "toy", "--set", "train.learning_rate=-1", *NET])
    assert rc == 2 and "train.learning_rate" in capsys.readouterr().err
    rc = main(["train", "--resume", str(tmp_path / "missing")])
    assert rc == 2 and "checkpoint not found" in capsys.readouterr().err
    rc = main(["train", "--resume", str(run), "--task", "push"])
    assert rc == 2 and "toy run" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["train", "--help"])
    assert e.value.code == 0
    assert "--resume PATH_OR_RUN_DIR" in capsys.readouterr().out


def test_cli_config_from(tmp_path, capsys):
    """--config-from trains from scratch with a checkpoint's config: its overrides carry over,
    its weights and counters do not; bad combinations are refused by name."""
    src = tmp_path / "src"
    rc = main(["train", "--task", "toy", "--max-iterations", "2", "--run-dir", str(src),
               "--set", "train.entropy_coef=0.005", "--set", "train.save_interval=2",
               "--no-tensorboard", *NET])
    assert rc == 0
    new = tmp_path / "new"
    rc = main(["train", "--config-from", str(src), "--max-iterations", "1", "--run-dir",
               str(new), "--set", "train.gamma=0.98", "--no-tensorboard"])
    out = capsys.readouterr().out
    assert rc == 0 and "resumed" not in out
    assert ", eager update) for 1 iterations" in out        # graph_update None on a CPU
    conf = json.loads((new / "config.json").read_text())
    assert conf["task"] == "toy" and conf["train"]["entropy_coef"] == 0.005
    assert conf["train"]["actor_hidden_dims"] == [16, 16] and conf["train"]["gamma"] == 0.98
    assert conf["train"]["max_iterations"] == 1
    with open(new / "progress.csv") as f:
        assert [int(x["iteration"]) for x in csv.DictReader(f)] == [1]
    trained = torch.load(src / "model_latest.pt", weights_only=False)
    fresh = torch.load(new / "model_latest.pt", weights_only=False)
    assert fresh["iteration"] == 1 and trained["iteration"] == 2
    assert not torch.equal(fresh["policy"]["actor.0.weight"], trained["policy"]["actor.0.weight"])
    assert fresh["counters"]["env_steps"] < trained["counters"]["env_steps"]
    rc = main(["train", "--config-from", str(src), "--resume", str(src)])
    assert rc == 2 and "--config-from and --resume exclude each other" in capsys.readouterr().err
    rc = main(["train", "--config-from", str(src), "--task", "push"])
    assert rc == 2 and "given to --config-from is a toy run" in capsys.readouterr().err
    rc = main(["train", "--config-from", str(tmp_path / "missing")])
    assert rc == 2 and "checkpoint not found" in capsys.readouterr().err
    # the shipped policy's config, read without building a Sim; its preset is its own
    policies = Path(ckpt_io.__file__).parents[1] / "policies"
    parser = argparse.ArgumentParser(allow_abbrev=False)
    add_train_parser(parser.add_subparsers(dest="command", required=True))
    task, sim, train, _, ck_path, _, preset_name = _configs(parser.parse_args(
        ["train", "--config-from", str(policies / "full.pt"), "--num-envs", "8"]))
    assert (task, preset_name, ck_path, sim.num_envs) == ("push", "full", None, 8)
    assert train.entropy_coef == 0.003 and sim.cost.corridor_buffer == 0.05
    rc = main(["train", "--config-from", str(policies / "noc.pt"), "--preset", "full"])
    assert rc == 2 and "is a noc run" in capsys.readouterr().err


def test_cli_time_limit_counts_the_start_up(tmp_path, monkeypatch):
    """--time-limit-s is wall time from the command's start: what building the env took is
    taken off the limit handed to the runner."""
    import time

    import corridorpush.learn.cli as learn_cli
    seen = {}

    class SlowToy(PointMassCorridor):
        def __init__(self, *a, **kw):
            time.sleep(0.5)             # a slow start-up (the Sim: build, graph capture)
            super().__init__(*a, **kw)

    def learn(self, n, time_limit_s=None, clock_limit_s=None):
        seen["limit"] = time_limit_s
        return []

    monkeypatch.setattr(learn_cli, "PointMassCorridor", SlowToy)
    monkeypatch.setattr(OnPolicyRunner, "learn", learn)
    rc = main(["train", "--task", "toy", "--max-iterations", "5", "--run-dir",
               str(tmp_path / "t"), "--time-limit-s", "10", "--no-tensorboard", *NET])
    assert rc == 0 and 0.0 < seen["limit"] <= 9.5


def test_clock_limit_stops_at_the_runs_clock_over_resumes(tmp_path, capsys):
    """--clock-limit-s counts the run's training clock (collection + update, summed over its
    resumes), not the command's wall time: a resumed run stops before its clock passes it, a run
    already there does nothing, and bad limits are refused by name."""
    run = tmp_path / "t"
    rc = main(["train", "--task", "toy", "--max-iterations", "3", "--run-dir", str(run),
               "--no-tensorboard", *NET])
    assert rc == 0
    clock = torch.load(run / "model_latest.pt", weights_only=False)["counters"]["wall_time"]
    per_it = clock / 3
    limit = clock + 10 * per_it           # room for some more iterations like these
    capsys.readouterr()
    rc = main(["train", "--resume", str(run), "--max-iterations", "1000",
               "--clock-limit-s", f"{limit}", "--no-tensorboard"])
    out = capsys.readouterr().out
    ck = torch.load(run / "model_latest.pt", weights_only=False)
    assert rc == 0 and "clock limit" in out
    assert 4 <= ck["iteration"] < 1000
    # the stop rule: the last iteration began where one more like the one before it would not
    # pass the limit, so the clock less that last iteration lies within it (an iteration slower
    # than the one before may end past it; nothing stricter is knowable beforehand)
    with open(run / "progress.csv") as f:
        last = list(csv.DictReader(f))[-1]
    assert float(last["wall_time"]) == pytest.approx(ck["counters"]["wall_time"], abs=1e-3)
    assert ck["counters"]["wall_time"] - float(last["collection_time"]) \
        - float(last["learn_time"]) <= limit
    rc = main(["train", "--resume", str(run), "--max-iterations", "1000",
               "--clock-limit-s", f"{ck['counters']['wall_time']}", "--no-tensorboard"])
    assert rc == 0 and "nothing to do: the run's clock" in capsys.readouterr().out
    assert torch.load(run / "model_latest.pt", weights_only=False)["iteration"] == ck["iteration"]
    rc = main(["train", "--resume", str(run), "--clock-limit-s", "0"])
    assert rc == 2 and "--clock-limit-s 0.0; allowed range (0, inf)" in capsys.readouterr().err
    r = make_runner("none")
    with pytest.raises(ValueError, match="clock_limit_s = -1; allowed range"):
        r.learn(1, clock_limit_s=-1)
    assert r.learn(5, clock_limit_s=1e-9) and r.iteration == 1     # one, then over the clock


def test_episode_statistics_weighting():
    r = make_runner("none")
    rec = r.learn(3)[-1]
    # the toy's episode "reach" sum equals the runner's own episode return (same reward)
    if rec["episodes_finished"] > 0:
        assert math.isclose(rec["episode"]["reach"], rec["mean_reward"], rel_tol=1e-5)
    assert set(rec["violation"]) == {"corridor", "speed"}
    assert rec["collection_time"] > 0 and rec["learn_time"] > 0
    assert r.collection_time == rec["collection_time"]


def test_cli_resume_from_older_checkpoint_truncates_progress(tmp_path, capsys):
    # a run that logged iteration 3 but whose chosen checkpoint is model_2.pt (as if killed
    # between a log line and the next checkpoint): resuming drops the stale row 3
    run = tmp_path / "r"
    assert main(["train", "--task", "toy", "--max-iterations", "3", "--run-dir", str(run),
                 "--set", "train.save_interval=2", "--no-tensorboard", *NET]) == 0
    with open(run / "progress.csv") as f:
        row3 = list(csv.DictReader(f))[2]
    assert main(["train", "--resume", str(run / "model_2.pt"), "--max-iterations", "4",
                 "--no-tensorboard"]) == 0
    capsys.readouterr()
    with open(run / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
    # iteration 3 recomputed from model_2.pt gives the same statistics (exact resume)
    for col in ("mean_step_reward", "corridor_violation", "speed_violation", "env_steps"):
        assert rows[2][col] == row3[col], col
    assert torch.load(run / "model_latest.pt", weights_only=False)["iteration"] == 4


def test_rollout_stats_fall_share_and_curriculum_level():
    from corridorpush.learn.logger import RolloutStats
    st = RolloutStats(4, ("c",), torch.zeros(1), torch.device("cpu"))
    done = torch.tensor([True, True, False, False])
    fall = torch.tensor([True, False, True, False])   # env 2's flag without an end: not counted
    info = {"fall": fall, "curriculum_level": torch.tensor([2], dtype=torch.int32)}
    st.record(torch.zeros(4), torch.zeros(4, 1), done, info, torch.zeros(4))
    r = st.read()
    assert r["episode"]["fall"] == 0.5 and r["curriculum_level"] == 2.0
    st.reset()
    assert st.read()["curriculum_level"] is None


def test_rollout_stats_episode_and_term_means_by_name():
    """info["episode"] means are weighted by the envs that ended at each step (NaN if none
    did), info["terms"] are averaged over envs and steps; numbers and other dtypes are taken
    too; the whole dicts enter with a few device ops (not a few per name)."""
    from op_count import top_level_ops

    from corridorpush.learn.logger import RolloutStats
    st = RolloutStats(4, ("c",), torch.zeros(1), torch.device("cpu"))
    steps = [  # (done, episode means, terms)
        ([True, False, False, False], {"a": 1.0, "b": torch.tensor(4.0)},
         {"x": torch.tensor([1.0, 2.0, 3.0, 4.0]), "y": torch.zeros(4)}),
        ([False, False, False, False], {"a": float("nan"), "b": torch.tensor(9.0)},
         {"x": torch.tensor([0.0, 0.0, 0.0, 4.0]), "y": torch.ones(4, dtype=torch.float64)}),
        ([True, True, True, False], {"a": 3.0, "b": torch.tensor(1, dtype=torch.int32)},
         {"x": torch.ones(4), "y": torch.ones(4)}),
    ]
    for done, ep, terms in steps:
        st.record(torch.zeros(4), torch.zeros(4, 1), torch.tensor(done),
                  {"episode": ep, "terms": terms}, torch.zeros(4))
    r = st.read()
    assert r["episode"]["a"] == pytest.approx((1 * 1.0 + 3 * 3.0) / 4)   # the NaN step: weight 0
    assert r["episode"]["b"] == pytest.approx((1 * 4.0 + 3 * 1.0) / 4)
    assert r["terms"]["x"] == pytest.approx((2.5 + 1.0 + 1.0) / 3)
    assert r["terms"]["y"] == pytest.approx(2.0 / 3)
    st.reset()
    st.record(torch.zeros(4), torch.zeros(4, 1), torch.zeros(4, dtype=torch.bool),
              {"episode": {"a": torch.tensor(2.0)}}, torch.zeros(4))
    assert math.isnan(st.read()["episode"]["a"])                        # no episode ended
    # the Sim's layout (30 scalar views, 24 column views): a bounded number of ops a step
    table, scal = torch.rand(4, 24), torch.rand(30)
    info = {"episode": {f"e{i}": scal[i] for i in range(30)},
            "terms": {f"t{i}": table[:, i] for i in range(24)}}
    st.reset()
    ops = top_level_ops(lambda: st.record(torch.zeros(4), torch.zeros(4, 1),
                                          torch.ones(4, dtype=torch.bool), info, torch.zeros(4)))
    assert len(ops) < 40, sorted(set(ops))
    assert st.read()["terms"]["t3"] == pytest.approx(float(table[:, 3].mean()))
