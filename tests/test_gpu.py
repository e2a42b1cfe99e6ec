"""CUDA checks: run where a CUDA device exists (the GPU machine), skipped elsewhere."""

import copy

import pytest
import torch
import warp as wp

import corridorpush as cp
from corridorpush.config import RandomizationConfig, SimConfig

pytestmark = pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")


def _cfg(**kw):
    cfg = SimConfig(**kw)
    cfg.terrain.kind = "mixed"
    cfg.rand = RandomizationConfig.off()
    cfg.obs.noise = False
    return cfg


@pytest.mark.parametrize("contacts", ["newton", "probes"])
def test_cuda_step_matches_cpu_and_stays_on_device(contacts):
    runs = {}
    for dev in ("cpu", "cuda:0"):
        sim = cp.Sim(_cfg(terrain_contacts=contacts), num_envs=4, device=dev, seed=0)
        sim.reset()
        a = torch.zeros(4, 12, device=sim.device)
        for _ in range(25):
            out = sim.step(a)
        assert out.reward.device == sim.device and out.obs.actor.device == sim.device
        runs[dev] = (sim.state.base_pos.cpu().clone(), out.obs.actor.cpu().clone())
    torch.testing.assert_close(runs["cpu"][0], runs["cuda:0"][0], atol=2e-3, rtol=0)
    torch.testing.assert_close(runs["cpu"][1], runs["cuda:0"][1], atol=5e-2, rtol=0)


def test_torch_sees_each_steps_results_without_explicit_sync():
    """Stream ordering: actions written by torch reach the graph, outputs reach torch."""
    sim = cp.Sim(_cfg(), num_envs=4, device="cuda:0", seed=0)
    sim.reset()
    a = torch.zeros(4, 12, device=sim.device)
    last = None
    for i in range(10):
        a.fill_(0.5 if i % 2 else -0.5)
        out = sim.step(a)
        cur = out.obs.actor[:, -69 + 40:-69 + 52].clone()  # last-action slice of the newest frame
        assert torch.allclose(cur, torch.full_like(cur, 0.25 * a[0, 0].item()), atol=1e-6)
        last = cur
    assert last is not None


def test_sim_waits_for_torch_work_still_running():
    """Stream ordering under load, as within a rollout (the host runs ahead of the GPU): each
    step's actions come out of some 20 ms of torch work still running when ``step`` is
    called, and nothing synchronises the host in the loop. The Sim must apply each step's
    own actions and torch must read what the Sim wrote after them (the actions' echo in the
    newest observation frame, ``replay.sim_action_echo``), at training-like size."""
    from corridorpush.learn.replay import sim_action_echo
    sim = cp.Sim(_cfg(), num_envs=512, device="cuda:0", seed=0, validate_actions=False)
    sim.reset()
    big = torch.randn(2048, 2048, device=sim.device) / 2048 ** 0.5
    gaps, given = [], []
    for i in range(12):
        x = big
        for _ in range(40):                       # busy: the actions depend on all of it
            x = torch.tanh(x @ big)
        a = x[:512, :12] * 0.0 + (0.5 if i % 2 else -0.5)
        out = sim.step(a)
        gaps.append(sim_action_echo(a, out))      # 0-d tensors: no host sync
        given.append(a[0, 0])
    torch.cuda.synchronize()
    assert [float(v) for v in given] == [0.5 if i % 2 else -0.5 for i in range(12)]
    assert [float(g) for g in gaps] == [0.0] * 12, [float(g) for g in gaps]


_FIRST_CALLS = """
import torch, warp as wp
wp.config.log_level = 40
import corridorpush as cp
from corridorpush.config import RandomizationConfig, SimConfig
cfg = SimConfig(); cfg.rand = RandomizationConfig.off()
sim = cp.Sim(cfg, num_envs=2, device="cuda:0", seed=0)   # no torch CUDA work before this
obs = sim.reset()
out = sim.step(torch.zeros(2, 12, device=sim.device))
print("base height", float(sim.state.base_pos[:, 2].min()))
"""


def test_stream_waits_have_a_cuda_context_on_a_fresh_thread():
    """Warp's Stream.wait_stream has no context guard: called where no CUDA context is current
    (a fresh process before torch has launched anything) it printed "Warp CUDA error 201:
    invalid device context" and did not order the streams (H200, session 18). Each of the Sim's
    waits makes the device's context current; a fresh process must run reset and step silently."""
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-c", _FIRST_CALLS], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "CUDA error" not in r.stdout + r.stderr, (r.stdout + r.stderr)[-2000:]
    assert "base height" in r.stdout


def _cuda_ppo(graph: bool):
    from corridorpush.config import TrainConfig
    from corridorpush.learn.modules import ActorCritic, CostCritic
    from corridorpush.learn.ppo import PPO
    torch.manual_seed(0)
    cfg = TrainConfig(actor_hidden_dims=(64, 32), critic_hidden_dims=(64, 32),
                      num_steps_per_env=8, num_mini_batches=4, num_learning_epochs=2,
                      cat_p_max=(0.1, 0.1), graph_update=graph)
    pol, cc = ActorCritic(6, 7, 3, (64, 32), (64, 32)), CostCritic(7, 2, (64, 32))
    alg = PPO(pol.cuda(), cc.cuda(), cfg, [0.0, 0.0], "cuda:0")
    alg.init_storage(32, 6, 7, 3)
    return alg


def _cuda_fill(alg, seed: int):
    g = torch.Generator(device="cuda:0").manual_seed(seed)
    torch.manual_seed(seed)
    r = lambda *s: torch.randn(*s, device="cuda:0", generator=g)   # noqa: E731
    with torch.inference_mode():
        for _ in range(alg.cfg.num_steps_per_env):
            alg.act(r(32, 6), r(32, 7))
            alg.process_env_step(r(32), r(32, 2).abs(), torch.zeros(32, dtype=torch.bool,
                                 device="cuda:0"), torch.zeros(32, dtype=torch.bool,
                                 device="cuda:0"))
        alg.compute_returns(r(32, 7))


def test_graph_update_replays_the_eager_update():
    """train.graph_update: each minibatch step replayed as a captured CUDA graph takes the
    eager update's steps (parameters, learning rate, losses), over two updates with a changed
    kappa, and again after an optimizer state load (which makes it capture anew)."""
    torch.backends.cuda.matmul.allow_tf32 = False
    eager, graph = _cuda_ppo(False), _cuda_ppo(True)
    for it, seed in ((0, 1), (5, 2)):
        outs = []
        for alg in (eager, graph):
            _cuda_fill(alg, seed)
            torch.manual_seed(10 + seed)             # the same minibatch permutations
            outs.append(alg.update(iteration=it))
        assert isinstance(graph._graph, torch.cuda.CUDAGraph)
        a, b = outs
        assert a["skipped_updates"] == b["skipped_updates"] == 0
        assert a["learning_rate"] == pytest.approx(b["learning_rate"], rel=1e-6)
        for key in ("surrogate", "value_function", "approx_kl", "cost_value_function"):
            assert a[key] == pytest.approx(b[key], rel=1e-4, abs=1e-6), key
    for p, q in zip(eager.params, graph.params):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6)
    graph.load_state_dict(copy.deepcopy(eager.state_dict()))   # own tensors, as from a file
    assert graph._graph is None
    for alg in (eager, graph):
        _cuda_fill(alg, 3)
        torch.manual_seed(13)
        alg.update(iteration=6)
    for p, q in zip(eager.params, graph.params):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6)
    torch.backends.cuda.matmul.allow_tf32 = True


def _cuda_runner(env, graph_collect: bool, run_dir=None, sim_cfg=None, graph_update=False,
                 **kw):
    from corridorpush.config import TrainConfig
    from corridorpush.learn.runner import OnPolicyRunner
    cfg = TrainConfig(actor_hidden_dims=(64, 32), critic_hidden_dims=(64, 32),
                      num_steps_per_env=8, num_mini_batches=2, seed=0, tf32=False,
                      graph_update=graph_update, graph_collect=graph_collect,
                      save_interval=10 ** 6, **kw)
    return OnPolicyRunner(env, cfg, run_dir, sim_cfg=sim_cfg, verbose=False, tensorboard=False)


def test_graph_collect_replays_the_eager_rollout(tmp_path):
    """train.graph_collect on CUDA: the learner's side of each rollout step replayed as two
    captured CUDA graphs, with the update graphed too, takes the eager training's steps on the
    toy task (records and weights after 3 iterations, a checkpoint, and 2 more in a new runner
    that captures anew), and runs beside the Sim's own Warp graph (4 envs, 2 iterations): an
    eager learner trained on a replay of the Sim's outputs chooses its actions at every step and
    ends with the same networks."""
    from corridorpush.learn.toy import TOY_CAT_P_MAX, PointMassCorridor, ToyConfig
    runs = {}
    for gc in (False, True):
        d = tmp_path / f"toy{gc}"
        env = lambda: PointMassCorridor(ToyConfig(), num_envs=64, device="cuda:0", seed=1)  # noqa
        # the graphed run graphs the update too: its capture, outside inference mode, follows
        # the rollout's, inside it (collect._prime_generator)
        r = _cuda_runner(env(), gc, d, graph_update=gc, cat_p_max=TOY_CAT_P_MAX)
        hist = r.learn(3)
        r = _cuda_runner(env(), gc, d, graph_update=gc, cat_p_max=TOY_CAT_P_MAX)
        r.load(d / "model_latest.pt")
        hist += r.learn(2)
        runs[gc] = (r, hist)
    (eager, he), (static, hs) = runs[False], runs[True]
    assert static.static.graphed and static.alg.graph_captured
    for a, b in zip(he, hs, strict=True):
        for key in ("mean_step_reward", "surrogate", "value_function", "approx_kl"):
            assert a[key] == pytest.approx(b[key], rel=1e-4, abs=1e-6), key
    for p, q in zip(eager.alg.params, static.alg.params):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6)
    # the Sim: two runs of its contact solve on CUDA need not repeat to the bit, and Adam makes
    # rounding-size differences on an input that is zero up to rounding steps of the learning
    # rate's size (corridorpush/learn/replay.py); so an eager learner trains on a replay of
    # what the graphed one's Sim gave and must choose its actions at every step
    from corridorpush.learn.replay import network_outputs, replay_check
    cfg = _cfg()
    sim = cp.Sim(cfg, num_envs=4, device="cuda:0", seed=0)
    res = replay_check(sim, lambda env, first: _cuda_runner(env, first, sim_cfg=cfg,
                                                            graph_update=first), 2)
    static, eager = res["first"], res["replayed"]
    assert static.static.graphed and static.alg.graph_captured and sim._graph is not None
    assert len(res["recorder"].actions) == len(eager.env.actions) == 16
    assert max(res["control_gap"]) < 1e-6, res["control_gap"]   # eager repeats on CUDA
    assert max(res["gap"]) < 1e-5, res["gap"]
    for a, b in zip(res["history_replayed"], res["history_first"], strict=True):
        for key in ("mean_step_reward", "surrogate", "value_function", "approx_kl"):
            assert a[key] == pytest.approx(b[key], rel=1e-4, abs=1e-6), key
    # the trained networks as functions, on the last rollout's observations
    obs = (static.alg.storage.actor_obs, static.alg.storage.critic_obs)
    outs = [network_outputs(r, *obs) for r in (static, eager)]
    for a, b in zip(*outs, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    assert torch.isfinite(sim.state.base_pos).all()


def test_graph_update_stays_the_eager_update_in_lockstep():
    """lockstep_check on CUDA (4 envs, 6 iterations of 8 steps, 2 at a time, both learners
    resumed in new runners after 4): the graphed update and an eager learner on the replay of
    its Sim choose the same actions through every chunk, three captures and a resume, and the
    Sim applied every action the graphed learner gave it (its echo in the observations)."""
    from corridorpush.learn.replay import lockstep_check, sim_action_echo
    cfg = _cfg()
    sim = cp.Sim(cfg, num_envs=4, device="cuda:0", seed=0)
    res = lockstep_check(sim, lambda env, first: _cuda_runner(env, False, sim_cfg=cfg,
                                                              graph_update=first),
                         6, chunk=2, resume_every=4, tol=1e-5, echo=sim_action_echo)
    assert res["first"].alg.graph_captured and not res["replayed"].alg.graph_captured
    assert res["iterations"] == 6 and res["resumes"] == 1 and not res["stopped"]
    assert max(res["gap"]) < 1e-5, res["gap"]
    assert res["echo_gap"] == [0.0] * 6, res["echo_gap"]
    assert res["first"].env.dropped == 48 and res["replayed"].env.steps == 48
