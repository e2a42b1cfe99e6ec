"""Training on the real Sim resumes exactly on CPU: physics, task and learner state all restored."""

import torch

import corridorpush as cp
from corridorpush.config import TrainConfig
from corridorpush.learn.runner import OnPolicyRunner

N = 4  # the Sim tests' world count (MuJoCo Warp compiles per world count)


def make_runner(seed=0):
    cfg = cp.SimConfig()
    cfg.terrain.kind = "flat"
    sim = cp.Sim(cfg, num_envs=N, device="cpu", seed=seed, validate_actions=False)
    tc = TrainConfig(actor_hidden_dims=(32, 32), critic_hidden_dims=(32, 32), num_steps_per_env=6,
                     num_mini_batches=2, seed=seed)
    return OnPolicyRunner(sim, tc, sim_cfg=cfg, verbose=False, tensorboard=False)


def params(r):
    return {k: v.detach().clone() for k, v in r.policy.state_dict().items()}


def test_sim_training_resumes_exactly(tmp_path):
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        straight = make_runner()
        straight.learn(3)
        first = make_runner()
        first.learn(1)
        path = first.save(tmp_path / "ckpt.pt")
        del first
        resumed = make_runner(seed=0)
        torch.manual_seed(1234)  # the checkpoint must restore every RNG
        resumed.load(path)
        resumed.learn(2)
        a, b = params(straight), params(resumed)
        for k in a:
            assert torch.equal(a[k], b[k]), f"{k} differs after resume"
        assert torch.equal(straight.env.state.base_pos, resumed.env.state.base_pos)
    finally:
        torch.set_num_threads(n)
