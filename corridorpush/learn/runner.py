"""OnPolicyRunner: the training loop, logging, checkpoints and exact resume.

One iteration (``learn``)::

    for t in 0..T-1:                        # rollout, inside torch.inference_mode, no host sync
        a_t ~ pi(.|o_t);  out = env.step(a_t)
        storage <- (o_t, a_t, log pi, V(s_t), V^C(s_t), r_t, c_t, done_t, time_out_t, 1 - delta_t)
        o_{t+1} = normalise(out.obs)        # normaliser updated from the rollout, then applied
    GAE (rewards, CaT-scaled) and cost GAE;  PPO/NP3O update;  log;  checkpoint

Observations are normalised with running statistics updated at every step (rsl_rl order: update
with the new observation, then normalise it); the storage keeps the normalised observation the
action was sampled from, so the update sees exactly the inputs of the rollout.

Resume: ``load`` restores networks, normalisers, optimiser, learning rate, NP3O/CaT state,
iteration, ``env.load_state_dict``, the RNG states and the runner's current observation; an env
whose ``state_dict`` holds its full state (the toy task) then continues bit-identically on CPU.
An env that keeps only curriculum/RNG there continues from wherever it is, and its first
action after a resume is taken on the saved observation.

Several ranks (``dist``: :mod:`corridorpush.learn.distributed`): each rank runs its own env of
``num_envs`` envs (the same count on every rank) and seeds its RNGs with ``seed + rank``; the
initial parameters are broadcast from rank 0, and gradients, normaliser statistics, advantage
statistics, CaT maxima and logged statistics are combined, so every rank holds the same learner
state. Only rank 0 writes (config, progress, TensorBoard, checkpoints, console). ``env_steps``
and ``steps_per_s`` count the envs of all ranks. On resume every rank loads the same file; rank
0 restores its env, observation and RNG exactly, the other ranks only the env's shared state
(curriculum) and start their envs from reset.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np
import random
import torch
from torch import nn

from ..config import SimConfig, TrainConfig, save_configs
from ..env import Observation
from . import checkpoint as ckpt_io
from .checkpoint import load_policy  # noqa: F401  (re-exported for evaluation / export)
from .collect import StaticRollout
from .distributed import graph_wanted, rank_seed, shared_env_state
from .logger import RolloutStats, TrainLogger
from .modules import (ActorCritic, CostCritic, EmpiricalNormalization, InferencePolicy,
                      update_normalizers)
from .ppo import PPO, validate_train_config

MAX_BAD_ROLLOUTS = 5
"""Consecutive iterations with non-finite rollout data (update skipped) before training stops."""
_ENV_ATTRS = ("num_envs", "num_actions", "num_actor_obs", "num_critic_obs", "cost_names",
              "device", "reset", "step", "state_dict", "load_state_dict")


class OnPolicyRunner:
    """Trains an :class:`ActorCritic` + :class:`CostCritic` on any ``corridorpush.env.VecEnv``.

    ``cost_thresholds`` (K,): the per-step thresholds d_k of the constraints; default: the env's
    ``cost_thresholds`` attribute if it has one, else ``sim_cfg.cost.thresholds`` when
    ``sim_cfg`` is given and has K values, else zeros. ``run_dir=None`` writes nothing.
    After each iteration ``collection_time``/``learn_time`` [s] hold its timing split and
    ``history`` the list of per-iteration records. ``dist``: a
    ``corridorpush.learn.distributed.Distributed`` to train across ranks (ranks other than 0
    then write nothing and print nothing).
    """

    def __init__(self, env, train_cfg: TrainConfig, run_dir: str | Path | None = None, *,
                 sim_cfg: SimConfig | None = None, cost_thresholds=None,
                 extra_config: dict | None = None, log_interval: int = 1,
                 tensorboard: bool = True, verbose: bool = True, dist=None):
        missing = [a for a in _ENV_ATTRS if not hasattr(env, a)]
        if missing:
            raise ValueError(f"env does not implement the VecEnv contract: missing "
                             f"{', '.join(missing)}")
        self.env, self.cfg, self.sim_cfg = env, train_cfg, sim_cfg
        self.cost_names = tuple(env.cost_names)
        k = len(self.cost_names)
        if k < 1:
            raise ValueError("env.cost_names is empty: the constrained learner needs >= 1 cost")
        validate_train_config(train_cfg, k)
        self.device = torch.device(env.device)
        if self.device.type == "cuda":   # process-wide switch (TrainConfig.tf32)
            torch.backends.cuda.matmul.allow_tf32 = bool(train_cfg.tf32)
            torch.backends.cudnn.allow_tf32 = bool(train_cfg.tf32)
        self.num_envs = int(env.num_envs)
        self.dims = dict(num_actor_obs=int(env.num_actor_obs),
                         num_critic_obs=int(env.num_critic_obs),
                         num_actions=int(env.num_actions), num_costs=k,
                         cost_names=list(self.cost_names))
        self.thresholds = self._thresholds(cost_thresholds, k)
        self.dist = dist
        self.rank, self.world_size = (dist.rank, dist.world_size) if dist else (0, 1)
        if dist is not None:
            dist.check_equal("num_envs", self.num_envs)
        self.num_envs_total = self.num_envs * self.world_size
        self._seed(rank_seed(train_cfg.seed, self.rank))
        c = train_cfg
        self.policy = ActorCritic(self.dims["num_actor_obs"], self.dims["num_critic_obs"],
                                  self.dims["num_actions"], c.actor_hidden_dims,
                                  c.critic_hidden_dims, c.init_noise_std).to(self.device)
        self.cost_critic = CostCritic(self.dims["num_critic_obs"], k,
                                      c.critic_hidden_dims).to(self.device)
        norm = lambda d: (EmpiricalNormalization(d).to(self.device) if c.empirical_normalization
                          else nn.Identity())
        self.actor_normalizer = norm(self.dims["num_actor_obs"])
        self.critic_normalizer = norm(self.dims["num_critic_obs"])
        if dist is not None:   # identical start on every rank
            dist.broadcast_modules(self.policy, self.cost_critic, self.actor_normalizer,
                                   self.critic_normalizer)
        self.alg = PPO(self.policy, self.cost_critic, c, self.thresholds, self.device, dist)
        self.alg.init_storage(self.num_envs, self.dims["num_actor_obs"],
                              self.dims["num_critic_obs"], self.dims["num_actions"])
        self.stats = RolloutStats(self.num_envs, self.cost_names, self.thresholds, self.device)
        collect = graph_wanted("graph_collect", c.graph_collect, self.device, dist)
        self.static = StaticRollout(self) if collect else None
        """The static rollout (``train.graph_collect``; None turns it on for a CUDA device with
        one rank), or None: the eager one."""
        main = dist is None or dist.is_main
        self.run_dir = Path(run_dir) if run_dir is not None and main else None
        self.extra_config = dict(extra_config or {})
        self.log_interval, self.tensorboard = log_interval, tensorboard
        self.verbose = verbose and main
        self.logger: TrainLogger | None = None
        self.iteration, self.env_steps, self.wall_time = 0, 0, 0.0
        self.collection_time = self.learn_time = 0.0
        self.history: list[dict] = []
        self._obs: tuple[torch.Tensor, torch.Tensor] | None = None
        self._bad_rollouts = 0
        self._resumed_at: int | None = None

    # ------------------------------------------------------------------ setup helpers
    def _thresholds(self, given, k: int) -> torch.Tensor:
        if given is None:
            given = getattr(self.env, "cost_thresholds", None)
        if given is None and self.sim_cfg is not None and len(self.sim_cfg.cost.thresholds) == k:
            given = self.sim_cfg.cost.thresholds
        t = torch.zeros(k) if given is None else torch.as_tensor(given, dtype=torch.float32)
        if t.shape != (k,) or not torch.isfinite(t).all():
            raise ValueError(f"cost thresholds {given!r}: need {k} finite values, one per cost "
                             f"{self.cost_names}")
        return t.to(self.device)

    @staticmethod
    def _seed(seed: int) -> None:
        torch.manual_seed(seed)
        np.random.seed(seed % 2**32)
        random.seed(seed)

    def _observe(self, obs: Observation, update: bool = True):
        """Normalise (and first update the normalisers with) a fresh env observation."""
        self._check_obs(obs)
        a, c = obs.actor, obs.critic
        if update and self.cfg.empirical_normalization:
            update_normalizers([(self.actor_normalizer, a), (self.critic_normalizer, c)],
                               self.dist)
        return self.actor_normalizer(a), self.critic_normalizer(c)

    def _check_obs(self, obs: Observation) -> None:
        a, c = obs.actor, obs.critic
        if a.shape != (self.num_envs, self.dims["num_actor_obs"]) or \
                c.shape != (self.num_envs, self.dims["num_critic_obs"]):
            raise ValueError(f"env returned obs.actor {tuple(a.shape)} and obs.critic "
                             f"{tuple(c.shape)}; expected ({self.num_envs}, "
                             f"{self.dims['num_actor_obs']}) and ({self.num_envs}, "
                             f"{self.dims['num_critic_obs']}) from env.num_*_obs")

    def _check_step(self, out) -> None:
        n, k = self.num_envs, len(self.cost_names)
        for name, x, shape in (("reward", out.reward, (n,)), ("cost", out.cost, (n, k)),
                               ("done", out.done, (n,)), ("time_out", out.time_out, (n,))):
            if tuple(x.shape) != shape:
                raise ValueError(f"env.step returned {name} of shape {tuple(x.shape)}, "
                                 f"expected {shape} (cost columns: {self.cost_names})")

    def _train_mode(self, on: bool) -> None:
        for m in (self.policy, self.cost_critic, self.actor_normalizer, self.critic_normalizer):
            m.train(on)

    # ------------------------------------------------------------------ training
    def learn(self, num_iterations: int, time_limit_s: float | None = None,
              clock_limit_s: float | None = None) -> list[dict]:
        """Run ``num_iterations`` more iterations, fewer where a limit would be passed: then it
        stops early with a checkpoint. ``time_limit_s`` [s]: wall time of this call;
        ``clock_limit_s`` [s]: the run's training clock (``wall_time``: collection and update
        time summed over all its resumes), so that a run split over several commands ends at
        the same minute of its clock. Returns the records of the iterations run."""
        if num_iterations < 0:
            raise ValueError(f"num_iterations = {num_iterations}; allowed range [0, inf)")
        for name, lim in (("time_limit_s", time_limit_s), ("clock_limit_s", clock_limit_s)):
            if lim is not None and not lim > 0:
                raise ValueError(f"{name} = {lim}; allowed range (0, inf)")
        if clock_limit_s is not None and self._stop(self.wall_time >= clock_limit_s):
            return []                                # the clock is already there: nothing to run
        start, first = time.perf_counter(), len(self.history)
        limited = time_limit_s is not None or clock_limit_s is not None
        if self.logger is None:
            self.logger = TrainLogger(self.run_dir, self.cost_names, self.log_interval,
                                      self.tensorboard, self._resumed_at,
                                      stream=None if self.verbose else _Null())
            self._write_config()
        if self._obs is None:
            # after a resume with several ranks only some ranks reset here: no normaliser
            # update then (it is collective), the restored statistics normalise the first obs
            update = self.dist is None or self._resumed_at is None
            with torch.inference_mode():
                self._obs = self._observe(self.env.reset(), update)
            # spread episode ends over the horizon (rsl_rl's init_at_random_ep_len), if offered
            spread = getattr(self.env, "randomize_episode_steps", None)
            if callable(spread):
                spread()
        self._train_mode(True)
        total = self.iteration + num_iterations
        for _ in range(num_iterations):
            t0 = time.perf_counter()
            self.stats.reset()
            with torch.inference_mode():
                rollout = self._rollout_eager if self.static is None else self.static.rollout
                self._obs = rollout(*self._obs)
            self._sync()
            t1 = time.perf_counter()
            losses = self.alg.update(self.iteration)
            self._sync()
            t2 = time.perf_counter()
            self._end_iteration(losses, t1 - t0, t2 - t1, total)
            # stop where one more iteration like this one would pass a limit (the wall time
            # keeps a margin for the checkpoint write; the clock counts iterations only)
            over_time = (time_limit_s is not None
                         and time.perf_counter() - start + 1.5 * (t2 - t0) > time_limit_s)
            over_clock = clock_limit_s is not None and self.wall_time + (t2 - t0) > clock_limit_s
            if limited and self._stop(over_time or over_clock):
                if self.verbose:
                    what = (f"time limit {time_limit_s:g} s" if over_time else
                            f"clock limit {clock_limit_s:g} s (the run's clock "
                            f"{self.wall_time:.1f} s)" if over_clock else "another rank's limit")
                    print(f"{what} reached at iteration {self.iteration}: stopping with a "
                          "checkpoint", flush=True)
                break
        if self.run_dir is not None and len(self.history) > first:
            self.save()
        return self.history[first:]

    def _rollout_eager(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor):
        """One rollout from the normalised observation, each operator launched from Python;
        returns the last normalised observation (``train.graph_collect``: the static one)."""
        for _ in range(self.cfg.num_steps_per_env):
            actions = self.alg.act(actor_obs, critic_obs)
            out = self.env.step(actions)
            if self.stats.steps == 0:
                self._check_step(out)
            delta = self.alg.process_env_step(out.reward, out.cost, out.done, out.time_out)
            self.stats.record(out.reward, out.cost, out.done, out.info, delta)
            actor_obs, critic_obs = self._observe(out.obs)
        self.alg.compute_returns(critic_obs)
        return actor_obs, critic_obs

    def _stop(self, mine: bool) -> bool:
        """Stop if any rank must stop (all ranks stop together)."""
        if self.dist is None:
            return mine
        flag = torch.tensor([1.0 if mine else 0.0], device=self.device)
        return bool(self.dist.all_reduce_max(flag).item() > 0.5)

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def _end_iteration(self, losses: dict, t_coll: float, t_learn: float, total: int) -> None:
        self.iteration += 1
        self.env_steps += self.num_envs_total * self.cfg.num_steps_per_env
        self.collection_time, self.learn_time = t_coll, t_learn
        self.wall_time += t_coll + t_learn
        if not losses["rollout_finite"]:
            self._bad_rollouts += 1
            warnings.warn(f"iteration {self.iteration}: non-finite observations, actions or "
                          "returns in the rollout; update skipped "
                          f"({self._bad_rollouts}/{MAX_BAD_ROLLOUTS} in a row)")
            if self._bad_rollouts >= MAX_BAD_ROLLOUTS:
                raise FloatingPointError(f"{MAX_BAD_ROLLOUTS} consecutive rollouts with "
                                         "non-finite data: the env or the policy diverged")
        else:
            self._bad_rollouts = 0
            if losses["skipped_updates"]:
                warnings.warn(f"iteration {self.iteration}: {losses['skipped_updates']} "
                              "minibatch update(s) skipped (non-finite loss or gradient)")
        record = dict(iteration=self.iteration, env_steps=self.env_steps,
                      wall_time=self.wall_time, collection_time=t_coll, learn_time=t_learn,
                      steps_per_s=(self.num_envs_total * self.cfg.num_steps_per_env
                                   / (t_coll + t_learn)),
                      noise_std=float(self.policy.std.detach().mean()), **losses,
                      **self.stats.read(self.dist))
        record["cat_running_max"] = (self.alg.cat.running_max.tolist()
                                     if self.alg.cat is not None else None)
        self.history.append(record)
        self.logger.log(self.iteration, record, total)
        if self.run_dir is not None and self.iteration % self.cfg.save_interval == 0:
            self.save(self.run_dir / f"model_{self.iteration}.pt")
            self.save()

    # ------------------------------------------------------------------ policy access
    def act_inference(self, actor_obs: torch.Tensor) -> torch.Tensor:
        """Raw actor observation (N, A) -> mean action (N, U); normaliser applied, not updated."""
        with torch.no_grad():
            return self.policy.act_inference(self.actor_normalizer(actor_obs))

    def get_inference_policy(self, device: str | torch.device | None = None) -> InferencePolicy:
        """Callable (B, A) raw actor obs -> (B, U) mean action. On another device: a copy."""
        import copy
        pol = InferencePolicy(self.policy.actor, self.actor_normalizer)
        if device is not None and torch.device(device) != self.device:
            pol = copy.deepcopy(pol).to(device)
        return pol

    # ------------------------------------------------------------------ checkpoints
    def _configs(self) -> dict:
        return {"train": self.cfg.to_dict(),
                "sim": self.sim_cfg.to_dict() if self.sim_cfg is not None else None,
                "extra": self.extra_config}

    def _write_config(self) -> None:
        if self.run_dir is None:
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        path = self.run_dir / "config.json"
        tmp = self.run_dir / ".config.json.tmp"
        if self.sim_cfg is not None:
            save_configs(tmp, self.sim_cfg, self.cfg, extra=self.extra_config)
            tmp.replace(path)
        else:
            import json
            ckpt_io.atomic_write_text(path, json.dumps(
                {"sim": None, "train": self.cfg.to_dict(), **self.extra_config}, indent=2))

    def state_dict(self) -> dict:
        sd = lambda m: m.state_dict() if isinstance(m, EmpiricalNormalization) else None
        return {"format": ckpt_io.FORMAT, "version": ckpt_io.VERSION,
                "iteration": self.iteration, "policy": self.policy.state_dict(),
                "cost_critic": self.cost_critic.state_dict(),
                "actor_normalizer": sd(self.actor_normalizer),
                "critic_normalizer": sd(self.critic_normalizer),
                "algorithm": self.alg.state_dict(), "env": self.env.state_dict(),
                "configs": self._configs(), "dims": dict(self.dims),
                "rng": ckpt_io.rng_state(),
                "obs": None if self._obs is None else {"actor": self._obs[0].clone(),
                                                       "critic": self._obs[1].clone()},
                "counters": {"env_steps": self.env_steps, "wall_time": self.wall_time,
                             "stats": self.stats.state_dict(), "num_envs": self.num_envs,
                             "world_size": self.world_size}}

    def save(self, path: str | Path | None = None) -> Path:
        """Write a checkpoint atomically (default: ``<run_dir>/model_latest.pt``)."""
        if path is None:
            if self.run_dir is None:
                raise ValueError("save() needs a path when the runner has no run_dir")
            path = self.run_dir / ckpt_io.LATEST
        return ckpt_io.atomic_save(self.state_dict(), path)

    def load(self, path: str | Path, load_optimizer: bool = True) -> dict:
        """Restore a checkpoint (file or run folder) for resuming. ValueError if it does not
        fit this runner's env (dims, cost names) or is corrupt; FileNotFoundError if absent.

        A policy-only checkpoint (``policy_only``: a shipped policy such as
        ``corridorpush/policies/full.pt``, with actor, critic, cost critic and normalisers but
        no optimizer, env or RNG state) warm-starts the learner: networks, normalisers and the
        iteration and step counters carry on, Adam starts fresh at the configured learning
        rate, NP3O's kappa follows its schedule from the saved iteration, and the envs and the
        curriculum start from the config (``sim.corridor.curriculum=false`` trains at the last
        level). An actor-only snapshot cannot be trained on: ValueError."""
        ck = ckpt_io.read_checkpoint(path, map_location=self.device)
        if ck.get("actor_only"):
            raise ValueError(f"checkpoint {path} holds the actor only (a snapshot for "
                             "evaluation); training needs the critics too: resume from a "
                             "learner or policy checkpoint")
        warm = bool(ck.get("policy_only"))
        for key in ("num_actor_obs", "num_critic_obs", "num_actions", "num_costs"):
            if ck["dims"][key] != self.dims[key]:
                raise ValueError(f"checkpoint {path}: {key} = {ck['dims'][key]} but the env has "
                                 f"{self.dims[key]}; the config does not fit this env")
        if tuple(ck["dims"]["cost_names"]) != self.cost_names:
            raise ValueError(f"checkpoint {path}: cost names {ck['dims']['cost_names']} differ "
                             f"from the env's {list(self.cost_names)}")
        try:
            self.policy.load_state_dict(ck["policy"])
            self.cost_critic.load_state_dict(ck["cost_critic"])
            for m, key in ((self.actor_normalizer, "actor_normalizer"),
                           (self.critic_normalizer, "critic_normalizer")):
                if isinstance(m, EmpiricalNormalization) and ck[key] is not None:
                    m.load_state_dict(ck[key])
        except RuntimeError as e:   # shape mismatch: hidden dims differ
            raise ValueError(f"checkpoint {path} does not fit this network configuration: "
                             f"{e}") from e
        if not warm:
            self.alg.load_state_dict(ck["algorithm"], load_optimizer)
        self.iteration = int(ck["iteration"])
        self.env_steps = int(ck["counters"]["env_steps"])
        self.wall_time = float(ck["counters"]["wall_time"])
        saved_envs = ck["counters"].get("num_envs")
        if not warm and self.rank == 0 and saved_envs in (None, self.num_envs):
            # the saved env, its statistics, observation and RNG: the run continues exactly
            self.env.load_state_dict(ck["env"])
            self.stats.load_state_dict(ck["counters"]["stats"])
            if ck["obs"] is not None:
                self._obs = (ck["obs"]["actor"].to(self.device),
                             ck["obs"]["critic"].to(self.device))
            ckpt_io.set_rng_state(ck["rng"])
        else:
            # another rank's (or another size of) env: keep only its rank-independent part
            # (curriculum; a policy file has none), start the envs from reset, fresh RNG
            # streams for this rank
            if self.rank == 0 and warm:
                warnings.warn(f"checkpoint {path} is policy-only: networks and normalisers "
                              "restored, a fresh optimizer at train.learning_rate = "
                              f"{self.alg.learning_rate:g} (at 1e-3 its first update moves a "
                              "trained policy far: docs/training.md, warm starts), envs and "
                              "curriculum from the config")
            elif self.rank == 0 and saved_envs == 0:
                warnings.warn(f"checkpoint {path} is a portable learner (no per-env state: "
                              "checkpoint.portable_learner): the learner state is restored, "
                              f"the {self.num_envs} envs restart from reset")
            elif self.rank == 0:
                warnings.warn(f"checkpoint {path} holds {saved_envs} envs, this run has "
                              f"{self.num_envs}: the learner state is restored, the envs "
                              "restart from reset")
            shared = shared_env_state(ck["env"])
            if shared is not None:
                self.env.load_state_dict(shared)
            self._obs = None
            self._seed(rank_seed(self.cfg.seed, self.rank, self.iteration))
        if self.static is not None:
            self.static.reset()          # its graphs read the tensors the load replaced
        self._resumed_at = self.iteration
        return ck


class _Null:
    def write(self, *_):
        pass

    def flush(self):
        pass

