"""GAE, cost GAE, NP3O cost normalisation, the normaliser and the rollout storage (CPU)."""

import numpy as np
import pytest
import torch

from corridorpush.learn.modules import EmpiricalNormalization
from corridorpush.learn.storage import (ADV_EPS, RolloutStorage, compute_gae,
                                        normalize_cost_advantages)

TOL = 1e-5  # one tolerance for this module (float32 arithmetic)


def t(x, dtype=torch.float32):
    return torch.tensor(x, dtype=dtype)


def gae_reference(r, v, last, done, to, gamma, lam, surv=None):
    """NumPy reference of storage.compute_gae, written independently (plain loops)."""
    r, v, last = np.asarray(r, np.float64), np.asarray(v, np.float64), np.asarray(last)
    T = r.shape[0]
    surv = np.ones(done.shape) if surv is None else np.asarray(surv, np.float64)
    adv = np.zeros_like(v)
    for n in range(r.shape[1]):
        a = np.zeros(r.shape[2:])
        for i in range(T - 1, -1, -1):
            s, m = surv[i, n], 0.0 if done[i, n] else 1.0
            nv = last[n] if i == T - 1 else v[i + 1, n]
            rr = s * (r[i, n] + gamma * v[i, n] * float(to[i, n]))
            a = rr + gamma * s * m * nv - v[i, n] + gamma * lam * s * m * a
            adv[i, n] = a
    return adv + v, adv


def test_gae_hand_computed():
    # gamma = lam = 0.5 -> gamma*lam = 0.25. rewards (1, 2, 3), values (0.5, 1.0, 1.5), V(s_3)=2.
    r = t([[1.0] * 3, [2.0] * 3, [3.0] * 3])          # (T=3, N=3): the same numbers per env
    v = t([[0.5] * 3, [1.0] * 3, [1.5] * 3])
    last = t([2.0] * 3)
    # env 0: no done. env 1: time-out after t=1. env 2: termination after t=1.
    done = t([[0, 0, 0], [0, 1, 1], [0, 0, 0]], torch.bool)
    to = t([[0, 0, 0], [0, 1, 0], [0, 0, 0]], torch.bool)
    ret, adv = compute_gae(r, v, last, done, to, 0.5, 0.5)
    # env 0: d2 = 3 + 0.5*2 - 1.5 = 2.5, A2 = 2.5
    #        d1 = 2 + 0.5*1.5 - 1 = 1.75, A1 = 1.75 + 0.25*2.5 = 2.375
    #        d0 = 1 + 0.5*1 - 0.5 = 1.0,  A0 = 1 + 0.25*2.375 = 1.59375
    # env 1: A2 = 2.5; t=1 time-out: r' = 2 + 0.5*V(s_1) = 2.5, d1 = 2.5 - 1 = 1.5, A1 = 1.5
    #        A0 = 1.0 + 0.25*1.5 = 1.375
    # env 2: A2 = 2.5; t=1 terminal: d1 = 2 - 1 = 1.0, A1 = 1.0; A0 = 1 + 0.25*1 = 1.25
    expected_adv = [[1.59375, 1.375, 1.25], [2.375, 1.5, 1.0], [2.5, 2.5, 2.5]]
    assert torch.allclose(adv, t(expected_adv), atol=TOL)
    # returns = A + V
    assert torch.allclose(ret, t(expected_adv) + v, atol=TOL)


def test_gae_cat_survival_hand_computed():
    # env 0 of the test above with survive_0 = 0.8 (CaT delta_0 = 0.2):
    # A2 = 2.5, A1 = 2.375 (unchanged); r'_0 = 0.8*1 = 0.8,
    # d0 = 0.8 + 0.5*0.8*1.0 - 0.5 = 0.7, A0 = 0.7 + 0.25*0.8*2.375 = 1.175, R0 = 1.675
    r, v = t([[1.0], [2.0], [3.0]]), t([[0.5], [1.0], [1.5]])
    z = torch.zeros(3, 1, dtype=torch.bool)
    ret, adv = compute_gae(r, v, t([2.0]), z, z, 0.5, 0.5, survive=t([[0.8], [1.0], [1.0]]))
    assert torch.allclose(adv[:, 0], t([1.175, 2.375, 2.5]), atol=TOL)
    assert abs(ret[0, 0].item() - 1.675) < TOL


def test_cost_gae_hand_computed():
    # T=2, N=1, K=2, gamma = lam = 0.5, time-out after t=1.
    c = t([[[1.0, 0.0]], [[0.0, 2.0]]])
    vc = t([[[0.2, 0.4]], [[0.6, 0.8]]])
    done = t([[0], [1]], torch.bool)
    ret, adv = compute_gae(c, vc, t([[1.0, 1.0]]), done, done, 0.5, 0.5)
    # k0: t=1: c' = 0 + 0.5*0.6 = 0.3, A1 = 0.3 - 0.6 = -0.3
    #     t=0: d0 = 1 + 0.5*0.6 - 0.2 = 1.1, A0 = 1.1 + 0.25*(-0.3) = 1.025 -> R = (1.225, 0.3)
    # k1: t=1: c' = 2 + 0.5*0.8 = 2.4, A1 = 2.4 - 0.8 = 1.6
    #     t=0: d0 = 0 + 0.5*0.8 - 0.4 = 0.0, A0 = 0.25*1.6 = 0.4 -> R = (0.8, 2.4)
    assert torch.allclose(adv[:, 0], t([[1.025, 0.4], [-0.3, 1.6]]), atol=TOL)
    assert torch.allclose(ret[:, 0], t([[1.225, 0.8], [0.3, 2.4]]), atol=TOL)


@pytest.mark.parametrize("k", [None, 3])
def test_gae_random_against_numpy(k):
    g = torch.Generator().manual_seed(0)
    T, N = 7, 5
    shape = (T, N) if k is None else (T, N, k)
    r, v = torch.randn(*shape, generator=g), torch.randn(*shape, generator=g)
    last = torch.randn(*shape[1:], generator=g)
    done = torch.rand(T, N, generator=g) < 0.3
    to = done & (torch.rand(T, N, generator=g) < 0.5)
    surv = 1.0 - 0.3 * torch.rand(T, N, generator=g)
    ret, adv = compute_gae(r, v, last, done, to, 0.99, 0.95, surv)
    ret_np, adv_np = gae_reference(r.numpy(), v.numpy(), last.numpy(), done.numpy(),
                                   to.numpy(), 0.99, 0.95, surv.numpy())
    assert np.allclose(adv.numpy(), adv_np, atol=TOL)
    assert np.allclose(ret.numpy(), ret_np, atol=TOL)


def test_gae_shape_error():
    with pytest.raises(ValueError, match="compute_gae"):
        compute_gae(torch.zeros(3, 2), torch.zeros(3, 2), torch.zeros(3),
                    torch.zeros(3, 2, dtype=torch.bool), torch.zeros(3, 2, dtype=torch.bool),
                    0.99, 0.95)


def test_cost_normalisation_hand_computed():
    # T=1, N=2, K=2, gamma = 0.9, d = (0.5, 0). std is the unbiased (n - 1) one.
    adv = t([[[1.0, 0.0], [3.0, 4.0]]])
    ret = t([[[10.0, 0.0], [20.0, 4.0]]])
    a_hat, viol = normalize_cost_advantages(adv, ret, 0.9, t([0.5, 0.0]))
    s0, s1 = 2.0 ** 0.5, 8.0 ** 0.5          # k0: mu 2, sigma sqrt(2); k1: mu 2, sigma sqrt(8)
    assert torch.allclose(a_hat[0], t([[-1 / s0, -2 / s1], [1 / s0, 2 / s1]]), atol=TOL)
    # v = ((1 - 0.9) R - d + mu) / sigma
    # k0: (1 - 0.5 + 2)/sqrt2 = 1.76777, (2 - 0.5 + 2)/sqrt2 = 2.47487
    # k1: (0 + 2)/sqrt8 = 0.70711, (0.4 + 2)/sqrt8 = 0.84853
    assert torch.allclose(viol[0], t([[1.767767, 0.707107], [2.474874, 0.848528]]), atol=TOL)


def test_cost_normalisation_random_against_numpy():
    g = torch.Generator().manual_seed(1)
    adv, ret = torch.randn(6, 4, 3, generator=g), torch.rand(6, 4, 3, generator=g) * 5
    d = t([0.0, 0.1, 0.3])
    a_hat, viol = normalize_cost_advantages(adv, ret, 0.99, d)
    flat = adv.numpy().reshape(-1, 3)
    mu, sd = flat.mean(0), flat.std(0, ddof=1)
    assert np.allclose(a_hat.numpy(), (adv.numpy() - mu) / (sd + ADV_EPS), atol=TOL)
    ref = (0.01 * ret.numpy() - d.numpy() + mu) / (sd + ADV_EPS)
    assert np.allclose(viol.numpy(), ref, atol=TOL)
    # each constraint is normalised on its own: mean 0, std 1 per column
    assert np.allclose(a_hat.reshape(-1, 3).mean(0).numpy(), 0.0, atol=TOL)
    assert np.allclose(a_hat.reshape(-1, 3).std(0).numpy(), 1.0, atol=TOL)


def test_normalizer_against_numpy_and_skips_nonfinite_rows():
    g = torch.Generator().manual_seed(2)
    norm = EmpiricalNormalization(3)
    batches = [torch.randn(n, 3, generator=g) * 2 + 1 for n in (5, 17, 8)]
    bad = batches[1].clone()
    bad[3, 1] = float("nan")
    bad[7, 0] = float("inf")
    for b in (batches[0], bad, batches[2]):
        norm.update(b)
    good = torch.cat([batches[0], bad[torch.isfinite(bad).all(1)], batches[2]]).double().numpy()
    assert norm.count.item() == good.shape[0]
    assert np.allclose(norm.mean.numpy(), good.mean(0), atol=TOL)
    assert np.allclose(norm.var.numpy(), good.var(0), atol=TOL)
    x = torch.randn(4, 3, generator=g)
    ref = (x.numpy() - good.mean(0)) / (np.sqrt(good.var(0)) + norm.eps)
    assert np.allclose(norm(x).numpy(), ref, atol=TOL)
    # a batch with no finite row changes nothing
    before = (norm.mean.clone(), norm.var.clone(), norm.count.clone())
    norm.update(torch.full((2, 3), float("nan")))
    assert all(torch.equal(a, b) for a, b in zip(before, (norm.mean, norm.var, norm.count)))
    fresh = EmpiricalNormalization(3)                  # ... nor on a normaliser that saw none
    fresh.update(torch.full((2, 3), float("inf")))
    assert fresh.count.item() == 0 and torch.equal(fresh.var, torch.ones(3))
    assert torch.equal(fresh.mean, torch.zeros(3))


def test_normalizer_constant_columns_stay_finite():
    """Every env after a reset reports the same feet positions: a column of equal values has
    variance 0, which the moment formula gives a few ulp below 0 in float32 (this exact batch
    gave -7e-11 and -3e-10, and NaN observations, before the floor)."""
    row = torch.tensor([0.1763, 0.1727, 0.1763, -0.1727, 0.72])
    for n in (2, 3, 4096):
        norm = EmpiricalNormalization(5)
        norm.update(row.expand(n, 5).clone())
        assert ((norm.var >= 0) & (norm.var < 1e-6)).all(), norm.var
        out = norm(row.expand(n, 5))
        assert torch.isfinite(out).all() and torch.allclose(out, torch.zeros(n, 5), atol=1e-4)
        norm.update(row.expand(n, 5) + 0.1)            # a later varied batch: positive variance
        assert (norm.var > 0).all() and torch.isfinite(norm(row.expand(2, 5))).all()


def test_normalizer_update_is_a_few_ops_per_step():
    """The runner updates two normalisers every policy step: a bounded number of device ops
    (each one a kernel launch on a GPU), independent of the observation width."""
    from op_count import top_level_ops

    from corridorpush.learn.modules import update_normalizers
    a, c = EmpiricalNormalization(276), EmpiricalNormalization(690)
    xa, xc = torch.randn(8, 276), torch.randn(8, 690)
    update_normalizers([(a, xa), (c, xc)])
    ops = top_level_ops(lambda: update_normalizers([(a, xa), (c, xc)]), views=False)
    assert len(ops) <= 2 * 25, sorted(ops)


def _filled_storage(T=4, N=3):
    st = RolloutStorage(N, T, 5, 6, 2, 2, "cpu")
    _add_rollout(st, torch.Generator().manual_seed(3))
    return st


def _add_rollout(st, g):
    """``st.num_steps`` random transitions drawn from ``g`` into ``st``."""
    N = st.num_envs
    for _ in range(st.num_steps):
        r = lambda *s: torch.randn(N, *s, generator=g)
        st.add(r(5), r(6), r(2), r(), r(2), r(2).abs(), r(), r(2).abs(), r(), r(2).abs(),
               torch.zeros(N, dtype=torch.bool), torch.zeros(N, dtype=torch.bool),
               torch.ones(N))


def test_storage_copies_minibatches_and_overflow():
    st = _filled_storage()
    with pytest.raises(RuntimeError, match="overflow"):
        st.add(*[torch.zeros(3)] * 13)
    st.compute_returns(torch.zeros(3), torch.zeros(3, 2), 0.99, 0.95, torch.zeros(2))
    assert bool(st.all_finite())
    mbs = list(st.mini_batches(num_mini_batches=4, num_epochs=2))
    assert len(mbs) == 8 and mbs[0].actor_obs.shape == (3, 5)        # 12 samples / 4
    assert mbs[0].cost_advantages.shape == (3, 2)
    # one epoch covers each sample once (4 minibatches x 3 = all 12 actor-obs rows)
    epoch = torch.cat([m.actor_obs for m in mbs[:4]])
    ref = st.actor_obs.flatten(0, 1)
    assert sorted(map(tuple, epoch.tolist())) == sorted(map(tuple, ref.tolist()))
    with pytest.raises(ValueError, match="num_mini_batches"):
        next(st.mini_batches(num_mini_batches=13, num_epochs=1))


def test_storage_cost_gae_ignores_cat_survival():
    a, b = _filled_storage(), _filled_storage()
    b.survive.fill_(0.5)
    for st in (a, b):
        st.compute_returns(torch.ones(3), torch.ones(3, 2), 0.9, 0.9, torch.zeros(2))
    assert torch.equal(a.cost_returns, b.cost_returns)
    assert not torch.allclose(a.returns, b.returns)


def test_storage_buffers_stay_put_across_rollouts():
    """A captured CUDA graph of the update (train.graph_update) reads the tensors that were in the
    storage at its capture: compute_returns and a second rollout must write into the same
    buffers (session 41's first GPU run of the graph failed when compute_returns rebound five
    of them), and what they hold must be the second rollout's GAE."""
    st = _filled_storage()
    st.compute_returns(torch.zeros(3), torch.zeros(3, 2), 0.99, 0.95, torch.zeros(2))
    bufs = {k: v for k, v in vars(st).items() if isinstance(v, torch.Tensor)}
    ptrs = {k: v.data_ptr() for k, v in bufs.items()}
    assert {"returns", "advantages", "cost_returns", "cost_advantages",
            "cost_violation"} <= set(bufs)
    first = st.returns.clone()
    st.clear()
    g = torch.Generator().manual_seed(4)
    _add_rollout(st, g)
    last, last_c = torch.randn(3, generator=g), torch.randn(3, 2, generator=g)
    st.compute_returns(last, last_c, 0.99, 0.95, torch.zeros(2))
    for k, v in vars(st).items():
        if isinstance(v, torch.Tensor):
            assert v is bufs[k] and v.data_ptr() == ptrs[k], k
    ret, _ = compute_gae(st.rewards, st.values, last, st.dones, st.time_outs, 0.99, 0.95,
                         st.survive)
    cret, _ = compute_gae(st.costs, st.cost_values, last_c, st.dones, st.time_outs, 0.99, 0.95)
    torch.testing.assert_close(st.returns, ret)
    torch.testing.assert_close(st.cost_returns, cret)
    assert not torch.allclose(st.returns, first)
    mb = st.gather(torch.arange(12))
    torch.testing.assert_close(mb.advantages, st.advantages.flatten())
