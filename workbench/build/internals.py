"""Internals inside a hopper (issue 17): BINSERT-type cone inserts, perforated baffles, tube banks and user meshes.

Built from the case's ``[[inserts]]`` tables (validated by :mod:`workbench.case.schema`) for any hopper of
:mod:`workbench.build.geometry` (every built-in kind and ``geometry.kind = "mesh"``), in the hopper's frame (SI,
z up, outlet plane z = 0, axis through ``hopper.axis_xy``). Every internal is a triangle mesh the engine takes as
one more wall (:class:`dem.walls.Mesh`, the wall material):

- ``cone_insert``: an inverted, open-bottomed frustum coaxial with the hopper, its outlet ``z_bottom_m`` above
  the hopper outlet, height ``(top - bottom) / (2 tan half_angle)``. Its cross-section follows the hopper's: a
  tessellated cone (round hoppers, same number of segments), an inverted pyramid (square hoppers), two inclined
  plates along the periodic depth (the slab: the plane-flow insert). A thin shell: two-sided.
- ``baffle``: a plate through ``(axis, z_m)`` tilted by ``tilt_deg`` about the x axis, spanning the hopper: its
  outline is where the plate plane is inside the walls less an edge gap of :data:`ATTACH_GAP_FRACTION` particle
  diameters (found by bisection along rays from the axis with ``Hopper.inside``). Perforated with round holes
  (``hole_segments``-gons on the true circle) on a square or hexagonal lattice centred on the axis; each cell
  of the lattice that lies inside the outline carries its hole, cells cut by the outline are solid (unless the
  hole fits whole). In the slab the pitch along the depth is made a divisor of the period (``pitch_used_m``, used
  in both directions). Thin: two-sided.
- ``tube_bank``: ``rows`` rows of horizontal tubes along x (``segments``-gons, vertices on the circle), rows at
  ``first_row_z_m + j vertical_pitch_m``, tubes in a row at ``axis_y + k horizontal_pitch_m`` (staggered: odd
  rows shifted by half a pitch); a tube is kept where its section keeps one particle diameter from the walls
  in the plane x = axis_x. In the slab the tubes run along the periodic depth (open tubes through the overhang);
  in a 3-D hopper each tube reaches the walls with the edge gap (its length found by bisection) and is capped.
  Closed: one-sided, normals outwards (a bead found inside a tube stops the run).
- ``mesh``: an STL/OBJ/PLY file scaled by ``mesh_units`` and moved by ``offset_m``; two-sided; ``closed``
  keeps its inside free of particles.

Clearance (the rule said in the case docs): every internal keeps at least one (largest) particle diameter from
the hopper walls and from every other internal, so a bead can always pass between them; a baffle and the ends of
a 3-D tube are attached to the walls and keep only the edge gap of 0.2 diameters, too narrow for a bead (a
gap of a whole diameter would let beads run down the wall past a baffle). A violation is a
:class:`~workbench.build.geometry.GeometryError` naming both parts and the distance found.

Angled-periodic sectors (``geometry.sector_deg``, :mod:`dem.sector`): a sector simulates 1/n of a rotationally
symmetric hopper, every other sector being a rotated copy, so an internal is allowed there only when it repeats
every 360/n degrees about the hopper axis. The rule is checked on the built mesh, not on the kind
(:func:`check_sector_symmetry`): every vertex and face centroid rotated by the sector angle must lie on the mesh
(within :data:`SECTOR_SYMMETRY_TOL_DIAMETERS` diameters). A coaxial ``cone_insert`` always passes (same
tessellation as the cone, whose segments the schema makes a multiple of n); a horizontal baffle passes when solid
or when its whole holes repeat (a square lattice for 90/180 deg, hexagonal for 60/120/180 deg, or the central hole
alone); a tilted baffle, a tube bank (except a row layout symmetric about the axis under a half turn) and most
user meshes are refused, naming the insert and the point that does not map onto it. Internals are built and
checked whole (the full plate, the full cone); the engine gets the triangles within reach of the wedge
(:func:`dem.sector.triangles_near_wedge`, as the walls), and closed volumes count 1/n in the sector's bed.

:meth:`Internals.clear` is the fill's and the runner's query: True where a point keeps a clearance from every
internal (mesh distance) and is not inside a closed one (a tube, a closed user mesh).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import trimesh
from scipy.spatial import cKDTree

__all__ = ["Internal", "Internals", "build_internals", "check_sector_symmetry", "sector_symmetry_defect", "ATTACH_GAP_FRACTION", "perforation_pitch",
           "pattern_open_fraction"]

#: gap between an attached internal (baffle edge, 3-D tube end) and the walls, in largest particle diameters
ATTACH_GAP_FRACTION = 0.2
#: clearance of free-standing internals from the walls and of internals from each other, in particle diameters
CLEARANCE_DIAMETERS = 1.0
#: a sector's internal must map onto itself under the sector rotation within this many particle diameters
SECTOR_SYMMETRY_TOL_DIAMETERS = 1e-3


# ------------------------------------------------------------------------------------------------ helpers
def _gerr(field_: str, msg: str, value=None):
    from workbench.build.geometry import GeometryError

    return GeometryError([(field_, msg, value)])


def _mesh(V, F) -> trimesh.Trimesh:
    """A processed mesh (duplicate vertices merged) without zero-area triangles (the engine's closest-point test
    divides by a triangle's edge lengths)."""
    m = trimesh.Trimesh(vertices=np.asarray(V, float), faces=np.asarray(F, np.int64), process=True, validate=False)
    keep = m.nondegenerate_faces(height=1e-12)
    if not keep.all():
        m.update_faces(keep)
        m.remove_unreferenced_vertices()
    return m


def _soup(tris) -> trimesh.Trimesh:
    arr = np.asarray(tris, dtype=float).reshape(-1, 3)
    return _mesh(arr, np.arange(len(arr)).reshape(-1, 3))


def pattern_open_fraction(pattern: str, hole_d: float, pitch: float) -> float:
    """Open-area fraction of an infinite hole lattice of round holes: square pi D^2 / (4 p^2), hexagonal
    pi D^2 / (2 sqrt(3) p^2) (cell area p^2 sqrt(3) / 2)."""
    cell = pitch * pitch if pattern == "square" else pitch * pitch * math.sqrt(3.0) / 2.0
    return math.pi * hole_d * hole_d / 4.0 / cell


def perforation_pitch(pattern: str, hole_d: float, open_fraction: float) -> float:
    """The pitch [m] of a hole lattice with the given open-area fraction (inverse of :func:`pattern_open_fraction`)."""
    k = 1.0 if pattern == "square" else math.sqrt(3.0) / 2.0
    return hole_d * math.sqrt(math.pi / (4.0 * k * open_fraction))


def _sample_points(m: trimesh.Trimesh, step: float) -> np.ndarray:
    """Vertices of the mesh subdivided to edges <= step, plus face centroids: points covering its surface."""
    V, F = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=step, max_iter=20)
    return np.vstack([V, V[F].mean(axis=1)])


def near_distance(points: np.ndarray, tri: np.ndarray, reach: float) -> np.ndarray:
    """Distance [m] from each point (N, 3) to the nearest triangle of ``tri`` (T, 3, 3), exact where it is below
    ``reach`` [m]; ``inf`` where no triangle is that near. Candidate triangles from a k-d tree of their centroids
    (radius reach + the largest centroid-vertex distance), exact closest points from trimesh."""
    points = np.asarray(points, float).reshape(-1, 3)
    out = np.full(len(points), np.inf)
    if not len(points) or not len(tri):
        return out
    cen = tri.mean(axis=1)
    circ = float(np.sqrt(((tri - cen[:, None, :]) ** 2).sum(axis=2)).max())
    tree = cKDTree(cen)
    lists = tree.query_ball_point(points, reach + circ)
    counts = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
    if counts.sum() == 0:
        return out
    pi = np.repeat(np.arange(len(points)), counts)
    ti = np.fromiter((t for x in lists for t in x), dtype=np.int64, count=int(counts.sum()))
    for a in range(0, len(pi), 400_000):
        p, t = pi[a:a + 400_000], ti[a:a + 400_000]
        q = trimesh.triangles.closest_point(tri[t], points[p])
        np.minimum.at(out, p, np.sqrt(((q - points[p]) ** 2).sum(axis=1)))
    return out


def _bisect(ok, lo: np.ndarray, hi: np.ndarray, iters: int = 40) -> np.ndarray:
    """Largest t in [lo, hi] with ok(t) True (ok monotone: True below, False above), per element."""
    lo, hi = lo.astype(float).copy(), hi.astype(float).copy()
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        good = ok(mid)
        lo = np.where(good, mid, lo)
        hi = np.where(good, hi, mid)
    return lo


# ------------------------------------------------------------------------------------------- 2-D polygons
def _clip_convex(poly: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: polygon ``poly`` (k, 2) clipped by the convex counter-clockwise polygon ``clip``."""
    out = poly
    for i in range(len(clip)):
        if not len(out):
            break
        a, b = clip[i], clip[(i + 1) % len(clip)]
        e = b - a

        def side(p):
            return e[0] * (p[..., 1] - a[1]) - e[1] * (p[..., 0] - a[0])
        s = side(out)
        new = []
        for k in range(len(out)):
            p, q = out[k], out[(k + 1) % len(out)]
            sp, sq = s[k], s[(k + 1) % len(out)]
            if sp >= 0:
                new.append(p)
            if (sp >= 0) != (sq >= 0):
                t = sp / (sp - sq)
                new.append(p + t * (q - p))
        out = np.array(new) if new else np.zeros((0, 2))
    return out


def _area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _inside_convex(pts: np.ndarray, poly: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Points (k, 2) inside the convex counter-clockwise polygon by at least ``margin``."""
    ok = np.ones(len(pts), bool)
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        e = b - a
        L = math.hypot(*e)
        if L == 0:
            continue
        ok &= (e[0] * (pts[:, 1] - a[1]) - e[1] * (pts[:, 0] - a[0])) / L >= margin
    return ok


def _ray_hit(c: np.ndarray, ang: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Points where rays from c (inside the convex polygon) at angles ``ang`` leave the polygon."""
    d = np.column_stack([np.cos(ang), np.sin(ang)])
    best = np.full(len(ang), np.inf)
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        e = b - a
        den = d[:, 0] * (-e[1]) - d[:, 1] * (-e[0])
        rhs = a - c
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (rhs[0] * (-e[1]) - rhs[1] * (-e[0])) / den
            s = (d[:, 0] * rhs[1] - d[:, 1] * rhs[0]) / den
        hit = (np.abs(den) > 1e-300) & (t > 0) & (s >= -1e-12) & (s <= 1 + 1e-12)
        best = np.where(hit & (t < best), t, best)
    return c + d * best[:, None]


def _annulus(outer: np.ndarray, centre: np.ndarray, r_hole: float, n_hole: int, phase: float) -> list:
    """Triangles (2-D, counter-clockwise) of the convex polygon ``outer`` minus the hole polygon (n_hole vertices
    on the circle of radius r_hole around ``centre``, first at angle ``phase``): both loops sampled on the union
    of their vertex angles and joined by quads."""
    ho = phase + 2.0 * np.pi * np.arange(n_hole) / n_hole
    oa = np.arctan2(outer[:, 1] - centre[1], outer[:, 0] - centre[0])
    ang = np.unique(np.round(np.mod(np.concatenate([ho, oa]), 2 * np.pi), 12))
    op = _ray_hit(centre, ang, outer)
    hole = centre + r_hole * np.column_stack([np.cos(ho), np.sin(ho)])
    ip = _ray_hit(centre, ang, hole)
    tris = []
    for i in range(len(ang)):
        j = (i + 1) % len(ang)
        tris += [(ip[i], op[i], op[j]), (ip[i], op[j], ip[j])]
    return tris


def _fan2(poly: np.ndarray) -> list:
    c = poly.mean(axis=0)
    return [(c, poly[i], poly[(i + 1) % len(poly)]) for i in range(len(poly))]


# ------------------------------------------------------------------------------------------------ Internal
@dataclass
class Internal:
    """One internal: its mesh (hopper frame, m), how the engine treats it and what result.json says about it.

    ``one_sided``: the engine's flag (closed tubes: normals outwards); ``closed``: its inside is kept free of
    particles; ``attached``: it reaches the walls with the edge gap (baffle, 3-D tube ends); ``levels_m``: heights
    of its uniformity sections; ``tubes``: (k, 5) rows ``y, z, x_lo, x_hi, radius`` (m) of a tube bank;
    ``info``: its numbers (volume, open area, tube positions), JSON-safe."""

    index: int
    kind: str
    name: str
    mesh: trimesh.Trimesh
    one_sided: bool = False
    closed: bool = False
    attached: bool = False
    levels_m: list = field(default_factory=list)
    tubes: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    @property
    def label(self) -> str:
        return f"inserts[{self.index}] ({self.kind} {self.name!r})"

    def enclosed(self, p: np.ndarray) -> np.ndarray:
        """True where points (N, 3) lie inside this internal's solid (tubes analytically, closed meshes by ray
        parity); always False for open internals."""
        if not self.closed:
            return np.zeros(len(p), bool)
        if self.tubes is not None:
            inside = np.zeros(len(p), bool)
            for y, z, x0, x1, r in self.tubes:
                inside |= (p[:, 0] >= x0) & (p[:, 0] <= x1) & (np.hypot(p[:, 1] - y, p[:, 2] - z) < r)
            return inside
        from workbench.build.geometry import _mesh_enclosed

        lo, hi = self.mesh.bounds
        cand = np.flatnonzero(np.all((p >= lo) & (p <= hi), axis=1))
        out = np.zeros(len(p), bool)
        if len(cand):
            out[cand] = _mesh_enclosed(p[cand], np.asarray(self.mesh.triangles))
        return out


@dataclass
class Internals:
    """The internals of one hopper: the engine meshes, the fill's clearance query, result.json's block."""

    items: list[Internal]
    clearance_m: float
    #: the hopper's :class:`dem.sector.Sector` (None: the full hopper) and the reach [m] within which the engine
    #: keeps an internal's triangles near the wedge
    sector: Any = None
    sector_reach_m: float = 0.0

    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self):
        return iter(self.items)

    def clear(self, points, clearance) -> np.ndarray:
        """True where a point (N, 3) [m] is at least ``clearance`` [m] (scalar or (N,)) from every internal's
        triangles and not inside a closed internal."""
        p = np.asarray(points, float).reshape(-1, 3)
        c = np.broadcast_to(np.asarray(clearance, float), (len(p),))
        ok = np.ones(len(p), bool)
        reach = float(c.max()) if len(c) else 0.0
        for it in self.items:
            lo, hi = it.mesh.bounds
            near = np.all((p >= lo - reach) & (p <= hi + reach), axis=1)
            idx = np.flatnonzero(near & ok)
            if not len(idx):
                continue
            d = near_distance(p[idx], np.asarray(it.mesh.triangles), reach)
            bad = (d < c[idx]) | it.enclosed(p[idx])
            ok[idx[bad]] = False
        return ok

    def engine_meshes(self, material: int = 1) -> list:
        """:class:`dem.walls.Mesh` objects, one per internal (names ``insert<i>_<name>``); in a sector only the
        triangles within ``sector_reach_m`` of the wedge (an internal with none there is left out)."""
        from dem import Mesh

        out = []
        for it in self.items:
            m = it.mesh
            if self.sector is not None:
                from dem.sector import triangles_near_wedge

                keep = triangles_near_wedge(m.vertices, m.faces, self.sector, self.sector_reach_m)
                if not keep.any():
                    continue
                m = trimesh.Trimesh(vertices=m.vertices.copy(), faces=m.faces[keep].copy(), process=True,
                                    validate=False)
            out.append(Mesh.from_trimesh(m, material=material, name=f"insert{it.index}_{it.name}",
                                         one_sided=it.one_sided))
        return out

    def combined(self) -> trimesh.Trimesh:
        """All internals as one mesh (for internals.stl, the renders and the VTK export)."""
        return trimesh.util.concatenate([it.mesh for it in self.items])

    def levels(self) -> list[float]:
        """Heights [m] of every insert and tube row (uniformity sections), sorted, without repeats."""
        return sorted({round(float(z), 9) for it in self.items for z in it.levels_m})

    def to_info(self) -> list[dict]:
        """result.json's ``inserts`` block: per internal its kind, name, sidedness and numbers."""
        return [dict(index=it.index, kind=it.kind, name=it.name, one_sided=it.one_sided, closed=it.closed,
                     attached=it.attached, levels_m=[float(z) for z in it.levels_m], triangles=int(len(it.mesh.faces)),
                     **it.info) for it in self.items]

    def solid_volume_below(self, z_m: float) -> float:
        """Volume [m^3] the closed internals take from the hopper below height ``z_m`` (per period for the slab,
        per sector in a sector): tubes whose axis is below it, closed meshes whose centre is (whole volumes: a
        bed's top cuts few)."""
        vol = 0.0
        for it in self.items:
            v = it.info.get("solid_volume_m3", 0.0)
            if not v:
                continue
            if it.tubes is not None:
                vol += v * float(np.mean(it.tubes[:, 1] < z_m))
            elif it.mesh.centroid[2] < z_m:
                vol += v
        return float(vol) / (self.sector.n if self.sector is not None else 1)


# ------------------------------------------------------------------------------------------------ builders
@dataclass
class _Frame:
    """What the builders need of a hopper."""

    hopper: Any
    dmax: float
    x_lo: float          # x extent of the walls (the slab's overhang included)
    x_hi: float
    slab: bool
    shape: str
    segments: int


def _frame(hopper, dmax: float) -> _Frame:
    """The builders' view of ``hopper``; a sector hopper is seen whole (its walls are rotationally symmetric, and
    the internals are built and checked in the full hopper: ``inside`` without the cut planes)."""
    if getattr(hopper, "sector_n", 1) > 1:
        import copy

        full = copy.copy(hopper)
        full.sector_n, full.internals = 1, None
        # the box of the whole hopper (the sector's is the wedge's): the rim's distance from the axis all round
        R = float(np.hypot(*(hopper.walls.vertices[:, :2] - hopper.axis_xy).T).max())
        ax, ay = hopper.axis_xy
        m = float(hopper.axis_xy[0] - hopper.box_lo[0]) if hopper.box_lo[0] < ax else 0.0
        full.box_lo = np.array([ax - R - m, ay - R - m, hopper.box_lo[2]])
        full.box_hi = np.array([ax + R + m, ay + R + m, hopper.box_hi[2]])
        hopper = full
    lo, hi = hopper.walls.bounds
    slab = bool(hopper.periodic[0])
    n = hopper._segments if hopper._segments else 96
    return _Frame(hopper, dmax, float(lo[0]), float(hi[0]), slab, hopper.shape, int(n))


def _inside_walls(fr: _Frame, pts, clearance) -> np.ndarray:
    return fr.hopper.inside(pts, clearance)


def _cone_insert(fr: _Frame, ins: dict, i: int, name: str) -> Internal:
    from workbench.build.geometry import _ring, _ring_band

    h = fr.hopper
    ax, ay = h.axis_xy
    zb, rb, rt = ins["z_bottom_m"], 0.5 * ins["bottom_diameter_m"], 0.5 * ins["top_diameter_m"]
    a = math.radians(ins["half_angle_deg"])
    height = (rt - rb) / math.tan(a)
    zt = zb + height
    if fr.slab:
        x0, x1 = fr.x_lo, fr.x_hi
        tris = []
        for sgn in (-1.0, 1.0):
            pb, pt = (ay + sgn * rb, zb), (ay + sgn * rt, zt)
            tris += [((x0, pb[0], pb[1]), (x1, pb[0], pb[1]), (x1, pt[0], pt[1])),
                     ((x0, pb[0], pb[1]), (x1, pt[0], pt[1]), (x0, pt[0], pt[1]))]
        m = _soup(tris)
        D = h._depth
        enclosed = 0.5 * (2 * rb + 2 * rt) * height * D            # trapezoid x depth, per period
        area = 2.0 * math.hypot(rt - rb, height) * D
        shape = "two plates (slab)"
    else:
        shape_ = "square" if fr.shape == "square" else "circle"
        n = 4 if shape_ == "square" else fr.segments
        r0, r1 = _ring(shape_, rb, n, ax, ay, zb), _ring(shape_, rt, n, ax, ay, zt)
        m = _soup(_ring_band(r0, r1))
        if shape_ == "square":
            A0, A1 = (2 * rb) ** 2, (2 * rt) ** 2
        else:
            A0, A1 = (0.5 * n * rb * rb * math.sin(2 * math.pi / n), 0.5 * n * rt * rt * math.sin(2 * math.pi / n))
        enclosed = height / 3.0 * (A0 + A1 + math.sqrt(A0 * A1))   # frustum of the tessellated section
        area = float(m.area)
        shape = "inverted pyramid" if shape_ == "square" else f"inverted cone ({n} segments)"
    info = {"shape": shape, "z_bottom_m": float(zb), "z_top_m": float(zt), "height_m": float(height),
            "enclosed_volume_m3": float(enclosed), "surface_area_m2": float(area), "solid_volume_m3": 0.0}
    return Internal(i, "cone_insert", name, m, one_sided=False, closed=False, attached=False,
                    levels_m=[zb, zt], info=info)


def _plate_outline(fr: _Frame, C: np.ndarray, eu: np.ndarray, ev: np.ndarray, gap: float, field_: str,
                   z_value: float) -> np.ndarray:
    """Counter-clockwise outline (k, 2) in plate coordinates (u along eu, v along ev) of the plate inside the
    walls less ``gap``."""
    h = fr.hopper
    if not _inside_walls(fr, C[None, :], gap)[0]:
        raise _gerr(field_, f"{field_} = {z_value!r}: the plate's centre (on the hopper axis) is not inside the "
                            f"hopper; allowed: {gap:.3g} < z < {h.top_z_m - gap:.4g} m", z_value)
    span = float(np.linalg.norm(h.box_hi - h.box_lo))
    if fr.slab:
        dirs = np.array([ev, -ev])
        t = _bisect(lambda tt: _inside_walls(fr, C + tt[:, None] * dirs, gap), np.zeros(2), np.full(2, span))
        u0, u1 = fr.x_lo - h.axis_xy[0], fr.x_hi - h.axis_xy[0]
        return np.array([[u0, -t[1]], [u1, -t[1]], [u1, t[0]], [u0, t[0]]])
    K = 96
    ang = 2 * np.pi * np.arange(K) / K
    d2 = np.column_stack([np.cos(ang), np.sin(ang)])
    dirs = d2[:, :1] * eu + d2[:, 1:] * ev
    t = _bisect(lambda tt: _inside_walls(fr, C + tt[:, None] * dirs, gap), np.zeros(K), np.full(K, span))
    poly = d2 * t[:, None]
    from scipy.spatial import ConvexHull

    hull = ConvexHull(poly)
    return poly[hull.vertices]        # counter-clockwise for 2-D input


def _baffle(fr: _Frame, ins: dict, i: int, name: str) -> Internal:
    h = fr.hopper
    ax, ay = h.axis_xy
    where = f"inserts[{i}]"
    th = math.radians(ins["tilt_deg"])
    C = np.array([ax, ay, ins["z_m"]])
    eu = np.array([1.0, 0.0, 0.0])
    ev = np.array([0.0, math.cos(th), math.sin(th)])
    gap = ATTACH_GAP_FRACTION * fr.dmax
    outline = _plate_outline(fr, C, eu, ev, gap, f"{where}.z_m", ins["z_m"])
    holes_d = ins.get("hole_diameter_m")
    pattern = ins["pattern"]
    tris2: list = []
    hole_centres = []
    pitch = None
    if holes_d:
        pitch = ins.get("pitch_m") or perforation_pitch(pattern, holes_d, ins["open_area_fraction"])
        if fr.slab:   # the pattern must repeat with the period: a whole number of pitches per depth
            D = h._depth
            pitch = D / max(1, round(D / pitch))
            if pitch <= holes_d:
                raise _gerr(f"{where}.hole_diameter_m", f"{where}.hole_diameter_m = {holes_d!r}: with the pitch "
                            f"fitted to the slab's depth ({pitch:.4g} m) the holes touch; allowed: hole_diameter_m "
                            f"< {pitch:.4g} m", holes_d)
        pu = pitch
        pv = pitch if pattern == "square" else pitch * math.sqrt(3.0) / 2.0
        r = 0.5 * holes_d
        nh = ins["hole_segments"]
        if pattern == "square":
            cell = 0.5 * pitch * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
            phase = math.pi / 4
        else:
            ca = np.pi / 6 + np.pi / 3 * np.arange(6)
            cell = (pitch / math.sqrt(3.0)) * np.column_stack([np.cos(ca), np.sin(ca)])
            phase = math.pi / 6
        # hole centres: u = (k + 1/2) pu from the period start in the slab, k pu from the axis elsewhere
        u_ref = (0.5 * pu - ax) if fr.slab else 0.0
        if fr.slab:   # whole cells one pitch beyond the overhang: the part a bead near the seam feels repeats
            u0 = u_ref + (math.floor((outline[0, 0] - pu - u_ref) / pu + 0.5) - 0.5) * pu
            u1 = u_ref + (math.ceil((outline[1, 0] + pu - u_ref) / pu - 0.5) + 0.5) * pu
            outline = outline.copy()
            outline[[0, 3], 0], outline[[1, 2], 0] = u0, u1
        umin, vmin = outline.min(axis=0)
        umax, vmax = outline.max(axis=0)
        jlo, jhi = int(math.floor(vmin / pv)) - 1, int(math.ceil(vmax / pv)) + 1
        for j in range(jlo, jhi + 1):
            shift = 0.5 * pu if (pattern == "hexagonal" and j % 2) else 0.0
            klo = int(math.floor((umin - u_ref - shift) / pu)) - 1
            khi = int(math.ceil((umax - u_ref - shift) / pu)) + 1
            for k in range(klo, khi + 1):
                c = np.array([u_ref + shift + k * pu, j * pv])
                poly = cell + c
                full = _inside_convex(poly, outline).all()
                if full:
                    tris2 += _annulus(poly, c, r, nh, phase)
                    hole_centres.append(c)
                    continue
                cp = _clip_convex(poly, outline)
                if len(cp) < 3 or abs(_area(cp)) < 1e-18:
                    continue
                hv = c + r * np.column_stack([np.cos(phase + 2 * np.pi * np.arange(nh) / nh),
                                              np.sin(phase + 2 * np.pi * np.arange(nh) / nh)])
                if _inside_convex(hv, cp, 0.05 * r).all():
                    tris2 += _annulus(cp, c, r, nh, phase)
                    hole_centres.append(c)
                else:
                    tris2 += _fan2(cp)
        hole_area = 0.5 * nh * r * r * math.sin(2 * math.pi / nh)
    else:
        tris2 = _fan2(outline)
        hole_area = 0.0
    T = np.asarray(tris2, float)                    # (t, 3, 2)
    P3 = C + T[..., :1] * eu + T[..., 1:] * ev
    m = _soup(P3)
    hc = np.array(hole_centres).reshape(-1, 2)
    if fr.slab:       # per period: holes whose centres are in one period, the period's plate area
        D = h._depth
        x = hc[:, 0] + ax
        n_holes = int(np.count_nonzero((x >= 0.0) & (x < D - 1e-12)))
        plate_area = D * float(outline[:, 1].max() - outline[:, 1].min())
    else:
        n_holes = len(hc)
        plate_area = abs(_area(outline))
    open_frac = n_holes * hole_area / plate_area if plate_area > 0 else 0.0
    info = {"z_m": float(ins["z_m"]), "tilt_deg": float(ins["tilt_deg"]), "pattern": pattern if holes_d else None,
            "hole_diameter_m": holes_d, "pitch_used_m": pitch, "n_holes": n_holes, "n_holes_mesh": int(len(hc)),
            "hole_area_m2": float(hole_area), "mesh_outline_area_m2": float(abs(_area(outline))),
            "plate_area_m2": float(plate_area), "open_area_m2": float(n_holes * hole_area),
            "open_area_fraction": float(open_frac),
            "pattern_open_area_fraction": (pattern_open_fraction(pattern, holes_d, pitch) if holes_d else 0.0),
            "edge_gap_m": float(gap), "solid_volume_m3": 0.0,
            "per_period": bool(fr.slab)}
    v = outline[:, 1]
    lv = [float(ins["z_m"] + math.sin(th) * vv) for vv in (v.min(), v.max())]
    info["z_range_m"] = [min(lv), max(lv)]
    return Internal(i, "baffle", name, m, one_sided=False, closed=False, attached=True,
                    levels_m=[float(ins["z_m"])], info=info)


def _tube_mesh(y: float, z: float, x0: float, x1: float, r: float, n: int, caps: bool) -> list:
    """Triangles of a tube along x (vertices on the circle), normals outwards, optionally capped."""
    a = 0.5 * np.pi + np.pi / n + 2 * np.pi * np.arange(n) / n   # a face on top (a bead rests on a face, not a ridge)
    ring = np.column_stack([np.cos(a), np.sin(a)]) * r + (y, z)
    A = np.column_stack([np.full(n, x0), ring])
    B = np.column_stack([np.full(n, x1), ring])
    tris = []
    for k in range(n):
        j = (k + 1) % n
        # outward normal: (x1 - x0) x (ring_j - ring_k) points away from the axis for counter-clockwise (y, z)
        tris += [(A[k], A[j], B[j]), (A[k], B[j], B[k])]
    if caps:
        ca, cb = np.array([x0, y, z]), np.array([x1, y, z])
        for k in range(n):
            j = (k + 1) % n
            tris += [(ca, A[j], A[k]), (cb, B[k], B[j])]
    return tris


def _tube_bank(fr: _Frame, ins: dict, i: int, name: str) -> Internal:
    h = fr.hopper
    ax, ay = h.axis_xy
    where = f"inserts[{i}]"
    R = 0.5 * ins["tube_diameter_m"]
    n = ins["segments"]
    hp, vp = ins["horizontal_pitch_m"], ins["vertical_pitch_m"]
    clear = CLEARANCE_DIAMETERS * fr.dmax
    gap = ATTACH_GAP_FRACTION * fr.dmax
    span = float(np.linalg.norm(h.box_hi - h.box_lo))
    ring = np.column_stack([np.cos(2 * np.pi * np.arange(32) / 32), np.sin(2 * np.pi * np.arange(32) / 32)])
    kmax = int(math.ceil(span / hp)) + 1
    tubes, tris, levels, per_row = [], [], [], []
    for j in range(ins["rows"]):
        z = ins["first_row_z_m"] + j * vp
        shift = 0.5 * hp if (ins["layout"] == "staggered" and j % 2) else 0.0
        ys = ay + shift + hp * np.arange(-kmax, kmax + 1)
        kept = 0
        for y in ys:
            sec = np.column_stack([np.full(32, ax), y + R * ring[:, 0], z + R * ring[:, 1]])
            if not _inside_walls(fr, sec, clear).all():
                continue
            if fr.slab:
                x0, x1 = fr.x_lo, fr.x_hi
            else:   # reach the walls at both ends with the edge gap
                cap = lambda xx: np.column_stack([np.repeat(xx, 32), np.tile(y + R * ring[:, 0], len(xx)),  # noqa: E731
                                                  np.tile(z + R * ring[:, 1], len(xx))])
                ends = []
                for sgn in (1.0, -1.0):
                    def ok(tt, sgn=sgn):
                        return _inside_walls(fr, cap(ax + sgn * tt), gap).reshape(len(tt), 32).all(axis=1)
                    ends.append(float(_bisect(ok, np.zeros(1), np.full(1, span))[0]))
                x1, x0 = ax + ends[0], ax - ends[1]
                if x1 - x0 < 2 * R:
                    continue
            tubes.append((y, z, x0, x1, R))
            tris += _tube_mesh(y, z, x0, x1, R, n, caps=not fr.slab)
            kept += 1
        if not kept:
            raise _gerr(f"{where}.first_row_z_m", f"{where} (tube_bank {name!r}): row {j} at z = {z:.4g} m holds "
                        f"no tube of diameter {2 * R:.4g} m keeping one particle diameter ({clear:.4g} m) from the "
                        f"walls; allowed: rows inside the hopper (0 < z < {h.top_z_m:.4g} m) where the section is "
                        f"wider than {2 * R + 2 * clear:.4g} m", ins["first_row_z_m"])
        levels.append(z)
        per_row.append(kept)
    tb = np.array(tubes, float)
    m = _soup(tris)
    apo = 0.5 * n * R * R * math.sin(2 * math.pi / n)    # polygon area of the tube section
    if fr.slab:
        solid = len(tb) * apo * h._depth
    else:
        solid = float(np.sum((tb[:, 3] - tb[:, 2]) * apo))
    info = {"tube_diameter_m": float(2 * R), "layout": ins["layout"], "rows": int(ins["rows"]),
            "tubes_per_row": per_row, "tube_y_m": [float(t[0]) for t in tb], "tube_z_m": [float(t[1]) for t in tb],
            "tube_x_range_m": [[float(t[2]), float(t[3])] for t in tb], "solid_volume_m3": float(solid),
            "per_period": bool(fr.slab)}
    return Internal(i, "tube_bank", name, m, one_sided=True, closed=True, attached=not fr.slab,
                    levels_m=levels, tubes=tb, info=info)


def _user_mesh(fr: _Frame, ins: dict, i: int, name: str) -> Internal:
    where = f"inserts[{i}].mesh_file"
    path = ins["mesh_file"]
    try:
        m = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for bad files
        raise _gerr(where, f"{where} = {path!r} could not be read as a mesh ({exc}); allowed: an STL, OBJ or PLY "
                           "triangle mesh", path) from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise _gerr(where, f"{where} = {path!r} has no triangles; allowed: an STL, OBJ or PLY triangle mesh", path)
    V = np.asarray(m.vertices, float) * float(ins["mesh_units"]) + np.asarray(ins["offset_m"], float)
    m = _mesh(V, np.asarray(m.faces))
    if ins["closed"] and not m.is_watertight:
        raise _gerr(f"inserts[{i}].closed", f"inserts[{i}].closed = true but the mesh {path!r} is not watertight "
                    "(it has open edges); allowed: false for an open mesh", True)
    vol = float(abs(m.volume)) if ins["closed"] else 0.0
    lo, hi = m.bounds
    info = {"mesh_file": path, "bounds_m": [lo.tolist(), hi.tolist()], "surface_area_m2": float(m.area),
            "solid_volume_m3": vol}
    return Internal(i, "mesh", name, m, one_sided=False, closed=bool(ins["closed"]), attached=False,
                    levels_m=[float(0.5 * (lo[2] + hi[2]))], info=info)


_BUILDERS = {"cone_insert": _cone_insert, "baffle": _baffle, "tube_bank": _tube_bank, "mesh": _user_mesh}


def _check_clearances(fr: _Frame, items: list[Internal]) -> None:
    """Free-standing internals keep CLEARANCE_DIAMETERS from the walls; attached ones stay inside the walls;
    every pair keeps CLEARANCE_DIAMETERS. Raises GeometryError naming both parts."""
    h = fr.hopper
    clear = CLEARANCE_DIAMETERS * fr.dmax
    step = max(0.5 * fr.dmax, 1e-4)
    pts = {it.index: _sample_points(it.mesh, step) for it in items}
    if fr.slab:   # the overhang beyond the period repeats the period: judge the period only
        for k, p in pts.items():
            pts[k] = p[(p[:, 0] >= 0.0) & (p[:, 0] <= h._depth)]
    for it in items:
        p = pts[it.index]
        need = 0.5 * ATTACH_GAP_FRACTION * fr.dmax if it.attached else clear
        ok = _inside_walls(fr, p, need)
        if not ok.all():
            bad = p[~ok]
            inside0 = _inside_walls(fr, bad, 0.0)
            dist = h.wall_distance(bad[inside0]) if inside0.any() else np.array([])
            how = (f"comes within {float(dist.min()):.4g} m of them" if len(dist) and inside0.all()
                   else "crosses them or reaches above the rim")
            zb = bad[:, 2]
            raise _gerr(f"inserts[{it.index}]", f"{it.label} and the hopper walls: the insert {how} (z = "
                        f"{zb.min():.4g} .. {zb.max():.4g} m); allowed: at least {need:.4g} m ("
                        + ("the edge gap" if it.attached else "one particle diameter") + ") from the walls")
    for a in range(len(items)):
        for b in range(a + 1, len(items)):
            A, B = items[a], items[b]
            d_ab = near_distance(pts[A.index], np.asarray(B.mesh.triangles), clear)
            d_ba = near_distance(pts[B.index], np.asarray(A.mesh.triangles), clear)
            inside = B.enclosed(pts[A.index]).any() or A.enclosed(pts[B.index]).any()
            dmin = float(min(d_ab.min(), d_ba.min()))
            if dmin < clear or inside:
                pa = pts[A.index][np.argmin(d_ab)] if d_ab.min() <= d_ba.min() else pts[B.index][np.argmin(d_ba)]
                what = ("one lies inside the other" if inside and dmin >= clear else
                        f"they come within {dmin:.4g} m of each other near (x, y, z) = "
                        f"({pa[0]:.4g}, {pa[1]:.4g}, {pa[2]:.4g}) m")
                raise _gerr(f"inserts[{B.index}]", f"{A.label} and {B.label} overlap: {what}; allowed: at least "
                            f"{clear:.4g} m (one particle diameter) between internals")


def sector_symmetry_defect(mesh, sector, tol: float):
    """How far ``mesh`` (a trimesh) is from mapping onto itself under the rotation by one sector angle about the
    sector's axis (:class:`dem.sector.Sector`): every vertex and face centroid is rotated and its distance [m] to
    the unrotated mesh measured. None when each lies within ``tol`` [m]; else (distance [m], or inf when more than
    10 tol; the worst point (3,) [m] before the rotation). Used for the internals (:func:`check_sector_symmetry`)
    and the hopper's own walls and valve (:func:`workbench.build.geometry.build_hopper`)."""
    pts = np.vstack([mesh.vertices, mesh.triangles_center])
    d = near_distance(sector.rotate(pts, 1), np.asarray(mesh.triangles), 10.0 * tol)
    if np.all(d <= tol):
        return None
    k = int(np.argmax(d))
    return float(d[k]), pts[k]


def check_sector_symmetry(items: Sequence[Internal], sector, dmax: float, sector_deg: float | None = None) -> None:
    """GeometryError unless every internal maps onto itself under the rotation by the sector angle about the
    sector's axis (:func:`sector_symmetry_defect` with a tolerance of :data:`SECTOR_SYMMETRY_TOL_DIAMETERS` x
    ``dmax`` [m]). The error names the insert, the sector angle and the worst point."""
    tol = SECTOR_SYMMETRY_TOL_DIAMETERS * dmax
    deg = 360.0 / sector.n if sector_deg is None else float(sector_deg)
    for it in items:
        bad = sector_symmetry_defect(it.mesh, sector, tol)
        if bad is None:
            continue
        dist, p = bad
        far = f"{dist:.4g} m" if np.isfinite(dist) else f"more than {10.0 * tol:.3g} m"
        raise _gerr(f"inserts[{it.index}]",
                    f"{it.label} does not repeat in every sector of geometry.sector_deg = {deg:g}: rotated by "
                    f"{deg:g} deg about the hopper axis, its point ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m lands "
                    f"{far} from the insert. A sector simulates 1/{sector.n} of a rotationally symmetric hopper "
                    "(the other sectors are rotated copies of it), so each insert must be symmetric under that "
                    "rotation; allowed: coaxial inserts (cone_insert, a horizontal baffle that is solid or whose "
                    "whole holes repeat: a square lattice for 90/180 deg, hexagonal for 60/120/180 deg), or the "
                    "full hopper (remove geometry.sector_deg)")


def build_internals(hopper, inserts: Sequence[dict], dmax: float | None) -> Internals | None:
    """The internals of ``hopper`` from canonical ``[[inserts]]`` tables; None when there are none.

    ``dmax``: the largest particle diameter [m] (the clearance unit); without it (a geometry-only build) the
    clearance checks use 1 mm. Raises :class:`~workbench.build.geometry.GeometryError` naming the insert (and the
    part it overlaps)."""
    if not inserts:
        return None
    dm = float(dmax) if dmax else 1e-3
    fr = _frame(hopper, dm)
    items = []
    for i, ins in enumerate(inserts):
        name = ins.get("name") or f"{ins['kind']}_{i}"
        items.append(_BUILDERS[ins["kind"]](fr, ins, i, name))
    _check_clearances(fr, items)
    sector = hopper.sector() if getattr(hopper, "sector_n", 1) > 1 else None
    if sector is not None:
        check_sector_symmetry(items, sector, dm, (hopper.info or {}).get("sector_deg"))
    # the engine's reach near the wedge: as the walls' (geometry.build_hopper: two largest diameters)
    return Internals(items, CLEARANCE_DIAMETERS * dm, sector=sector, sector_reach_m=2.0 * dm)
