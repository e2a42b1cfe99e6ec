"""The PPO update's rules on the device (CPU): the adaptive learning rate and the skip of a
non-finite minibatch take the same steps as the host-side rules they replace (a reference
loop that reads loss, KL and gradient norm back every minibatch), and the whole update reads
the device back twice, however many minibatches it has."""

import copy
import math

import pytest
import torch
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_leaves

from corridorpush.config import TrainConfig
from corridorpush.learn.ppo import LR_MAX, LR_MIN
from test_learn_losses import _fill, _ppo, _rollout

pytestmark = pytest.mark.usefixtures("one_torch_thread")

EPOCHS, MINIBATCHES = 3, 2          # 6 minibatches


def _nan_on(alg, calls):
    """Make ``alg._losses`` return a NaN loss on the given (0-based) calls."""
    losses, n = alg._losses, [0]

    def patched(mb):
        loss, kl, stats = losses(mb)
        if n[0] in calls:
            loss = loss * float("nan")
        n[0] += 1
        return loss, kl, stats
    alg._losses = patched


def _reference_update(alg, indices):
    """The update as a host loop (rsl_rl's form): a Python-float learning rate, one read-back
    and an ``if`` per minibatch. Returns (learning rate, steps taken, steps skipped, optimiser)."""
    cfg = alg.cfg
    lr = cfg.learning_rate
    opt = torch.optim.Adam(alg.params, lr=lr, weight_decay=cfg.weight_decay, fused=True)
    taken = skipped = 0
    for mb in alg.storage.mini_batches(cfg.num_mini_batches, cfg.num_learning_epochs, indices):
        loss, kl, _ = alg._losses(mb)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = nn.utils.clip_grad_norm_(alg.params, cfg.max_grad_norm)
        loss_v, kl_v, gn_v = torch.stack([loss.detach(), kl, gn]).tolist()
        if not (math.isfinite(loss_v) and math.isfinite(gn_v)):
            skipped += 1
            continue
        if kl_v > 2.0 * cfg.desired_kl:
            lr = max(LR_MIN, lr / 1.5)
        elif 0.0 < kl_v < 0.5 * cfg.desired_kl:
            lr = min(LR_MAX, lr * 1.5)
        for group in opt.param_groups:
            group["lr"] = lr
        opt.step()
        taken += 1
    alg.storage.clear()
    return lr, taken, skipped, opt


def _pair(**kw):
    alg = _ppo(num_steps_per_env=6, num_mini_batches=MINIBATCHES, num_learning_epochs=EPOCHS,
               **kw)
    _fill(alg)
    ref = copy.deepcopy(alg)
    torch.manual_seed(3)
    indices = alg.storage.batch_indices(MINIBATCHES, EPOCHS)
    return alg, ref, indices


@pytest.mark.parametrize("nan_calls", [(), (1, 4)])
@pytest.mark.parametrize("desired_kl", [0.01, 1e-6, 10.0])   # target, lr falls, lr grows
def test_device_rules_take_the_reference_steps(nan_calls, desired_kl):
    alg, ref, indices = _pair(desired_kl=desired_kl)
    _nan_on(alg, nan_calls)
    _nan_on(ref, nan_calls)
    out = alg.update(iteration=0, indices=indices)
    lr, taken, skipped, opt = _reference_update(ref, indices)
    assert out["skipped_updates"] == skipped == len(nan_calls)
    assert taken == EPOCHS * MINIBATCHES - len(nan_calls)
    assert out["learning_rate"] == pytest.approx(lr, rel=1e-6)
    if desired_kl != 0.01:                      # the rule fired
        assert (lr < alg.cfg.learning_rate) == (desired_kl < 0.01) and lr != alg.cfg.learning_rate
    for a, b in zip(alg.params, ref.params):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    for p, q in zip(alg.params, ref.params):    # moments and step counts, skips left out
        sa, sb = alg.optimizer.state[p], opt.state[q]
        assert float(sa["step"]) == float(sb["step"]) == taken
        torch.testing.assert_close(sa["exp_avg"], sb["exp_avg"], rtol=1e-5, atol=1e-7)
        torch.testing.assert_close(sa["exp_avg_sq"], sb["exp_avg_sq"], rtol=1e-5, atol=1e-9)


def test_every_minibatch_skipped_leaves_the_learner_as_it_was():
    alg, _, indices = _pair(desired_kl=1e-6)
    _nan_on(alg, range(EPOCHS * MINIBATCHES))
    before = [p.detach().clone() for p in alg.params]
    out = alg.update(iteration=0, indices=indices)
    assert out["skipped_updates"] == EPOCHS * MINIBATCHES
    assert out["learning_rate"] == pytest.approx(alg.cfg.learning_rate, rel=1e-7)
    assert all(torch.equal(a, b) for a, b in zip(before, alg.params))
    assert all(math.isfinite(v) for v in (out["surrogate"], out["approx_kl"]))   # means of none: 0
    assert not alg.optimizer.state or all(float(s["step"]) == 0
                                          for s in alg.optimizer.state.values())


def test_update_reads_the_device_back_twice(monkeypatch):
    counts = {}
    for name in ("item", "tolist", "__bool__", "__float__", "__int__", "__index__", "numpy",
                 "cpu"):
        orig = getattr(torch.Tensor, name)

        def counted(self, *a, _orig=orig, _name=name, **k):
            counts[_name] = counts.get(_name, 0) + 1
            return _orig(self, *a, **k)
        monkeypatch.setattr(torch.Tensor, name, counted)
    for minibatches, graph in ((2, False), (4, False), (4, True)):
        alg = _ppo(num_steps_per_env=8, num_mini_batches=minibatches, num_learning_epochs=3,
                   graph_update=graph)
        _fill(alg)
        counts.clear()
        alg.update(iteration=0)
        assert sum(counts.values()) == 2, counts       # rollout finiteness, the mean losses


def _static_pair(nan_calls=(), **kw):
    """Two learners on the same rollout and minibatches, the second with ``graph_update`` (on
    the CPU: the static-buffer step run eagerly, the body a CUDA graph replays)."""
    alg, ref, indices = _pair(**kw)
    ref.graph_update = True
    _nan_on(alg, nan_calls)
    _nan_on(ref, nan_calls)
    return alg, ref, indices


@pytest.mark.parametrize("nan_calls", [(), (0, 3)])
@pytest.mark.parametrize("desired_kl", [0.01, 1e-6])
def test_static_buffer_steps_equal_the_eager_update(nan_calls, desired_kl):
    alg, static, indices = _static_pair(nan_calls, desired_kl=desired_kl)
    a = alg.update(iteration=0, indices=indices)
    b = static.update(iteration=0, indices=indices)
    assert static._graph == "eager" and static._g["idx"].numel() == indices[0].numel()
    static.init_storage(8, 4, 5, 2)               # new buffers: the static step is made anew
    assert static._graph is None
    assert a == b                                 # losses, lr, skips: the same floats
    for p, q in zip(alg.params, static.params):
        assert torch.equal(p, q)
    for p, q in zip(alg.params, static.params):
        sa, sb = alg.optimizer.state[p], static.optimizer.state[q]
        assert all(torch.equal(sa[key], sb[key]) for key in ("step", "exp_avg", "exp_avg_sq"))


def test_static_buffers_follow_kappa_and_a_second_update():
    """kappa changes between updates (its schedule): the static step reads the learner's kappa
    tensor, so a second update with a larger kappa equals the eager one too."""
    alg, static, indices = _static_pair(np3o_penalty_growth=1.5, np3o_penalty_max=100.0)
    for it in (0, 4):
        if it:                                    # the same rollout (actions: global RNG)
            for x in (alg, static):
                torch.manual_seed(7)
                _fill(x)
        a = alg.update(iteration=it, indices=indices)
        b = static.update(iteration=it, indices=indices)
        assert a == b and a["kappa"] == pytest.approx(1.5 ** it)
    assert all(torch.equal(p, q) for p, q in zip(alg.params, static.params))


def test_static_steps_fall_back_to_eager_for_uneven_minibatches():
    alg, static, indices = _static_pair()
    uneven = [indices[0], indices[1][:-1]]
    assert alg.update(iteration=0, indices=uneven) == static.update(iteration=0, indices=uneven)
    assert static._graph is None                  # nothing captured or allocated
    assert all(torch.equal(p, q) for p, q in zip(alg.params, static.params))


def test_graph_update_is_refused_with_several_ranks():
    from corridorpush.learn.ppo import PPO
    base = _ppo(graph_update=True)
    with pytest.warns(UserWarning, match="graph_update is not supported with several ranks"):
        alg = PPO(base.policy, base.cost_critic, base.cfg, [0.0, 0.0], "cpu", dist=object())
    assert not alg.graph_update


def test_graph_update_default_is_on_where_it_captures(recwarn):
    """train.graph_update None (the default): the eager update on a CPU and with several ranks
    (no warning: nothing was asked for), the static step where asked for on a CPU; a value that
    is not a bool or null is refused by name."""
    from corridorpush.learn.ppo import PPO
    assert TrainConfig().graph_update is None
    auto = _ppo()
    assert auto.cfg.graph_update is None and not auto.graph_update   # CPU: eager
    assert _ppo(graph_update=True).graph_update and not _ppo(graph_update=False).graph_update
    alg = PPO(auto.policy, auto.cost_critic, auto.cfg, [0.0, 0.0], "cpu", dist=object())
    assert not alg.graph_update
    assert not [w for w in recwarn if "graph_update" in str(w.message)]
    with pytest.raises(ValueError, match="train.graph_update must be true, false or null"):
        TrainConfig(graph_update="yes").validate()


class _StepRecord(TorchDispatchMode):
    """What a block of torch code hands a CUDA graph of it: ``inputs``, the tensors it reads
    that it did not make itself (by storage; each kept alive so that no later tensor can take
    its address), and ``ops``, every operator it runs, in order, with its arguments that are
    not tensors (Python numbers, shapes, dtypes), which a graph freezes."""

    def __init__(self):
        super().__init__()
        self.made, self.inputs, self.ops = set(), {}, []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        consts = []
        for a in tree_leaves((args, kwargs)):
            if not isinstance(a, torch.Tensor):
                # the profiler's records (torch.ScriptObject) are new objects at every call
                consts.append(type(a).__name__ if isinstance(a, torch.ScriptObject) else repr(a))
            elif a.numel() and a.untyped_storage().data_ptr() not in self.made:
                self.inputs.setdefault(a.untyped_storage().data_ptr(), a)
        self.ops.append((str(func), tuple(consts)))
        out = func(*args, **kwargs)
        for o in tree_leaves(out):
            if isinstance(o, torch.Tensor):
                self.made.add(o.untyped_storage().data_ptr())
        return out


def _record_three_updates():
    """Three graph_update updates (iterations 0, 1, 2: three values of kappa; 2 epochs x 2
    minibatches each, a new rollout before the second and third) with every static step run
    under a fresh ``_StepRecord``. Returns (alg, the 12 records, the kappas)."""
    alg = _ppo(num_steps_per_env=6, num_mini_batches=2, num_learning_epochs=2,
               graph_update=True)
    _fill(alg)
    body, modes, kappas = alg._static_body, [], []

    def recorded():
        with _StepRecord() as mode:
            body()
        modes.append(mode)
    alg._static_body = recorded
    kappas.append(alg.update(iteration=0)["kappa"])
    for it, seed in ((1, 11), (2, 12)):
        _rollout(alg, seed)
        kappas.append(alg.update(iteration=it)["kappa"])
    assert alg._graph == "eager" and len(modes) == 12     # the CPU runs the static step eagerly
    return alg, modes, kappas


def test_static_step_reads_the_same_memory_at_every_update():
    """What a CUDA graph of the step replays reads the memory of its capture: every tensor the
    static step reads (parameters, Adam's moments and step, learning rate, kappa, the storage's
    buffers, the static index and sums) must be the same storage at each minibatch of each
    update, new rollouts in between. Session 41's first GPU run found compute_returns binding
    new tensors each rollout, which the eager CPU path could not show."""
    alg, modes, _ = _record_three_updates()
    seen = [m.inputs for m in modes]
    # the first step makes Adam's moments; from the second on the inputs are fixed
    ref = set(seen[1])
    assert len(ref) > len(list(alg.params)) + 10
    for i, inputs in enumerate(seen[2:], 2):
        assert set(inputs) == ref, (i, len(set(inputs) ^ ref))


def test_static_step_runs_the_same_ops_and_constants_each_update():
    """A captured graph replays the operators of its capture with the Python numbers of its
    capture: a value that changes between updates (kappa grows every iteration) must reach the
    step as a tensor it reads, and no branch may depend on the data. So the operator sequence
    and its non-tensor arguments are the same at each minibatch of three updates at different
    iterations (different kappa), with new rollouts between; the eager CPU path cannot show a
    frozen number otherwise."""
    _, modes, kappas = _record_three_updates()
    seen = [m.ops for m in modes]
    assert len(set(kappas)) == 3, kappas                 # the test moves kappa
    assert len(seen[1]) > 100
    for i, ops in enumerate(seen[2:], 2):                # the first step makes Adam's state
        diff = [(a, b) for a, b in zip(ops, seen[1]) if a != b]
        assert len(ops) == len(seen[1]) and not diff, (i, diff[:3])
