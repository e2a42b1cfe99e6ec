"""The learner's side of a rollout from static buffers, replayed as CUDA graphs
(``train.graph_collect``).

A rollout step of :class:`~corridorpush.learn.runner.OnPolicyRunner` is: the actor samples
actions for the normalised observation, the env steps, the learner records the transition
(rollout storage, CaT, the iteration's statistics) and normalises the next observation. Run
eagerly (``OnPolicyRunner._rollout_eager``) the learner's part is some hundred small torch
operators a step launched from Python, about 44 ms of host time a 24-step rollout at 4 096 envs
on an H200 (``bench/update_bench.py``'s fill, session 43), against some 0.16 s of Sim steps.
:class:`StaticRollout` runs the same operators as two bodies over fixed buffers:

* ``act``: ``mu = actor(o_hat)``, ``a = mu + sigma * eps``, ``log pi(a)``, ``V(s_hat)``,
  ``V^C(s_hat)`` into static tensors; the noise ``eps`` (N, U) is drawn before it from torch's
  generator, outside the body (``eps.normal_()``, the draw that ``Normal.sample`` makes), so
  that the graphed rollout draws the eager one's numbers;
* ``record``: CaT, :meth:`RolloutStorage.write` at a step index held on the device,
  :meth:`RolloutStats.accumulate`, the normaliser update and the normalisation of the next
  observation, from static copies of the env's outputs (an env may hand out new tensors each
  step, as the toy task does; the Sim's views are copied too, a few copies a step).

Per step that is ``eps.normal_()``, one replay, ``env.step``, about ten copies and one replay.
On CUDA each body runs eagerly once on a side stream at its first step (that step's real work,
and the warm-up that capture needs) and is captured then; every later step replays it. On a CPU
the bodies run eagerly: the same operators as the eager rollout, so the two agree to the bit
there (``tests/test_learn_collect.py``). The graphs read the parameters, normalisers and
storage in place: :meth:`reset` drops them wherever those tensors are replaced (a new storage,
a loaded checkpoint).
"""

from __future__ import annotations

from types import SimpleNamespace

import torch

from ..env import Observation


class StaticRollout:
    """The rollout of ``runner`` (an ``OnPolicyRunner``) through static buffers; see the
    module's docstring. ``graphed`` says whether both bodies are held as CUDA graphs now."""

    def __init__(self, runner):
        self.r = runner
        self.device = runner.device
        self.reset()

    def reset(self) -> None:
        """Forget the buffers and graphs (they are made again at the next rollout)."""
        self.s: SimpleNamespace | None = None
        self._graphs: dict[str, object] = {}

    @property
    def graphed(self) -> bool:
        return len(self._graphs) == 2 and all(isinstance(g, torch.cuda.CUDAGraph)
                                              for g in self._graphs.values())

    # ------------------------------------------------------------------ the rollout
    def rollout(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor):
        """One rollout of ``num_steps_per_env`` steps from the normalised observation; fills
        the storage, computes the returns and gives the last normalised observation (the
        static buffers: copy what you keep past the next rollout). Call in inference mode."""
        r, alg = self.r, self.r.alg
        if self.s is not None and self.s.storage is not alg.storage:
            self.reset()                 # new rollout buffers (PPO.init_storage)
        if self.s is None:
            self._alloc(actor_obs, critic_obs)
        s = self.s
        if actor_obs is not s.norm_a:
            s.norm_a.copy_(actor_obs)
            s.norm_c.copy_(critic_obs)
        s.idx.zero_()
        for _ in range(r.cfg.num_steps_per_env):
            s.eps.normal_()
            self._run("act", self._act)
            out = r.env.step(s.actions)
            if r.stats.steps == 0:
                r._check_step(out)
            self._load(out)
            self._run("record", self._record)
            alg.storage.step += 1
            r.stats.count(out.info, r.num_envs)
        alg.compute_returns(s.norm_c)
        return s.norm_a, s.norm_c

    def _alloc(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor) -> None:
        r = self.r
        n, u, k = r.num_envs, r.dims["num_actions"], r.dims["num_costs"]
        z = lambda *shape, dtype=torch.float32: torch.zeros(*shape, dtype=dtype,
                                                            device=self.device)
        self.s = SimpleNamespace(
            norm_a=actor_obs.clone(), norm_c=critic_obs.clone(), eps=z(n, u),
            idx=z(1, dtype=torch.long),
            t=dict(actions=z(n, u), log_prob=z(n), mu=z(n, u), sigma=z(n, u), values=z(n),
                   cost_values=z(n, k)),
            env=None, packed=None, storage=r.alg.storage)
        self.s.actions = self.s.t["actions"]

    def _load(self, out) -> None:
        """Copy the env's step outputs into the static inputs of ``record`` (made at the
        first step, shaped like the env's)."""
        s, stats = self.s, self.r.stats
        self.r._check_obs(out.obs)
        src = (out.reward, out.cost, out.done, out.time_out, out.obs.actor, out.obs.critic)
        if s.env is None:
            s.env = tuple(x.detach().clone() for x in src)
            packed = stats.pack(out.info)
            s.packed = tuple(x.clone() if isinstance(x, torch.Tensor) else x for x in packed)
            return
        info = out.info
        names = (tuple(info.get("episode") or {}), info.get("fall") is not None,
                 tuple(info.get("terms") or {}))
        if names != (s.packed[0], s.packed[2] is not None, s.packed[3]):
            raise RuntimeError(f"train.graph_collect: the env's info keys changed from "
                               f"{s.packed[0] + s.packed[3]} to {names[0] + names[2]}; "
                               "a static rollout needs the same keys every step")
        for buf, x in zip(s.env, src, strict=True):
            buf.copy_(x)
        stats.pack(info, s.packed)

    # ------------------------------------------------------------------ the two bodies
    def _act(self) -> None:
        s, alg = self.s, self.r.alg
        alg.act(s.norm_a, s.norm_c, s.eps)
        for key, buf in s.t.items():
            buf.copy_(alg._t[key])
        # what process_env_step records: the static tensors, which every replay rewrites
        alg._t = {**s.t, "actor_obs": s.norm_a, "critic_obs": s.norm_c}

    def _record(self) -> None:
        s, r = self.s, self.r
        reward, cost, done, time_out, raw_a, raw_c = s.env
        delta = r.alg.process_env_step(reward, cost, done, time_out, idx=s.idx)
        s.idx += 1
        r.stats.accumulate(reward, cost, done, delta, *s.packed)
        norm_a, norm_c = r._observe(Observation(raw_a, raw_c))
        s.norm_a.copy_(norm_a)
        s.norm_c.copy_(norm_c)

    def _run(self, name: str, body) -> None:
        """Replay ``name``'s graph; at its first call run ``body`` (eagerly on a CPU; on CUDA on
        a side stream, then captured for the later calls)."""
        graph = self._graphs.get(name)
        if isinstance(graph, torch.cuda.CUDAGraph):
            graph.replay()
            return
        if self.device.type != "cuda":
            body()
            return
        _prime_generator(self.device)
        cur = torch.cuda.current_stream(self.device)
        side = torch.cuda.Stream(self.device)
        side.wait_stream(cur)
        with torch.cuda.stream(side):
            body()                       # this step's work, and the capture's warm-up
        cur.wait_stream(side)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):    # recorded, not run: the warm-up did this step
            body()
        self._graphs[name] = graph


_PRIMED: set[torch.device] = set()


def _prime_generator(device: torch.device) -> None:
    """Capture a one-operator graph outside inference mode before the rollout's first capture
    (which is inside it): some torch versions make the CUDA generator's graph state (its seed
    and offset tensors) at a device's first capture, as inference tensors when that capture is
    in inference mode, and a later capture or replay outside it (the update's) then fails with
    "Inplace update to inference tensor outside InferenceMode" (pytorch issue 166792)."""
    if device in _PRIMED:
        return
    with torch.inference_mode(False):
        x = torch.zeros(1, device=device)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            x.add_(1.0)
    _PRIMED.add(device)
