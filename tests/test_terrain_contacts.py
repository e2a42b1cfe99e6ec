"""The closed-form terrain contacts (``sim.terrain_contacts = "probes"``) on CPU Warp: the
triangle geometry, the probe table, Newton's contact record, and robot and box at rest and
pushed on rough and sloped ground as with Newton's own terrain contacts."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import warp as wp

import corridorpush as cp
from corridorpush import terrain_contacts as tc
from corridorpush.config import RandomizationConfig, SimConfig
from corridorpush.kernels import terrain_contacts as k
from test_sim import _place_behind_box

N = 4


def cfg_on(kind: str, contacts: str, difficulty: float = 1.0) -> SimConfig:
    """1.0: the roughest ground and steepest slopes; 0.5 is the training default."""
    cfg = SimConfig(terrain_contacts=contacts)
    cfg.terrain.kind = kind
    cfg.terrain.difficulty = difficulty
    cfg.rand = RandomizationConfig.off()
    cfg.corridor.curriculum = False
    cfg.obs.noise = False
    return cfg


@wp.kernel
def _closest(p: wp.array(dtype=wp.vec3), a: wp.array(dtype=wp.vec3), b: wp.array(dtype=wp.vec3),
             c: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = k.closest_point_triangle(p[i], a[i], b[i], c[i])


def _closest_np(p, a, b, c):
    """Reference: the projection if it falls inside the triangle, else the nearest of the three
    edges' closest points."""
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n)
    q = p - np.dot(p - a, n) * n
    bary = np.linalg.lstsq(np.stack([b - a, c - a], 1), q - a, rcond=None)[0]
    if bary.min() >= 0 and bary.sum() <= 1:
        return q
    best = None
    for u, v in ((a, b), (b, c), (c, a)):
        t = np.clip(np.dot(p - u, v - u) / np.dot(v - u, v - u), 0.0, 1.0)
        e = u + t * (v - u)
        if best is None or np.linalg.norm(p - e) < np.linalg.norm(p - best):
            best = e
    return best


def test_closest_point_on_triangle_matches_a_reference():
    rng = np.random.default_rng(3)
    m = 400
    tri = rng.normal(size=(3, m, 3)).astype(np.float32)
    p = (2.0 * rng.normal(size=(m, 3))).astype(np.float32)
    out = wp.zeros(m, dtype=wp.vec3, device="cpu")
    arrs = [wp.array(x, dtype=wp.vec3, device="cpu") for x in (p, *tri)]
    wp.launch(_closest, dim=m, inputs=arrs, outputs=[out], device="cpu")
    got = out.numpy()
    want = np.stack([_closest_np(p[i], tri[0][i], tri[1][i], tri[2][i]) for i in range(m)])
    assert np.abs(got - want).max() < 1e-4


def test_probe_table_covers_each_shape_by_its_type():
    sim = cp.Sim(cfg_on("rough", "probes"), num_envs=2, device="cpu")
    probes = sim.terrain_probes
    # trunk and 4 thighs (boxes: 14), head and 4 hips (cylinders: 16), 8 calves (capsules: 2),
    # head sphere and 4 feet (1); the box: 14
    assert probes.num_probes == 5 * 14 + 5 * 16 + 8 * 2 + 5 * 1 + 14
    shapes, units = tc.probe_table(sim.model, sim.scene.robot_shape_range, sim.scene.box_shape,
                                   "low")
    names = [lbl.split("/")[-1] for lbl in sim.model.shape_label]
    kept = {names[s] for s in set(shapes[shapes >= 0].tolist())}
    legs = ("FL", "FR", "RL", "RR")
    assert kept == {"trunk_collision", "head_lower"} | {
        f"{leg}_{p}" for leg in legs for p in ("calf_upper", "calf_lower", "foot")}
    assert (shapes == -1).sum() == 14 and np.abs(units).max() == 1.0
    # Newton's pipeline is handed no robot or box pair with the terrain, and keeps robot-box pairs
    from corridorpush import scene
    pairs = scene.contact_pairs(sim.model, sim.scene.robot_shape_range, "all",
                                sim.scene.box_shape).numpy()
    terrain = {i for i, n in enumerate(names) if n == "terrain"}
    box = set(sim.scene.box_shape.tolist())
    assert not any(int(a) in terrain or int(b) in terrain for a, b in pairs)
    assert any((int(a) in box) != (int(b) in box) for a, b in pairs)
    full = scene.contact_pairs(sim.model, sim.scene.robot_shape_range, "all").numpy() \
        if scene.contact_pairs(sim.model, sim.scene.robot_shape_range, "all") is not None \
        else sim.model.shape_contact_pairs.numpy()
    assert len(full) - len(pairs) == 2 * 24       # 23 robot shapes and the box, two worlds
    # a box of at most 0.6 m on 0.4 m cells, turned any way: a 3 x 3 window of grid vertices
    assert tc.vertex_window(0.6, 0.4) == 3 and tc.vertex_window(0.2, 0.4) == 1
    assert probes.per_env == probes.num_probes + probes.window ** 2


def test_contact_records_match_newtons_for_feet_and_box():
    """In the same state, each foot's and the box's terrain contacts carry Newton's record: the
    sphere centre or box point in the body frame, the terrain point, the normal (ours from the
    shape into the terrain, Newton's the other way), margins and offsets."""
    sims = {c: cp.Sim(cfg_on("slope", c), num_envs=2, device="cpu") for c in ("newton", "probes")}
    a, b = sims["newton"], sims["probes"]
    a.reset()
    for _ in range(30):
        a.step(torch.zeros(2, 12))
    b._s0.assign(a._s0)
    a._collide(a._s0)
    b._collide(b._s0)
    names = [lbl.split("/")[-1] for lbl in a.model.shape_label]

    def records(sim, flip):
        c = sim.contacts
        n = int(c.rigid_contact_count.numpy()[0])
        s0, s1 = c.rigid_contact_shape0.numpy()[:n], c.rigid_contact_shape1.numpy()[:n]
        f = {x: getattr(c, "rigid_contact_" + x).numpy()[:n] for x in
             ("point0", "point1", "normal", "margin0", "margin1", "offset0", "offset1")}
        out = {}
        for i in range(n):
            shape, other = (s1[i], s0[i]) if flip else (s0[i], s1[i])
            if names[other] != "terrain":
                continue
            if flip:     # Newton writes the terrain first: swap to our order
                rec = (f["point1"][i], f["point0"][i], -f["normal"][i], f["margin1"][i],
                       f["offset1"][i])
            else:
                rec = (f["point0"][i], f["point1"][i], f["normal"][i], f["margin0"][i],
                       f["offset0"][i])
            out.setdefault(int(shape), []).append(rec)
        return out

    ours, newton = records(b, False), records(a, True)
    feet = [s for s in ours if names[s].endswith("_foot")]
    checked = 0
    assert len(feet) == 8                  # every foot of both robots stands
    for s in feet + [int(x) for x in b.scene.box_shape]:
        assert s in newton, names[s]
        for rec in ours[s]:
            # Newton has a contact at the same points with the same normal
            err = min(max(np.abs(rec[0] - r[0]).max(), np.abs(rec[1] - r[1]).max(),
                          np.abs(rec[2] - r[2]).max(), abs(rec[3] - r[3]),
                          np.abs(rec[4] - r[4]).max()) for r in newton[s])
            corner = np.abs(np.abs(rec[0]) - np.abs(newton[s][0][0]).max()).max() < 1e-4
            if names[s].endswith("_foot") or corner:      # feet, box corners (cubes)
                assert err < 2e-4, (names[s], rec, newton[s])
                checked += 1
    assert checked >= 8 + 2 * 3, checked


@pytest.mark.parametrize("kind", ["rough", "slope"])
def test_robot_and_box_rest_and_move_as_with_newtons_contacts(kind):
    """On the training's rough ground and slopes: standing (zero actions), base and box heights
    within 2 mm of Newton's contacts and every foot in contact; then driven into the box at a
    scripted 1 m/s, the box moves as far (within 3 cm over 0.6 s) with contact force."""
    rest, moved = {}, {}
    zero = torch.zeros(N, 12)
    for contacts in ("newton", "probes"):
        cfg = cfg_on(kind, contacts, 0.5)
        cfg.terminate_on_base_contact = False     # the scripted push tips robots onto their heads
        sim = cp.Sim(cfg, num_envs=N, device="cpu")
        sim.reset()
        _place_behind_box(sim)
        for _ in range(50):
            out = sim.step(zero)
        st = sim.state
        assert torch.isfinite(st.base_pos).all() and not out.done.any()
        assert (st.foot_contact_force.norm(dim=-1) > 1.0).all(), contacts
        rest[contacts] = torch.cat([st.base_pos[:, 2:], st.box_pos[:, 2:]], 1).clone()
        box0 = st.box_pos.clone()
        qd = wp.to_torch(sim._s0.joint_qd).view(N, -1)
        force = torch.zeros(N)
        for _ in range(30):
            qd[:, 0] = 1.0
            out = sim.step(zero)
            force = torch.maximum(force, out.info["robot_box_force"])
            assert not out.done.any()     # (a reset would put the box back)
        moved[contacts] = sim.state.box_pos[:, 0] - box0[:, 0]
        assert (force > 1.0).all() and (moved[contacts] > 0.1).all(), (contacts, moved)
    assert (rest["newton"] - rest["probes"]).abs().max() < 2e-3
    assert (moved["newton"] - moved["probes"]).abs().max() < 0.03, moved


def test_bad_terrain_contacts_value_raises():
    with pytest.raises(ValueError, match="sim.terrain_contacts = 'gjk'; allowed: newton, probes"):
        SimConfig(terrain_contacts="gjk").validate()
    # flat ground keeps Newton's plane contacts
    cfg = cfg_on("flat", "probes")
    assert cp.Sim(cfg, num_envs=1, device="cpu").terrain_probes is None


def test_flipped_robot_ends_its_episode_as_with_newtons_contacts():
    """Thrown up and rolled over on rough ground, each robot's episode ends by a fall (base
    contact with the terrain, not a time-out or a divergence) at the same step with both."""
    ends = {}
    zero = torch.zeros(N, 12)
    for contacts in ("newton", "probes"):
        sim = cp.Sim(cfg_on("rough", contacts, 0.5), num_envs=N, device="cpu")
        sim.reset()
        for _ in range(20):
            sim.step(zero)
        qd = wp.to_torch(sim._s0.joint_qd).view(N, -1)
        qd[:, 2], qd[:, 3] = 2.0, 14.0          # up at 2 m/s, rolling at 14 rad/s
        end = np.full(N, -1)
        for step in range(60):
            out = sim.step(zero)
            new = out.done.numpy().astype(bool) & (end < 0)
            assert not out.time_out.numpy()[new].any()
            assert int(out.info["num_diverged"].sum()) == 0
            end[new] = step
        assert (end >= 0).all() and torch.isfinite(sim.state.base_pos).all(), (contacts, end)
        ends[contacts] = end
    assert (np.abs(ends["newton"] - ends["probes"]) <= 1).all(), ends
