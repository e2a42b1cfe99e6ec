"""``train.graph_collect``: the static rollout (``corridorpush.learn.collect``) takes the eager
rollout's steps to the bit on a CPU (toy task and the Sim, through a checkpoint and a resume),
issues a handful of operators a step outside its two bodies, and refuses an env whose info
keys change."""

import math

import pytest
import torch

import corridorpush as cp
from corridorpush.config import TrainConfig
from corridorpush.learn.replay import lockstep_check, replay_check
from corridorpush.learn.runner import OnPolicyRunner
from corridorpush.learn.toy import TOY_CAT_P_MAX, PointMassCorridor, ToyConfig

from op_count import top_level_ops

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def toy_runner(graph_collect: bool | None, run_dir, method: str = "np3o") -> OnPolicyRunner:
    env = PointMassCorridor(ToyConfig(), num_envs=16, device="cpu", seed=3)
    cfg = TrainConfig(seed=3, graph_collect=graph_collect, cat_p_max=TOY_CAT_P_MAX,
                      constraint_method=method, num_steps_per_env=8, num_mini_batches=2,
                      actor_hidden_dims=(32, 32), critic_hidden_dims=(32, 32),
                      save_interval=10 ** 6)
    return OnPolicyRunner(env, cfg, run_dir, verbose=False, tensorboard=False)


def records(hist: list[dict]) -> list[dict]:
    """The training records without the timings (which differ from run to run)."""
    drop = ("wall_time", "collection_time", "learn_time", "steps_per_s")
    return [{k: v for k, v in h.items() if k not in drop} for h in hist]


def same(a, b) -> bool:
    """Equal records, NaN equal to NaN (no episode ended)."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


@pytest.mark.parametrize("method", ["np3o", "cat"])
def test_static_rollout_is_the_eager_rollout_on_the_toy_task(tmp_path, method):
    runs = {}
    for gc in (False, True):
        d = tmp_path / str(gc)
        r = toy_runner(gc, d, method)
        hist = r.learn(2)
        r = toy_runner(gc, d, method)            # a new runner resumes from the checkpoint
        r.load(d / "model_latest.pt")
        hist += r.learn(2)
        runs[gc] = (r, records(hist))
    (eager, rec_e), (static, rec_s) = runs[False], runs[True]
    assert eager.static is None and static.static is not None and not static.static.graphed
    assert len(rec_e) == 4 and same(rec_e, rec_s)
    for p, q in zip(eager.alg.params, static.alg.params, strict=True):
        assert torch.equal(p, q)
    for name in ("actor_obs", "actions", "log_probs", "values", "cost_values", "rewards",
                 "dones", "survive", "returns", "cost_violation"):
        assert torch.equal(getattr(eager.alg.storage, name), getattr(static.alg.storage, name))
    assert torch.equal(eager.actor_normalizer.mean, static.actor_normalizer.mean)
    assert torch.equal(eager._obs[0], static._obs[0])
    assert torch.equal(eager.stats.ep_return, static.stats.ep_return)


def test_static_rollout_is_the_eager_rollout_on_the_sim():
    def run(gc: bool):
        cfg = cp.SimConfig()
        cfg.terrain.kind = "flat"
        sim = cp.Sim(cfg, num_envs=4, device="cpu", seed=0, validate_actions=False)
        tc = TrainConfig(actor_hidden_dims=(32, 32), critic_hidden_dims=(32, 32),
                         num_steps_per_env=6, num_mini_batches=2, seed=0, graph_collect=gc)
        r = OnPolicyRunner(sim, tc, sim_cfg=cfg, verbose=False, tensorboard=False)
        return r, records(r.learn(2))

    (eager, rec_e), (static, rec_s) = run(False), run(True)
    assert same(rec_e, rec_s)
    assert rec_s[-1]["terms"] and rec_s[-1]["violation"]   # every term logged by name
    for p, q in zip(eager.alg.params, static.alg.params, strict=True):
        assert torch.equal(p, q)
    assert torch.equal(eager.env.state.base_pos, static.env.state.base_pos)


def test_eager_learner_on_a_replay_of_the_static_rollouts_sim_chooses_its_actions():
    """The check of the CUDA test and of bench/replay_check.py, here on a CPU where it holds to
    the bit: an eager learner trained on a replay of the Sim outputs a static rollout saw
    chooses the static rollout's actions at every step, through an update, and ends with its
    weights; a stale read in the static rollout breaks it (checked by hand in session 46)."""
    cfg = cp.SimConfig()
    cfg.terrain.kind = "flat"
    sim = cp.Sim(cfg, num_envs=4, device="cpu", seed=0, validate_actions=False)

    def make(env, first: bool) -> OnPolicyRunner:
        tc = TrainConfig(actor_hidden_dims=(32, 32), critic_hidden_dims=(32, 32),
                         num_steps_per_env=6, num_mini_batches=2, seed=0, graph_collect=first)
        return OnPolicyRunner(env, tc, sim_cfg=cfg, verbose=False, tensorboard=False)

    res = replay_check(sim, make, 2)
    static, eager, rec = res["first"], res["replayed"], res["recorder"]
    assert static.static is not None and eager.static is None
    assert len(rec.actions) == len(eager.env.actions) == 12 and len(rec.resets) == 1
    assert res["gap"] == res["control_gap"] == [0.0, 0.0]
    assert same(records(res["history_first"]), records(res["history_replayed"]))
    for p, q in zip(static.alg.params, eager.alg.params, strict=True):
        assert torch.equal(p, q)
    with pytest.raises(IndexError, match="step 13 asked of a recording of 12 steps"):
        eager.env.step(rec.actions[0])
    with pytest.raises(IndexError, match="reset 2 asked of a recording of 1 resets"):
        eager.env.reset()
    with pytest.raises(ValueError, match="iterations = 0; allowed range"):
        replay_check(sim, make, 0)


def test_lockstep_check_holds_one_chunk_and_resumes_both_learners():
    """lockstep_check: the static learner and an eager one on a replay of it, a chunk at a
    time with the recording let go after each, new runners every two chunks: the same actions
    and weights to the bit; each learner keeps its own RNG stream though they alternate."""
    cfg = cp.SimConfig()
    cfg.terrain.kind = "flat"
    sim = cp.Sim(cfg, num_envs=4, device="cpu", seed=0, validate_actions=False)

    def make(env, first: bool) -> OnPolicyRunner:
        tc = TrainConfig(actor_hidden_dims=(32, 32), critic_hidden_dims=(32, 32),
                         num_steps_per_env=3, num_mini_batches=2, seed=0, graph_collect=first,
                         graph_update=first)
        return OnPolicyRunner(env, tc, sim_cfg=cfg, verbose=False, tensorboard=False)

    calls = []
    res = lockstep_check(sim, make, 5, chunk=1, resume_every=2,
                         progress=lambda done, gap: calls.append((done, len(gap))))
    assert calls == [(i, i) for i in range(1, 6)]
    static, eager = res["first"], res["replayed"]
    assert static.static is not None and eager.static is None and static.iteration == 5
    assert res["gap"] == [0.0] * 5 and res["resumes"] == 2 and not res["stopped"]
    assert same(records(res["history_first"]), records(res["history_replayed"]))
    for p, q in zip(static.alg.params, eager.alg.params, strict=True):
        assert torch.equal(p, q)
    rec = static.env
    assert rec.dropped == 15 and rec.outputs == [] and eager.env.steps == 15
    with pytest.raises(IndexError, match=r"step 16 asked of a recording of 15 steps \(15 let go"):
        eager.env.step(torch.zeros(4, 12))
    with pytest.raises(ValueError, match="resume_every = 3; allowed: a multiple of chunk = 2"):
        lockstep_check(sim, make, 4, chunk=2, resume_every=3)
    with pytest.raises(ValueError, match="iterations = 0, chunk = 1"):
        lockstep_check(sim, make, 0, chunk=1)


def test_static_rollout_launches_a_handful_of_operators_a_step(tmp_path):
    """Outside its two bodies (one CUDA graph replay each on a GPU) a static step issues the
    noise draw and the copies of the env's outputs; the eager step's learner part issues some
    hundred operators, each a launch from Python on a GPU."""
    r = toy_runner(True, tmp_path)
    r.learn(1)                                    # buffers made
    e = toy_runner(False, tmp_path / "e")
    e.learn(1)
    obs = e._obs
    s = r.static
    with torch.inference_mode():
        out = r.env.step(s.s.actions)
        outside = top_level_ops(lambda: (s.s.eps.normal_(), s._load(out)), views=False)
        s.s.idx.zero_()
        bodies = top_level_ops(lambda: (s._act(), s._record()), views=False)

        def eager_step():
            e.alg.act(*obs)
            delta = e.alg.process_env_step(out.reward, out.cost, out.done, out.time_out)
            e.stats.record(out.reward, out.cost, out.done, out.info, delta)
            e._observe(out.obs)
            e.alg.storage.clear()
        eager = top_level_ops(eager_step, views=False)
    assert len(outside) <= 12, outside
    assert len(bodies) >= 60 and len(eager) >= 10 * len(outside), (len(bodies), len(eager))


def test_static_rollout_errors(tmp_path):
    with pytest.raises(ValueError, match="train.graph_collect must be true, false or null"):
        TrainConfig(graph_collect="yes").validate()
    r = toy_runner(True, tmp_path)
    r.learn(1)
    step = r.env.step

    def renamed(actions):
        out = step(actions)
        out.info = {**out.info, "episode": {"other": torch.zeros(())}}
        return out
    r.env.step = renamed
    with pytest.raises(RuntimeError, match="info keys changed"):
        r.learn(1)


def test_graph_collect_default_is_on_where_it_captures(tmp_path):
    """``train.graph_collect`` None (the default): the static rollout on a CUDA device with one
    rank only, so a CPU run keeps the eager rollout and ``true`` still asks for the static
    bodies there."""
    assert TrainConfig().graph_collect is None
    TrainConfig(graph_collect=None).validate()
    assert toy_runner(None, tmp_path / "default").static is None
    assert toy_runner(True, tmp_path / "on").static is not None
    assert toy_runner(False, tmp_path / "off").static is None


def test_static_bodies_read_the_same_memory_and_constants_every_step(tmp_path):
    """A CUDA graph of a body replays the memory and the Python numbers of its capture: every
    tensor ``act`` and ``record`` read that they did not make (parameters, normalisers, the
    storage, the statistics' sums, CaT's running maximum, the static buffers) must be the same
    storage, and their operators and constants the same, at every step of three rollouts with
    updates (and the statistics' reset) between; the eager CPU path cannot show it otherwise
    (session 41's stale storage was found that way on the update)."""
    from test_learn_update import _StepRecord
    r = toy_runner(True, tmp_path, method="both")
    seen = {"act": [], "record": []}
    for name in seen:
        body = getattr(r.static, "_" + name)

        def recorded(body=body, name=name):
            with _StepRecord() as mode:
                body()
            seen[name].append(mode)
        setattr(r.static, "_" + name, recorded)
    r.learn(3)
    for name, modes in seen.items():
        assert len(modes) == 3 * 8, name
        # the first record makes the statistics' accumulators; from the second on all is fixed
        ref_in, ref_ops = set(modes[1].inputs), modes[1].ops
        assert len(ref_in) > len(list(r.alg.params)), name
        for i, m in enumerate(modes[2:], 2):
            assert set(m.inputs) == ref_in, (name, i, len(set(m.inputs) ^ ref_in))
            assert m.ops == ref_ops, (name, i)
