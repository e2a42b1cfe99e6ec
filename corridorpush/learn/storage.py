"""Rollout storage, GAE with time-out bootstrapping, cost GAE and the NP3O cost normalisation.

Buffers are ``(T, N, ...)`` with ``T = num_steps_per_env`` and ``N = num_envs``; they are
allocated once and filled with ``copy_`` (the env hands out views that it reuses).

Conventions, per step ``t`` of env ``n`` (``s_t`` the state the action was taken in):

* ``done_t``: the episode ended after this step (env already reset).
* ``time_out_t`` (subset of ``done_t``): ended by the time limit; the return is bootstrapped with
  ``V(s_t)`` as a stand-in for the value of the lost terminal state (rsl_rl convention; the env
  hands out the next episode's first observation, not the terminal one).
* ``survive_t = 1 - delta_t`` (Constraints-as-Terminations, 1 when CaT is off): the probability
  that the episode goes on; it scales this step's reward and the discount of everything after.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

ADV_EPS = 1e-8
"""Added to standard deviations when normalising advantages."""


def compute_gae(rewards: torch.Tensor, values: torch.Tensor, last_values: torch.Tensor,
                dones: torch.Tensor, time_outs: torch.Tensor, gamma: float, lam: float,
                survive: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation, for rewards (T, N) or costs (T, N, K).

    ``rewards``/``values`` are (T, N, *E); ``last_values`` (N, *E) = V(s_T) of the observation
    after the last step; ``dones``/``time_outs``/``survive`` are (T, N). With
    ``m_t = 1 - done_t`` and ``s_t = survive_t``::

        r'_t  = s_t * (r_t + gamma * V(s_t) * time_out_t)       # time-out bootstrap, CaT scale
        d_t   = r'_t + gamma * s_t * m_t * V(s_{t+1}) - V(s_t)  # TD error
        A_t   = d_t + gamma * lam * s_t * m_t * A_{t+1}         # A_T = 0
        R_t   = A_t + V(s_t)                                    # return target

    Returns (returns, advantages), both shaped like ``rewards``.
    """
    if rewards.shape != values.shape or last_values.shape != values.shape[1:]:
        raise ValueError(f"compute_gae: rewards {tuple(rewards.shape)}, values "
                         f"{tuple(values.shape)} and last_values {tuple(last_values.shape)} "
                         "must be (T, N, ...), (T, N, ...), (N, ...)")
    extra = (1,) * (values.dim() - 2)                 # broadcast (T, N) masks over E
    not_done = (~dones.bool()).to(values.dtype).reshape(*dones.shape, *extra)
    timeout = time_outs.to(values.dtype).reshape(*time_outs.shape, *extra)
    surv = (torch.ones_like(not_done) if survive is None
            else survive.to(values.dtype).reshape(*survive.shape, *extra))
    r_eff = surv * (rewards + gamma * values * timeout)
    advantages = torch.zeros_like(values)
    adv_next = torch.zeros_like(last_values)
    for t in reversed(range(values.shape[0])):
        next_values = last_values if t == values.shape[0] - 1 else values[t + 1]
        carry = gamma * surv[t] * not_done[t]
        delta = r_eff[t] + carry * next_values - values[t]     # TD error
        adv_next = delta + lam * carry * adv_next               # A_t = d_t + gamma lam A_{t+1}
        advantages[t] = adv_next
    return advantages + values, advantages


def batch_mean_std(flat: torch.Tensor, dist=None) -> tuple[torch.Tensor, torch.Tensor]:
    """(S, K) samples -> (mean (K,), unbiased std (K,)) over the S samples of this rank, or of
    every rank with ``dist`` (a ``Distributed``), in two passes::

        n = sum_r S_r,   mu = sum_r sum_i x_i / n,   sigma^2 = sum_r sum_i (x_i - mu)^2 / (n - 1)

    (sigma = 0 for a single sample)."""
    if dist is None:
        mu = flat.mean(0)
        return mu, flat.std(0) if flat.shape[0] > 1 else torch.zeros_like(mu)
    k = flat.shape[1]
    count = torch.full((1,), float(flat.shape[0]), dtype=flat.dtype, device=flat.device)
    first = dist.all_reduce_sum(torch.cat([flat.sum(0), count]))
    n = first[k]
    mu = first[:k] / n
    sq = dist.all_reduce_sum(((flat - mu) ** 2).sum(0))
    sigma = torch.where(n > 1, (sq / (n - 1).clamp(min=1.0)).sqrt(), torch.zeros_like(mu))
    return mu, sigma


def normalize_advantages(adv: torch.Tensor, dist=None) -> torch.Tensor:
    """(T, N) -> (T, N): ``(A - mean(A)) / (std(A) + eps)`` over the whole batch (of every
    rank, with ``dist``)."""
    if dist is None:
        return (adv - adv.mean()) / (adv.std() + ADV_EPS)
    mu, sigma = batch_mean_std(adv.reshape(-1, 1), dist)
    return (adv - mu[0]) / (sigma[0] + ADV_EPS)


def normalize_cost_advantages(cost_adv: torch.Tensor, cost_returns: torch.Tensor, gamma: float,
                              thresholds: torch.Tensor, dist=None
                              ) -> tuple[torch.Tensor, torch.Tensor]:
    """NP3O per-constraint normalisation. Inputs (T, N, K) and ``thresholds`` d (K,).

    For each constraint k, over all T*N samples (of every rank, with ``dist``): mean mu_k and
    std sigma_k of A^C_k, then::

        Ahat^C_k = (A^C_k - mu_k) / (sigma_k + eps)
        v_k      = ((1 - gamma) R^C_k - d_k + mu_k) / (sigma_k + eps)

    ``v_k`` is the P3O violation term ``(1 - gamma)(J_Ck - d_k / (1 - gamma))`` estimated per
    sample from the cost return R^C_k (``(1 - gamma) J`` is the average per-step cost, compared
    with the per-step threshold d_k) and divided by the same sigma_k, so that the clipped
    surrogate of the normalised advantage plus ``v_k`` approximates the P3O constraint term of
    the unnormalised one divided by sigma_k (the ``+ mu_k`` puts back the mean removed from A^C).
    Returns (Ahat^C, v), both (T, N, K).
    """
    mu, sigma = batch_mean_std(cost_adv.reshape(-1, cost_adv.shape[-1]), dist)
    adv_hat = (cost_adv - mu) / (sigma + ADV_EPS)
    violation = ((1.0 - gamma) * cost_returns - thresholds + mu) / (sigma + ADV_EPS)
    return adv_hat, violation


@dataclass
class MiniBatch:
    """One minibatch, flattened over (T, N): ``M`` samples."""

    actor_obs: torch.Tensor       # (M, A) normalised actor observation
    critic_obs: torch.Tensor      # (M, C) normalised critic observation
    actions: torch.Tensor         # (M, U)
    old_log_prob: torch.Tensor    # (M,)
    old_mu: torch.Tensor          # (M, U)
    old_sigma: torch.Tensor       # (M, U)
    values: torch.Tensor          # (M,)   V at collection
    returns: torch.Tensor         # (M,)
    advantages: torch.Tensor      # (M,)   normalised
    cost_values: torch.Tensor     # (M, K) V^C at collection
    cost_returns: torch.Tensor    # (M, K)
    cost_advantages: torch.Tensor  # (M, K) normalised per constraint
    cost_violation: torch.Tensor  # (M, K) v_k of normalize_cost_advantages


class RolloutStorage:
    """Fixed-size (T, N) buffers for one rollout, filled step by step, then turned into
    minibatches. ``add`` copies its inputs."""

    def __init__(self, num_envs: int, num_steps: int, num_actor_obs: int, num_critic_obs: int,
                 num_actions: int, num_costs: int, device: torch.device | str):
        t, n = int(num_steps), int(num_envs)
        z = lambda *s, dtype=torch.float32: torch.zeros(t, n, *s, dtype=dtype, device=device)
        self.actor_obs = z(num_actor_obs)
        self.critic_obs = z(num_critic_obs)
        self.actions = z(num_actions)
        self.rewards = z()
        self.costs = z(num_costs)
        self.dones = z(dtype=torch.bool)
        self.time_outs = z(dtype=torch.bool)
        self.survive = z()
        self.values = z()
        self.cost_values = z(num_costs)
        self.log_probs = z()
        self.mu = z(num_actions)
        self.sigma = z(num_actions)
        self.returns = z()
        self.advantages = z()
        self.cost_returns = z(num_costs)
        self.cost_advantages = z(num_costs)
        self.cost_violation = z(num_costs)
        self.num_steps, self.num_envs, self.device = t, n, torch.device(device)
        self.step = 0

    def add(self, actor_obs, critic_obs, actions, log_prob, mu, sigma, values, cost_values,
            rewards, costs, dones, time_outs, survive) -> None:
        """Record one transition; every argument has leading dimension N."""
        if self.step >= self.num_steps:
            raise RuntimeError(f"RolloutStorage overflow: already holds {self.num_steps} steps; "
                               "call clear() after each update")
        i = self.step
        for buf, x in self._pairs(actor_obs, critic_obs, actions, log_prob, mu, sigma, values,
                                  cost_values, rewards, costs, dones, time_outs, survive):
            buf[i].copy_(x)
        self.step += 1

    def write(self, idx: torch.Tensor, actor_obs, critic_obs, actions, log_prob, mu, sigma,
              values, cost_values, rewards, costs, dones, time_outs, survive) -> None:
        """:meth:`add` at the step held by ``idx`` ((1,) long, on the device), device ops only:
        what a captured rollout step replays (``train.graph_collect``). The caller advances
        ``idx`` and ``step``."""
        for buf, x in self._pairs(actor_obs, critic_obs, actions, log_prob, mu, sigma, values,
                                  cost_values, rewards, costs, dones, time_outs, survive):
            buf.index_copy_(0, idx, x.to(buf.dtype).unsqueeze(0))

    def _pairs(self, actor_obs, critic_obs, actions, log_prob, mu, sigma, values, cost_values,
               rewards, costs, dones, time_outs, survive) -> tuple:
        return ((self.actor_obs, actor_obs), (self.critic_obs, critic_obs),
                (self.actions, actions), (self.log_probs, log_prob), (self.mu, mu),
                (self.sigma, sigma), (self.values, values), (self.cost_values, cost_values),
                (self.rewards, rewards), (self.costs, costs), (self.dones, dones),
                (self.time_outs, time_outs), (self.survive, survive))

    def clear(self) -> None:
        self.step = 0

    def compute_returns(self, last_values: torch.Tensor, last_cost_values: torch.Tensor,
                        gamma: float, lam: float, thresholds: torch.Tensor, dist=None) -> None:
        """GAE for rewards (with CaT survival) and costs (true terminations only), then the
        normalised advantages, per-constraint normalised cost advantages and violations
        (normalised with the statistics of every rank's batch when ``dist`` is given)."""
        if self.step != self.num_steps:
            raise RuntimeError(f"compute_returns on a partial rollout ({self.step} of "
                               f"{self.num_steps} steps)")
        # written into the buffers of __init__, never rebound: a captured CUDA graph of the
        # update (train.graph_update) reads the tensors that were there at its capture
        ret, adv = compute_gae(self.rewards, self.values, last_values, self.dones,
                               self.time_outs, gamma, lam, self.survive)
        self.returns.copy_(ret)
        self.advantages.copy_(normalize_advantages(adv, dist))
        cret, cadv = compute_gae(self.costs, self.cost_values, last_cost_values,
                                 self.dones, self.time_outs, gamma, lam)
        self.cost_returns.copy_(cret)
        cadv_hat, violation = normalize_cost_advantages(cadv, cret, gamma, thresholds, dist)
        self.cost_advantages.copy_(cadv_hat)
        self.cost_violation.copy_(violation)

    def all_finite(self) -> torch.Tensor:
        """() bool on the device: every buffer the update reads is finite."""
        bufs = (self.actor_obs, self.critic_obs, self.actions, self.log_probs, self.returns,
                self.advantages, self.cost_returns, self.cost_advantages, self.cost_violation)
        return torch.stack([torch.isfinite(b).all() for b in bufs]).all()

    def batch_indices(self, num_mini_batches: int, num_epochs: int) -> list[torch.Tensor]:
        """``num_epochs * num_mini_batches`` index tensors into the flattened (T*N) samples, each
        of ``T*N // num_mini_batches``: a fresh random permutation each epoch (torch's global
        RNG); the remainder is dropped."""
        total = self.num_steps * self.num_envs
        if not 1 <= num_mini_batches <= total:
            raise ValueError(f"train.num_mini_batches = {num_mini_batches}; allowed range "
                             f"[1, num_envs * num_steps_per_env = {total}]")
        size = total // num_mini_batches
        out = []
        for _ in range(num_epochs):
            perm = torch.randperm(total, device=self.device)
            out += [perm[i * size:(i + 1) * size] for i in range(num_mini_batches)]
        return out

    def mini_batches(self, num_mini_batches: int, num_epochs: int, indices=None):
        """Yield ``num_epochs * num_mini_batches`` :class:`MiniBatch` es (:meth:`batch_indices`),
        or one per tensor of ``indices`` (flat sample indices in [0, T*N)) when given."""
        if indices is None:
            indices = self.batch_indices(num_mini_batches, num_epochs)
        for idx in indices:
            yield self.gather(idx)

    def gather(self, idx: torch.Tensor) -> MiniBatch:
        """The :class:`MiniBatch` of the flat sample indices ``idx`` (M,) in [0, T*N): one
        gather a buffer, no host read (a CUDA graph can hold it)."""
        f = lambda x: x.flatten(0, 1)[idx]
        return MiniBatch(actor_obs=f(self.actor_obs), critic_obs=f(self.critic_obs),
                         actions=f(self.actions), old_log_prob=f(self.log_probs),
                         old_mu=f(self.mu), old_sigma=f(self.sigma), values=f(self.values),
                         returns=f(self.returns), advantages=f(self.advantages),
                         cost_values=f(self.cost_values), cost_returns=f(self.cost_returns),
                         cost_advantages=f(self.cost_advantages),
                         cost_violation=f(self.cost_violation))
