"""Constraints-as-Terminations (CaT, Chane-Sane et al. 2024) as a learner extension.

Each constraint ``J_Ck <= d_k`` turns its violation into a probability that the episode ends::

    v_k     = max(0, c_k - d_k)                                 # violation of step cost c_k
    m_k    <- tau * m_k + (1 - tau) * max_n v_k[n]         # running max (1st step: m_k = max)
    delta_k = p_max_k * clip(v_k / max(m_k, eps), 0, 1)         # per-constraint probability
    delta   = max_k delta_k                                     # (N,)

The episode is not actually cut: the learner treats ``delta`` as the chance that it ended after
this step, i.e. the reward becomes ``(1 - delta_t) r_t`` and the discount of everything after it
``gamma (1 - delta_t)`` (see ``storage.compute_gae``). The running maxima are updated every
policy step on the device (no host synchronisation) and saved with checkpoints. With several
ranks (``dist``), ``max_n`` runs over the envs of all ranks (an all-reduce of K values per step),
so every rank holds the same running maxima.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

CAT_EPS = 1e-6
"""Floor of the running maximum, so a constraint never violated gives 0 / eps = 0."""


def update_running_max(running_max: torch.Tensor, violation: torch.Tensor, tau: float,
                       initialized: torch.Tensor, dist=None) -> torch.Tensor:
    """(K,) running max, (N, K) violation, () bool -> new (K,) running max.

    ``m <- tau m + (1 - tau) max_n v`` once initialised; ``m <- max_n v`` on the first call.
    ``dist`` (a ``Distributed``): ``max_n`` over the envs of every rank."""
    batch_max = violation.max(dim=0).values.clamp(min=CAT_EPS)
    if dist is not None:
        dist.all_reduce_max(batch_max)
    return torch.where(initialized, tau * running_max + (1.0 - tau) * batch_max, batch_max)


def termination_probability(violation: torch.Tensor, running_max: torch.Tensor,
                            p_max: torch.Tensor) -> torch.Tensor:
    """(N, K) violation, (K,) running max, (K,) p_max -> (N,) delta = max_k delta_k."""
    ratio = (violation / running_max.clamp(min=CAT_EPS)).clamp(0.0, 1.0)
    return (p_max * ratio).max(dim=-1).values


class ConstraintsAsTerminations:
    """Per-constraint CaT state: running maxima (K,) and the p_max (K,) caps."""

    def __init__(self, p_max: Sequence[float], thresholds: Sequence[float], tau: float,
                 device: torch.device | str, dist=None):
        if not 0.0 <= tau < 1.0:
            raise ValueError(f"train.cat_tau = {tau}; allowed range [0, 1)")
        if len(p_max) != len(thresholds):
            raise ValueError(f"train.cat_p_max has {len(p_max)} values but the env has "
                             f"{len(thresholds)} costs; give one p_max per cost")
        for i, p in enumerate(p_max):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"train.cat_p_max[{i}] = {p}; allowed range [0, 1]")
        self.p_max = torch.tensor(p_max, dtype=torch.float32, device=device)
        self.thresholds = torch.tensor(thresholds, dtype=torch.float32, device=device)
        self.tau = float(tau)
        self.running_max = torch.zeros(len(p_max), device=device)
        self.initialized = torch.zeros((), dtype=torch.bool, device=device)
        self.dist = dist

    def __call__(self, costs: torch.Tensor) -> torch.Tensor:
        """(N, K) step costs -> (N,) termination probability delta; updates the running max."""
        violation = (costs - self.thresholds).clamp(min=0.0)
        self.running_max.copy_(update_running_max(self.running_max, violation, self.tau,
                                                  self.initialized, self.dist))
        self.initialized.fill_(True)
        return termination_probability(violation, self.running_max, self.p_max)

    def state_dict(self) -> dict:
        return {"running_max": self.running_max.clone(), "initialized": self.initialized.clone()}

    def load_state_dict(self, state: dict) -> None:
        rm = state["running_max"]
        if rm.shape != self.running_max.shape:
            raise ValueError(f"checkpoint CaT running_max has {rm.shape[0]} constraints, the env "
                             f"has {self.running_max.shape[0]}")
        self.running_max.copy_(rm)
        self.initialized.copy_(state["initialized"])
