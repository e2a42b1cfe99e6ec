"""Training statistics: device-side accumulation per iteration, TensorBoard, progress.csv, console.

:class:`RolloutStats` adds up everything on the device while the rollout runs (no ``.item()``
per step) and :meth:`RolloutStats.read` moves it to the host once per iteration (with several
ranks it first sums the accumulators over the ranks, so every rank reads the statistics of all
envs).

Metric names (TensorBoard tags; the CSV uses the short names in brackets):

* ``Train/mean_reward`` [mean_reward]: mean return of the episodes that ended this iteration
  (NaN if none ended), ``Train/mean_episode_length`` [mean_episode_length] in steps,
  ``Train/mean_step_reward`` [mean_step_reward]
* ``Episode/<name>`` [Episode/<name>]: the env's ``info["episode"][name]``, weighted by the
  number of envs that ended at each step (NaN, not written to TensorBoard, if none ended);
  ``Terms/<name>``: mean over envs and steps of
  ``info["terms"][name]``
* ``Episode/fall`` [Episode/fall]: share of the episodes that ended this iteration with a fall
  (from ``info["fall"]``), ``Curriculum/level`` [curriculum_level]: the env's
  ``info["curriculum_level"]`` at the iteration's last step
* ``Costs/<name>_violation`` [<name>_violation]: share of steps with cost > threshold d_k;
  ``Costs/<name>_mean``: mean step cost
* ``Loss/*``, ``Policy/mean_noise_std``, ``NP3O/kappa``, ``CaT/*``, ``Perf/*``

``progress.csv`` columns: iteration, wall_time (training time so far, summed over resumed
segments [s]), env_steps, mean_reward, mean_episode_length, mean_step_reward, collection_time
and learn_time of the iteration [s], the ``Episode/<name>`` terms of the env's first ``info["episode"]``, then
``<cost>_violation`` per cost. On resume, rows past the checkpoint's iteration are dropped.
"""

from __future__ import annotations

import csv
import math
import sys
import warnings
from pathlib import Path

import torch

LOSS_COLUMNS = ("surrogate", "value_function", "cost_value_function", "cost_violation", "entropy",
                "approx_kl", "clip_fraction", "learning_rate", "kappa", "entropy_coef",
                "skipped_updates")
"""The update's statistics written to ``progress.csv`` as ``Loss/<name>``."""


class RolloutStats:
    """Per-iteration sums on the device, plus per-env running episode return and length."""

    def __init__(self, num_envs: int, cost_names: tuple[str, ...], thresholds: torch.Tensor,
                 device: torch.device):
        self.cost_names, self.device = tuple(cost_names), device
        self.thresholds = thresholds
        self.ep_return = torch.zeros(num_envs, device=device)
        self.ep_length = torch.zeros(num_envs, device=device)
        self.reset()

    def reset(self) -> None:
        """Start an iteration's sums: zeroed in place once they exist, so that a captured
        rollout step (``train.graph_collect``) keeps adding into the tensors it was captured
        with; the accumulators of ``info`` key sets seen before stay (an env's keys are fixed)."""
        if hasattr(self, "_scalars"):
            with torch.inference_mode():   # the rollout made some of them in inference mode
                for t in (self._scalars, self._cost_sum, self._viol_count,
                          *self._episode.values(), *self._terms.values()):
                    t.zero_()
        else:
            k = len(self.cost_names)
            z = lambda n=(): torch.zeros(n, device=self.device)
            # [finished return sum, finished length sum, finished count, reward sum, CaT delta]
            self._scalars = z(5)
            self._cost_sum, self._viol_count = z(k), z(k)
            # one accumulator per key set (the env's keys are fixed, so one each in practice):
            # names -> (E, 2) [weighted sum, weight] of info["episode"], (T,) sum of per-step
            # means of info["terms"]; a whole dict enters with a few device ops, not a few a name
            self._episode: dict[tuple[str, ...], torch.Tensor] = {}
            self._terms: dict[tuple[str, ...], torch.Tensor] = {}
        self._level_src = None   # the env's level tensor (a view that the env keeps current)
        self.steps = 0
        self.samples = 0

    def record(self, reward, cost, done, info: dict, delta) -> None:
        """One env step; every tensor has leading dimension N. Device ops only."""
        self.accumulate(reward, cost, done, delta, *self.pack(info))
        self.count(info, reward.shape[0])

    def pack(self, info: dict, out: tuple | None = None) -> tuple:
        """``info`` -> (episode names, (E,) their values or None, (N,) fall or None, term names,
        (T, N) the terms or None): one stack a dict, into the tensors of ``out`` (an earlier
        ``pack``'s result, the static inputs of a captured step) where given."""
        episode, terms = info.get("episode") or {}, info.get("terms") or {}
        fall = info.get("fall")
        ep = self._stack(episode.values(), (), out and out[1]) if episode else None
        tm = (self._stack(terms.values(), None, out and out[4]).reshape(len(terms), -1)
              if terms else None)
        if out is not None and fall is not None:
            fall = out[2].copy_(fall)
        return tuple(episode), ep, fall, tuple(terms), tm

    def accumulate(self, reward, cost, done, delta, ep_names, ep, fall, term_names,
                   terms) -> None:
        """The device part of :meth:`record` (what a captured step replays), on the packed
        ``info`` of :meth:`pack`."""
        done_f = done.to(torch.float32)
        n_done = done_f.sum()
        self.ep_return += reward
        self.ep_length += 1.0
        self._scalars += torch.stack([(self.ep_return * done_f).sum(),
                                      (self.ep_length * done_f).sum(), n_done, reward.sum(),
                                      delta.sum()])
        self.ep_return *= 1.0 - done_f
        self.ep_length *= 1.0 - done_f
        self._cost_sum += cost.sum(0)
        self._viol_count += (cost > self.thresholds).to(torch.float32).sum(0)
        if fall is not None:   # share of the finished episodes that ended in a fall
            f = ((fall.to(torch.float32) * done_f).sum() / n_done.clamp(min=1.0)).reshape(1)
            ep_names, ep = ep_names + ("fall",), f if ep is None else torch.cat([ep, f])
        if ep is not None:     # (E,) episode means of the envs that ended at this step
            acc = self._episode.get(ep_names)
            if acc is None:
                acc = self._episode[ep_names] = torch.zeros(len(ep), 2, device=self.device)
            acc += torch.stack([torch.where(n_done > 0, ep * n_done, 0.0),
                                n_done.expand_as(ep)], 1)
        if terms is not None:  # (T, N) per-env terms -> (T,) means over the envs
            acc = self._terms.get(term_names)
            if acc is None:
                acc = self._terms[term_names] = torch.zeros(len(terms), device=self.device)
            acc.add_(terms.mean(1))

    def count(self, info: dict, n: int) -> None:
        """The host part of :meth:`record`: step and sample counts, the level's source."""
        if info.get("curriculum_level") is not None:   # read at read(): the last step's level
            self._level_src = info["curriculum_level"]
        self.steps += 1
        self.samples += int(n)

    def _stack(self, values, shape, out=None) -> torch.Tensor:
        """float32 device tensors (or numbers) of one shape -> one stacked tensor: a single
        device op when they already are (the Sim's views); ``shape=()`` checks scalars;
        written into ``out`` where given."""
        vals = list(values)
        if not all(isinstance(v, torch.Tensor) and v.dtype == torch.float32
                   and v.device == self.device for v in vals):
            vals = [torch.as_tensor(v, dtype=torch.float32, device=self.device) for v in vals]
        if shape is not None:
            vals = [v if v.shape == shape else v.reshape(shape) for v in vals]
        return torch.stack(vals) if out is None else torch.stack(vals, out=out)

    def read(self, dist=None) -> dict:
        """Host dict of this iteration's statistics (one device->host transfer). ``dist`` (a
        ``Distributed``): of the envs of every rank (one all-reduce; the same keys on every
        rank, since every rank runs the same env code)."""
        ep_names = [n for names in self._episode for n in names]
        term_names = [n for names in self._terms for n in names]
        n_envs = self.ep_return.shape[0]
        parts = [self._scalars, self._cost_sum, self._viol_count]
        parts += [acc.reshape(-1) for acc in self._episode.values()]   # [sum, weight] a name
        # per-step env means, weighted by this rank's env count: sum_r N_r mean_r / sum_r N_r
        parts += [acc * n_envs for acc in self._terms.values()]
        level = (torch.zeros(1, device=self.device) if self._level_src is None else
                 torch.as_tensor(self._level_src, device=self.device).reshape(-1)[:1].float())
        parts.append(level)   # summed over ranks, divided by the rank count below
        parts.append(torch.tensor([float(self.samples), float(n_envs), 1.0], device=self.device))
        flat = torch.cat(parts)
        if dist is not None:
            dist.all_reduce_sum(flat)
        vals = flat.tolist()
        samples, total_envs, ranks = vals[-3:]
        level = vals[-4] / ranks
        vals = vals[:-4]
        fin_ret, fin_len, fin_n, rew_sum, delta_sum = vals[:5]
        k = len(self.cost_names)
        cost_sum, viol = vals[5:5 + k], vals[5 + k:5 + 2 * k]
        rest = vals[5 + 2 * k:]
        out = {
            "mean_reward": fin_ret / fin_n if fin_n > 0 else math.nan,
            "mean_episode_length": fin_len / fin_n if fin_n > 0 else math.nan,
            "episodes_finished": fin_n,
            "mean_step_reward": rew_sum / max(samples, 1),
            "cat_termination_prob": delta_sum / max(samples, 1),
            "violation": {n: viol[i] / max(samples, 1)
                          for i, n in enumerate(self.cost_names)},
            "cost_mean": {n: cost_sum[i] / max(samples, 1)
                          for i, n in enumerate(self.cost_names)},
            "episode": {}, "terms": {},
            "curriculum_level": level if self._level_src is not None else None,
        }
        for i, n in enumerate(ep_names):
            s, w = rest[2 * i], rest[2 * i + 1]
            out["episode"][n] = s / w if w > 0 else math.nan   # NaN: no episode ended
        base = 2 * len(ep_names)
        for i, n in enumerate(term_names):
            out["terms"][n] = rest[base + i] / (max(self.steps, 1) * max(total_envs, 1))
        return out

    def state_dict(self) -> dict:
        return {"ep_return": self.ep_return.clone(), "ep_length": self.ep_length.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.ep_return.copy_(state["ep_return"])
        self.ep_length.copy_(state["ep_length"])


class TrainLogger:
    """TensorBoard scalars, ``progress.csv`` rows and a console line per iteration."""

    def __init__(self, run_dir: Path | None, cost_names: tuple[str, ...], log_interval: int = 1,
                 tensorboard: bool = True, resume_iteration: int | None = None,
                 stream=None):
        if log_interval < 1:
            raise ValueError(f"log_interval = {log_interval}; allowed range [1, inf)")
        self.run_dir, self.cost_names = run_dir, tuple(cost_names)
        self.log_interval, self.stream = int(log_interval), stream or sys.stdout
        self.writer = None
        self._csv_fields: list[str] | None = None
        if run_dir is None:
            return
        self.csv_path = Path(run_dir) / "progress.csv"
        if resume_iteration is not None and self.csv_path.exists():
            self._truncate_csv(resume_iteration)
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # pragma: no cover - depends on the install
                warnings.warn("tensorboard is not installed: no TensorBoard logs "
                              "(pip install tensorboard)")
            else:
                # purge events a killed run logged after its checkpoint (steps > resume_iteration)
                purge = None if resume_iteration is None else resume_iteration + 1
                self.writer = SummaryWriter(str(run_dir), purge_step=purge)

    def _truncate_csv(self, iteration: int) -> None:
        """Keep only rows up to ``iteration`` (a killed run may have logged past its last
        checkpoint)."""
        with open(self.csv_path, newline="") as f:
            reader = csv.DictReader(f)
            rows, fields = list(reader), reader.fieldnames
        if not fields:
            return
        self._csv_fields = fields
        tmp = self.csv_path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows(r for r in rows if int(r["iteration"]) <= iteration)
        tmp.replace(self.csv_path)

    def log(self, it: int, record: dict, total_iterations: int | None = None) -> None:
        """``record``: the runner's per-iteration dict (see ``OnPolicyRunner.learn``)."""
        if self.writer is not None:
            for tag, value in self.scalars(record).items():
                if value is not None and math.isfinite(value):
                    self.writer.add_scalar(tag, value, it)
        if self.run_dir is not None:
            self._write_csv(record)
        if it % self.log_interval == 0 or (total_iterations is not None
                                           and it == total_iterations):
            print(self.console_line(record, total_iterations), file=self.stream, flush=True)

    def scalars(self, r: dict) -> dict[str, float]:
        s = {"Train/mean_reward": r["mean_reward"],
             "Train/mean_episode_length": r["mean_episode_length"],
             "Train/mean_step_reward": r["mean_step_reward"],
             "Perf/total_fps": r["steps_per_s"], "Perf/collection_time": r["collection_time"],
             "Perf/learning_time": r["learn_time"], "Policy/mean_noise_std": r["noise_std"],
             "NP3O/kappa": r["kappa"], "CaT/termination_prob": r["cat_termination_prob"]}
        for key in LOSS_COLUMNS:
            if key != "kappa":                             # NP3O/kappa above
                s[f"Loss/{key}"] = float(r[key])
        for i, n in enumerate(self.cost_names):
            s[f"Loss/cost_violation_{n}"] = r["cost_violation_k"][i]
            s[f"Costs/{n}_violation"] = r["violation"][n]
            s[f"Costs/{n}_mean"] = r["cost_mean"][n]
            if r.get("cat_running_max") is not None:
                s[f"CaT/{n}_running_max"] = r["cat_running_max"][i]
        for n, v in r["episode"].items():
            s[f"Episode/{n}"] = v
        if r.get("curriculum_level") is not None:
            s["Curriculum/level"] = r["curriculum_level"]
        for n, v in r["terms"].items():
            s[f"Terms/{n}"] = v
        return s

    def _write_csv(self, r: dict) -> None:
        row = {"iteration": r["iteration"], "wall_time": f"{r['wall_time']:.3f}",
               "env_steps": r["env_steps"], "mean_reward": r["mean_reward"],
               "mean_episode_length": r["mean_episode_length"],
               "mean_step_reward": r["mean_step_reward"],
               "collection_time": f"{r['collection_time']:.4f}",
               "learn_time": f"{r['learn_time']:.4f}"}
        # the update's health beside the episodes (as in TensorBoard's Loss/ and Policy/ tags):
        # a run brought back without its event files still shows its KL, step size and std
        row.update({f"Loss/{k}": float(r[k]) for k in LOSS_COLUMNS})
        row.update(noise_std=float(r["noise_std"]), steps_per_s=float(r["steps_per_s"]))
        row.update({f"Episode/{n}": v for n, v in r["episode"].items()})
        if r.get("curriculum_level") is not None:
            row["curriculum_level"] = r["curriculum_level"]
        row.update({f"{n}_violation": r["violation"][n] for n in self.cost_names})
        new = self._csv_fields is None
        if new:   # columns are fixed by the first row written
            self._csv_fields = list(row)
        with open(self.csv_path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self._csv_fields, extrasaction="ignore")
            if new and f.tell() == 0:
                w.writeheader()
            w.writerow(row)

    def console_line(self, r: dict, total: int | None) -> str:
        it = f"{r['iteration']}/{total}" if total else f"{r['iteration']}"
        rew = r["mean_reward"]
        rew_s = f"{rew:8.3f}" if math.isfinite(rew) else "     n/a"
        viol = " ".join(f"{n} {100.0 * r['violation'][n]:.1f}%" for n in self.cost_names)
        ep = r["episode"]
        task = "".join(f" {k} {100.0 * ep[k]:.0f}%" for k in ("arrival", "success", "fall")
                       if k in ep and math.isfinite(ep[k]))
        if r.get("curriculum_level") is not None:
            task += f" level {r['curriculum_level']:.0f}"
        task = f" |{task}" if task else ""
        return (f"[it {it}] {r['steps_per_s']:9.0f} steps/s | reward {rew_s}{task} | "
                f"step reward {r['mean_step_reward']:.4f} | viol: {viol} | "
                f"coll {r['collection_time']:.2f}s learn {r['learn_time']:.2f}s")

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
