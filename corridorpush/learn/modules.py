"""Networks of the constrained learner: MLP, asymmetric actor-critic, cost critic, normaliser.

Shapes use ``B`` for the batch (envs, or samples of a minibatch), ``A`` for the actor input
(the flattened actor history), ``C`` for the privileged critic input, ``U`` for actions and ``K``
for costs (constraints).

* :class:`ActorCritic`: Gaussian policy ``pi(a|o) = N(mu_theta(o), diag(sigma^2))``, ``mu`` an MLP
  on the actor history, ``sigma = exp(log_std)`` a learnable state-independent vector
  initialised to ``TrainConfig.init_noise_std`` (1.0); value ``V_phi(s)`` an MLP on the
  privileged observation. Both MLPs are [512, 256, 128] ELU by default (paper, Sec. III-A).
* :class:`CostCritic`: ``V^C_psi(s)`` with one output per cost, made non-negative with a softplus
  (a cost return is a discounted sum of non-negative costs).
* :class:`EmpiricalNormalization`: running mean / variance of the inputs, updated from rollouts,
  saved with the model (``state_dict`` buffers).
* :class:`InferencePolicy`: normaliser + actor mean, the deployable policy (export, evaluation).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.distributions import Normal

_ACTIVATIONS = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}


def _check_dims(name: str, dims: Sequence[int]) -> tuple[int, ...]:
    dims = tuple(dims)
    if len(dims) == 0 or any(int(d) != d or d < 1 for d in dims):
        raise ValueError(f"{name} = {dims!r}: needs one or more positive integer layer widths")
    return tuple(int(d) for d in dims)


class MLP(nn.Sequential):
    """``Linear -> act -> ... -> Linear``: (B, in_dim) -> (B, out_dim)."""

    def __init__(self, in_dim: int, hidden_dims: Sequence[int], out_dim: int,
                 activation: str = "elu"):
        if activation not in _ACTIVATIONS:
            raise ValueError(f"activation = {activation!r}; allowed: {', '.join(_ACTIVATIONS)}")
        if in_dim < 1 or out_dim < 1:
            raise ValueError(f"MLP needs in_dim >= 1 and out_dim >= 1, got {in_dim}, {out_dim}")
        hidden = _check_dims("hidden_dims", hidden_dims)
        layers: list[nn.Module] = []
        last = in_dim
        for h in hidden:
            layers += [nn.Linear(last, h), _ACTIVATIONS[activation]()]
            last = h
        layers.append(nn.Linear(last, out_dim))
        super().__init__(*layers)
        self.in_dim, self.out_dim = int(in_dim), int(out_dim)


class ActorCritic(nn.Module):
    """Asymmetric actor-critic with a state-independent Gaussian policy."""

    def __init__(self, num_actor_obs: int, num_critic_obs: int, num_actions: int,
                 actor_hidden_dims: Sequence[int] = (512, 256, 128),
                 critic_hidden_dims: Sequence[int] = (512, 256, 128),
                 init_noise_std: float = 1.0, activation: str = "elu"):
        super().__init__()
        if not (math.isfinite(init_noise_std) and init_noise_std > 0.0):
            raise ValueError(f"init_noise_std = {init_noise_std}; allowed range (0, inf)")
        self.actor = MLP(num_actor_obs, actor_hidden_dims, num_actions, activation)
        self.critic = MLP(num_critic_obs, critic_hidden_dims, 1, activation)
        # sigma = exp(log_std): always positive, unlike a raw std parameter
        self.log_std = nn.Parameter(torch.full((num_actions,), math.log(init_noise_std)))
        self.num_actor_obs, self.num_critic_obs = int(num_actor_obs), int(num_critic_obs)
        self.num_actions = int(num_actions)

    @property
    def std(self) -> torch.Tensor:
        """(U,) policy standard deviation sigma."""
        return self.log_std.exp()

    def distribution(self, actor_obs: torch.Tensor) -> Normal:
        """pi(.|o) for (B, A) normalised actor observations; batch shape (B, U)."""
        mean = self.actor(actor_obs)
        # no argument validation: it syncs with the host, and a NaN must reach the NaN checks
        return Normal(mean, self.std.expand_as(mean), validate_args=False)

    def act(self, actor_obs: torch.Tensor, eps: torch.Tensor | None = None):
        """Sample a ~ pi(.|o). Returns (actions, log_prob, mean, std): (B, U), (B,), (B, U),
        (B, U); ``log_prob = sum_u log N(a_u; mu_u, sigma_u)``. ``eps`` (B, U): standard normal
        noise drawn by the caller, ``a = mu + sigma eps`` (``Normal.sample``'s own arithmetic on
        its own draw, so the two agree to the bit for the same generator state)."""
        dist = self.distribution(actor_obs)
        actions = dist.sample() if eps is None else eps * dist.stddev + dist.mean
        return actions, dist.log_prob(actions).sum(-1), dist.mean, dist.stddev

    def act_inference(self, actor_obs: torch.Tensor) -> torch.Tensor:
        """(B, A) -> (B, U): the mean action mu_theta(o)."""
        return self.actor(actor_obs)

    def evaluate(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """(B, C) -> (B,): V_phi(s)."""
        return self.critic(critic_obs).squeeze(-1)


class CostCritic(nn.Module):
    """``V^C(s) = softplus(MLP(s))``: (B, C) -> (B, K), one non-negative value per cost."""

    def __init__(self, num_critic_obs: int, num_costs: int,
                 hidden_dims: Sequence[int] = (512, 256, 128), activation: str = "elu"):
        super().__init__()
        if num_costs < 1:
            raise ValueError(f"num_costs = {num_costs}; a cost critic needs at least 1 cost")
        self.net = MLP(num_critic_obs, hidden_dims, num_costs, activation)
        self.num_costs = int(num_costs)

    def forward(self, critic_obs: torch.Tensor) -> torch.Tensor:
        return nn.functional.softplus(self.net(critic_obs))


class EmpiricalNormalization(nn.Module):
    """Running mean/variance normaliser: ``x_hat = (x - mu) / (sqrt(var) + eps)``.

    ``update`` merges a batch with the parallel-variance rule (Chan et al.)::

        n = n_a + n_b,   delta = mu_b - mu_a
        mu  = mu_a + delta * n_b / n
        var = (var_a n_a + var_b n_b + delta^2 n_a n_b / n) / n

    The batch enters as its moments shifted by the running mean ``mu_a`` (which keeps float32
    sums accurate for inputs with a large offset)::

        n_b,   S1 = sum_i (x_i - mu_a),   S2 = sum_i (x_i - mu_a)^2
        mu_b = mu_a + S1 / n_b,   var_b = S2 / n_b - (S1 / n_b)^2

    Moments add up over batches, so several ranks merge their batches by summing them
    (:func:`update_normalizers` with a ``Distributed``): every rank then holds the statistics of
    the union of the ranks' batches. Rows with any non-finite entry are left out of the
    statistics (so one diverged env cannot poison the normaliser); a batch with no finite row
    leaves it unchanged. Everything stays on the device: no host synchronisation.
    """

    def __init__(self, dim: int, eps: float = 1e-2):
        super().__init__()
        if dim < 1:
            raise ValueError(f"EmpiricalNormalization dim = {dim}; allowed range [1, inf)")
        self.eps = float(eps)
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.dim = int(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / (self.var.sqrt() + self.eps)

    @torch.no_grad()
    def moments(self, x: torch.Tensor) -> torch.Tensor:
        """(B, dim) -> (1 + 2 dim,) float64 ``[n_b, S1, S2]`` of the finite rows of ``x``."""
        if x.dim() != 2 or x.shape[1] != self.dim:
            raise ValueError(f"EmpiricalNormalization.update: x of shape {tuple(x.shape)}; "
                             f"expected (B, {self.dim})")
        valid = torch.isfinite(x).all(dim=-1, keepdim=True)            # (B, 1)
        d = torch.where(valid, x - self.mean, 0.0)                      # x - mu_a, 0 if invalid
        # one reduction over the batch for all three moments (a handful of operators a step)
        return torch.cat([valid.to(x.dtype), d, d * d], dim=1).sum(0).double()

    @torch.no_grad()
    def merge(self, moments: torch.Tensor) -> None:
        """Fold batch moments ``[n_b, S1, S2]`` (of :meth:`moments`, possibly summed over
        ranks) into the running statistics.

        With ``M2 = var n`` the rule above reduces to (``S1``, ``S2`` taken about ``mu_a``)::

            n = n_a + n_b,   mu = mu_a + S1 / n,   var = (var_a n_a + S2 - S1^2 / n) / n

        which leaves the statistics as they are when ``n_b = 0`` (``S1 = S2 = 0``); with
        ``n_c = max(n, 1)`` and ``n_a = n_c - n_b`` that holds for a fresh normaliser too. The
        variance is floored at 0 (round-off on a constant column)."""
        n_b, s = moments[0], moments[1:].view(2, self.dim)
        n = self.count + n_b
        n_c = n.clamp(min=1.0)
        inv = 1.0 / n_c
        s1 = s[0] * inv                                                 # S1 / n
        # S2 - S1^2 / n of a column whose values are all equal (every env's feet at the default
        # pose after a reset) is zero but comes out a few ulp below it: without the floor its
        # square root is NaN and so is every normalised observation of that column
        new_var = torch.addcmul(self.var.double() * (n_c - n_b) + s[1], s1, s[0],
                                value=-1.0).mul_(inv).clamp_(min=0.0)
        self.mean.add_(s1.to(self.mean.dtype))
        self.var.copy_(new_var)
        self.count.copy_(n)

    @torch.no_grad()
    def update(self, x: torch.Tensor, dist=None) -> None:
        """Merge the finite rows of ``x`` (B, dim) (of every rank, with ``dist``) into the
        running statistics."""
        update_normalizers([(self, x)], dist)


@torch.no_grad()
def update_normalizers(pairs, dist=None) -> None:
    """Update several :class:`EmpiricalNormalization` s, ``pairs = [(normaliser, x), ...]``,
    with one all-reduce of their concatenated moments when ``dist`` (a
    ``corridorpush.learn.distributed.Distributed``) is given."""
    pairs = [(m, x) for m, x in pairs if isinstance(m, EmpiricalNormalization)]
    if not pairs:
        return
    parts = [m.moments(x) for m, x in pairs]
    if dist is not None:
        flat = dist.all_reduce_sum(torch.cat(parts))
        parts = list(flat.split([p.numel() for p in parts]))
    for (m, _), mom in zip(pairs, parts):
        m.merge(mom)


class InferencePolicy(nn.Module):
    """Deployable policy: raw actor observation (B, A) -> mean action (B, U).

    ``forward(o) = mu_theta((o - mean) / (std + eps))``; plain modules only, so it can be traced
    or exported to ONNX."""

    def __init__(self, actor: nn.Module, normalizer: nn.Module):
        super().__init__()
        self.normalizer = normalizer
        self.actor = actor

    @torch.no_grad()
    def forward(self, actor_obs: torch.Tensor) -> torch.Tensor:
        return self.actor(self.normalizer(actor_obs))
