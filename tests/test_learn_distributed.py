"""Training across two gloo processes on the CPU (torch.distributed), against one process.

The two ranks (N toy envs each, env seeds SEED + rank) must hold bit-identical parameters,
normalisers and CaT maxima after several iterations; and each iteration's update must equal the
single-process update on the combined batch. The "combined" run is fed identical batches: each
rank records its rollout (raw buffers, last values), the minibatch indices it drew and its
parameters after the update; the single process then puts the two rollouts side by side in a
(T, 2N) storage (env n of rank r = env r N + n), recomputes GAE and the advantage normalisation on
the whole batch, and updates with minibatch j = union of the ranks' minibatch j (same sizes, so
the mean over the union = the mean of the ranks' means). Rollouts can not be replayed exactly in
one process (each rank samples its actions from its own RNG stream), so the equivalence is
checked where it is exact up to float summation order: per update, from the recorded batches.
"""

import csv
import os
import socket
import subprocess
import sys

import pytest
import torch
import torch.multiprocessing as mp

from corridorpush.config import TrainConfig
from corridorpush.learn import distributed
from corridorpush.learn.cat import ConstraintsAsTerminations
from corridorpush.learn.cli import main
from corridorpush.learn.modules import EmpiricalNormalization
from corridorpush.learn.runner import OnPolicyRunner
from corridorpush.learn.toy import TOY_CAT_P_MAX, PointMassCorridor, ToyConfig

TOL = 2e-6
"""One tolerance for this module: float32 sums over 2 x M samples taken in another order (two
ranks + an all-reduce vs one batch), carried through a few Adam steps."""
WORLD, N, T, ITERS, SEED = 2, 8, 8, 3, 0
CFG = dict(actor_hidden_dims=(16, 16), critic_hidden_dims=(16, 16), num_steps_per_env=T,
           num_mini_batches=2, num_learning_epochs=2, cat_p_max=TOY_CAT_P_MAX,
           constraint_method="both", seed=SEED)
RAW = ("actor_obs", "critic_obs", "actions", "rewards", "costs", "dones", "time_outs", "survive",
       "values", "cost_values", "log_probs", "mu", "sigma")
DERIVED = ("returns", "advantages", "cost_returns", "cost_advantages", "cost_violation")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def params(r: OnPolicyRunner) -> dict:
    sd = {f"policy.{k}": v.detach().clone() for k, v in r.policy.state_dict().items()}
    sd.update({f"cost.{k}": v.detach().clone() for k, v in r.cost_critic.state_dict().items()})
    return sd


# ---------------------------------------------------------------------- the two ranks
def _record_run(ctx) -> dict:
    """Train ITERS iterations on this rank, recording what the single-process check needs."""
    env = PointMassCorridor(ToyConfig(), num_envs=N, seed=SEED + ctx.rank)
    runner = OnPolicyRunner(env, TrainConfig(**CFG), dist=ctx, verbose=False, tensorboard=False)
    rec = {"init": params(runner), "raw_obs": [], "iters": []}
    observe, st, update = runner._observe, runner.alg.storage, runner.alg.update
    compute_returns = st.compute_returns

    def observe_rec(obs, update=True):                 # raw observations the normaliser saw
        if update:
            rec["raw_obs"].append((obs.actor.clone(), obs.critic.clone()))
        return observe(obs, update)

    def compute_returns_rec(last_v, last_cv, *a, **k):
        rec["iters"].append({"last_values": last_v.clone(), "last_cost_values": last_cv.clone()})
        return compute_returns(last_v, last_cv, *a, **k)

    def update_rec(iteration, indices=None):
        it = rec["iters"][-1]
        it.update({k: getattr(st, k).clone() for k in RAW + DERIVED})
        idx = st.batch_indices(CFG["num_mini_batches"], CFG["num_learning_epochs"])
        it["indices"] = [i.clone() for i in idx]
        out = update(iteration, indices=idx)
        it["params"], it["losses"] = params(runner), out
        return out

    runner._observe, st.compute_returns, runner.alg.update = (observe_rec, compute_returns_rec,
                                                              update_rec)
    runner.learn(ITERS)
    rec["history"] = runner.history
    rec["actor_normalizer"] = dict(runner.actor_normalizer.state_dict())
    rec["critic_normalizer"] = dict(runner.critic_normalizer.state_dict())
    rec["cat_running_max"] = runner.alg.cat.running_max.clone()
    rec["adam"] = [s["exp_avg_sq"].clone()
                   for s in runner.alg.optimizer.state_dict()["state"].values()]
    return rec


def _curriculum_share(ctx) -> float | None:
    """The Sim's curriculum accumulator (kernels/stats.EpisodeStats), summed over the ranks."""
    import types

    import warp as wp
    wp.config.quiet = True
    wp.init()
    from corridorpush.kernels.stats import EpisodeStats

    stats = EpisodeStats(4, 3, 2, "cpu")
    # rank 0: 2 episodes with shares 0.2 + 0.4; rank 1: 1 episode with share 0.9
    stats.share_acc.assign([0.6, 2.0] if ctx.rank == 0 else [0.9, 1.0])
    env = types.SimpleNamespace(stats=stats)
    assert distributed.sync_curriculum_share(env, ctx)
    share = env.stats.pop_r1_share()
    assert stats.share_acc.numpy().tolist() == [0.0, 0.0]     # popped: cleared on every rank
    return share


def _worker(rank: int, port: int, out_dir: str) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(WORLD), LOCAL_RANK=str(rank),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    ctx = distributed.init_from_env("cpu")
    try:
        assert (ctx.rank, ctx.world_size, ctx.backend) == (rank, WORLD, "gloo")
        rec = _record_run(ctx)
        rec["share"] = _curriculum_share(ctx)
        try:                                   # every rank must have the same env count
            ctx.check_equal("num_envs", N + rank)
            rec["check_equal"] = None
        except ValueError as e:
            rec["check_equal"] = str(e)
        torch.save(rec, os.path.join(out_dir, f"rank{rank}.pt"))
    finally:
        distributed.shutdown(ctx)


@pytest.fixture(scope="module")
def ranks(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    mp.spawn(_worker, args=(free_port(), str(out)), nprocs=WORLD, join=True)
    return [torch.load(out / f"rank{r}.pt", weights_only=False) for r in range(WORLD)]


# ---------------------------------------------------------------------- checks
def _cat(recs, key, it=None):
    """Rank r's (T, N, ...) buffer -> the combined (T, 2N, ...): env r N + n."""
    return torch.cat([(r["iters"][it] if it is not None else r)[key] for r in recs], dim=1)


def _assert_close(a, b, what):
    err = (a.double() - b.double()).abs().max().item()
    assert err <= TOL, f"{what}: max error {err:.3g} > TOL {TOL}"


def test_ranks_hold_identical_learner_state(ranks):
    r0, r1 = ranks
    for key in r0["init"]:            # rank 1 got rank 0's initial parameters
        assert torch.equal(r0["init"][key], r1["init"][key]), key
    for i in range(ITERS):
        for key, v in r0["iters"][i]["params"].items():
            assert torch.equal(v, r1["iters"][i]["params"][key]), f"iteration {i}: {key}"
        assert r0["iters"][i]["losses"] == r1["iters"][i]["losses"]
    for name in ("actor_normalizer", "critic_normalizer"):
        for key, v in r0[name].items():
            assert torch.equal(v, r1[name][key]), f"{name}.{key}"
    assert torch.equal(r0["cat_running_max"], r1["cat_running_max"])
    assert all(torch.equal(a, b) for a, b in zip(r0["adam"], r1["adam"]))
    # the ranks ran different envs (seed + rank), so the sync is not trivially true
    assert not torch.equal(r0["iters"][0]["rewards"], r1["iters"][0]["rewards"])
    # the parameters moved, and the NP3O term was active (its ReLU gate is exercised)
    assert any(not torch.equal(r0["init"][k], r0["iters"][-1]["params"][k]) for k in r0["init"])
    assert any(it["losses"]["cost_violation"] > 0 for it in r0["iters"])
    # logged statistics: the same on every rank, of all 2N envs
    for h0, h1 in zip(r0["history"], r1["history"]):
        for key in ("mean_step_reward", "violation", "cost_mean", "terms", "episode",
                    "mean_reward", "env_steps"):
            assert repr(h0[key]) == repr(h1[key]), key
    for i, h in enumerate(r0["history"]):
        rew, cost = _cat(ranks, "rewards", i), _cat(ranks, "costs", i)
        assert abs(h["mean_step_reward"] - rew.mean().item()) <= TOL
        assert abs(h["violation"]["corridor"] - (cost[..., 0] > 0).float().mean().item()) <= TOL
        assert h["env_steps"] == (i + 1) * WORLD * N * T


def test_normalizer_and_cat_equal_single_process(ranks):
    r0 = ranks[0]
    # the normaliser of one process that saw both ranks' observations, step by step
    na, nc = EmpiricalNormalization(9), EmpiricalNormalization(11)
    for (a0, c0), (a1, c1) in zip(*(r["raw_obs"] for r in ranks)):
        na.update(torch.cat([a0, a1]))
        nc.update(torch.cat([c0, c1]))
    assert len(r0["raw_obs"]) == 1 + ITERS * T            # reset + every step
    assert r0["actor_normalizer"]["count"].item() == WORLD * N * (1 + ITERS * T)
    for norm, name in ((na, "actor_normalizer"), (nc, "critic_normalizer")):
        _assert_close(norm.mean, r0[name]["mean"], f"{name}.mean")
        _assert_close(norm.var, r0[name]["var"], f"{name}.var")
    # CaT on the combined costs: the same termination probabilities and running maxima
    cat = ConstraintsAsTerminations(TOY_CAT_P_MAX, [0.0, 0.0], TrainConfig().cat_tau, "cpu")
    for i in range(ITERS):
        costs, survive = _cat(ranks, "costs", i), _cat(ranks, "survive", i)
        for t in range(T):
            _assert_close(1.0 - cat(costs[t]), survive[t], f"CaT survive it {i} step {t}")
    _assert_close(cat.running_max, r0["cat_running_max"], "CaT running max")


def test_update_equals_single_process_on_combined_batch(ranks):
    r0 = ranks[0]
    env = PointMassCorridor(ToyConfig(), num_envs=WORLD * N, seed=SEED)
    ref = OnPolicyRunner(env, TrainConfig(**CFG), verbose=False, tensorboard=False)
    for key, v in params(ref).items():         # same seed: the same start as rank 0
        assert torch.equal(v, r0["init"][key]), key
    st, cfg = ref.alg.storage, ref.cfg
    for i in range(ITERS):
        for key in RAW:
            getattr(st, key).copy_(_cat(ranks, key, i))
        st.step = T
        last = [torch.cat([r["iters"][i][k] for r in ranks])        # (2N,), (2N, K)
                for k in ("last_values", "last_cost_values")]
        st.compute_returns(*last, cfg.gamma, cfg.lam, ref.alg.thresholds)
        # global advantage normalisation = the normalisation of the combined batch
        for key in DERIVED:
            _assert_close(getattr(st, key), _cat(ranks, key, i), f"iteration {i}: {key}")
        # minibatch j of the combined batch = union of the ranks' minibatches j;
        # flat index t N + n of rank r -> t 2N + r N + n of the combined storage
        union = [torch.cat([(idx // N) * (WORLD * N) + r * N + idx % N
                            for r, idx in enumerate(mbs)])
                 for mbs in zip(*(rk["iters"][i]["indices"] for rk in ranks))]
        out = ref.alg.update(i, indices=union)
        for key, v in params(ref).items():
            _assert_close(v, r0["iters"][i]["params"][key], f"iteration {i}: {key}")
        got = r0["iters"][i]["losses"]
        assert out["learning_rate"] == pytest.approx(got["learning_rate"], rel=1e-6)
        for key in ("surrogate", "value_function", "cost_value_function", "cost_violation",
                    "approx_kl", "entropy"):
            assert abs(out[key] - got[key]) <= TOL * max(1.0, abs(got[key])), key


def test_curriculum_share_and_rank_checks(ranks):
    # rank 0: shares 0.2 + 0.4 over 2 episodes, rank 1: 0.9 over 1 -> (0.6 + 0.9) / 3 = 0.5
    for r in ranks:
        assert r["share"] == pytest.approx(0.5, abs=1e-6)
    # num_envs 8 on rank 0 and 9 on rank 1: both ranks refuse
    for r in ranks:
        assert "num_envs differs between ranks (from 8 to 9" in r["check_equal"]


def test_normalizer_moments_add_up_hand_worked():
    # moments relative to the running mean (0 at the start): [n, S1 = sum x, S2 = sum x^2]
    # rank 0 sees {1, 3}: [2, 4, 10]; rank 1 sees {5}: [1, 5, 25]; summed: [3, 9, 35]
    # -> mean 9 / 3 = 3, var 35 / 3 - 3^2 = 8/3 (= ((1-3)^2 + 0 + (5-3)^2) / 3)
    a, b = EmpiricalNormalization(1), EmpiricalNormalization(1)
    m0, m1 = a.moments(torch.tensor([[1.0], [3.0]])), a.moments(torch.tensor([[5.0]]))
    assert m0.tolist() == [2.0, 4.0, 10.0] and m1.tolist() == [1.0, 5.0, 25.0]
    a.merge(m0 + m1)                                   # what the all-reduce hands every rank
    assert a.count.item() == 3 and abs(a.mean.item() - 3.0) <= TOL
    assert abs(a.var.item() - 8.0 / 3.0) <= TOL
    # a second batch {3, 3} merged after: shifted by mean 3 -> [2, 0, 0]; Chan's rule:
    # n = 5, mean 3, var = (8/3 * 3 + 0 * 2 + 0^2 * 3 * 2 / 5) / 5 = 8/5
    m2 = a.moments(torch.tensor([[3.0], [3.0]]))
    assert m2.tolist() == [2.0, 0.0, 0.0]
    a.merge(m2)
    assert abs(a.mean.item() - 3.0) <= TOL and abs(a.var.item() - 1.6) <= TOL
    b.update(torch.tensor([[1.0], [3.0], [5.0], [3.0], [3.0]]))   # the same five in one batch
    assert torch.allclose(a.var, b.var, atol=TOL) and torch.allclose(a.mean, b.mean, atol=TOL)
    with pytest.raises(ValueError, match=r"x of shape \(2, 3\); expected \(B, 1\)"):
        a.update(torch.zeros(2, 3))


def test_init_from_env_single_process_and_bad_variables(monkeypatch):
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    assert distributed.init_from_env("cpu") is None and distributed.is_main(None)
    monkeypatch.setenv("WORLD_SIZE", "1")
    assert distributed.init_from_env("cpu") is None
    monkeypatch.setenv("WORLD_SIZE", "two")
    with pytest.raises(ValueError, match=r"WORLD_SIZE='two'.*\[1, inf\)"):
        distributed.init_from_env("cpu")
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "2")
    with pytest.raises(ValueError, match=r"RANK='2'.*\[0, 1\]"):
        distributed.init_from_env("cpu")
    monkeypatch.setenv("RANK", "1")
    monkeypatch.delenv("MASTER_ADDR", raising=False)
    monkeypatch.delenv("MASTER_PORT", raising=False)
    with pytest.raises(ValueError, match="MASTER_ADDR, MASTER_PORT unset"):
        distributed.init_from_env("cpu")
    for bad in ("meta", "gpu0"):
        with pytest.raises(ValueError, match=f"device '{bad}'; allowed .*: cpu, cuda"):
            distributed.init_from_env(bad)
    # seeds: seed + rank at the start, a distinct stream per resumed rank and iteration
    assert distributed.rank_seed(5, 0) == 5 and distributed.rank_seed(5, 3) == 8
    assert distributed.rank_seed(5, 1, 2) == 5 + 1 + 2 * distributed.SEED_STRIDE
    # what ranks > 0 take from a checkpoint's env state
    assert distributed.shared_env_state({"task": {"curriculum": 1}, "steps": 48,
                                         "arrays": {"x": 0}}) == {"task": {"curriculum": 1},
                                                                  "steps": 48}
    assert distributed.shared_env_state({"pos": torch.zeros(2)}) is None


def test_torchrun_cli_two_ranks_then_resume_in_one(tmp_path, capsys):
    run = tmp_path / "run"
    net = ["--set", "train.actor_hidden_dims=[16,16]", "--set", "train.critic_hidden_dims=[16,16]",
           "--set", f"train.num_steps_per_env={T}", "--device", "cpu", "--num-envs", str(N)]
    def launch():
        cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2", "--nnodes",
               "1", "--master-addr", "127.0.0.1", "--master-port", str(free_port()),
               "-m", "corridorpush", "train", "--task", "toy", "--max-iterations", "2",
               "--run-dir", str(run), "--no-tensorboard", *net]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=180,
                              env={**os.environ, "OMP_NUM_THREADS": "1"})

    p = launch()
    text = (p.stdout + p.stderr).lower()
    if p.returncode != 0 and ("address already in use" in text or "sigabrt" in text):
        # a port taken between probe and bind, or (before shutdown() met at a barrier) a gloo
        # peer aborting at teardown on a loaded machine: one new launch on a new port
        import shutil
        shutil.rmtree(run, ignore_errors=True)
        p = launch()
    assert p.returncode == 0, p.stdout + p.stderr
    # rank 0 alone prints and writes
    assert p.stdout.count("training toy (8 envs x 2 ranks (gloo)") == 1, p.stdout
    assert p.stdout.count("[it 2/2]") == 1
    with open(run / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["iteration"]) for r in rows] == [1, 2]
    assert int(rows[-1]["env_steps"]) == 2 * 2 * N * T            # both ranks' envs count
    ck = torch.load(run / "model_latest.pt", weights_only=False)
    assert ck["iteration"] == 2 and ck["counters"]["world_size"] == 2
    # resume the two-rank run in a single process
    assert main(["train", "--resume", str(run), "--max-iterations", "3",
                 "--no-tensorboard"]) == 0
    assert "resumed" in capsys.readouterr().out
    with open(run / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    assert int(rows[-1]["env_steps"]) == 2 * 2 * N * T + N * T
    ck3 = torch.load(run / "model_latest.pt", weights_only=False)
    assert ck3["iteration"] == 3 and ck3["counters"]["world_size"] == 1
    # the resumed run started from the two-rank checkpoint's networks
    moved = [not torch.equal(ck["policy"][k], ck3["policy"][k]) for k in ck["policy"]]
    assert any(moved)
