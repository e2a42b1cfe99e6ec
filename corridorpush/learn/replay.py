"""Recording an env's step outputs and replaying them to another learner: whether a graphed
learner (``train.graph_update``, ``train.graph_collect``) trains as the eager one does, on the
Sim, at any size.

Two training runs of the Sim are no measure of that. Its contact solve on CUDA need not repeat
to the bit from run to run, and Adam turns rounding-size gradient differences on an observation
that is zero up to rounding (the base x-axis' y component in the heading frame) into steps of
the learning rate's size (session 46: 5 of 44 160 first-layer weights, all of that input's
column, 2e-4 apart after 2 iterations of 4 envs). So:

* :class:`Recorder` wraps an env and keeps a copy of what each ``reset`` and ``step`` gave and
  of the actions each step got, and hands the env's own outputs on (the learner reads the Sim's
  zero-copy views as in training);
* :class:`Replay` is an env that gives those outputs back in order, whatever the actions;
* :func:`replay_check` trains a learner on a :class:`Recorder` of the env, then a second one
  from the same seed on a :class:`Replay` of it, and a third on the replay again (the control):
  the second sees exactly the first one's inputs, so the same learner code chooses the same
  actions at every step, through every update. Where the first is graphed and the second eager,
  a graph that reads stale memory (an old observation, a freed buffer, a value baked in at its
  capture) chooses other actions from the step after; rounding alone drifts slowly;
* :func:`lockstep_check` does the same over hundreds of iterations in the memory of a few: the
  two learners take turns, a chunk of iterations at a time, and the recording of each chunk is
  let go once replayed (each learner keeps its own RNG stream across the turns).

What a replay cannot see is the env's own stream ordering (the recorded outputs are what the
learner read). :func:`sim_action_echo` looks at it from the recording: each Sim observation holds
the action the Sim applied in that step, so where the Sim read a stale action buffer, or torch
read the observation before the Sim wrote it, the echo differs from the action the learner gave
(``echo=`` in both checks; ``tests/test_gpu.py`` checks the ordering on its own too).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import torch

from ..env import Observation, StepResult
from ..layout import ACTOR_FRAME_DIM, ACTOR_TERMS, actor_term_slices
from .checkpoint import rng_state, set_rng_state


def clone(x):
    """A deep copy of step outputs: tensors cloned, dicts and step results rebuilt."""
    if isinstance(x, torch.Tensor):
        return x.detach().clone()
    if isinstance(x, dict):
        return {k: clone(v) for k, v in x.items()}
    if isinstance(x, Observation):
        return Observation(clone(x.actor), clone(x.critic))
    if isinstance(x, StepResult):
        return StepResult(obs=clone(x.obs), reward=clone(x.reward), cost=clone(x.cost),
                          done=clone(x.done), time_out=clone(x.time_out),
                          info=clone(x.info))
    return x


class Recorder:
    """``env`` with a copy of every ``reset`` (``resets``), ``step`` output (``outputs``) and
    the actions each step got (``actions``); every other attribute is the env's."""

    def __init__(self, env):
        self.env = env
        self.resets: list[Observation] = []
        self.outputs: list[StepResult] = []
        self.actions: list[torch.Tensor] = []
        self.dropped = 0
        """Steps recorded and then let go (:meth:`drop`): ``outputs[i]`` is step
        ``dropped + i``."""

    def __getattr__(self, name):
        if name == "env":            # not set yet (a copy being made): no recursion
            raise AttributeError(name)
        return getattr(self.env, name)

    def reset(self):
        obs = self.env.reset()
        self.resets.append(clone(obs))
        return obs

    def step(self, actions: torch.Tensor):
        self.actions.append(clone(actions))
        out = self.env.step(actions)
        self.outputs.append(clone(out))
        return out

    def drop(self) -> None:
        """Let the recorded steps go (a replay has taken them): memory for one chunk only."""
        self.dropped += len(self.outputs)
        self.outputs.clear()
        self.actions.clear()


class Replay:
    """A VecEnv that hands back ``rec``'s resets and step outputs in order (fresh copies) and
    keeps the actions it gets (``actions``), to compare with ``rec.actions``."""

    def __init__(self, rec: Recorder):
        env = rec.env
        self.num_envs, self.num_actions = env.num_envs, env.num_actions
        self.num_actor_obs, self.num_critic_obs = env.num_actor_obs, env.num_critic_obs
        self.cost_names, self.device = tuple(env.cost_names), env.device
        self._rec = rec
        self.actions: list[torch.Tensor] = []
        """The actions of the steps since the last :meth:`Recorder.drop` of ``rec``."""
        self.steps = 0
        self._resets = 0

    def reset(self) -> Observation:
        if self._resets >= len(self._rec.resets):
            raise IndexError(f"Replay: reset {self._resets + 1} asked of a recording of "
                             f"{len(self._rec.resets)} resets")
        obs = clone(self._rec.resets[self._resets])
        self._resets += 1
        return obs

    def step(self, actions: torch.Tensor) -> StepResult:
        rec = self._rec
        i = self.steps - rec.dropped
        if not 0 <= i < len(rec.outputs):
            raise IndexError(f"Replay: step {self.steps + 1} asked of a recording of "
                             f"{rec.dropped + len(rec.outputs)} steps"
                             + (f" ({rec.dropped} let go)" if rec.dropped else ""))
        self.actions.append(clone(actions))
        self.steps += 1
        return clone(rec.outputs[i])

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


def _floats(per_step: list[torch.Tensor]) -> list[float]:
    """0-d tensors as floats, with one host sync for the list."""
    return torch.stack(per_step).tolist() if per_step else []


def _per_iteration(per_step: list[float], k: int) -> list[float]:
    """The largest value of each iteration's ``k`` steps."""
    return [max(per_step[i:i + k]) for i in range(0, len(per_step), k)]


def step_gaps(a: list[torch.Tensor], b: list[torch.Tensor]) -> list[float]:
    """Per step, the largest ``|a - b|`` of two recordings' actions."""
    if len(a) != len(b):
        raise ValueError(f"step_gaps: {len(a)} against {len(b)} recorded steps")
    return _floats([(x - y).abs().max() for x, y in zip(a, b, strict=True)])


def action_gaps(a: list[torch.Tensor], b: list[torch.Tensor], steps_per_iteration: int
                ) -> list[float]:
    """Per iteration, the largest ``|a - b|`` over its steps' actions (two recordings)."""
    return _per_iteration(step_gaps(a, b), steps_per_iteration)


_LAST_ACTION = actor_term_slices()["last_action"]
_LAST_ACTION_SCALE = next(s for n, _, s, _ in ACTOR_TERMS if n == "last_action")


def sim_action_echo(actions: torch.Tensor, out: StepResult) -> torch.Tensor:
    """The largest ``|a - echo|`` (0-d tensor, no host sync) over the envs that did not reset in
    the step, where ``echo`` is the newest actor frame's ``last_action`` (the action the Sim
    applied in the step, scaled by 0.25 and noise-free) divided by its scale: 0 to the bit where
    the Sim applied ``actions`` and torch read the observation the Sim wrote after applying it
    (a reset env starts with a zero action, so it is left out). Non-finite actions, which the
    Sim zeroes, show as gaps."""
    start = out.obs.actor.shape[1] - ACTOR_FRAME_DIM          # the newest frame
    echo = out.obs.actor[:, start + _LAST_ACTION.start:start + _LAST_ACTION.stop]
    echo = echo / _LAST_ACTION_SCALE
    live = ~out.done.bool()
    gap = (actions - echo).abs().amax(dim=1)
    return torch.where(live, gap, torch.zeros_like(gap)).amax()


def echo_gaps(actions: list[torch.Tensor], outputs: list[StepResult], steps_per_iteration: int,
              echo=sim_action_echo) -> list[float]:
    """Per iteration, the largest ``echo(action, output)`` over its recorded steps (a
    :class:`Recorder`'s ``actions`` and ``outputs``)."""
    if len(actions) != len(outputs):
        raise ValueError(f"echo_gaps: {len(actions)} actions against {len(outputs)} outputs")
    per_step = _floats([echo(a, o) for a, o in zip(actions, outputs, strict=True)])
    return _per_iteration(per_step, steps_per_iteration)


def network_outputs(runner, actor_obs: torch.Tensor, critic_obs: torch.Tensor) -> tuple:
    """(mean action, value, cost values) of ``runner``'s networks on normalised observations:
    two learners compared as functions (a weight on an input that is always zero changes no
    output, though Adam may move it by the learning rate)."""
    with torch.inference_mode():
        return (runner.policy.act_inference(actor_obs), runner.policy.evaluate(critic_obs),
                runner.cost_critic(critic_obs))


def _resumed(runner, make_runner, env, first: bool, path):
    """``runner``'s checkpoint at ``path``, loaded by a new runner (its graphs captured anew),
    as a resumed command does."""
    runner.save(path)
    r = make_runner(env, first)
    r.load(path)
    return r


def _train(make_runner, env, first: bool, iterations: int, resume_at: int | None, path):
    """``iterations`` of a new runner on ``env``; with ``resume_at``, a checkpoint at that
    iteration and the rest in another new runner that loads it."""
    r = make_runner(env, first)
    hist = r.learn(resume_at or iterations)
    if resume_at:
        r = _resumed(r, make_runner, env, first, path)
        hist += r.learn(iterations - resume_at)
    return r, hist


def replay_check(env, make_runner, iterations: int, resume_at: int | None = None,
                 echo=None) -> dict:
    """Train ``make_runner(env_like, first=True)`` for ``iterations`` on a :class:`Recorder`
    of ``env``, then ``make_runner(replay, first=False)`` twice on replays of it (the second
    is the control). ``make_runner`` must seed alike each call (``OnPolicyRunner`` does, from
    its ``TrainConfig.seed``). With ``resume_at`` (in [1, iterations)) every learner saves a
    checkpoint at that iteration and goes on in a new runner loaded from it, as a training
    resumed across commands does. Returns the runners (``first``, ``replayed``, ``control``),
    their records (``history_*``), the :class:`Recorder` (``recorder``) and per iteration the
    largest action gap of ``replayed`` against ``first`` (``gap``; per step: ``step_gap``) and
    of ``control`` against ``replayed`` (``control_gap``: the learner's own repeatability on
    the device). With ``echo`` (e.g. :func:`sim_action_echo`), per iteration the largest gap
    between the actions given to ``env`` and the ones its outputs say it applied
    (``echo_gap``)."""
    if iterations < 1:
        raise ValueError(f"replay_check: iterations = {iterations}; allowed range [1, inf)")
    if resume_at is not None and not 1 <= resume_at < iterations:
        raise ValueError(f"replay_check: resume_at = {resume_at}; allowed range "
                         f"[1, {iterations - 1}] (iterations = {iterations})")
    rec = Recorder(env)
    with tempfile.TemporaryDirectory() as tmp:
        ck = lambda name: Path(tmp) / f"{name}.pt"   # noqa: E731
        first, hist_first = _train(make_runner, rec, True, iterations, resume_at, ck("first"))
        runs = {name: _train(make_runner, Replay(rec), False, iterations, resume_at, ck(name))
                for name in ("replayed", "control")}
    k = first.cfg.num_steps_per_env
    out = {"first": first, "history_first": hist_first, "recorder": rec}
    for name, (r, hist) in runs.items():
        out[name], out["history_" + name] = r, hist
    replayed = runs["replayed"][0].env.actions
    out["step_gap"] = step_gaps(rec.actions, replayed)
    out["gap"] = action_gaps(rec.actions, replayed, k)
    out["control_gap"] = action_gaps(replayed, runs["control"][0].env.actions, k)
    if echo is not None:
        out["echo_gap"] = echo_gaps(rec.actions, rec.outputs, k, echo)
    return out


def lockstep_check(env, make_runner, iterations: int, chunk: int = 2,
                   resume_every: int | None = None, tol: float | None = None,
                   progress=None, echo=None) -> dict:
    """:func:`replay_check` over a long run in bounded memory. ``make_runner(Recorder of env,
    first=True)`` trains ``chunk`` iterations, then ``make_runner(Replay of it, first=False)``
    the same ``chunk`` on their replay; the two runs' actions are compared, the recording is let
    go (:meth:`Recorder.drop`), and so on for ``iterations``: memory holds one chunk of the
    env's outputs however long the check. With ``resume_every`` (a multiple of ``chunk``) both
    learners save a checkpoint every that many iterations and go on in new runners loaded from
    it, as the commands of a long training do. With ``tol`` it stops after the first chunk with
    a gap over it (the two runs have parted; later gaps say no more). ``progress(iterations
    done, gaps so far)`` is called after every chunk (a log that outlives a timeout). With
    ``echo`` (e.g. :func:`sim_action_echo`) each chunk's recording is also checked against what
    ``env`` says it applied (``echo_gap`` per iteration, in the ``tol`` stop too).

    Returns the last runners (``first``, ``replayed``), their records (``history_*``), per
    iteration the largest action gap (``gap``) and echo gap (``echo_gap``, None without
    ``echo``), the iterations done (``iterations``), the
    resumes made (``resumes``) and whether it stopped before ``iterations`` (``stopped``)."""
    if iterations < 1 or chunk < 1:
        raise ValueError(f"lockstep_check: iterations = {iterations}, chunk = {chunk}; "
                         "allowed range [1, inf) for both")
    if resume_every is not None and (resume_every < chunk or resume_every % chunk):
        raise ValueError(f"lockstep_check: resume_every = {resume_every}; allowed: a multiple "
                         f"of chunk = {chunk}")
    rec = Recorder(env)
    rep = Replay(rec)
    runners, rng = [], []        # each learner keeps its own torch / numpy / python RNG stream
    for e, first in ((rec, True), (rep, False)):
        runners.append(make_runner(e, first))      # seeds the global RNGs
        rng.append(rng_state())
    hist: list[list[dict]] = [[], []]
    gap: list[float] = []
    echoed: list[float] = []
    done = resumes = 0
    k = runners[0].cfg.num_steps_per_env
    with tempfile.TemporaryDirectory() as tmp:
        while done < iterations:
            if resume_every and done and done % resume_every == 0:
                for j, (r, e) in enumerate(zip(runners, (rec, rep), strict=True)):
                    set_rng_state(rng[j])             # saved, then restored by the load
                    runners[j] = _resumed(r, make_runner, e, j == 0, Path(tmp) / f"{j}.pt")
                    rng[j] = rng_state()
                resumes += 1
            n = min(chunk, iterations - done)
            for j, r in enumerate(runners):
                set_rng_state(rng[j])
                hist[j] += r.learn(n)
                rng[j] = rng_state()
            gap += action_gaps(rec.actions, rep.actions, k)
            if echo is not None:
                echoed += echo_gaps(rec.actions, rec.outputs, k, echo)
            rec.drop()
            rep.actions.clear()
            done += n
            if progress is not None:
                progress(done, gap)
            if tol is not None and max(gap[-n:] + echoed[-n:]) > tol:
                break
    return {"first": runners[0], "replayed": runners[1], "history_first": hist[0],
            "history_replayed": hist[1], "gap": gap,
            "echo_gap": echoed if echo is not None else None, "iterations": done,
            "resumes": resumes, "stopped": done < iterations}
