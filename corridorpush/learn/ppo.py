"""PPO with the NP3O constraint extension and optional Constraints-as-Terminations.

Per minibatch of M samples, with ratio ``rho_i = exp(log pi(a_i|o_i) - log pi_old(a_i|o_i))``,
``clip(x) = clamp(x, 1 - eps, 1 + eps)``, normalised reward advantages ``Ahat_i`` and, for each
constraint k, normalised cost advantages ``Ahat^C_ik`` and violations ``v_ik``
(``storage.normalize_cost_advantages``)::

    L^R      = mean_i max(-rho_i Ahat_i, -clip(rho_i) Ahat_i)                 # PPO surrogate
    L^{C_k}  = mean_i max(rho_i Ahat^C_ik, clip(rho_i) Ahat^C_ik)             # cost surrogate
    L^viol   = sum_k kappa_t * max(0, L^{C_k} + mean_i v_ik)                  # NP3O, per k
    L^V      = mean_i max((V_i - R_i)^2, (V_old,i + clamp(V_i - V_old,i, -eps, eps) - R_i)^2)
    L^{V_C}  = the same, averaged over samples and the K cost values
    L        = L^R + c_viol L^viol + c_V L^V + c_VC L^{V_C} - c_H mean_i H[pi(.|o_i)]

(P3O, Zhang et al. 2022: ``L^R + kappa sum_k max(0, L^{C_k} + (1 - gamma)(J_Ck - d_k))``; NP3O
normalises both terms of each constraint by that constraint's advantage std, so constraints of
different scale weigh alike.) Each constraint has its own ReLU: a satisfied constraint adds
nothing, and one violated constraint is not averaged away by the others.

Penalty weight schedule (documented and bounded)::

    kappa_t = min(kappa_max, kappa_0 * growth^t),   t = learning iteration,  growth >= 1

so kappa starts at ``np3o_penalty_init``, never decreases, and never exceeds
``np3o_penalty_max``. With ``constraint_method`` ``cat`` or ``none`` the NP3O terms and the cost
value loss are left out (the cost critic is then not trained). ``cat``/``both`` switch on
:class:`~corridorpush.learn.cat.ConstraintsAsTerminations` at every step.

Learning rate: Adam, adaptive-KL rule (rsl_rl): with the KL of the minibatch before its step,
``lr /= 1.5`` if ``KL > 2 d_targ``, ``lr *= 1.5`` if ``0 < KL < d_targ / 2``, clamped to
``[1e-5, 1e-2]``. A minibatch whose loss or gradient norm is not finite is skipped (counted and
logged, no optimiser step). Both rules run on the device: the learning rate is a 0-d tensor that
the fused Adam reads, the rule rewrites it with ``torch.where``, and a non-finite minibatch is
handed to Adam as ``found_inf``, which leaves parameters, moments and step count as they were
(the skip of the per-minibatch ``if`` it replaces). So the update reads the device back twice
(the rollout's finiteness before it, the mean losses after it), not once per minibatch; the
rollout itself never synchronises. With ``TrainConfig.graph_update`` each minibatch step reads
static buffers (the minibatch's indices, kappa as a 0-d tensor) and is replayed as one captured
CUDA graph (:meth:`PPO._static_steps`): the same device operations without the host issuing
hundreds of kernels a minibatch.

Several ranks (``dist``, see :mod:`corridorpush.learn.distributed`): after ``backward`` the
gradients are averaged over the ranks together with the minibatch's loss, KL and statistics (one
all-reduce), then clipped; so every rank takes the same step with the same learning rate, and
the step equals the single-process one on the union of the ranks' minibatches. NP3O's ReLU is
gated by the global mean (:func:`np3o_violation_loss` with ``dist``).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ..config import TrainConfig
from .cat import ConstraintsAsTerminations
from .distributed import graph_wanted
from .modules import ActorCritic, CostCritic
from .storage import MiniBatch, RolloutStorage

LR_MIN, LR_MAX = 1e-5, 1e-2
"""Bounds of the adaptive-KL learning rate."""
KL_EPS = 1e-5
"""Inside the log of the KL between Gaussians (rsl_rl)."""


def validate_train_config(cfg: TrainConfig, num_costs: int) -> TrainConfig:
    """``cfg.validate()`` plus the learner's own ranges; ``cat_p_max`` must have one value per
    cost of the env. Raises ValueError naming the field and the allowed range."""
    cfg.validate()
    checks = (("max_grad_norm", 0.0, 1e6, True), ("entropy_coef", 0.0, 1e3, False),
              ("entropy_coef_final", 0.0, 1e3, False),
              ("value_loss_coef", 0.0, 1e3, False), ("cost_value_loss_coef", 0.0, 1e3, False),
              ("cost_violation_loss_coef", 0.0, 1e3, False), ("weight_decay", 0.0, 1.0, False),
              ("np3o_penalty_init", 0.0, 1e6, True), ("np3o_penalty_max", 0.0, 1e6, True),
              ("np3o_penalty_growth", 1.0, 10.0, False),
              ("cat_tau", 0.0, 1.0 - 1e-9, False))   # integer fields: TrainConfig.validate
    for name, lo, hi, lo_open in checks:
        v = float(getattr(cfg, name))
        if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
            raise ValueError(f"train.{name} = {v} is outside the allowed range "
                             f"{'(' if lo_open else '['}{lo}, {hi}]")
    if cfg.np3o_penalty_max < cfg.np3o_penalty_init:
        raise ValueError(f"train.np3o_penalty_max = {cfg.np3o_penalty_max} must be >= "
                         f"train.np3o_penalty_init = {cfg.np3o_penalty_init}")
    if len(cfg.cat_p_max) != num_costs:
        raise ValueError(f"train.cat_p_max has {len(cfg.cat_p_max)} values but the env has "
                         f"{num_costs} costs; give one value in [0, 1] per cost")
    return cfg


def penalty_weight(iteration: int, init: float, growth: float, maximum: float) -> float:
    """NP3O kappa_t = min(kappa_max, kappa_0 * growth^t)."""
    return float(min(maximum, init * growth ** float(iteration)))


def entropy_weight(iteration: int, start: float, final: float, iterations: int) -> float:
    """The entropy bonus at ``iteration``: linear from ``start`` (iteration 0) to ``final``
    (``iterations`` and after); ``iterations`` 0: ``start`` throughout."""
    if iterations <= 0:
        return float(start)
    return float(start + (final - start) * min(1.0, iteration / iterations))


def surrogate_loss(log_prob, old_log_prob, advantages, clip: float) -> torch.Tensor:
    """(M,) each -> (): mean_i max(-rho_i A_i, -clip(rho_i) A_i)."""
    ratio = torch.exp(log_prob - old_log_prob)
    return torch.max(-advantages * ratio,
                     -advantages * ratio.clamp(1.0 - clip, 1.0 + clip)).mean()


def cost_surrogate(log_prob, old_log_prob, cost_advantages, clip: float) -> torch.Tensor:
    """(M,), (M,), (M, K) -> (K,): mean_i max(rho_i A^C_ik, clip(rho_i) A^C_ik)."""
    ratio = torch.exp(log_prob - old_log_prob).unsqueeze(-1)
    return torch.max(cost_advantages * ratio,
                     cost_advantages * ratio.clamp(1.0 - clip, 1.0 + clip)).mean(0)


def np3o_violation_loss(log_prob, old_log_prob, cost_advantages, cost_violation, clip: float,
                        kappa, dist=None) -> tuple[torch.Tensor, torch.Tensor]:
    """L^viol = sum_k kappa max(0, L^{C_k} + mean_i v_ik). Returns (total (), per-k (K,)).
    ``kappa``: a float or a 0-d tensor (the learner's, so that a CUDA graph reads its value).

    With ``dist`` (several ranks, equal minibatch sizes) the argument of the ReLU is the global
    mean ``g_k = (1/W) sum_r g_k,r``; each rank's loss is ``sum_k kappa 1[g_k > 0] g_k,r``, whose
    rank-averaged gradient ``kappa 1[g_k > 0] grad g_k`` is the gradient of the global term; the
    returned per-k values are the global ``kappa max(0, g_k)``."""
    local = (cost_surrogate(log_prob, old_log_prob, cost_advantages, clip)
             + cost_violation.mean(0))
    if dist is None:
        per_k = kappa * torch.relu(local)
        return per_k.sum(), per_k
    g = dist.all_reduce_mean(local.detach().clone())
    total = (kappa * (g > 0).to(local.dtype) * local).sum()
    return total, kappa * torch.relu(g)


def value_loss(pred, old, returns, clip: float, clipped: bool = True) -> torch.Tensor:
    """Clipped value loss, mean over every element (M,) or (M, K)."""
    unclipped = (pred - returns) ** 2
    if not clipped:
        return unclipped.mean()
    pred_clipped = old + (pred - old).clamp(-clip, clip)
    return torch.max(unclipped, (pred_clipped - returns) ** 2).mean()


def gaussian_kl(mu_old, sigma_old, mu, sigma) -> torch.Tensor:
    """(M, U) each -> (): mean_i KL(N_old || N_new), summed over action dims:
    ``log(s/s_old) + (s_old^2 + (mu_old - mu)^2) / (2 s^2) - 1/2``."""
    kl = (torch.log(sigma / sigma_old + KL_EPS)
          + (sigma_old ** 2 + (mu_old - mu) ** 2) / (2.0 * sigma ** 2) - 0.5)
    return kl.sum(-1).mean()


class PPO:
    """The algorithm: ``act``, ``process_env_step``, ``compute_returns``, ``update``."""

    def __init__(self, policy: ActorCritic, cost_critic: CostCritic, cfg: TrainConfig,
                 cost_thresholds, device: torch.device | str, dist=None):
        """``dist``: a ``corridorpush.learn.distributed.Distributed`` to train across ranks."""
        self.policy, self.cost_critic, self.cfg, self.dist = policy, cost_critic, cfg, dist
        self.device = torch.device(device)
        k = cost_critic.num_costs
        self.thresholds = torch.as_tensor(cost_thresholds, dtype=torch.float32,
                                          device=self.device).reshape(k)
        self.use_np3o = cfg.constraint_method in ("np3o", "both")
        self.cat = (ConstraintsAsTerminations(cfg.cat_p_max, self.thresholds.tolist(),
                                              cfg.cat_tau, self.device, dist)
                    if cfg.constraint_method in ("cat", "both") else None)
        self.params = list(policy.parameters()) + list(cost_critic.parameters())
        self.learning_rate = float(cfg.learning_rate)      # host copy, refreshed by update()
        # fused: one kernel for the whole parameter update; it reads the learning rate from
        # this device tensor and skips a step when ``optimizer.found_inf`` is 1. Capturable on
        # CUDA, so that a CUDA graph may hold the step (``graph_update``); the fused kernel is
        # the same either way
        self._lr = torch.tensor(self.learning_rate, dtype=torch.float32, device=self.device)
        self._capturable = self.device.type == "cuda"
        self.optimizer = torch.optim.Adam(self.params, lr=self._lr,
                                          weight_decay=cfg.weight_decay, fused=True,
                                          capturable=self._capturable)
        self.kappa = penalty_weight(0, cfg.np3o_penalty_init, cfg.np3o_penalty_growth,
                                    cfg.np3o_penalty_max)
        self._kappa = torch.tensor(self.kappa, dtype=torch.float32, device=self.device)
        self.entropy_coef = entropy_weight(0, cfg.entropy_coef, cfg.entropy_coef_final,
                                           cfg.entropy_anneal_iterations)
        self._entropy_coef = torch.tensor(self.entropy_coef, dtype=torch.float32,
                                          device=self.device)   # read by a captured update
        self.graph_update = graph_wanted("graph_update", cfg.graph_update, self.device, dist)
        """Run the minibatch steps from static buffers, replayed as one CUDA graph each on a
        CUDA device (:meth:`_static_steps`); not with several ranks (their all-reduce runs
        eagerly). ``train.graph_update`` None turns it on for a CUDA device with one rank."""
        self._graph = None             # captured lazily at the first graphed update
        self._g: dict[str, torch.Tensor] = {}
        self.storage: RolloutStorage | None = None
        self._t: dict[str, torch.Tensor] = {}

    @property
    def graph_captured(self) -> bool:
        """Whether the minibatch step is held as a captured CUDA graph now (``graph_update``
        on a CUDA device, after its first update; never on a CPU, where it runs eagerly)."""
        return isinstance(self._graph, torch.cuda.CUDAGraph)

    def init_storage(self, num_envs: int, num_actor_obs: int, num_critic_obs: int,
                     num_actions: int) -> None:
        self.storage = RolloutStorage(num_envs, self.cfg.num_steps_per_env, num_actor_obs,
                                      num_critic_obs, num_actions, self.cost_critic.num_costs,
                                      self.device)
        self._graph = None              # a captured step would read the old buffers

    # ------------------------------------------------------------------ rollout
    def act(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor,
            eps: torch.Tensor | None = None) -> torch.Tensor:
        """Sample actions (N, U) for normalised observations (with the caller's standard normal
        noise ``eps`` where given); remember what the step needs."""
        actions, log_prob, mu, sigma = self.policy.act(actor_obs, eps)
        self._t = dict(actor_obs=actor_obs, critic_obs=critic_obs, actions=actions,
                       log_prob=log_prob, mu=mu, sigma=sigma,
                       values=self.policy.evaluate(critic_obs),
                       cost_values=self.cost_critic(critic_obs))
        return actions

    def process_env_step(self, rewards, costs, dones, time_outs,
                         idx: torch.Tensor | None = None) -> torch.Tensor:
        """Record the transition of the last ``act``; returns the CaT termination probability
        delta (N,) (zeros when CaT is off). ``idx`` ((1,) long, on the device): write it at that
        step with device ops only (``RolloutStorage.write``, for a captured rollout step)."""
        if self.cat is not None:
            delta = self.cat(costs)
        else:
            delta = torch.zeros_like(rewards)
        step = dict(**self._t, rewards=rewards, costs=costs, dones=dones, time_outs=time_outs,
                    survive=1.0 - delta)
        if idx is None:
            self.storage.add(**step)
        else:
            self.storage.write(idx, **step)
        return delta

    def compute_returns(self, last_critic_obs: torch.Tensor) -> None:
        self.storage.compute_returns(self.policy.evaluate(last_critic_obs),
                                     self.cost_critic(last_critic_obs), self.cfg.gamma,
                                     self.cfg.lam, self.thresholds, self.dist)

    # ------------------------------------------------------------------ update
    def _losses(self, mb: MiniBatch):
        cfg = self.cfg
        dist = self.policy.distribution(mb.actor_obs)
        log_prob = dist.log_prob(mb.actions).sum(-1)
        entropy = dist.entropy().sum(-1).mean()
        with torch.no_grad():
            kl = gaussian_kl(mb.old_mu, mb.old_sigma, dist.mean, dist.stddev)
            ratio = torch.exp(log_prob - mb.old_log_prob)
            clip_frac = ((ratio - 1.0).abs() > cfg.clip_param).float().mean()
        l_r = surrogate_loss(log_prob, mb.old_log_prob, mb.advantages, cfg.clip_param)
        l_v = value_loss(self.policy.evaluate(mb.critic_obs), mb.values, mb.returns,
                         cfg.clip_param)
        loss = l_r + cfg.value_loss_coef * l_v - self._entropy_coef * entropy
        k = self.cost_critic.num_costs
        l_vc = torch.zeros((), device=self.device)
        viol_k = torch.zeros(k, device=self.device)
        if self.use_np3o:
            l_vc = value_loss(self.cost_critic(mb.critic_obs), mb.cost_values, mb.cost_returns,
                              cfg.clip_param)
            l_viol, viol_k = np3o_violation_loss(log_prob, mb.old_log_prob, mb.cost_advantages,
                                                 mb.cost_violation, cfg.clip_param, self._kappa,
                                                 self.dist)
            loss = loss + cfg.cost_violation_loss_coef * l_viol + cfg.cost_value_loss_coef * l_vc
        stats = torch.cat([torch.stack([l_r, l_v, entropy, kl, clip_frac, l_vc]).detach(),
                           viol_k.detach()])
        return loss, kl, stats

    def update(self, iteration: int, indices=None) -> dict:
        """Epochs x minibatches of gradient steps on the stored rollout; clears the storage.
        ``indices``: the minibatches' flat sample indices (default: ``storage.batch_indices``).

        Returns mean losses (``surrogate``, ``value_function``, ``entropy``, ``approx_kl``,
        ``clip_fraction``, ``cost_value_function``, ``cost_violation`` and per constraint
        ``cost_violation_k`` (list)), ``learning_rate``, ``kappa``, ``entropy_coef``,
        ``skipped_updates`` and ``rollout_finite`` (False: non-finite rollout data, the whole
        update was skipped)."""
        cfg = self.cfg
        self.kappa = penalty_weight(iteration, cfg.np3o_penalty_init, cfg.np3o_penalty_growth,
                                    cfg.np3o_penalty_max)
        self.entropy_coef = entropy_weight(iteration, cfg.entropy_coef, cfg.entropy_coef_final,
                                           cfg.entropy_anneal_iterations)
        k = self.cost_critic.num_costs
        n_updates = cfg.num_learning_epochs * cfg.num_mini_batches
        sums = torch.zeros(6 + k, device=self.device)
        done = torch.zeros((), device=self.device)
        finite = self.storage.all_finite().to(torch.float32).reshape(1)
        if self.dist is not None:                   # skip on every rank if one is not finite
            self.dist.all_reduce_min(finite)
        rollout_finite = bool(finite.item() > 0.5)
        self._kappa.fill_(self.kappa)
        self._entropy_coef.fill_(self.entropy_coef)
        if rollout_finite:
            if indices is None:
                indices = self.storage.batch_indices(cfg.num_mini_batches,
                                                     cfg.num_learning_epochs)
            if not (self.graph_update and self._static_steps(indices, sums, done)):
                for idx in indices:
                    self.optimizer.zero_grad(set_to_none=True)
                    self._step(self.storage.gather(idx), sums, done)
            self.optimizer.found_inf = None
        self.storage.clear()
        host = torch.cat([sums / done.clamp(min=1.0), done.reshape(1),
                          self._lr.reshape(1)]).tolist()    # the update's second read-back
        means, n_done, self.learning_rate = host[:6 + k], int(host[6 + k]), host[7 + k]
        skipped = n_updates - n_done if rollout_finite else n_updates
        names = ("surrogate", "value_function", "entropy", "approx_kl", "clip_fraction",
                 "cost_value_function")
        out = dict(zip(names, means[:6]))
        out["cost_violation_k"] = means[6:]
        out["cost_violation"] = float(sum(means[6:]))
        out.update(learning_rate=self.learning_rate, kappa=self.kappa,
                   entropy_coef=self.entropy_coef, skipped_updates=skipped,
                   rollout_finite=rollout_finite)
        return out

    def _step(self, mb: MiniBatch, sums: torch.Tensor, done: torch.Tensor,
              enable: torch.Tensor | None = None) -> None:
        """One gradient step on ``mb`` (gradients zeroed or None before): losses, backward,
        clip, the adaptive learning rate and Adam, skipped on the device where the loss or the
        gradient norm is not finite or ``enable`` (0-d bool) is False; the minibatch's
        statistics added to ``sums`` (6 + K,) and 1 to ``done`` () where it is taken. Device
        operations only, the same ones every call: a CUDA graph can hold it."""
        cfg = self.cfg
        loss, kl, stats = self._losses(mb)
        loss.backward()
        if self.dist is not None:
            # g <- (1/W) sum_r g_r, with [loss, KL, stats] averaged in the same buffer
            avg = self.dist.all_reduce_gradients(
                self.params, torch.cat([torch.stack([loss.detach(), kl]), stats]))
            loss, kl, stats = avg[0], avg[1], avg[2:]
        grad_norm = nn.utils.clip_grad_norm_(self.params, cfg.max_grad_norm)
        ok = torch.isfinite(loss.detach()) & torch.isfinite(grad_norm)
        if enable is not None:
            ok = ok & enable
        self.optimizer.found_inf = (~ok).to(torch.float32)    # 1: Adam skips the step
        if cfg.schedule == "adaptive":
            self._adapt_learning_rate(kl, ok)
        self.optimizer.step()
        sums += torch.where(ok, stats, 0.0)
        done += ok

    def _static_steps(self, indices, sums: torch.Tensor, done: torch.Tensor) -> bool:
        """The minibatch steps of ``indices`` through static buffers (``graph_update``): each
        index tensor is copied into one buffer and the step that reads it (:meth:`_step` on
        ``storage.gather`` of the buffer) is replayed as a CUDA graph, captured at the first
        call (after three warm-up runs that take no step). On a CPU the same static step runs
        eagerly. Returns False, having done nothing, where the index tensors are not all of one
        size (the caller then steps eagerly)."""
        size = int(indices[0].numel()) if len(indices) else 0
        if size == 0 or any(int(i.numel()) != size for i in indices):
            return False
        if self._graph is None or self._g["idx"].numel() != size:
            self._capture(size)
        g = self._g
        g["sums"].zero_()
        g["done"].zero_()
        g["enable"].fill_(True)
        for idx in indices:
            g["idx"].copy_(idx)
            if self.graph_captured:
                self._graph.replay()
            else:
                self.optimizer.zero_grad(set_to_none=True)
                self._static_body()
        sums += g["sums"]
        done += g["done"]
        return True

    def _static_body(self) -> None:
        g = self._g
        self._step(self.storage.gather(g["idx"]), g["sums"], g["done"], g["enable"])

    def _capture(self, size: int) -> None:
        """Allocate the static buffers for minibatches of ``size`` samples and, on CUDA, capture
        :meth:`_static_body` in a CUDA graph (torch's whole-network capture: warm-up on a side
        stream, gradients set to None before the capture so that the graph owns them)."""
        dev, k = self.device, self.cost_critic.num_costs
        self._g = dict(idx=torch.zeros(size, dtype=torch.long, device=dev),
                       sums=torch.zeros(6 + k, device=dev), done=torch.zeros((), device=dev),
                       enable=torch.zeros((), dtype=torch.bool, device=dev))
        self._graph = "eager"   # enable is False: the warm-up and the capture take no step
        if dev.type != "cuda":
            return
        side = torch.cuda.Stream(dev)
        side.wait_stream(torch.cuda.current_stream(dev))
        with torch.cuda.stream(side):
            for _ in range(3):
                self.optimizer.zero_grad(set_to_none=True)
                self._static_body()
        torch.cuda.current_stream(dev).wait_stream(side)
        self.optimizer.zero_grad(set_to_none=True)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            self._static_body()
        self._graph = graph

    def _adapt_learning_rate(self, kl: torch.Tensor, ok: torch.Tensor) -> None:
        """The adaptive-KL rule on the device tensor ``self._lr`` (unchanged where not ``ok``)."""
        d, lr = self.cfg.desired_kl, self._lr
        down = ok & (kl > 2.0 * d)
        up = ok & (kl > 0.0) & (kl < 0.5 * d)
        lr.copy_(torch.where(down, (lr / 1.5).clamp(min=LR_MIN),
                             torch.where(up, (lr * 1.5).clamp(max=LR_MAX), lr)))

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "learning_rate": self.learning_rate,
                "kappa": self.kappa, "cat": self.cat.state_dict() if self.cat else None}

    def load_state_dict(self, state: dict, load_optimizer: bool = True) -> None:
        if load_optimizer:
            self.optimizer.load_state_dict(state["optimizer"])
            self.learning_rate = float(state["learning_rate"])
            self._lr.fill_(self.learning_rate)
            for group in self.optimizer.param_groups:   # the live tensor, not the saved copy
                group["lr"] = self._lr
                group["capturable"] = self._capturable  # of this device, not the saving one
            self._graph = None          # the captured step held the replaced moment tensors
        self.kappa = float(state["kappa"])
        if self.cat is not None and state.get("cat") is not None:
            self.cat.load_state_dict(state["cat"])
