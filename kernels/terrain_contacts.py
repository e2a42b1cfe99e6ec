"""Terrain contacts in closed form (``SimConfig.terrain_contacts = "probes"``).

Newton meets every convex shape with each heightfield triangle under it through GJK/MPR on an
extruded prism, then reduces the contacts in a hashtable; on rough ground that is the larger
half of the physics step on a GPU (docs/simulation.md, session 3 profile). Our shapes are few
and simple, so these kernels write the robot-terrain and box-terrain contacts straight into
Newton's :class:`newton.Contacts` buffer, after ``CollisionPipeline.collide`` has written the
others (robot-box, obstacles) and with the terrain pairs left out of its pair list:

* :func:`probe_terrain` -- one thread per (world, probe point). A probe is a point of a shape
  with a radius: a sphere's centre (its radius), a capsule's two segment ends (its radius), a
  box's 8 corners and 6 face centres, a cylinder's two rims at 8 points each (radius 0). Each
  probe finds its signed distance to the triangulated heightfield (the two triangles of a cell,
  split along the p00-p11 diagonal as in Newton's ``Heightfield``) among the cells within its
  radius plus the contact gap, and writes one contact when it is within the gap.
* :func:`box_terrain_vertices` -- one thread per (world, grid vertex under the pushed box): a
  terrain vertex inside the box (a bump under its face, which its corners do not see) writes a
  contact on the box face it is closest to.

The contacts follow Newton's writer (``newton._src.sim.collide.write_contact``): shape 0 is the
robot or box shape, shape 1 the terrain; the normal points from shape 0 into the terrain;
``point0`` is the probe's core point in shape 0's body frame, ``point1`` the terrain point (the
terrain is static, so world = body frame); ``margin`` = effective radius + shape margin, and
``offset`` the normal scaled by it in each body frame. SolverMuJoCo, the contact sensors and
everything else read them as Newton's own.
"""

from __future__ import annotations

import warp as wp

import newton

GEO_SPHERE = wp.constant(int(newton.GeoType.SPHERE))
GEO_CAPSULE = wp.constant(int(newton.GeoType.CAPSULE))
GEO_CYLINDER = wp.constant(int(newton.GeoType.CYLINDER))


@wp.struct
class TerrainScene:
    """What both kernels read of the scene (constant): per world (N,) its box and terrain
    shapes and terrain variant; the variants' heights (V, n, n) [m] and highest points (V,) [m]
    on a grid of half extent ``half`` [m]; Newton's per-shape type, scale, shape-to-body
    transform, body, margin [m] and contact gap [m]."""

    box_shape: wp.array(dtype=wp.int32)
    terrain_shape: wp.array(dtype=wp.int32)
    env_variant: wp.array(dtype=wp.int32)
    heights: wp.array3d(dtype=wp.float32)
    variant_top: wp.array(dtype=wp.float32)
    half: float
    shape_type: wp.array(dtype=wp.int32)
    shape_scale: wp.array(dtype=wp.vec3)
    shape_transform: wp.array(dtype=wp.transform)
    shape_body: wp.array(dtype=wp.int32)
    shape_margin: wp.array(dtype=wp.float32)
    shape_gap: wp.array(dtype=wp.float32)


@wp.struct
class ContactsOut:
    """Newton's rigid-contact arrays (``newton.Contacts.rigid_contact_*``) the kernels append to,
    and their capacity."""

    contact_max: int
    count: wp.array(dtype=wp.int32)
    shape0: wp.array(dtype=wp.int32)
    shape1: wp.array(dtype=wp.int32)
    point0: wp.array(dtype=wp.vec3)
    point1: wp.array(dtype=wp.vec3)
    offset0: wp.array(dtype=wp.vec3)
    offset1: wp.array(dtype=wp.vec3)
    normal: wp.array(dtype=wp.vec3)
    margin0: wp.array(dtype=wp.float32)
    margin1: wp.array(dtype=wp.float32)
    tids: wp.array(dtype=wp.int32)


@wp.func
def closest_point_triangle(p: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3) -> wp.vec3:
    """Closest point to ``p`` on triangle ``abc`` (Voronoi regions of vertices, edges, face)."""
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = wp.dot(ab, ap)
    d2 = wp.dot(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return a
    bp = p - b
    d3 = wp.dot(ab, bp)
    d4 = wp.dot(ac, bp)
    if d3 >= 0.0 and d4 <= d3:
        return b
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        return a + ab * (d1 / (d1 - d3))
    cp = p - c
    d5 = wp.dot(ab, cp)
    d6 = wp.dot(ac, cp)
    if d6 >= 0.0 and d5 <= d6:
        return c
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        return a + ac * (d2 / (d2 - d6))
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))
    denom = 1.0 / (va + vb + vc)
    return a + ab * (vb * denom) + ac * (vc * denom)


@wp.func
def probe_point(shape_type: int, scale: wp.vec3, u: wp.vec3) -> wp.vec4:
    """A probe's point in its shape frame (xyz) and radius (w), from the shape's type and scale
    (sphere: radius; capsule and cylinder: radius, half height along z; box: half extents) and the
    probe's unit coordinates ``u``."""
    if shape_type == GEO_SPHERE:
        return wp.vec4(0.0, 0.0, 0.0, scale[0])
    if shape_type == GEO_CAPSULE:
        return wp.vec4(0.0, 0.0, u[2] * scale[1], scale[0])
    if shape_type == GEO_CYLINDER:
        return wp.vec4(u[0] * scale[0], u[1] * scale[0], u[2] * scale[1], 0.0)
    return wp.vec4(u[0] * scale[0], u[1] * scale[1], u[2] * scale[2], 0.0)


@wp.func
def grid_vertex(heights: wp.array3d(dtype=wp.float32), v: int, half: float, cell: float,
                r: int, c: int) -> wp.vec3:
    return wp.vec3(-half + float(c) * cell, -half + float(r) * cell, heights[v, r, c])


@wp.func
def write_terrain_contact(out: ContactsOut, shape: int, terrain: int, body: int,
                          body_q: wp.array(dtype=wp.transform), a_world: wp.vec3,
                          b_world: wp.vec3, n_ab: wp.vec3, margin_a: float, margin_b: float):
    """Append Newton's contact record (see the module docstring); ``margin_a`` includes the
    radius. A full buffer drops the contact, as Newton's writer does."""
    index = wp.atomic_add(out.count, 0, 1)
    if index >= out.contact_max:
        return
    X_bw = wp.transform_inverse(body_q[body])
    out.shape0[index] = shape
    out.shape1[index] = terrain
    out.point0[index] = wp.transform_point(X_bw, a_world)
    out.point1[index] = b_world
    out.offset0[index] = wp.transform_vector(X_bw, margin_a * n_ab)
    out.offset1[index] = -margin_b * n_ab
    out.normal[index] = n_ab
    out.margin0[index] = margin_a
    out.margin1[index] = margin_b
    out.tids[index] = 0


@wp.kernel
def probe_terrain(
    # Probes and scene (constant):
    probe_shape: wp.array(dtype=wp.int32),
    probe_u: wp.array(dtype=wp.vec3),
    robot_shape_start: wp.array(dtype=wp.int32),
    sc: TerrainScene,
    # State:
    body_q: wp.array(dtype=wp.transform),
    # Contacts (appended):
    out: ContactsOut,
):
    """Thread (w, k): probe k of world w against w's terrain; ``probe_shape[k]`` is the shape's
    offset in the world's robot shapes, or -1 for the box."""
    w, k = wp.tid()
    local = probe_shape[k]
    shape = sc.box_shape[w]
    if local >= 0:
        shape = robot_shape_start[w] + local
    ts = sc.terrain_shape[w]
    body = sc.shape_body[shape]
    pr = probe_point(sc.shape_type[shape], sc.shape_scale[shape], probe_u[k])
    radius = pr[3]
    X_ws = wp.transform_multiply(body_q[body], sc.shape_transform[shape])
    p_world = wp.transform_point(X_ws, wp.vec3(pr[0], pr[1], pr[2]))
    X_t = sc.shape_transform[ts]
    p = wp.transform_point(wp.transform_inverse(X_t), p_world)   # terrain frame

    margin_a = radius + sc.shape_margin[shape]
    margin_b = sc.shape_margin[ts]
    gap = sc.shape_gap[shape] + sc.shape_gap[ts]
    reach = margin_a + margin_b + gap       # a contact is written below this distance
    v = sc.env_variant[w]
    if p[2] - reach > sc.variant_top[v]:
        return                              # above the highest point of the patch (most probes)
    n = sc.heights.shape[1]
    if n < 3:
        return
    cell = 2.0 * sc.half / float(n - 1)
    fx = (p[0] + sc.half) / cell
    fy = (p[1] + sc.half) / cell
    c_lo = int(wp.floor(fx - reach / cell))
    c_hi = int(wp.floor(fx + reach / cell))
    r_lo = int(wp.floor(fy - reach / cell))
    r_hi = int(wp.floor(fy + reach / cell))
    c_lo = wp.max(c_lo, 0)
    r_lo = wp.max(r_lo, 0)
    c_hi = wp.min(c_hi, n - 2)
    r_hi = wp.min(r_hi, n - 2)
    # the cell and triangle whose vertical prism holds p (-1: off the patch)
    c_in = int(wp.floor(fx))
    r_in = int(wp.floor(fy))
    sub_in = int(0)
    if fy - float(r_in) > fx - float(c_in):
        sub_in = 1
    best = float(1.0e10)
    best_n = wp.vec3(0.0, 0.0, 1.0)
    for r in range(r_lo, r_hi + 1):
        for c in range(c_lo, c_hi + 1):
            p00 = grid_vertex(sc.heights, v, sc.half, cell, r, c)
            p10 = grid_vertex(sc.heights, v, sc.half, cell, r, c + 1)
            p01 = grid_vertex(sc.heights, v, sc.half, cell, r + 1, c)
            p11 = grid_vertex(sc.heights, v, sc.half, cell, r + 1, c + 1)
            zmax = wp.max(wp.max(p00[2], p10[2]), wp.max(p01[2], p11[2]))
            if p[2] - reach > zmax:
                continue
            for sub in range(2):
                a = p00
                b = p10
                cc = p11
                if sub == 1:
                    b = p11
                    cc = p01
                nrm = wp.normalize(wp.cross(b - a, cc - a))
                sd = wp.dot(p - a, nrm)
                if sd >= 0.0:
                    q = closest_point_triangle(p, a, b, cc)
                    d = wp.length(p - q)
                    if d < best:
                        best = d
                        best_n = nrm
                        if d > 1.0e-9:
                            best_n = (p - q) / d
                elif r == r_in and c == c_in and sub == sub_in:
                    # below the plane of the triangle under it: pushed out along its normal
                    if sd < best:
                        best = sd
                        best_n = nrm
    if best - margin_a - margin_b > gap:
        return
    q_world = wp.transform_point(X_t, p - best_n * best)
    n_ab = -wp.transform_vector(X_t, best_n)      # from the shape into the terrain
    write_terrain_contact(out, shape, ts, body, body_q, p_world, q_world, n_ab, margin_a,
                          margin_b)


@wp.kernel
def box_terrain_vertices(
    # Scene (constant):
    window: int,
    sc: TerrainScene,
    # State:
    body_q: wp.array(dtype=wp.transform),
    # Contacts (appended):
    out: ContactsOut,
):
    """Thread (w, k): grid vertex k of the ``window`` x ``window`` vertices from the lower corner
    of the box's footprint; a vertex within the contact gap of the box's downward face (the
    face it is nearest to leaving through, pointing down by more than 45 degrees) writes a
    contact on that face."""
    w, k = wp.tid()
    n = sc.heights.shape[1]
    if n < 3:
        return
    shape = sc.box_shape[w]
    ts = sc.terrain_shape[w]
    body = sc.shape_body[shape]
    h = sc.shape_scale[shape]
    X_t = sc.shape_transform[ts]
    # box in the terrain frame
    X_tb = wp.transform_multiply(wp.transform_inverse(X_t),
                                 wp.transform_multiply(body_q[body], sc.shape_transform[shape]))
    rot = wp.quat_to_matrix(wp.transform_get_rotation(X_tb))
    centre = wp.transform_get_translation(X_tb)
    ext_x = wp.abs(rot[0, 0]) * h[0] + wp.abs(rot[0, 1]) * h[1] + wp.abs(rot[0, 2]) * h[2]
    ext_y = wp.abs(rot[1, 0]) * h[0] + wp.abs(rot[1, 1]) * h[1] + wp.abs(rot[1, 2]) * h[2]
    cell = 2.0 * sc.half / float(n - 1)
    c = int(wp.ceil((centre[0] - ext_x + sc.half) / cell)) + k % window
    r = int(wp.ceil((centre[1] - ext_y + sc.half) / cell)) + k / window
    if c < 0 or r < 0 or c > n - 1 or r > n - 1:
        return
    vert = grid_vertex(sc.heights, sc.env_variant[w], sc.half, cell, r, c)
    lp = wp.transform_point(wp.transform_inverse(X_tb), vert)     # box frame
    margin_a = sc.shape_margin[shape]
    margin_b = sc.shape_margin[ts]
    gap = sc.shape_gap[shape] + sc.shape_gap[ts]
    # separation along each face normal; the largest is the way out
    axis = int(0)
    sep = wp.abs(lp[0]) - h[0]
    for i in range(1, 3):
        s = wp.abs(lp[i]) - h[i]
        if s > sep:
            sep = s
            axis = i
    if sep - margin_a - margin_b > gap:
        return
    face = wp.vec3(0.0, 0.0, 0.0)
    face[axis] = wp.sign(lp[axis])
    n_tb = wp.transform_vector(X_tb, face)          # out of the box face, into the terrain
    if n_tb[2] > -0.7:
        # a height field pokes up into the face the box rests on; a vertex beside a side face
        # is left to the corner and face-centre probes (no sideways shove off a bump's flank)
        return
    on_face = lp
    on_face[axis] = face[axis] * h[axis]
    X_wb = wp.transform_multiply(X_t, X_tb)
    a_world = wp.transform_point(X_wb, on_face)
    n_ab = wp.transform_vector(X_t, n_tb)
    write_terrain_contact(out, shape, ts, body, body_q, a_world, wp.transform_point(X_t, vert),
                          n_ab, margin_a, margin_b)
