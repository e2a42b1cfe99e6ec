"""The toy constrained task, and the learner on it: return up, corridor violations below 5 %
with the constraint mechanism, clearly more without (CPU, a few seconds per run)."""

import math

import pytest
import torch

from corridorpush.config import TrainConfig
from corridorpush.env import VecEnv
from corridorpush.learn.runner import OnPolicyRunner
from corridorpush.learn.toy import TOY_CAT_P_MAX, PointMassCorridor, ToyConfig

TOL = 1e-6  # one tolerance for this module
ITERATIONS = 25


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_toy_step_hand_computed():
    env = PointMassCorridor(ToyConfig(dt=0.1, max_speed=1.0, half_length=2.0,
                                      speed_limit=1.0, arena_margin=1.5), num_envs=3)
    assert isinstance(env, VecEnv)
    env.pos.copy_(torch.tensor([[0.0, 0.0], [1.0, 0.45], [0.0, 1.5]]))
    env.goal.copy_(torch.tensor([[0.3, 0.4], [1.0, 0.9], [0.0, 0.0]]))
    env.width.fill_(0.5)
    env.step_count.copy_(torch.tensor([0, 10, env.max_episode_length - 1]))
    out = env.step(torch.tensor([[1.0, 0.0], [2.0, 2.0], [0.0, 5.0]]))
    # env0: p = (0.1, 0); |p - g| = |(-0.2, -0.4)| = 0.44721 -> r = exp(-0.44721) = 0.63941;
    #       inside; |u| = 1 -> speed cost 0
    # env1: u clipped (1, 1): p = (1.1, 0.55) -> y > W = 0.5 -> outside;
    #       |u| = sqrt2 -> speed cost 0.41421; |p - g| = |(0.1, -0.35)| = 0.36401 -> r 0.69489
    # env2: p = (0, 1.6): |y| = 1.6 > W + 1.5 = 2.0? no; time-out (step 999 -> 1000)
    assert torch.allclose(out.reward[:2], torch.tensor([0.639407, 0.694891]), atol=1e-5)
    assert torch.allclose(out.cost[:2], torch.tensor([[0.0, 0.0], [1.0, 0.414214]]), atol=1e-5)
    assert out.done.tolist() == [False, False, True]
    assert out.time_out.tolist() == [False, False, True]
    # env2 was reset: a fresh episode that starts inside the corridor at step 0
    assert env.step_count[2].item() == 0 and abs(env.pos[2, 1].item()) <= env.width[2].item()
    # terminated (not a time-out) far outside the corridor
    env.pos[0] = torch.tensor([0.0, env.width[0].item() + 1.45])
    out = env.step(torch.tensor([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]]))
    assert out.done[0].item() and not out.time_out[0].item()


def test_toy_obs_layout_and_state_roundtrip():
    env = PointMassCorridor(num_envs=5, seed=3)
    obs = env.reset()
    assert obs.actor.shape == (5, 9) and obs.critic.shape == (5, 11)
    # edge distances: x - L, -x - L, y - W, -y - W
    x, y, w = env.pos[:, 0], env.pos[:, 1], env.width
    assert torch.allclose(obs.actor[:, 5], x - 2.0, atol=TOL)
    assert torch.allclose(obs.actor[:, 8], -y - w, atol=TOL)
    state = env.state_dict()
    a = [env.step(torch.zeros(5, 2)).obs.actor.clone() for _ in range(3)]
    env.load_state_dict(state)
    b = [env.step(torch.zeros(5, 2)).obs.actor.clone() for _ in range(3)]
    assert all(torch.equal(p, q) for p, q in zip(a, b))
    with pytest.raises(ValueError, match="toy.dt"):
        ToyConfig(dt=0.0).validate()


def _train(method: str, seed: int = 1):
    env = PointMassCorridor(ToyConfig(), num_envs=256, seed=seed)
    cfg = TrainConfig(actor_hidden_dims=(64, 64), critic_hidden_dims=(64, 64),
                      cat_p_max=TOY_CAT_P_MAX, constraint_method=method, seed=seed)
    hist = OnPolicyRunner(env, cfg, verbose=False, tensorboard=False).learn(ITERATIONS)
    last = hist[-5:]
    return (hist[0]["mean_step_reward"], sum(h["mean_step_reward"] for h in last) / 5,
            sum(h["violation"]["corridor"] for h in last) / 5)


@pytest.fixture(scope="module")
def unconstrained():
    return _train("none")


@pytest.mark.parametrize("method", ["np3o", "cat"])
def test_constrained_learning_on_toy(method, unconstrained):
    r0, r1, viol = _train(method)
    _, r1_none, viol_none = unconstrained
    assert r1 > r0 + 0.1, f"{method}: return did not rise ({r0:.3f} -> {r1:.3f})"
    assert viol < 0.05, f"{method}: corridor violation rate {viol:.3f} >= 5 %"
    # without the constraint mechanism the policy goes for the goals outside the corridor
    assert viol_none > 0.15 and viol_none > 5 * viol, (viol_none, viol)
    # ... and collects more reward doing so (the constraint costs return, as it should)
    assert r1_none > r1
    assert math.isfinite(r1)
