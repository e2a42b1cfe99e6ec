"""Episode statistics of envs that finish, and result flags, on device.

At each step, before done envs are reset, :class:`EpisodeStats` ``record`` adds the episode sums of
every done env into a (C,) accumulator and counts them, then writes the per-step means
``episode_mean`` (C,) = sums / count (0 when no env finished): ``info["episode"][name]`` views it.
The curriculum's r_1 share accumulator (sum over finished episodes of r1_sum / steps, count) is
read and cleared once per learner iteration by :meth:`EpisodeStats.pop_r1_share` (host side).
"""

from __future__ import annotations

import numpy as np
import warp as wp


@wp.kernel
def accumulate_done(
    # Model:
    r1_col: int,
    outside_col: int,
    # Data in:
    done: wp.array(dtype=wp.int32),
    diverged: wp.array(dtype=wp.int32),
    final_reached: wp.array(dtype=wp.int32),
    episode_sums: wp.array2d(dtype=wp.float32),
    episode_step: wp.array(dtype=wp.int32),
    # Data out:
    step_sum_out: wp.array(dtype=wp.float32),
    step_count_out: wp.array(dtype=wp.float32),
    share_acc_out: wp.array(dtype=wp.float32),
    diverged_total_out: wp.array(dtype=wp.int32),
):
    e = wp.tid()
    if done[e] == 0:
        return
    c = episode_sums.shape[1]
    for k in range(c):
        wp.atomic_add(step_sum_out, k, episode_sums[e, k])
    # training-task arrival (box at the final goal when the episode ends) and success (arrival
    # with robot and box inside the corridor at every step): the learning curve's y-axis
    arrived = wp.where(final_reached[e] != 0, 1.0, 0.0)
    wp.atomic_add(step_sum_out, c, arrived)
    wp.atomic_add(step_sum_out, c + 1, wp.where(episode_sums[e, outside_col] > 0.0, 0.0,
                                                arrived))
    steps = float(wp.max(episode_step[e], 1))
    wp.atomic_add(step_count_out, 0, 1.0)
    wp.atomic_add(share_acc_out, 0, episode_sums[e, r1_col] / steps)
    wp.atomic_add(share_acc_out, 1, 1.0)
    if diverged[e] != 0:
        wp.atomic_add(diverged_total_out, 0, 1)


@wp.kernel
def finish_means(
    # Data in:
    step_sum: wp.array(dtype=wp.float32),
    step_count: wp.array(dtype=wp.float32),
    # Data out:
    mean_out: wp.array(dtype=wp.float32),
):
    k = wp.tid()
    c = step_count[0]
    mean_out[k] = wp.where(c > 0.0, step_sum[k] / wp.max(c, 1.0), 0.0)


@wp.kernel
def write_flags(
    # Data in:
    done: wp.array(dtype=wp.int32),
    time_out: wp.array(dtype=wp.int32),
    terminated: wp.array(dtype=wp.int32),
    # Data out:
    done_out: wp.array(dtype=wp.bool),
    time_out_out: wp.array(dtype=wp.bool),
    fall_out: wp.array(dtype=wp.bool),
):
    """int32 task flags -> the bool tensors of StepResult (fall = terminated, not time-out)."""
    e = wp.tid()
    done_out[e] = done[e] != 0
    time_out_out[e] = time_out[e] != 0 and terminated[e] == 0
    fall_out[e] = terminated[e] != 0


@wp.kernel
def zero_masked_rows(
    # Data in:
    env_mask: wp.array(dtype=wp.int32),
    # Data out:
    a_out: wp.array2d(dtype=wp.float32),
    b_out: wp.array2d(dtype=wp.float32),
    c_out: wp.array2d(dtype=wp.float32),
):
    e, j = wp.tid()
    if env_mask[e] != 0:
        a_out[e, j] = 0.0
        b_out[e, j] = 0.0
        c_out[e, j] = 0.0


@wp.kernel
def sum_rows_norm(
    # Data in:
    forces: wp.array2d(dtype=wp.vec3),
    # Data out:
    norm_out: wp.array(dtype=wp.float32),
):
    """|sum_j forces[e, j]| per row: the robot-box contact force of each env [N]."""
    e = wp.tid()
    f = wp.vec3(0.0, 0.0, 0.0)
    for j in range(forces.shape[1]):
        f = f + forces[e, j]
    norm_out[e] = wp.length(f)


class EpisodeStats:
    """Device accumulators for the episodes that end at each step."""

    def __init__(self, num_envs: int, num_rewards: int, num_costs: int, device, level: int = 0):
        self.num_sums = num_rewards + num_costs + 2   # TaskArrays.episode_sums columns
        self.num_cols = self.num_sums + 2             # + arrival, success
        self.r1_col = num_rewards + num_costs
        self.outside_col = self.r1_col + 1
        self.device = device
        self.step_sum = wp.zeros(self.num_cols, dtype=wp.float32, device=device)
        self.step_count = wp.zeros(1, dtype=wp.float32, device=device)
        self.episode_mean = wp.zeros(self.num_cols, dtype=wp.float32, device=device)
        self.share_acc = wp.zeros(2, dtype=wp.float32, device=device)
        self.diverged_total = wp.zeros(1, dtype=wp.int32, device=device)
        self.level = wp.full(1, level, dtype=wp.int32, device=device)   # the curriculum's
        self.share_reducer = None
        """Optional callable on the (2,) torch view of ``share_acc`` (sum of episode shares,
        episode count), applied in place before the share is read: the distributed trainer sums
        it over ranks so that every rank's curriculum sees the same share."""

    def episode_views(self, reward_names, cost_names) -> dict:
        t = wp.to_torch(self.episode_mean)
        names = tuple(reward_names) + tuple(cost_names) + ("r1_sum", "steps_outside", "arrival",
                                                           "success")
        out = {f"rew_{n}" if i < len(reward_names) else
               (f"cost_{n}" if i < len(reward_names) + len(cost_names) else n): t[i]
               for i, n in enumerate(names)}
        out["count"] = wp.to_torch(self.step_count)[0]
        return out

    def record(self, task_arrays, episode_step) -> None:
        self.step_sum.zero_()
        self.step_count.zero_()
        n = task_arrays.done.shape[0]
        wp.launch(accumulate_done, dim=n,
                  inputs=[self.r1_col, self.outside_col, task_arrays.done, task_arrays.diverged,
                          task_arrays.final_reached, task_arrays.episode_sums, episode_step],
                  outputs=[self.step_sum, self.step_count, self.share_acc, self.diverged_total],
                  device=self.device)
        wp.launch(finish_means, dim=self.num_cols, inputs=[self.step_sum, self.step_count],
                  outputs=[self.episode_mean], device=self.device)

    def pop_r1_share(self) -> float | None:
        """Mean r_1 share of the episodes finished since the last call (host sync), or None."""
        if self.share_reducer is not None:
            wp.synchronize_device(self.device)  # Warp's stream wrote the accumulator
            self.share_reducer(wp.to_torch(self.share_acc))
        acc = self.share_acc.numpy().astype(np.float64)
        self.share_acc.zero_()
        return None if acc[1] <= 0 else float(acc[0] / acc[1])
