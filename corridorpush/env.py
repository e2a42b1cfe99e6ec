"""The environment contract between a simulator and the learner (shapes stated once, here).

Every tensor is a torch tensor on ``env.device``. The :class:`~corridorpush.Sim` returns views of
its Warp buffers that are *reused* from step to step: copy what you keep.

=====================  ==========================  =============================================
name                   shape                       meaning
=====================  ==========================  =============================================
``obs.actor``          (num_envs, num_actor_obs)   actor history, time-major, oldest frame first
``obs.critic``         (num_envs, num_critic_obs)  privileged critic input (no noise)
actions                (num_envs, num_actions)     float32, finite
``reward``             (num_envs,)                 weighted reward sum of this step
``cost``               (num_envs, num_costs)       scaled cost of each constraint this step
``done``               (num_envs,) bool            episode ended (termination or time-out); the
                                                   env was reset inside ``step`` and ``obs`` is
                                                   the new episode's first observation
``time_out``           (num_envs,) bool            subset of ``done`` ended by the time limit:
                                                   the learner bootstraps values there
``info``               dict                        ``"episode"``: {term name: mean episode sum
                                                   over envs done this step} (floats as tensors),
                                                   ``"terms"``: {name: (num_envs,) this step}
=====================  ==========================  =============================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import torch


@dataclass
class Observation:
    actor: torch.Tensor
    critic: torch.Tensor


@dataclass
class StepResult:
    obs: Observation
    reward: torch.Tensor
    cost: torch.Tensor
    done: torch.Tensor
    time_out: torch.Tensor
    info: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class VecEnv(Protocol):
    """What the learner needs from an environment (``Sim`` and the toy tasks implement it)."""

    num_envs: int
    num_actions: int
    num_actor_obs: int
    num_critic_obs: int
    cost_names: tuple[str, ...]
    max_episode_length: int
    device: torch.device

    def reset(self) -> Observation: ...

    def step(self, actions: torch.Tensor) -> StepResult: ...

    def state_dict(self) -> dict[str, Any]:
        """Curriculum and RNG state, saved with checkpoints."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


def resolve_device(device):
    """The Warp device named by ``device`` (``"cpu"``, ``"cuda:0"`` or a ``torch.device``); an
    unknown name raises a ValueError that lists the devices this machine has."""
    import warp as wp                         # here, so that `import corridorpush` needs no Warp

    try:
        return wp.get_device(str(device) if isinstance(device, torch.device) else device)
    except Exception as exc:  # noqa: BLE001
        avail = ", ".join(str(d) for d in wp.get_devices())
        raise ValueError(f"device = {device!r} is not available; allowed: {avail}") from exc


def quiet_warp() -> None:
    """Warp's info lines (its banner, one "Module ... load" line per kernel module) off; warnings
    and errors stay. For the command line and the benchmarks: Warp 1.19 reads
    ``wp.config.log_level`` (its ``quiet`` flag is gone)."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING


def host_arrays(tensors: dict[str, torch.Tensor], copy: bool | None = True) -> dict:
    """NumPy arrays of ``tensors`` (all on one device), with NumPy's meaning of ``copy``:

    * ``True``: host copies, a snapshot that later steps leave alone;
    * ``None``: views where the tensors live on the CPU (they change as the tensors do), host
      copies of CUDA tensors;
    * ``False``: views, or a ValueError where there are none (CUDA tensors).
    """
    if not (copy is None or isinstance(copy, bool)):   # 0 and 1.0 compare equal to bools
        raise ValueError(f"copy={copy!r}: allowed values True, False, None")
    on_cuda = [k for k, t in tensors.items() if t.device.type != "cpu"]
    if copy is False and on_cuda:
        raise ValueError(f"copy=False: {on_cuda[0]} is on {tensors[on_cuda[0]].device}, whose "
                         f"memory has no host view; use copy=True or copy=None (host copies)")
    out = {}
    for k, t in tensors.items():
        a = t.detach().cpu().numpy()        # of a CUDA tensor, already a host copy
        out[k] = a.copy() if copy and t.device.type == "cpu" else a
    return out
