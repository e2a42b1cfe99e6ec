"""PPO / NP3O losses, the penalty schedule, CaT probabilities and the PPO update (CPU)."""

import math

import numpy as np
import pytest
import torch

from corridorpush.config import TrainConfig
from corridorpush.learn.cat import (CAT_EPS, ConstraintsAsTerminations, termination_probability,
                                    update_running_max)
from corridorpush.learn.modules import ActorCritic, CostCritic
from corridorpush.learn.ppo import (PPO, cost_surrogate, entropy_weight, gaussian_kl,
                                    np3o_violation_loss, penalty_weight, surrogate_loss,
                                    validate_train_config, value_loss)
from corridorpush.learn.storage import MiniBatch

TOL = 1e-5  # one tolerance for this module


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def t(x):
    return torch.tensor(x, dtype=torch.float32)


# ------------------------------------------------------------------ NP3O / PPO losses
# A hand-worked minibatch: M = 2 samples, K = 2 constraints, clip 0.2, kappa 2.
# ratios rho = (1.5, 0.9)  ->  clip(rho) = (1.2, 0.9)
LOGP, OLD = t([math.log(1.5), math.log(0.9)]), t([0.0, 0.0])
ADV = t([1.0, -2.0])
CADV = t([[1.0, -0.5], [-1.0, 2.0]])
VIOL = t([[-1.0, 0.2], [-0.6, 0.0]])


def test_surrogate_hand_computed():
    # sample 0: max(-1.5*1, -1.2*1) = -1.2; sample 1: max(-0.9*-2, -0.9*-2) = 1.8; mean 0.3
    assert abs(surrogate_loss(LOGP, OLD, ADV, 0.2).item() - 0.3) < TOL


def test_np3o_loss_hand_computed():
    # cost surrogate, k0: max(1.5*1, 1.2*1) = 1.5 and max(-0.9, -0.9) = -0.9 -> mean 0.3
    #                 k1: max(-0.75, -0.6) = -0.6 and max(1.8, 1.8) = 1.8   -> mean 0.6
    assert torch.allclose(cost_surrogate(LOGP, OLD, CADV, 0.2), t([0.3, 0.6]), atol=TOL)
    total, per_k = np3o_violation_loss(LOGP, OLD, CADV, VIOL, 0.2, kappa=2.0)
    # mean violations: k0 (-1 - 0.6)/2 = -0.8, k1 (0.2 + 0)/2 = 0.1
    # k0: 2 * relu(0.3 - 0.8) = 0;  k1: 2 * relu(0.6 + 0.1) = 1.4;  total 1.4
    assert torch.allclose(per_k, t([0.0, 1.4]), atol=TOL)
    assert abs(total.item() - 1.4) < TOL
    # per constraint, not averaged: averaging first would give 2 * relu((-0.5 + 0.7)/2) = 0.2
    assert abs(total.item() - 0.2) > 1.0


def test_np3o_gradient_only_from_violated_constraint():
    logp = LOGP.clone().requires_grad_(True)
    total, _ = np3o_violation_loss(logp, OLD, CADV, VIOL, 0.2, kappa=2.0)
    total.backward()
    # only k1 is active: d/dlogp_i of 2 * mean_i max(rho_i A_i1, clip(rho_i) A_i1)
    # sample 0: the max is the clipped branch (-0.6 > -0.75): zero gradient
    # sample 1: rho inside the clip range, d(rho A)/dlogp = rho A = 0.9*2 = 1.8 -> 2*1.8/2 = 1.8
    assert torch.allclose(logp.grad, t([0.0, 1.8]), atol=TOL)


def test_value_loss_hand_computed():
    pred, old, ret = t([1.0, 0.0]), t([0.5, 0.0]), t([0.0, 1.0])
    # unclipped: (1)^2 = 1, (-1)^2 = 1; clipped pred: 0.5 + clamp(0.5, +-0.2) = 0.7 -> 0.49,
    # 0 + 0 = 0 -> 1; max -> (1, 1); mean 1.0
    assert abs(value_loss(pred, old, ret, 0.2).item() - 1.0) < TOL
    pred, old, ret = t([0.0]), t([1.0]), t([0.0])
    # unclipped 0; clipped 1 + clamp(-1) = 0.8 -> 0.64; max 0.64
    assert abs(value_loss(pred, old, ret, 0.2).item() - 0.64) < TOL
    assert abs(value_loss(pred, old, ret, 0.2, clipped=False).item()) < TOL


def test_gaussian_kl_against_torch():
    g = torch.Generator().manual_seed(0)
    mu0, mu1 = torch.randn(16, 3, generator=g), torch.randn(16, 3, generator=g)
    s0, s1 = torch.rand(16, 3, generator=g) + 0.5, torch.rand(16, 3, generator=g) + 0.5
    ref = torch.distributions.kl_divergence(torch.distributions.Normal(mu0, s0),
                                            torch.distributions.Normal(mu1, s1)).sum(-1).mean()
    # the +1e-5 inside the log (rsl_rl) moves the value by at most ~1e-5 * s0/s1 per dim
    assert abs(gaussian_kl(mu0, s0, mu1, s1).item() - ref.item()) < 3 * 3e-5


def test_penalty_weight_schedule_bounded():
    # kappa_t = min(kappa_max, kappa_0 * growth^t)
    assert penalty_weight(0, 1.0, 1.0004, 10.0) == 1.0
    assert abs(penalty_weight(1000, 1.0, 1.0004, 10.0) - 1.0004 ** 1000) < 1e-9   # 1.4918
    assert penalty_weight(10 ** 6, 1.0, 1.0004, 10.0) == 10.0
    ks = [penalty_weight(i, 0.5, 1.01, 2.0) for i in range(0, 400, 7)]
    assert all(b >= a for a, b in zip(ks, ks[1:])) and max(ks) == 2.0


# ------------------------------------------------------------------ CaT
def test_cat_worked_example():
    cat = ConstraintsAsTerminations([0.25, 0.1], [0.0, 0.0], tau=0.5, device="cpu")
    # step 1: violations = costs; the first step sets the running max to the batch max (1, 2)
    d = cat(t([[0.0, 2.0], [1.0, 0.0], [0.5, 1.0]]))
    # env0: k1 2/2 -> 0.1; env1: k0 1/1 -> 0.25; env2: max(0.25*0.5, 0.1*0.5) = 0.125
    assert torch.allclose(cat.running_max, t([1.0, 2.0]), atol=TOL)
    assert torch.allclose(d, t([0.1, 0.25, 0.125]), atol=TOL)
    # step 2: batch max (0.2, 6) -> m = 0.5*(1, 2) + 0.5*(0.2, 6) = (0.6, 4)
    d = cat(t([[0.2, 0.0], [0.0, 0.0], [0.0, 6.0]]))
    # env0: 0.25 * 0.2/0.6 = 0.083333; env1: 0; env2: 6/4 clipped to 1 -> 0.1
    assert torch.allclose(cat.running_max, t([0.6, 4.0]), atol=TOL)
    assert torch.allclose(d, t([0.25 / 3, 0.0, 0.1]), atol=TOL)


def test_cat_threshold_and_never_violated():
    cat = ConstraintsAsTerminations([0.5, 1.0], [0.5, 0.0], tau=0.9, device="cpu")
    # k0 threshold 0.5: costs 0.5 and 1.0 -> violations 0 and 0.5; k1 never violated
    d = cat(t([[0.5, 0.0], [1.0, 0.0]]))
    # running max (0.5, eps): env0 0; env1 0.5 * 0.5/0.5 = 0.5
    assert torch.allclose(d, t([0.0, 0.5]), atol=TOL)
    assert abs(cat.running_max[1].item() - CAT_EPS) < 1e-12


def test_cat_random_against_numpy():
    g = torch.Generator().manual_seed(4)
    p_max, tau = np.array([0.25, 0.1, 0.5]), 0.95
    cat = ConstraintsAsTerminations(p_max.tolist(), [0.0, 0.1, 0.0], tau, "cpu")
    m = None
    for _ in range(5):
        c = torch.rand(9, 3, generator=g) * (torch.rand(9, 3, generator=g) < 0.4)
        d = cat(c)
        v = np.maximum(c.numpy() - np.array([0.0, 0.1, 0.0]), 0.0)
        bm = np.maximum(v.max(0), CAT_EPS)
        m = bm if m is None else tau * m + (1 - tau) * bm
        ref = (p_max * np.clip(v / m, 0.0, 1.0)).max(1)
        assert np.allclose(cat.running_max.numpy(), m, atol=TOL)
        assert np.allclose(d.numpy(), ref, atol=TOL)
    # the pure functions agree with the class
    assert torch.allclose(termination_probability(t([[1.0, 0.0, 0.0]]), t([2.0, 1.0, 1.0]),
                                                  t(p_max.tolist())), t([0.125]), atol=TOL)
    rm = update_running_max(t([1.0]), t([[3.0]]), 0.5, torch.tensor(True))
    assert abs(rm.item() - 2.0) < TOL                # 0.5*1 + 0.5*3


def test_cat_bad_input():
    with pytest.raises(ValueError, match="cat_p_max"):
        ConstraintsAsTerminations([0.1], [0.0, 0.0], 0.9, "cpu")
    with pytest.raises(ValueError, match=r"cat_p_max\[0\].*\[0, 1\]"):
        ConstraintsAsTerminations([1.5], [0.0], 0.9, "cpu")
    with pytest.raises(ValueError, match="cat_tau"):
        ConstraintsAsTerminations([0.1], [0.0], 1.0, "cpu")


# ------------------------------------------------------------------ PPO update
def _ppo(method="np3o", **kw):
    torch.manual_seed(0)
    cfg = TrainConfig(actor_hidden_dims=(8,), critic_hidden_dims=(8,), cat_p_max=(0.1, 0.1),
                      constraint_method=method, **kw)
    pol, cc = ActorCritic(4, 5, 2, (8,), (8,)), CostCritic(5, 2, (8,))
    return PPO(pol, cc, cfg, [0.0, 0.0], "cpu")


def _minibatch(alg, m=6):
    g = torch.Generator().manual_seed(5)
    r = lambda *s: torch.randn(m, *s, generator=g)
    obs, cobs = r(4), r(5)
    with torch.no_grad():
        act, logp, mu, sigma = alg.policy.act(obs)
        return MiniBatch(obs, cobs, act, logp + 0.1 * r(), mu, sigma, r(), r(), r(),
                         r(2).abs(), r(2).abs(), r(2), r(2))


def test_ppo_total_loss_composition():
    alg = _ppo(entropy_coef=0.01, value_loss_coef=0.5, cost_value_loss_coef=2.0,
               cost_violation_loss_coef=3.0)
    mb = _minibatch(alg)
    loss, _, _ = alg._losses(mb)
    dist = alg.policy.distribution(mb.actor_obs)
    lp = dist.log_prob(mb.actions).sum(-1)
    l_viol, _ = np3o_violation_loss(lp, mb.old_log_prob, mb.cost_advantages,
                                    mb.cost_violation, 0.2, alg.kappa)
    ref = (surrogate_loss(lp, mb.old_log_prob, mb.advantages, 0.2)
           + 0.5 * value_loss(alg.policy.evaluate(mb.critic_obs), mb.values, mb.returns, 0.2)
           + 2.0 * value_loss(alg.cost_critic(mb.critic_obs), mb.cost_values, mb.cost_returns,
                              0.2)
           + 3.0 * l_viol - 0.01 * dist.entropy().sum(-1).mean())
    assert abs(loss.item() - ref.item()) < TOL
    # without NP3O the constrained terms are left out
    alg_none = _ppo("none", entropy_coef=0.01, value_loss_coef=0.5)
    loss_none, _, _ = alg_none._losses(mb)
    ref_none = (surrogate_loss(lp, mb.old_log_prob, mb.advantages, 0.2)
                + 0.5 * value_loss(alg.policy.evaluate(mb.critic_obs), mb.values, mb.returns,
                                   0.2) - 0.01 * dist.entropy().sum(-1).mean())
    assert abs(loss_none.item() - ref_none.item()) < TOL


def _fill(alg, n=8):
    alg.init_storage(n, 4, 5, 2)
    _rollout(alg, 6)


def _rollout(alg, seed: int):
    """A rollout into the learner's storage as the runner makes one (no init_storage)."""
    g = torch.Generator().manual_seed(seed)
    n = alg.storage.num_envs
    with torch.inference_mode():
        for _ in range(alg.cfg.num_steps_per_env):
            obs, cobs = torch.randn(n, 4, generator=g), torch.randn(n, 5, generator=g)
            alg.act(obs, cobs)
            alg.process_env_step(torch.rand(n, generator=g), torch.rand(n, 2, generator=g),
                                 torch.zeros(n, dtype=torch.bool),
                                 torch.zeros(n, dtype=torch.bool))
        alg.compute_returns(torch.randn(n, 5, generator=g))


def test_ppo_update_changes_parameters_and_adapts_lr():
    alg = _ppo(num_steps_per_env=6, num_mini_batches=2, num_learning_epochs=2)
    before = [p.detach().clone() for p in alg.params]
    _fill(alg)
    out = alg.update(iteration=0)
    assert out["rollout_finite"] and out["skipped_updates"] == 0
    assert any(not torch.equal(a, b) for a, b in zip(before, alg.params))
    assert out["learning_rate"] != 1e-3 and 1e-5 <= out["learning_rate"] <= 1e-2
    assert len(out["cost_violation_k"]) == 2
    assert alg.storage.step == 0


def test_ppo_update_skips_nan_loss():
    alg = _ppo(num_steps_per_env=6, num_mini_batches=2, num_learning_epochs=2)
    _fill(alg)
    alg.cfg.value_loss_coef = float("nan")          # finite rollout, NaN loss
    before = [p.detach().clone() for p in alg.params]
    out = alg.update(iteration=0)
    assert out["rollout_finite"] and out["skipped_updates"] == 4
    assert all(torch.equal(a, b) for a, b in zip(before, alg.params))


def test_ppo_update_skips_nonfinite_rollout():
    alg = _ppo(num_steps_per_env=6, num_mini_batches=2, num_learning_epochs=2)
    _fill(alg)
    alg.storage.actor_obs[2, 3, 1] = float("nan")
    before = [p.detach().clone() for p in alg.params]
    out = alg.update(iteration=0)
    assert not out["rollout_finite"] and out["skipped_updates"] == 4
    assert all(torch.equal(a, b) for a, b in zip(before, alg.params))


def test_entropy_weight_schedule():
    assert entropy_weight(0, 0.01, 0.003, 0) == entropy_weight(10 ** 6, 0.01, 0.003, 0) == 0.01
    assert entropy_weight(0, 0.01, 0.003, 100) == 0.01
    assert abs(entropy_weight(50, 0.01, 0.003, 100) - 0.0065) < 1e-12
    assert entropy_weight(100, 0.01, 0.003, 100) == entropy_weight(10 ** 6, 0.01, 0.003, 100)
    assert entropy_weight(100, 0.01, 0.003, 100) == 0.003


def test_ppo_update_anneals_the_entropy_bonus():
    """The update's loss takes the schedule's value at its iteration: at the end of an anneal to
    0 it takes the same steps, to the bit, as a learner without the bonus, and other steps than
    one that keeps it; the value is in the update's output (logged as Loss/entropy_coef)."""
    kw = dict(num_steps_per_env=6, num_mini_batches=2, num_learning_epochs=2)

    def updated(iteration, **cfg):
        alg = _ppo(**cfg, **kw)            # the same weights and rollout for every config
        _fill(alg)
        return alg, alg.update(iteration=iteration)

    annealed, out = updated(10, entropy_coef=0.05, entropy_coef_final=0.0,
                            entropy_anneal_iterations=10)
    plain, out_plain = updated(10, entropy_coef=0.0)
    kept, out_kept = updated(10, entropy_coef=0.05)
    assert out["entropy_coef"] == out_plain["entropy_coef"] == 0.0
    assert out_kept["entropy_coef"] == 0.05
    assert all(torch.equal(a, b) for a, b in zip(annealed.params, plain.params))
    assert any(not torch.equal(a, b) for a, b in zip(annealed.params, kept.params))
    _, out_mid = updated(4, entropy_coef=0.05, entropy_coef_final=0.0,
                         entropy_anneal_iterations=10)
    assert abs(out_mid["entropy_coef"] - 0.03) < 1e-12


def test_validate_train_config_ranges():
    with pytest.raises(ValueError, match=r"cat_p_max has 5 values .* 2 costs"):
        validate_train_config(TrainConfig(), 2)
    with pytest.raises(ValueError, match=r"train.max_grad_norm = 0.0 .* \(0.0"):
        validate_train_config(TrainConfig(max_grad_norm=0.0), 5)
    with pytest.raises(ValueError, match="np3o_penalty_max"):
        validate_train_config(TrainConfig(np3o_penalty_max=0.5), 5)
    with pytest.raises(ValueError, match=r"train.np3o_penalty_max = nan is outside"):
        validate_train_config(TrainConfig(np3o_penalty_max=float("nan")), 5)
    with pytest.raises(ValueError, match="np3o_penalty_growth"):
        validate_train_config(TrainConfig(np3o_penalty_growth=0.9), 5)
    with pytest.raises(ValueError, match="constraint_method"):
        validate_train_config(TrainConfig(constraint_method="lagrange"), 5)
    with pytest.raises(ValueError, match=r"train.entropy_coef_final = -0.1 is outside"):
        validate_train_config(TrainConfig(entropy_coef_final=-0.1), 5)
    with pytest.raises(ValueError, match="train.entropy_anneal_iterations must be an integer"):
        TrainConfig(entropy_anneal_iterations=2.5).validate()
    with pytest.raises(ValueError, match=r"train.entropy_anneal_iterations = -1 is outside"):
        TrainConfig(entropy_anneal_iterations=-1).validate()
    assert validate_train_config(TrainConfig(), 5).learning_rate == 1e-3
