"""Build the batched Newton scene: per world a Go2 (floating base), a free box, its terrain patch
and the static obstacles.

Per-world layout (fixed, relied on by ``kernels/gather.py`` and ``kernels/actuation.py``):

* bodies: 13 robot bodies (trunk, then FL/FR/RL/RR x hip, thigh, calf) then the box: 14 a world;
* joint coordinates: robot free joint (7: position, quaternion xyzw), 12 hinges, box free joint
  (7): 26 a world; dofs: 6 + 12 + 6 = 24 a world;
* articulations: robot, box: 2 a world (``eval_fk`` masks are per articulation).

Box size, mass and CoM, trunk mass offset and CoM shift, friction and gravity are drawn per env
here, once (Table VIII). They live in the solver's compiled model, and handing it new values
(``notify_model_changed``) recomputes MuJoCo's constants for every world, which is too slow to do
inside every step; with 4096 envs every combination is covered anyway. PD gains, motor strength,
motor offset and actuation lag are redrawn at every reset in our own actuation kernel (free).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import warp as wp

import newton

from . import robots as _robots_pkg  # noqa: F401  (package data)
from .config import SimConfig
from .terrain import TerrainPool, make_pool

BODIES_PER_WORLD = 14
COORDS_PER_WORLD = 26
DOFS_PER_WORLD = 24
MIN_TRIANGLE_PAIRS = 1024   # triangle-pair capacity floor (SimConfig.max_triangle_pairs_per_env)
ROBOT_BODIES = 13
BOX_BODY = 13
LEGS = ("FL", "FR", "RL", "RR")
# Shape groups whose contact forces are sensed, in this order per world.
SENSED_SHAPES = (["trunk_collision", "head_upper", "head_lower"]
                 + [f"{leg}_{part}" for leg in LEGS
                    for part in ("thigh_collision", "calf_upper", "calf_lower", "foot")])


@dataclass
class SceneParams:
    """Per-env physical parameters drawn at build time (host copies, float32)."""

    box_size: np.ndarray      # (N, 3) edge lengths [m]
    box_mass: np.ndarray      # (N,) [kg]
    box_com: np.ndarray       # (N, 3) [m] in the box frame
    trunk_mass_offset: np.ndarray  # (N,) [kg]
    trunk_com_shift: np.ndarray    # (N, 3) [m]
    friction: np.ndarray      # (N,)
    restitution: np.ndarray   # (N,) stored on the shapes; SolverMuJoCo ignores it
    gravity: np.ndarray       # (N,) g_z [m/s^2]


@dataclass
class Scene:
    model: newton.Model
    params: SceneParams
    terrain: TerrainPool
    shape_index: dict[str, np.ndarray]
    """For each name in SENSED_SHAPES: (N,) global shape index in every world."""
    obstacle_shapes: np.ndarray
    """(N, n_obstacles) global shape indices of the obstacles (empty if none)."""
    robot_shape_range: np.ndarray
    """(N, 2) first and one-past-last shape index of each world's robot."""
    box_shape: np.ndarray
    """(N,) shape index of each world's box."""
    ground_shape: np.ndarray
    """(N,) shape index of each world's ground (plane, heightfield or mesh)."""


def _u(rng, r, size=None):
    lo, hi = float(r[0]), float(r[1])
    return rng.uniform(lo, hi, size=size) if hi > lo else np.full(size or (), lo)


def draw_params(cfg: SimConfig, num_envs: int, seed: int) -> SceneParams:
    rng = np.random.default_rng(seed + 104729)
    r = cfg.rand
    n = num_envs
    edge = _u(rng, r.box_size, n)
    return SceneParams(
        box_size=np.repeat(edge[:, None], 3, axis=1).astype(np.float32),
        box_mass=_u(rng, r.box_mass, n).astype(np.float32),
        box_com=_u(rng, r.box_com, (n, 3)).astype(np.float32),
        trunk_mass_offset=_u(rng, r.body_mass_offset, n).astype(np.float32),
        trunk_com_shift=_u(rng, r.body_com, (n, 3)).astype(np.float32),
        friction=_u(rng, r.friction, n).astype(np.float32),
        restitution=_u(rng, r.restitution, n).astype(np.float32),
        gravity=(-9.81 + _u(rng, r.gravity_shift, n)).astype(np.float32),
    )


def _robot_builder(cfg: SimConfig) -> newton.ModelBuilder:
    from corridorpush.robots import GO2_XML

    rb = newton.ModelBuilder()
    rb.rigid_gap = cfg.rigid_gap
    rb.add_mjcf(str(GO2_XML), floating=True, enable_self_collisions=False,
                parse_visuals=False, parse_sites=False)
    q = rb.joint_q
    q[2] = cfg.spawn_height
    q[7:19] = list(cfg.default_joint_pos)
    return rb


def _box_inertia(m: float, s: np.ndarray) -> np.ndarray:
    # solid cuboid about its centre: I_xx = m (s_y^2 + s_z^2) / 12, ...
    return np.diag([m * (s[1] ** 2 + s[2] ** 2) / 12.0, m * (s[0] ** 2 + s[2] ** 2) / 12.0,
                    m * (s[0] ** 2 + s[1] ** 2) / 12.0]).astype(np.float32)


def build_scene(cfg: SimConfig, num_envs: int, device, seed: int) -> Scene:
    """Build and finalize the model. Runs on the host once (about 3 ms a world)."""
    params = draw_params(cfg, num_envs, seed)
    terrain = make_pool(cfg.terrain, num_envs, seed)
    rb = _robot_builder(cfg)
    ShapeConfig = newton.ModelBuilder.ShapeConfig

    # one heightfield (or mesh) object per variant, shared by the worlds that use it
    grounds = []
    if not terrain.flat:
        n = terrain.resolution
        for v in range(terrain.heights.shape[0]):
            if cfg.terrain.collider == "mesh":
                grounds.append(terrain_mesh(terrain.heights[v], terrain.half_size))
            else:
                grounds.append(newton.Heightfield(data=terrain.heights[v], nrow=n, ncol=n,
                                                  hx=terrain.half_size, hy=terrain.half_size))

    scene = newton.ModelBuilder()
    scene.rigid_gap = cfg.rigid_gap
    robot_shapes = rb.shape_count
    shape_index = {k: np.zeros(num_envs, np.int64) for k in SENSED_SHAPES}
    local_names = [lbl.split("/")[-1] for lbl in rb.shape_label]
    local_index = {}
    for k in SENSED_SHAPES:
        if k not in local_names:
            raise RuntimeError(f"robot model has no shape named {k!r} (robots/go2.xml)")
        local_index[k] = local_names.index(k)
    n_obs = len(cfg.obstacles)
    obstacle_shapes = np.zeros((num_envs, n_obs), np.int64)
    robot_range = np.zeros((num_envs, 2), np.int64)
    box_shape = np.zeros(num_envs, np.int64)
    ground_shape = np.zeros(num_envs, np.int64)

    for w in range(num_envs):
        mu = float(params.friction[w])
        scene.begin_world(gravity=(0.0, 0.0, float(params.gravity[w])))
        s0 = scene.shape_count
        scene.add_builder(rb)
        robot_range[w] = (s0, s0 + robot_shapes)
        for k in SENSED_SHAPES:
            shape_index[k][w] = s0 + local_index[k]
        for s in range(s0, s0 + robot_shapes):
            scene.shape_material_mu[s] = mu
            scene.shape_material_restitution[s] = float(params.restitution[w])
        trunk = scene.body_count - ROBOT_BODIES
        scene.body_mass[trunk] += float(params.trunk_mass_offset[w])
        com = scene.body_com[trunk]
        scene.body_com[trunk] = wp.vec3(*(np.array(com) + params.trunk_com_shift[w]))
        # free box: mass, CoM and inertia set on the body; the shape carries no density
        size = params.box_size[w]
        m = float(params.box_mass[w])
        b = scene.add_body(xform=wp.transform((1.0, 0.0, 0.5 * float(size[2]) + 0.01),
                                              wp.quat_identity()),
                           mass=m, com=wp.vec3(*params.box_com[w]),
                           inertia=wp.mat33(*_box_inertia(m, size).ravel()), label="box",
                           lock_inertia=True)
        box_shape[w] = scene.add_shape_box(
            b, hx=0.5 * float(size[0]), hy=0.5 * float(size[1]), hz=0.5 * float(size[2]),
            cfg=ShapeConfig(density=0.0, mu=mu, restitution=float(params.restitution[w])),
            label="box_shape")
        ground_cfg = ShapeConfig(mu=mu, restitution=float(params.restitution[w]))
        if terrain.flat:
            ground_shape[w] = scene.add_shape_plane(width=0.0, length=0.0, cfg=ground_cfg,
                                                    label="ground")
        elif cfg.terrain.collider == "mesh":
            ground_shape[w] = scene.add_shape_mesh(-1, mesh=grounds[terrain.env_variant[w]],
                                                   cfg=ground_cfg, label="terrain")
        else:
            ground_shape[w] = scene.add_shape_heightfield(
                heightfield=grounds[terrain.env_variant[w]], cfg=ground_cfg, label="terrain")
        for j, (cx, cy, sx, sy, hz, yaw) in enumerate(cfg.obstacles):
            obstacle_shapes[w, j] = scene.add_shape_box(
                -1, xform=wp.transform((cx, cy, 0.5 * hz), wp.quat_rpy(0.0, 0.0, yaw)),
                hx=0.5 * sx, hy=0.5 * sy, hz=0.5 * hz, cfg=ShapeConfig(mu=mu),
                label=f"obstacle_{j}")
        scene.end_world()

    with warnings.catch_warnings():
        # the only heightfields are the terrain patches, one a world: a pair of them never
        # meets, so Newton's note that it skips heightfield-heightfield pairs says nothing here
        warnings.filterwarnings("ignore", message="Heightfield-vs-heightfield collision")
        model = scene.finalize(device=device)
    if not terrain.flat and cfg.contacts == "newton":
        _fix_heightfield_aabbs(model)
    return Scene(model, params, terrain, shape_index, obstacle_shapes, robot_range, box_shape,
                 ground_shape)


def terrain_mesh(heights: np.ndarray, half: float) -> newton.Mesh:
    """A terrain variant's (n, n) height grid [m] as a triangle mesh in env-local coordinates:
    vertex (r, c) at x = -half + c * cell, y = -half + r * cell (the layout of
    ``terrain.terrain_height``), two counter-clockwise triangles a cell (normals up)."""
    n = heights.shape[0]
    lin = np.linspace(-half, half, n, dtype=np.float32)
    x, y = np.meshgrid(lin, lin)            # x varies along columns, y along rows
    verts = np.stack([x, y, heights.astype(np.float32)], axis=-1).reshape(-1, 3)
    r, c = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    v00 = (r * n + c).ravel()
    v01, v10, v11 = v00 + 1, v00 + n, v00 + n + 1
    faces = np.concatenate([np.stack([v00, v01, v11], 1), np.stack([v00, v11, v10], 1)])
    return newton.Mesh(verts, faces.astype(np.int32).ravel(), compute_inertia=False)


def uses_terrain_probes(cfg: SimConfig, sc: "Scene") -> bool:
    """Whether the terrain contacts are ours (``SimConfig.terrain_contacts = "probes"`` on a
    heightfield terrain) rather than Newton's."""
    return (cfg.terrain_contacts == "probes" and not sc.terrain.flat
            and cfg.terrain.collider == "heightfield")


def collision_pipeline(cfg: SimConfig, sc: "Scene", n: int) -> newton.CollisionPipeline:
    """Newton's collision pipeline for the scene: the explicit shape pairs of ``contact_pairs``,
    contact reduction, and the triangle-pair capacity and hashtable of ``cfg``
    (``max_triangle_pairs_per_env`` times the ``n`` envs, at least ``MIN_TRIANGLE_PAIRS``; 0
    leaves it to Newton). With terrain probes the terrain pairs are left out (so the
    triangle-pair buffer keeps only its floor) and the contact buffer holds what MuJoCo takes
    (``nconmax`` a world): Newton's few contacts and the probes'."""
    per_env = int(cfg.max_triangle_pairs_per_env)
    probes = uses_terrain_probes(cfg, sc)
    if probes:
        triangle_pairs = MIN_TRIANGLE_PAIRS        # no terrain pair is Newton's
    elif per_env > 0:
        triangle_pairs = max(per_env * n, MIN_TRIANGLE_PAIRS)
    else:
        triangle_pairs = None                      # Newton's own estimate
    return newton.CollisionPipeline(
        sc.model, shape_pairs_filtered=contact_pairs(sc.model, sc.robot_shape_range,
                                                     cfg.terrain_colliders,
                                                     sc.box_shape if probes else None),
        reduce_contacts=bool(cfg.reduce_contacts),
        rigid_contact_max=int(cfg.nconmax) * n if probes else None,
        max_triangle_pairs=triangle_pairs,
        contact_reduction_hashtable_size_factor=float(cfg.contact_hashtable_factor))


def contact_pairs(model: newton.Model, robot_shape_range: np.ndarray,
                  terrain_colliders: str, probe_box_shape: np.ndarray | None = None
                  ) -> wp.array | None:
    """The explicit broad phase's shape pairs (None: Newton's own list, every robot shape against
    the ground). ``terrain_colliders`` (``SimConfig``) names the robot shapes kept against the
    ground (``ground`` or ``terrain``); ``robot_shape_range`` (N, 2) is ``Scene``'s. With
    ``probe_box_shape`` ((N,) box shapes) the terrain contacts are the probes', so every robot
    and box shape leaves the ground's pairs. Every other pair is kept as it is."""
    from .config import TERRAIN_COLLIDERS

    keep = TERRAIN_COLLIDERS[terrain_colliders]
    if probe_box_shape is not None:
        keep = ()
    elif keep is None:
        return None
    names = [lbl.split("/")[-1] for lbl in model.shape_label]
    ground = np.array([n in ("ground", "terrain") for n in names])
    # robot shapes are named e.g. FL_calf_lower; keep those whose name ends in a kept part
    kept = np.array([any(n == k or n.endswith("_" + k) for k in keep) for n in names])
    robot = np.zeros(len(names), bool)
    for lo, hi in robot_shape_range:
        robot[lo:hi] = True
    if probe_box_shape is not None:
        robot[probe_box_shape] = True
    pairs = model.shape_contact_pairs.numpy()
    a, b = pairs[:, 0], pairs[:, 1]
    other = np.where(ground[a], b, a)
    drop = (ground[a] | ground[b]) & robot[other] & ~kept[other]
    return wp.array(pairs[~drop], dtype=wp.vec2i, device=model.device)


def _fix_heightfield_aabbs(model: newton.Model) -> None:
    """Newton 1.8 gives every heightfield the first one's collision bounding box when Newton
    contacts are used; rewrite each from its own source (half extents, height range, scale)."""
    types = model.shape_type.numpy()
    lo = model.shape_collision_aabb_lower.numpy()
    hi = model.shape_collision_aabb_upper.numpy()
    scale = model.shape_scale.numpy()
    hf_type = int(newton.GeoType.HFIELD)
    for i in np.nonzero(types == hf_type)[0]:
        src = model.shape_source[i]
        data = np.asarray(src.data)
        zmin = float(src.min_z) if getattr(src, "min_z", None) is not None else float(data.min())
        zmax = float(src.max_z) if getattr(src, "max_z", None) is not None else float(data.max())
        s = scale[i]
        lo[i] = (-src.hx * s[0], -src.hy * s[1], zmin * s[2])
        hi[i] = (src.hx * s[0], src.hy * s[1], zmax * s[2])
    model.shape_collision_aabb_lower.assign(lo)
    model.shape_collision_aabb_upper.assign(hi)


def quiet_solver(solver) -> None:
    """MuJoCo Warp prints a line per world when the solver or line search hits its iteration cap;
    with thousands of worlds that floods the log (the step is still valid). Turn the prints off."""
    m = getattr(solver, "mjw_model", None)
    opt = getattr(m, "opt", None)
    if opt is not None and hasattr(opt, "warn_overflow"):
        try:
            opt.warn_overflow = 0
        except Exception:  # noqa: BLE001  (older mujoco_warp: leave the warnings on)
            pass
