"""The Sim on terrain: resting on rough ground and slopes, the terrain colliders and contact
options (which shapes meet the ground, heightfield vs mesh, contact reduction, buffer sizes), and
the integrators. The flat-ground Sim tests and the shared helpers are in tests/test_sim.py."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import newton
import warp as wp

import corridorpush as cp
from corridorpush.config import SimConfig, TerrainConfig
from test_sim import N, base_height, make, quiet_cfg


@pytest.mark.parametrize("kind", ["rough", "slope"])
def test_dropped_robot_comes_to_rest_on_terrain(kind):
    cfg = quiet_cfg(spawn_height=0.5)
    cfg.terrain.kind = kind
    cfg.terrain.difficulty = 0.5  # the training default: slopes up to 7 degrees
    sim = make(cfg)
    sim.reset()
    zero = torch.zeros(N, 12)
    for _ in range(200):  # 4 s
        sim.step(zero)
    h = base_height(sim)
    assert torch.isfinite(sim.state.base_pos).all()
    assert (h > 0.15).all() and (h < 0.45).all(), f"height above terrain {h}"
    assert sim.state.base_lin_vel.norm(dim=1).max() < 0.2
    # the terrain under the robot is not flat (the heightfield is really there)
    spread = sim.scene.terrain.heights.max() - sim.scene.terrain.heights.min()
    assert spread > 0.01
    assert (sim.state.box_pos[:, 2] - 0.5 * torch.as_tensor(sim.scene.params.box_size[:, 2])
            - sim.state.terrain_height).abs().max() < 0.2


def test_terrain_colliders_low_drops_only_high_shapes_against_the_ground():
    """``terrain_colliders='low'`` with Newton's terrain contacts: hips, thighs and the head
    cylinder no longer meet the terrain; every pair with the box stays; the robot still stands
    on rough ground (the probes' table: tests/test_terrain_contacts.py)."""
    cfg = quiet_cfg(terrain_colliders="low", terrain_contacts="newton")
    cfg.terrain.kind = "rough"
    sim = make(cfg)
    names = [lbl.split("/")[-1] for lbl in sim.model.shape_label]
    full = {(names[a], names[b]) for a, b in sim.model.shape_contact_pairs.numpy()}
    kept = {(names[a], names[b]) for a, b in sim.pipeline.shape_pairs_filtered.numpy()}
    dropped = full - kept
    assert kept <= full and dropped
    for a, b in dropped:
        robot = a if b == "terrain" else b
        assert "terrain" in (a, b)
        assert robot.endswith(("hip_collision", "thigh_collision")) or robot == "head_upper"
    for leg in ("FL", "FR", "RL", "RR"):
        for part in ("foot", "calf_lower", "calf_upper", "thigh_collision"):
            assert any(f"{leg}_{part}" in p and "box_shape" in p for p in kept)
    assert any("trunk_collision" in p and "terrain" in p for p in kept)
    sim.reset()
    zero = torch.zeros(N, 12)
    for _ in range(100):
        sim.step(zero)
    h = base_height(sim)
    assert (h > 0.25).all() and (h < 0.35).all(), f"height above terrain {h}"
    with pytest.raises(ValueError, match="sim.terrain_colliders.*allowed: all, low"):
        SimConfig(terrain_colliders="feet").validate()


def test_euler_and_implicitfast_integrate_alike():
    """The default integrator (euler) and Newton's (implicitfast) give the same trajectory up to
    float rounding: the PD law is explicit and Euler integrates the joint damping implicitly."""
    sims = {}
    for integ in ("euler", "implicitfast"):
        cfg = SimConfig(solver_integrator=integ)
        cfg.terrain.kind = "rough"
        sims[integ] = cp.Sim(cfg, num_envs=N, device="cpu", seed=3)
        sims[integ].reset()
    assert sims["euler"].solver.mjw_model.opt.integrator == 0
    assert sims["implicitfast"].solver.mjw_model.opt.integrator == 3
    g = torch.Generator().manual_seed(0)
    for _ in range(20):
        a = torch.rand(N, 12, generator=g) * 2 - 1
        for s in sims.values():
            s.step(a)
    e, i = sims["euler"].state, sims["implicitfast"].state
    assert (e.base_pos - i.base_pos).abs().max() < 1e-5
    assert (e.joint_pos - i.joint_pos).abs().max() < 1e-4
    with pytest.raises(ValueError, match="sim.solver_integrator.*allowed"):
        SimConfig(solver_integrator="rk4").validate()


def test_mesh_terrain_collider_matches_the_heightfield():
    """terrain.collider = 'mesh' (the same grid as triangles): robot and box rest at the heights
    they rest at on the heightfield (within 2 mm); a bad collider name raises."""
    rest = {}
    for collider in ("heightfield", "mesh"):
        cfg = quiet_cfg()
        cfg.terrain.kind = "rough"
        cfg.terrain.collider = collider
        sim = make(cfg)
        names = [lbl.split("/")[-1] for lbl in sim.model.shape_label]
        types = sim.model.shape_type.numpy()[[i for i, n in enumerate(names) if n == "terrain"]]
        want = newton.GeoType.MESH if collider == "mesh" else newton.GeoType.HFIELD
        assert len(types) == N and (types == int(want)).all()
        sim.reset()
        zero = torch.zeros(N, 12)
        for _ in range(100):
            sim.step(zero)
        rest[collider] = (base_height(sim), sim.state.box_pos[:, 2].clone())
    for a, b in zip(rest["heightfield"], rest["mesh"]):
        assert (a - b).abs().max() < 2e-3
    assert (rest["mesh"][0] > 0.25).all()
    with pytest.raises(ValueError, match="terrain.collider.*allowed: heightfield, mesh"):
        TerrainConfig(collider="sdf").validate()


def test_unreduced_triangle_contacts_rest_alike_with_more_contacts():
    """sim.reduce_contacts = False: every heightfield-triangle contact reaches the solver (more
    contacts a world), the robot rests at the same height."""
    rest = {}
    for reduce in (True, False):
        cfg = quiet_cfg(reduce_contacts=reduce, terrain_contacts="newton")
        cfg.terrain.kind = "rough"
        sim = make(cfg)
        sim.reset()
        zero = torch.zeros(N, 12)
        for _ in range(100):
            sim.step(zero)
        rest[reduce] = (base_height(sim), int(sim.contacts.rigid_contact_count.numpy()[0]))
    assert (rest[True][0] - rest[False][0]).abs().max() < 2e-3
    assert rest[False][1] > 2 * rest[True][1]


def test_triangle_pair_capacity_per_env(monkeypatch):
    """sim.max_triangle_pairs_per_env sizes Newton's triangle-pair buffer (times num_envs, at
    least MIN_TRIANGLE_PAIRS; 0: Newton's own estimate, at least 1 M pairs), contact_hashtable_factor
    its reduction hashtable. The default (64 a world, factor 1) gives the trajectory of Newton's
    own sizes on mixed terrain under random actions (a factor of 0.25 there drops contacts: the
    robot stands 9 mm lower, CPU bench); out-of-range values raise."""
    import corridorpush.scene as scene
    rest = {}
    acts = torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, (60, N, 12)).astype(np.float32))
    assert (SimConfig().max_triangle_pairs_per_env, SimConfig().contact_hashtable_factor) == (64, 1)
    # 64 a world exactly (the floor off: as at thousands of envs), then 1 a world (the floor)
    for per_env, factor, floor in ((0, 0.25, 1024), (64, 1.0, 0), (1, 1.0, 1024)):
        monkeypatch.setattr(scene, "MIN_TRIANGLE_PAIRS", floor)
        cfg = quiet_cfg(max_triangle_pairs_per_env=per_env, contact_hashtable_factor=factor,
                        terrain_contacts="newton")
        cfg.terrain.kind = "mixed"
        sim = make(cfg)
        cap = sim.pipeline.narrow_phase.max_triangle_pairs
        assert cap >= 1_000_000 if per_env == 0 else cap == max(per_env * N, floor)
        sim.reset()
        used = 0
        for a in acts:
            sim.step(a)
            used = max(used, int(sim.pipeline.narrow_phase.triangle_pairs_count.numpy()[0]))
        assert 0 < used <= 64 * N
        rest[per_env] = sim.state.base_pos.clone()
    assert (rest[0] - rest[64]).abs().max() < 1e-5
    assert (rest[0] - rest[1]).abs().max() < 1e-5      # the floor: a few envs have room to spare
    with pytest.raises(ValueError, match=r"sim.max_triangle_pairs_per_env = -1(\.0)? is outside "
                                         r"the allowed range \[0, 100000\]"):
        SimConfig(max_triangle_pairs_per_env=-1).validate()
    with pytest.raises(ValueError, match="sim.contact_hashtable_factor = 0.0 is outside"):
        SimConfig(contact_hashtable_factor=0.0).validate()


def test_terrain_scene_builds_without_warnings():
    # Newton warns at finalize that it skips heightfield-heightfield pairs; ours (one terrain
    # patch a world) never meet, so the Sim filters that one note and nothing else
    import warnings

    from corridorpush import scene

    cfg = quiet_cfg()
    cfg.terrain.kind = "mixed"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scene.build_scene(cfg.validate(), 2, wp.get_device("cpu"), 0)
    assert [str(w.message) for w in caught] == []
