"""Triangle-mesh walls: loading (trimesh), adjacency, sphere-triangle contact detection without double
counting, and the binning of triangles into a grid so only particles near a wall test it.

Double counting: a sphere near a shared edge or vertex of a tessellated surface finds its closest point on
several triangles. A face contact (closest point strictly inside a triangle) always counts; an edge or
vertex contact counts only if this triangle is the unique nearest of all triangles sharing that edge or
vertex (ties broken by the lower triangle index). A sphere on a finely tessellated plane therefore feels one
contact, with the overlap of the plane, and rolls across edges without bumps; a sphere in a concave corner
feels both faces; a sphere on a convex edge feels the edge once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit, prange

from dem.config import NJIT, NJIT_PARALLEL
from dem.errors import DEMInputError

FEAT_FACE = 0  # 1..3: edges ab, bc, ca; 4..6: vertices a, b, c


@dataclass
class Mesh:
    """A wall: vertices (V, 3) [m], triangles (F, 3) int, a material index, a name.

    ``velocity_m_s`` is the wall's translation velocity used in the contact's relative velocity (a moving
    wall); ``active`` False removes it from the force loop (the valve). ``one_sided`` True declares that the
    particles belong on the side the triangle normals (right-hand winding) point to: a particle whose centre
    is found behind a face (placed inside the wall, or tunnelled through it) stops the run with an error.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    material: int = 0
    name: str = "wall"
    active: bool = True
    velocity_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    one_sided: bool = False

    def __post_init__(self):
        # own copies: move_mesh translates a mesh's vertices in place, which must not move the caller's array
        # (or another mesh built from the same one)
        self.vertices = np.array(self.vertices, dtype=np.float64, order="C")
        self.triangles = np.array(self.triangles, dtype=np.int64, order="C")
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3 or len(self.vertices) == 0:
            raise DEMInputError(f"mesh '{self.name}' vertices have shape {self.vertices.shape}: allowed (V>0, 3)")
        if self.triangles.ndim != 2 or self.triangles.shape[1] != 3 or len(self.triangles) == 0:
            raise DEMInputError(f"mesh '{self.name}' faces have shape {self.triangles.shape}: allowed (F>0, 3) triangles")
        if self.triangles.min() < 0 or self.triangles.max() >= len(self.vertices):
            raise DEMInputError(f"mesh '{self.name}' faces index vertices outside 0..{len(self.vertices) - 1}")
        if not np.all(np.isfinite(self.vertices)):
            raise DEMInputError(f"mesh '{self.name}' has non-finite vertices")
        self.velocity_m_s = np.asarray(self.velocity_m_s, dtype=np.float64).reshape(3)

    @classmethod
    def from_trimesh(cls, tm, material=0, name="wall", one_sided=False) -> "Mesh":
        return cls(np.asarray(tm.vertices), np.asarray(tm.faces), material=material, name=name, one_sided=one_sided)


def load_mesh(path, scale=1.0, material=0, name=None) -> Mesh:
    """Load an STL, OBJ or PLY file with trimesh; ``scale`` converts file units to metres (0.001 for mm).

    Duplicate vertices are merged and degenerate (zero-area) faces dropped. Errors name the file: missing,
    empty, or not made of triangles.
    """
    import trimesh

    p = Path(path)
    if not p.is_file():
        raise DEMInputError(f"mesh file '{p}' does not exist")
    if not (np.isfinite(scale) and scale > 0):
        raise DEMInputError(f"mesh scale = {scale!r} is out of range: allowed > 0")
    try:
        tm = trimesh.load(str(p), force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types for bad files
        raise DEMInputError(f"mesh file '{p}' could not be read as triangles: {exc}") from exc
    if not isinstance(tm, trimesh.Trimesh) or len(tm.faces) == 0:
        raise DEMInputError(f"mesh file '{p}' is empty or has no triangles")
    tm.merge_vertices()
    tm.update_faces(tm.nondegenerate_faces())
    if len(tm.faces) == 0:
        raise DEMInputError(f"mesh file '{p}' has only degenerate triangles")
    return Mesh(np.asarray(tm.vertices) * scale, np.asarray(tm.faces), material=material, name=name or p.stem)


# --------------------------------------------------------------------------------------------------
# geometry kernels
FEAT_TOL = 1e-9  # barycentric tolerance: a closest point this close to an edge or vertex lies on it


@njit(**NJIT)
def _edge_feature(s, edge, va, vb):
    """Feature of a point at parameter s along an edge: the edge itself, or one of its end vertices when s is
    within FEAT_TOL of 0 or 1 (so a sphere exactly above a vertex is judged against every triangle there)."""
    if s <= FEAT_TOL:
        return va
    if s >= 1.0 - FEAT_TOL:
        return vb
    return edge


@njit(**NJIT)
def closest_point_on_triangle(p0, p1, p2, verts, tris, t):
    """Closest point of triangle ``t`` to point p and the feature it lies on (Ericson, Real-Time Collision
    Detection, 5.1.5). Returns (q0, q1, q2, feature): 0 face interior, 1/2/3 edge ab/bc/ca, 4/5/6 vertex a/b/c.
    Points within a relative FEAT_TOL of an edge or vertex are reported on it, so round-off cannot turn a
    shared edge or vertex contact into a face contact of two triangles at once."""
    ia = tris[t, 0]
    ib = tris[t, 1]
    ic = tris[t, 2]
    a0 = verts[ia, 0]
    a1 = verts[ia, 1]
    a2 = verts[ia, 2]
    ab0 = verts[ib, 0] - a0
    ab1 = verts[ib, 1] - a1
    ab2 = verts[ib, 2] - a2
    ac0 = verts[ic, 0] - a0
    ac1 = verts[ic, 1] - a1
    ac2 = verts[ic, 2] - a2
    ap0 = p0 - a0
    ap1 = p1 - a1
    ap2 = p2 - a2
    d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2
    d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2
    if d1 <= 0.0 and d2 <= 0.0:
        return a0, a1, a2, 4
    bp0 = p0 - verts[ib, 0]
    bp1 = p1 - verts[ib, 1]
    bp2 = p2 - verts[ib, 2]
    d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2
    d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2
    if d3 >= 0.0 and d4 <= d3:
        return verts[ib, 0], verts[ib, 1], verts[ib, 2], 5
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        s = d1 / (d1 - d3)
        return a0 + s * ab0, a1 + s * ab1, a2 + s * ab2, _edge_feature(s, 1, 4, 5)
    cp0 = p0 - verts[ic, 0]
    cp1 = p1 - verts[ic, 1]
    cp2 = p2 - verts[ic, 2]
    d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2
    d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2
    if d6 >= 0.0 and d5 <= d6:
        return verts[ic, 0], verts[ic, 1], verts[ic, 2], 6
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        s = d2 / (d2 - d6)
        return a0 + s * ac0, a1 + s * ac1, a2 + s * ac2, _edge_feature(s, 3, 4, 6)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        s = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        bx = verts[ib, 0]
        by = verts[ib, 1]
        bz = verts[ib, 2]
        return (bx + s * (verts[ic, 0] - bx), by + s * (verts[ic, 1] - by), bz + s * (verts[ic, 2] - bz),
                _edge_feature(s, 2, 5, 6))
    den = 1.0 / (va + vb + vc)
    v_ = vb * den
    w_ = vc * den
    u_ = 1.0 - v_ - w_
    feat = 0
    if w_ <= FEAT_TOL:  # on edge ab (w = 0)
        feat = _edge_feature(v_, 1, 4, 5)
    elif v_ <= FEAT_TOL:  # on edge ca (v = 0)
        feat = _edge_feature(w_, 3, 4, 6)
    elif u_ <= FEAT_TOL:  # on edge bc (u = 0)
        feat = _edge_feature(w_, 2, 5, 6)
    return a0 + ab0 * v_ + ac0 * w_, a1 + ab1 * v_ + ac1 * w_, a2 + ab2 * v_ + ac2 * w_, feat


@njit(**NJIT)
def point_triangle_dist2(p0, p1, p2, verts, tris, t):
    """Squared distance [m^2] from point p to triangle t."""
    q0, q1, q2, f = closest_point_on_triangle(p0, p1, p2, verts, tris, t)
    return (q0 - p0) ** 2 + (q1 - p1) ** 2 + (q2 - p2) ** 2


@njit(**NJIT)
def feature_is_owned(p0, p1, p2, dist2, t, feat, verts, tris, topo_tris, edge_nb, vt_start, vt_tris, tri_mesh,
                     mesh_active):
    """True if triangle ``t`` owns its edge/vertex contact with point p: no other active triangle sharing that
    feature is strictly nearer, and none at equal distance has a lower index (see module docstring)."""
    tol = 1e-10 * dist2 + 1e-30
    if feat <= 3:
        t2 = edge_nb[t, feat - 1]
        if t2 >= 0 and mesh_active[tri_mesh[t2]]:
            d2 = point_triangle_dist2(p0, p1, p2, verts, tris, t2)
            if d2 < dist2 - tol or (d2 <= dist2 + tol and t2 < t):
                return False
        return True
    vid = topo_tris[t, feat - 4]
    for k in range(vt_start[vid], vt_start[vid + 1]):
        t2 = vt_tris[k]
        if t2 == t or not mesh_active[tri_mesh[t2]]:
            continue
        d2 = point_triangle_dist2(p0, p1, p2, verts, tris, t2)
        if d2 < dist2 - tol or (d2 <= dist2 + tol and t2 < t):
            return False
    return True


@njit(**NJIT)
def feature_is_covered(i, k, q0, q1, q2, dist2, t, x, wl_tri, wl_code, wl_count, shift, verts, tris, tri_mesh,
                       mesh_active):
    """True if the closest point q of an edge/vertex contact of triangle ``t`` (entry k of particle i's wall
    list) also lies on another active triangle of the same mesh in the list that is strictly nearer, or as near
    and either touching with its face (face contacts are never dropped, so the edge must yield) or of lower index. This catches what the topological test cannot: non-conforming meshes (T-junctions,
    slivers) where a triangle's edge runs along part of a neighbour's edge without sharing its vertices."""
    # "the same point": within 1e-4 of the contact distance (~r). A sphere cannot touch one surface at two points
    # that close, so they are one contact; this covers slivers and T-junction gaps up to ~1e-4 r wide (a bead on
    # a seam 7.5e-8 m from a sliver's edge felt two contacts in 20-50% of its steps with 1e-6)
    on_tol = (1e-4 * math.sqrt(dist2) + 1e-15) ** 2
    tol = 1e-10 * dist2 + 1e-30
    ck = wl_code[i, k]
    for m in range(wl_count[i]):
        if m == k:
            continue
        t2 = wl_tri[i, m]
        if t2 == t or tri_mesh[t2] != tri_mesh[t] or not mesh_active[tri_mesh[t2]]:
            continue
        cm = wl_code[i, m]
        # q in the image frame of entry m
        e0 = q0 + shift[cm, 0] - shift[ck, 0]
        e1 = q1 + shift[cm, 1] - shift[ck, 1]
        e2 = q2 + shift[cm, 2] - shift[ck, 2]
        if point_triangle_dist2(e0, e1, e2, verts, tris, t2) > on_tol:
            continue
        p0 = x[i, 0] + shift[cm, 0]
        p1 = x[i, 1] + shift[cm, 1]
        p2 = x[i, 2] + shift[cm, 2]
        r0, r1, r2, feat2 = closest_point_on_triangle(p0, p1, p2, verts, tris, t2)
        d2 = (r0 - p0) ** 2 + (r1 - p1) ** 2 + (r2 - p2) ** 2
        # as near: a face contact there (never dropped itself) or the lower index keeps the contact
        if d2 < dist2 - tol or (d2 <= dist2 + tol and (t2 < t or feat2 == 0)):
            return True
    return False


@njit(**NJIT)
def behind_face(p0, p1, p2, q0, q1, q2, verts, tris, t):
    """True if point p lies behind triangle t's face (negative side of its right-hand normal)."""
    ia = tris[t, 0]
    ib = tris[t, 1]
    ic = tris[t, 2]
    ab0 = verts[ib, 0] - verts[ia, 0]
    ab1 = verts[ib, 1] - verts[ia, 1]
    ab2 = verts[ib, 2] - verts[ia, 2]
    ac0 = verts[ic, 0] - verts[ia, 0]
    ac1 = verts[ic, 1] - verts[ia, 1]
    ac2 = verts[ic, 2] - verts[ia, 2]
    n0 = ab1 * ac2 - ab2 * ac1
    n1 = ab2 * ac0 - ab0 * ac2
    n2 = ab0 * ac1 - ab1 * ac0
    return (p0 - q0) * n0 + (p1 - q1) * n1 + (p2 - q2) * n2 < 0.0


# --------------------------------------------------------------------------------------------------
# the wall set: all meshes in one array set
class WallSet:
    """All meshes of a simulation concatenated: vertices, triangles, triangle -> mesh, edge neighbours and
    vertex -> triangle incidence (within a mesh), plus a triangle grid for the wall Verlet list."""

    def __init__(self, meshes: list[Mesh]):
        self.meshes = list(meshes)
        names = [m.name for m in self.meshes]
        if len(set(names)) != len(names):
            raise DEMInputError(f"mesh names must be unique: got {names}")
        self.rebuild_topology()

    def rebuild_topology(self):
        vs, ts, tm = [], [], []
        off = 0
        for k, m in enumerate(self.meshes):
            vs.append(m.vertices)
            ts.append(m.triangles + off)
            tm.append(np.full(len(m.triangles), k, np.int64))
            off += len(m.vertices)
        if self.meshes:
            self.verts = np.ascontiguousarray(np.concatenate(vs))
            self.tris = np.ascontiguousarray(np.concatenate(ts))
            self.tri_mesh = np.ascontiguousarray(np.concatenate(tm))
        else:
            self.verts = np.zeros((1, 3))
            self.tris = np.zeros((0, 3), np.int64)
            self.tri_mesh = np.zeros(0, np.int64)
        self.vert_offset = np.cumsum([0] + [len(m.vertices) for m in self.meshes])
        # adjacency on merged vertex positions (within each mesh), so duplicated vertices of a mesh given as
        # raw arrays (unprocessed STL soup) still share their edges and vertices
        topo = _merged_vertex_ids(self.verts, self.vert_offset)
        ttopo = topo[self.tris] if len(self.tris) else self.tris
        self.edge_nb = _edge_neighbours(ttopo)
        self.vt_start, self.vt_tris = _vertex_incidence(ttopo, len(self.verts))
        self.topo_tris = np.ascontiguousarray(ttopo)
        self.refresh_state()

    def refresh_state(self):
        """Copy the per-mesh flags (active, velocity, material) into kernel arrays."""
        n = max(len(self.meshes), 1)
        self.mesh_active = np.array([m.active for m in self.meshes] or [False], dtype=np.bool_)
        self.mesh_vel = np.ascontiguousarray(np.array([m.velocity_m_s for m in self.meshes] or [np.zeros(3)]).reshape(n, 3))
        self.mesh_mat = np.array([m.material for m in self.meshes] or [0], dtype=np.int64)
        self.mesh_one_sided = np.array([m.one_sided for m in self.meshes] or [False], dtype=np.bool_)

    def mesh_index(self, name) -> int:
        for k, m in enumerate(self.meshes):
            if m.name == name:
                return k
        raise DEMInputError(f"no mesh named {name!r}: allowed {[m.name for m in self.meshes]}")

    def translate(self, k, displacement):
        """Move mesh k by ``displacement`` [m] (vertices in the concatenated array too)."""
        d = np.asarray(displacement, dtype=np.float64).reshape(3)
        self.meshes[k].vertices += d
        a, b = self.vert_offset[k], self.vert_offset[k + 1]
        self.verts[a:b] += d

    @property
    def n_triangles(self):
        return len(self.tris)


def _merged_vertex_ids(verts, offsets, rel_tol=1e-9):
    """For each vertex, the index of the first vertex of the same mesh at the same position (within rel_tol of
    the mesh size)."""
    ids = np.arange(len(verts), dtype=np.int64)
    for k in range(len(offsets) - 1):
        a, b = int(offsets[k]), int(offsets[k + 1])
        if b - a < 2:
            continue
        v = verts[a:b]
        scale = max(float(np.ptp(v, axis=0).max()), 1e-12)
        key = np.round((v - v.min(axis=0)) / (scale * rel_tol)).astype(np.int64)
        _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
        ids[a:b] = a + first[inv.ravel()]
    return ids


def _edge_neighbours(tris):
    """(F, 3) index of the triangle across edge ab, bc, ca (-1 on a boundary edge; for a non-manifold edge,
    the first other triangle)."""
    nf = len(tris)
    nb = -np.ones((nf, 3), np.int64)
    if nf == 0:
        return nb
    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    owner = np.concatenate([np.arange(nf)] * 3)
    slot = np.repeat(np.arange(3), nf)
    order = np.lexsort((key[:, 1], key[:, 0]))
    ks = key[order]
    same = np.all(ks[1:] == ks[:-1], axis=1)
    for idx in np.nonzero(same)[0]:
        a, b = order[idx], order[idx + 1]
        if nb[owner[a], slot[a]] < 0:
            nb[owner[a], slot[a]] = owner[b]
        if nb[owner[b], slot[b]] < 0:
            nb[owner[b], slot[b]] = owner[a]
    return np.ascontiguousarray(nb)


def _vertex_incidence(tris, nverts):
    """CSR (start (V+1,), triangles) of the triangles around each vertex."""
    flat = tris.ravel()
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=nverts)
    start = np.zeros(nverts + 1, np.int64)
    np.cumsum(counts, out=start[1:])
    return start, np.ascontiguousarray((order // 3).astype(np.int64))


# --------------------------------------------------------------------------------------------------
# triangle grid and the wall Verlet list
class TriangleGrid:
    """Triangles binned into a uniform (non-periodic) grid: a triangle is listed in every cell that comes within
    ``reach`` [m] of it, so a particle (or one of its periodic images) looks into exactly one cell for its
    candidate triangles. (Binning by the grown bounding box alone would list a large slanted hopper wall in
    every cell of the bin's interior, and every particle would test it at every list build.)"""

    def __init__(self, verts, tris, reach, max_cells=2_000_000):
        self.reach = float(reach)
        if len(tris) == 0:
            self.lo = np.zeros(3)
            self.ncell = np.ones(3, np.int64)
            self.inv = np.ones(3)
            self.start = np.zeros(2, np.int64)
            self.items = np.zeros(0, np.int64)
            return
        tv = verts[tris]  # (F, 3, 3)
        tlo = tv.min(axis=1) - reach
        thi = tv.max(axis=1) + reach
        lo = tlo.min(axis=0)
        hi = thi.max(axis=0)
        ext = np.maximum(hi - lo, 1e-9)
        size = max(reach, 1e-6)
        while np.prod(np.ceil(ext / size)) > max_cells:
            size *= 1.5
        ncell = np.maximum(np.ceil(ext / size).astype(np.int64), 1)
        self.lo, self.ncell, self.inv = lo, ncell, ncell / ext
        self.start, self.items = _bin_boxes(tlo, thi, lo, self.inv, ncell, verts, tris, self.reach)


@njit(**NJIT)
def _bin_boxes(tlo, thi, lo, inv, ncell, verts, tris, reach):
    """CSR (start, items) of the triangles per cell: triangle t is in every cell of its grown bounding box whose
    centre is within reach + half the cell diagonal of it (conservative: any point of the cell within reach of
    the triangle passes)."""
    nf = tlo.shape[0]
    h0 = 0.5 / inv[0]
    h1 = 0.5 / inv[1]
    h2 = 0.5 / inv[2]
    grow = reach + math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
    grow2 = grow * grow
    ntot = ncell[0] * ncell[1] * ncell[2]
    counts = np.zeros(ntot + 1, np.int64)
    for pass_ in range(2):
        if pass_ == 1:
            for c in range(ntot):
                counts[c + 1] += counts[c]
            fill = counts[:-1].copy()
            items = np.empty(counts[ntot], np.int64)
        for t in range(nf):
            i0 = np.empty(3, np.int64)
            i1 = np.empty(3, np.int64)
            for a in range(3):
                i0[a] = min(max(int((tlo[t, a] - lo[a]) * inv[a]), 0), ncell[a] - 1)
                i1[a] = min(max(int((thi[t, a] - lo[a]) * inv[a]), 0), ncell[a] - 1)
            for cx in range(i0[0], i1[0] + 1):
                for cy in range(i0[1], i1[1] + 1):
                    for cz in range(i0[2], i1[2] + 1):
                        c = (cx * ncell[1] + cy) * ncell[2] + cz
                        if point_triangle_dist2(lo[0] + (2 * cx + 1) * h0, lo[1] + (2 * cy + 1) * h1,
                                                lo[2] + (2 * cz + 1) * h2, verts, tris, t) > grow2:
                            continue
                        if pass_ == 0:
                            counts[c + 1] += 1
                        else:
                            items[fill[c]] = t
                            fill[c] += 1
    return counts, items


@njit(**NJIT_PARALLEL)
def build_wall_list(x, radius, alive, skin, periodic, box_lo, box_len, glo, ginv, gncell, gstart, gitems,
                    verts, tris, wl_tri, wl_code, wl_count):
    """Wall Verlet list: for each particle, the triangles within r_i + skin of the particle or of one of its
    periodic images (the nearest image per triangle), with the image code. Mutates ``wl_tri``, ``wl_code``
    (N, cap) and ``wl_count`` (N,); returns the largest count wanted (> cap means overflow: call again with a
    larger cap)."""
    n = x.shape[0]
    cap = wl_tri.shape[1]
    want = np.zeros(n, np.int64)
    for i in prange(n):
        wl_count[i] = 0
        if not alive[i]:
            continue
        cut = radius[i] + skin
        cut2 = cut * cut
        cnt = 0
        for sx in range(-1, 2):
            if sx != 0 and not periodic[0]:
                continue
            for sy in range(-1, 2):
                if sy != 0 and not periodic[1]:
                    continue
                for sz in range(-1, 2):
                    if sz != 0 and not periodic[2]:
                        continue
                    p0 = x[i, 0] + sx * box_len[0]
                    p1 = x[i, 1] + sy * box_len[1]
                    p2 = x[i, 2] + sz * box_len[2]
                    c0 = int(math.floor((p0 - glo[0]) * ginv[0]))
                    c1 = int(math.floor((p1 - glo[1]) * ginv[1]))
                    c2 = int(math.floor((p2 - glo[2]) * ginv[2]))
                    if c0 < 0 or c1 < 0 or c2 < 0 or c0 >= gncell[0] or c1 >= gncell[1] or c2 >= gncell[2]:
                        continue
                    cell = (c0 * gncell[1] + c1) * gncell[2] + c2
                    code = (sx + 1) * 9 + (sy + 1) * 3 + (sz + 1)
                    for k in range(gstart[cell], gstart[cell + 1]):
                        t = gitems[k]
                        d2 = point_triangle_dist2(p0, p1, p2, verts, tris, t)
                        if d2 >= cut2:
                            continue
                        # keep the nearest image per triangle
                        dup = -1
                        for m in range(min(cnt, cap)):
                            if wl_tri[i, m] == t:
                                dup = m
                                break
                        if dup >= 0:
                            cc = wl_code[i, dup]
                            q0 = x[i, 0] + ((cc // 9) - 1) * box_len[0]
                            q1 = x[i, 1] + (((cc // 3) % 3) - 1) * box_len[1]
                            q2 = x[i, 2] + ((cc % 3) - 1) * box_len[2]
                            if d2 < point_triangle_dist2(q0, q1, q2, verts, tris, t):
                                wl_code[i, dup] = code
                            continue
                        if cnt < cap:
                            wl_tri[i, cnt] = t
                            wl_code[i, cnt] = code
                        cnt += 1
        want[i] = cnt
        wl_count[i] = min(cnt, cap)
    best = 0
    for i in range(n):
        if want[i] > best:
            best = want[i]
    return best
