"""Hopper geometry: wall and valve meshes (trimesh, exportable to STL) plus analytic queries.

Conventions (docs/ARCHITECTURE.md): SI units, z up, the outlet plane is z = 0 and the hopper axis is vertical
through ``(axis_x_m, axis_y_m)``. The top footprint of every built-in hopper starts at x = y = 0 (LIGGGHTS-deck
style, like ``shared/reference/liggghts/make_wedge_stl.py``):

- ``wedge``: quasi-3D slab, periodic in x over ``[0, depth_m]``, width along y over ``[0, top_width_m]``,
  axis ``(depth/2, width/2)``. Its two walls (inclined + vertical) overhang the periodic box in x by
  ``x_overhang_m`` on each side (default: one particle diameter) so a particle near the periodic boundary
  always sees the face. With ``depth_walls = "plates"`` (the lab's slab, issue 18) x is not periodic: two flat
  plates at x = 0 and x = depth_m (meshes ``plate_front``/``plate_back`` in :attr:`Hopper.plates`, normals
  into the slab, from the box bottom to the top rim) close it, and ``info["depth_walls"]`` says so
  (``info["periodic_depth_m"]`` stays the slab's depth, the length of its slot).
- ``pyramid`` / ``bin_square``: square cross-section, side ``top_width_m``, axis ``(W/2, W/2)``.
- ``cone`` / ``bin_cylinder``: circular cross-section tessellated with ``segments`` vertices on the true circle,
  axis ``(W/2, W/2)``.
- ``mesh``: an STL/OBJ/PLY file (``trimesh.load``), scaled to metres and moved down by ``outlet_z_m``; x and y
  are kept; the axis is the centre of the mesh's vertices on the outlet plane.

Each built-in hopper = a converging section (half angle from the vertical; 90 deg = flat bottom with the outlet
hole in it) + an optional vertical bin of ``bin_height_m`` + a removable valve: a flat plate at z = 0 under the
outlet, slightly larger than the outlet (exactly the outlet for a flat bottom, where a larger plate would lie
on the bottom).

Mesh orientation: every face is wound counter-clockwise seen from inside, i.e. its right-hand normal points INTO
the hopper, towards the particles (the valve's normal points up, +z). Tested in tests/test_geometry.py.

Queries (analytic for the built-in kinds; brute-force numpy on the triangles for ``mesh`` since trimesh's ray
and proximity queries need rtree, which this project does not depend on):

- :meth:`Hopper.inside` - inside the hopper volume with a clearance from every wall, above the valve (z >=
  clearance) and below the top rim (z <= top - clearance). It is tested against the tessellated facets (not
  the ideal circle) and is conservative near the edges between facets.
- :meth:`Hopper.wall_distance` - distance to the nearest wall (valve excluded; outlet and top openings are
  not walls).
- :meth:`Hopper.cross_section_width`, :meth:`Hopper.cross_section_area`, :meth:`Hopper.volume_between`.

Errors are :class:`GeometryError` (a ``ValueError``) naming the field, the value and the allowed range;
:func:`check_geometry` runs every check (including those that need the particle diameter) before a run.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import trimesh

from workbench.case import Case, CaseError, resolve_geometry, sector_count
from workbench.store.runfolder import atomic_output
from workbench.build.errors import GeometryError
from workbench.build.mesh_walls import (_load_mesh, _mesh_distance, _mesh_enclosed, _mesh_section, _orient_inward,
                                        check_mesh_against_metadata, mesh_openings)  # noqa: F401 (re-exported)

__all__ = ["GeometryError", "Hopper", "build_hopper", "check_geometry", "geometry_problems",
           "OUTLET_KIND", "MIN_OUTLET_DIAMETERS"]

OUTLET_KIND = {"wedge": "slot", "pyramid": "square", "bin_square": "square", "cone": "circle",
               "bin_cylinder": "circle"}
SHAPE = {"wedge": "slot", "pyramid": "square", "bin_square": "square", "cone": "circle", "bin_cylinder": "circle"}
MIN_OUTLET_DIAMETERS = 3.0   # an outlet narrower than this many (largest) particle diameters is refused
#: a sector's chord of the outlet rim (outlet sin(180/n)) below this many particle diameters draws a warning: the
#: imposed n-fold symmetry near the axis biases the rate by more than 3% (benchmarks/sector_accuracy.py)
SECTOR_ACCURATE_CHORD_DIAMETERS = 5.0
VALVE_MARGIN_FRACTION = 0.05  # valve plate is larger than the outlet by this fraction of the outlet (>= 1 mm)


# ------------------------------------------------------------------------------------------------ checks
def _split_input(obj) -> tuple[dict, float | None, Path]:
    """(geometry dict (raw or canonical), largest particle diameter or None, base dir)."""
    if isinstance(obj, Case):
        return obj.geometry, obj.max_diameter_m, obj.base_dir
    if isinstance(obj, Mapping) and "geometry" in obj:
        p = obj.get("particles", {}) or {}
        d = p.get("diameter_m")
        dmax = d * (1.0 + p.get("diameter_spread", 0.0)) if isinstance(d, (int, float)) else None
        if dmax is not None and p.get("size_distribution", "uniform") != "uniform":
            try:   # a raw dict: the table path may be relative to an unknown case file (then no diameter check)
                from workbench.build.size_distribution import case_largest_diameter
                dmax = case_largest_diameter(p)
            except (KeyError, TypeError, ValueError):
                dmax = None
        return dict(obj["geometry"]), dmax, Path(".")
    if isinstance(obj, Mapping):
        return dict(obj), None, Path(".")
    raise TypeError(f"expected a Case, a case dict or a geometry dict, got {type(obj).__name__}")


def geometry_problems(g: Mapping[str, Any], max_diameter_m: float | None = None) -> list[tuple]:
    """Every problem of a canonical geometry dict as ``(dotted field, message, value)``; empty when fine."""
    out: list[tuple] = []
    kind = g["kind"]
    a = g.get("half_angle_deg")
    b = g.get("outlet_m")
    if a is not None and not (0.0 < a <= 90.0):
        out.append(("geometry.half_angle_deg", f"geometry.half_angle_deg = {a!r} is out of range; allowed: 0 < "
                                               f"half_angle_deg <= 90 (degrees from the vertical; 90 = flat bottom)", a))
    if kind != "mesh":
        w = g["top_width_m"]
        if b >= w:
            out.append(("geometry.outlet_m", f"geometry.outlet_m = {b!r} is not smaller than geometry.top_width_m = "
                                             f"{w!r}; allowed: 0 < outlet_m < top_width_m", b))
        if a is not None and a == 90.0 and g.get("bin_height_m", 0.0) <= 0.0:
            out.append(("geometry.bin_height_m", f"geometry.bin_height_m = {g.get('bin_height_m', 0.0)!r} with a flat "
                                                 f"bottom (half_angle_deg = 90) leaves no volume; allowed: > 0",
                        g.get("bin_height_m", 0.0)))
    if max_diameter_m is not None and b is not None:
        need = MIN_OUTLET_DIAMETERS * max_diameter_m
        if b < need:
            out.append(("geometry.outlet_m", f"geometry.outlet_m = {b!r} is narrower than {MIN_OUTLET_DIAMETERS:g} "
                                             f"particle diameters ({MIN_OUTLET_DIAMETERS:g} x {max_diameter_m:.4g} m); "
                                             f"allowed: outlet_m >= {need:.4g} m (or smaller particles)", b))
        n_sec = sector_count(g)
        need_arc = MIN_OUTLET_DIAMETERS * max_diameter_m
        if n_sec > 1 and b * math.sin(math.pi / n_sec) < need_arc * (1.0 - 1e-9):
            # the chord b sin(180/n) between a bead at the outlet rim and its image in the next sector: narrower than
            # an outlet may be, the beads near the axis see their own images and the imposed n-fold symmetry
            # arches the outlet (benchmarks/sector_accuracy.py: a 30 deg cone, b = 6 d, n = 8 jammed)
            n_max = int(math.floor(math.pi / math.asin(need_arc / b) + 1e-9)) if need_arc < b else 1
            allowed = (f"sector_deg >= {360.0 / n_max:.6g} (n <= {n_max})" if n_max >= 2
                       else "no sector (a larger outlet)")
            out.append(("geometry.sector_deg", f"geometry.sector_deg = {g['sector_deg']!r} is too thin: its share of "
                                               f"the outlet rim, the chord outlet_m sin(180/n) = "
                                               f"{b * math.sin(math.pi / n_sec):.4g} m, is narrower than "
                                               f"{MIN_OUTLET_DIAMETERS:g} particle diameters ({need_arc:.4g} m): beads "
                                               f"near the axis would see their own rotated images; allowed: {allowed}",
                        g["sector_deg"]))
        if kind == "wedge" and g["depth_m"] <= max_diameter_m:
            out.append(("geometry.depth_m", f"geometry.depth_m = {g['depth_m']!r} is not larger than the largest "
                                            f"particle diameter {max_diameter_m:.4g} m (a particle would touch its own "
                                            f"periodic image); allowed: depth_m > {max_diameter_m:.4g} m", g["depth_m"]))
    return out


def check_geometry(case) -> dict:
    """Check a case's geometry before any simulation; return the canonical geometry dict.

    Accepts a :class:`~workbench.case.Case`, a raw case dict (with ``geometry`` and ``particles``) or a geometry
    dict (then the checks that need the particle diameter are skipped). Raises :class:`GeometryError` naming
    the field, its value and the allowed range: outlet not smaller than the top, half angle outside (0, 90],
    flat bottom without a bin, outlet narrower than 3 particle diameters, wedge depth not above one diameter,
    mesh file that does not load or has no faces.
    """
    graw, dmax, base = _split_input(case)
    if isinstance(case, Case):
        g = graw
    else:
        try:
            g = resolve_geometry(graw, base)
        except CaseError as exc:  # schema problems of a raw geometry dict are geometry problems here
            raise GeometryError([(k, m, v) for (k, m), v in zip(exc.errors, exc.values)]) from None
    problems = geometry_problems(g, dmax)
    if g["kind"] == "mesh" and not problems:
        try:
            _load_mesh(g)
        except GeometryError as exc:
            problems += exc.problems
    if problems:
        raise GeometryError(problems)
    return g


# -------------------------------------------------------------------------------------- 2-D profile math
def _seg_dist(px, pz, a, b):
    """Distance from points (px, pz) to the 2-D segment a-b."""
    ax, az = a
    bx, bz = b
    dx, dz = bx - ax, bz - az
    L2 = dx * dx + dz * dz
    if L2 == 0.0:
        return np.hypot(px - ax, pz - az)
    t = np.clip(((px - ax) * dx + (pz - az) * dz) / L2, 0.0, 1.0)
    return np.hypot(px - (ax + t * dx), pz - (az + t * dz))


@dataclass(frozen=True)
class _Profile:
    """Half-width s of the wall as a function of z: s0 at z = 0, linear to sT at zc, then sT up to H."""

    s0: float
    sT: float
    zc: float
    H: float

    def half_width(self, z):
        z = np.asarray(z, float)
        if self.zc <= 0.0:
            return np.full_like(z, self.sT)
        return np.where(z < self.zc, self.s0 + (self.sT - self.s0) * np.clip(z, 0, None) / self.zc, self.sT)

    def distance(self, s, z):
        d = _seg_dist(s, z, (self.s0, 0.0), (self.sT, self.zc))
        if self.H > self.zc:
            d = np.minimum(d, _seg_dist(s, z, (self.sT, self.zc), (self.sT, self.H)))
        return d

    def scaled(self, c: float) -> "_Profile":
        return _Profile(self.s0 * c, self.sT * c, self.zc, self.H)


# ------------------------------------------------------------------------------------------------ Hopper
@dataclass
class Hopper:
    """A hopper: wall and valve meshes, the simulation box and analytic queries.

    Fields: ``walls`` (open at the outlet and the top; normals into the hopper), ``valve`` (plate at z = 0,
    normal +z), ``periodic`` (3 bools), ``box_lo``/``box_hi`` (3,) m: the domain (periodic axes exactly one
    period; a particle below ``box_lo[2]`` has exited), ``axis_xy`` (2,) m, ``info`` (the ``geometry`` block of
    result.json), ``kind``.
    """

    kind: str
    walls: trimesh.Trimesh
    valve: trimesh.Trimesh
    periodic: tuple[bool, bool, bool]
    box_lo: np.ndarray
    box_hi: np.ndarray
    axis_xy: np.ndarray
    info: dict
    top_z_m: float
    _profile: _Profile | None = field(default=None, repr=False)
    _segments: int = field(default=0, repr=False)
    _depth: float | None = field(default=None, repr=False)
    _tri: np.ndarray | None = field(default=None, repr=False)
    #: problems found that do not stop a run (a mesh with holes), one sentence each
    warnings: list = field(default_factory=list)
    #: mesh only: the outlet opening measured from the mesh [m] (``info['outlet_m']`` is the case's value)
    outlet_measured_m: float | None = None
    #: the case's ``[[inserts]]`` (:class:`workbench.build.internals.Internals`) or None
    internals: Any = None

    def free(self, points, clearance=0.0) -> np.ndarray:
        """:meth:`inside` and, with internals, at least ``clearance`` (m, scalar or (N,)) from every internal and
        not inside a closed one: where the fill may put a particle centre."""
        ok = self.inside(points, clearance)
        if self.internals is not None and ok.any():
            idx = np.flatnonzero(ok)
            c = np.broadcast_to(np.asarray(clearance, dtype=float), (len(ok),))[idx]
            ok[idx] = self.internals.clear(self._pts(points)[idx], c)
        return ok

    #: n of ``geometry.sector_deg`` (1 = the full hopper): the meshes, box, volumes, areas and ``inside`` are
    #: those of the sector 0 <= phi < 360/n deg about the axis (phi from +x); ``walls``/``valve`` keep the
    #: triangles within reach of it (dem.sector.triangles_near_wedge)
    sector_n: int = 1

    def sector(self):
        """The :class:`dem.sector.Sector` of this hopper (None for the full hopper)."""
        if self.sector_n <= 1:
            return None
        from dem.sector import Sector

        return Sector(self.sector_n, tuple(float(v) for v in self.axis_xy))

    def _in_sector(self, p, c):
        """Points inside the sector with clearance c from both cut planes (half-planes through the axis)."""
        th = 2.0 * math.pi / self.sector_n
        dx = p[:, 0] - self.axis_xy[0]
        dy = p[:, 1] - self.axis_xy[1]
        rho = np.hypot(dx, dy)
        cs, sn = math.cos(th), math.sin(th)
        cross1 = cs * dy - sn * dx
        inside = (dy >= 0.0) & (cross1 <= 0.0)
        d0 = np.where(dx > 0.0, dy, rho)
        d1 = np.where(dx * cs + dy * sn > 0.0, -cross1, rho)
        return inside & (np.minimum(d0, d1) >= c)

    #: wedge with ``depth_walls = "plates"``: [(name, trimesh)] of the front (x = 0) and back (x = depth) plates
    plates: list = field(default_factory=list)

    @property
    def depth_walls(self) -> str:
        """``"plates"`` when front and back plates close the slab, else ``"periodic"`` (every other kind too)."""
        return "plates" if self.plates else "periodic"

    # -- basics
    @property
    def shape(self) -> str:
        """Cross-section shape: slot | square | circle (mesh: its outlet_kind)."""
        return SHAPE.get(self.kind, self.info["outlet_kind"])

    def _s(self, points):
        """Lateral coordinate of the 2-D profile: |y - ay| (slot), max(|dx|, |dy|) (square), radius (circle)."""
        dx = points[:, 0] - self.axis_xy[0]
        dy = points[:, 1] - self.axis_xy[1]
        if self.kind == "wedge":
            return np.abs(dy)
        if self.shape == "square":
            return np.maximum(np.abs(dx), np.abs(dy))
        # tessellated circle (vertices at angles 2 pi k / n): distance from the axis along the normal of the
        # facet the point faces, so the facets sit at the apothem profile (see _safe_profile)
        n = self._segments
        phi = np.mod(np.arctan2(dy, dx), 2.0 * np.pi / n)
        return np.hypot(dx, dy) * np.cos(phi - np.pi / n)

    def _safe_profile(self) -> _Profile:
        # the facets of the tessellated circle lie at the apothem R cos(pi/n) from the axis
        if self.shape == "circle":
            return self._profile.scaled(math.cos(math.pi / self._segments))
        return self._profile

    @staticmethod
    def _pts(points) -> np.ndarray:
        p = np.asarray(points, dtype=float)
        if p.ndim == 1:
            p = p[None, :]
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points: expected an (N, 3) array, got shape {np.shape(points)}")
        return p

    # -- queries
    def wall_distance(self, points) -> np.ndarray:
        """Distance (m) from each point to the nearest wall face (valve, outlet and top openings excluded).

        Analytic: the 2-D profile distance in the plane normal to the nearest facet (exact for the wedge and
        away from the edges of the pyramid's and the tessellated cone's facets, a lower bound near them);
        brute force over the triangles for ``mesh``."""
        p = self._pts(points)
        if self._tri is not None:
            return _mesh_distance(p, self._tri)
        prof = self._safe_profile()
        dist = prof.distance(self._s(p), p[:, 2])
        if self.plates:
            dist = np.minimum(dist, np.minimum(p[:, 0], self._depth - p[:, 0]))
        return dist

    def inside(self, points, clearance=0.0) -> np.ndarray:
        """True where a point is inside the hopper with at least ``clearance`` (m, scalar or (N,)) from every wall,
        above the valve (z >= clearance) and below the top rim (z <= top - clearance). x is free on a periodic
        axis. A sector: inside the sector too, ``clearance`` from both cut planes (so a particle placed there
        never touches a rotated image of another)."""
        p = self._pts(points)
        c = np.broadcast_to(np.asarray(clearance, dtype=float), (len(p),))
        z = p[:, 2]
        ok = (z >= c) & (z <= self.top_z_m - c)
        if self.sector_n > 1:
            ok &= self._in_sector(p, c)
        if self._tri is not None:
            idx = np.flatnonzero(ok)
            if len(idx):
                sub = p[idx]
                enc = _mesh_enclosed(sub, self._tri)
                idx2 = idx[enc]
                res = np.zeros(len(p), dtype=bool)
                if len(idx2):
                    res[idx2] = _mesh_distance(p[idx2], self._tri) >= c[idx2]
                return res
            return ok
        prof = self._safe_profile()
        s = self._s(p)
        ok &= s <= prof.half_width(z)
        ok &= prof.distance(s, z) >= c
        if self.plates:
            ok &= (p[:, 0] >= c) & (p[:, 0] <= self._depth - c)
        return ok

    def cross_section_width(self, z) -> np.ndarray:
        """Width (m) of the hopper at height z (m): slot width / square side / circle diameter (vertex circle).
        ValueError for z outside [0, top]."""
        z = np.asarray(z, dtype=float)
        if np.any(z < 0) or np.any(z > self.top_z_m):
            raise ValueError(f"z = {z!r}: outside the hopper; allowed: 0 <= z <= {self.top_z_m:.6g} m")
        if self._tri is not None:
            return np.vectorize(lambda zz: _mesh_section(self._tri, zz)[1], otypes=[float])(z)
        return 2.0 * self._profile.half_width(z)

    def cross_section_area(self, z) -> np.ndarray:
        """Horizontal cross-section area (m^2) at height z (m); for the wedge the area of one period
        (width x depth); for a cone the area of the tessellated polygon; for a sector 1/n of it."""
        z = np.asarray(z, dtype=float)
        if self._tri is not None:
            if np.any(z < 0) or np.any(z > self.top_z_m):
                raise ValueError(f"z = {z!r}: outside the hopper; allowed: 0 <= z <= {self.top_z_m:.6g} m")
            return np.vectorize(lambda zz: _mesh_section(self._tri, zz)[0], otypes=[float])(z)
        w = self.cross_section_width(z)
        if self.kind == "wedge":
            return w * self._depth
        if self.shape == "square":
            return w * w / self.sector_n
        n = self._segments
        return 0.5 * n * (w / 2) ** 2 * math.sin(2 * math.pi / n) / self.sector_n

    def volume_between(self, z0: float, z1: float) -> float:
        """Volume (m^3) of the hopper between the planes z0 <= z1 (parts outside [0, top] hold no volume);
        for the wedge, per period; for a sector, of the sector (1/n). Exact (Simpson on each linear piece) for the built-in kinds, 400-slice
        trapezoid for ``mesh``."""
        if z1 < z0:
            raise ValueError(f"volume_between: z1 = {z1!r} < z0 = {z0!r}; allowed: z0 <= z1")
        a, b = max(z0, 0.0), min(z1, self.top_z_m)
        if b <= a:
            return 0.0
        if self._tri is not None:
            zs = np.linspace(a, b, 401)
            return float(np.trapezoid(self.cross_section_area(zs), zs))
        knots = sorted({a, b} | ({self._profile.zc} if a < self._profile.zc < b else set()))
        vol = 0.0
        for lo, hi in zip(knots, knots[1:]):
            f = self.cross_section_area(np.array([lo, 0.5 * (lo + hi), hi]))
            vol += (hi - lo) / 6.0 * (f[0] + 4 * f[1] + f[2])
        return float(vol)

    @property
    def volume_m3(self) -> float:
        """Total volume (m^3) from the outlet to the top rim (per period for the wedge, per sector for a sector)."""
        return self.volume_between(0.0, self.top_z_m)

    # -- output
    def export(self, folder: str | os.PathLike, walls_name: str = "hopper.stl", valve_name: str | None = "valve.stl"
               ) -> list[Path]:
        """Write the walls (and the valve) as binary STL in metres, atomically; return the paths."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        out = []
        for mesh, name in ((self.walls, walls_name), (self.valve, valve_name)):
            if not name:
                continue
            path = folder / name
            with atomic_output(path) as tmp:
                mesh.export(tmp, file_type="stl")
            out.append(path)
        return out


# ------------------------------------------------------------------------------------------------ builders
def _quad(v0, v1, v2, v3):
    """Two triangles of the quad v0-v1-v2-v3 (counter-clockwise seen from the side the normal points to)."""
    return [(v0, v1, v2), (v0, v2, v3)]


def _mesh_from_triangles(tris) -> trimesh.Trimesh:
    arr = np.asarray(tris, dtype=float).reshape(-1, 3)
    faces = np.arange(len(arr)).reshape(-1, 3)
    return trimesh.Trimesh(vertices=arr, faces=faces, process=True, validate=False)


def _ring(shape: str, half: float, n: int, ax: float, ay: float, z: float) -> np.ndarray:
    """Closed loop of a cross-section (counter-clockwise seen from above): square corners or n circle vertices."""
    if shape == "square":
        ang = np.deg2rad([-135.0, -45.0, 45.0, 135.0])
        r = half * math.sqrt(2.0)
    else:
        ang = 2 * np.pi * np.arange(n) / n
        r = half
    return np.column_stack([ax + r * np.cos(ang), ay + r * np.sin(ang), np.full(len(ang), z)])


def _ring_band(lower: np.ndarray, upper: np.ndarray):
    """Quads between two rings; normals point towards the axis/up (into the hopper)."""
    tris = []
    n = len(lower)
    for i in range(n):
        j = (i + 1) % n
        # seen from inside (the axis) the loop runs clockwise, so wind lower_i -> upper_i -> upper_j -> lower_j
        tris += _quad(lower[i], upper[i], upper[j], lower[j])
    return tris


def _fan(center, ring):
    """Disk/polygon triangle fan, normal +z (ring counter-clockwise seen from above)."""
    return [(center, ring[i], ring[(i + 1) % len(ring)]) for i in range(len(ring))]


def build_hopper(case, *, x_overhang_m: float | None = None, exit_depth_m: float | None = None) -> Hopper:
    """Build the hopper of a :class:`~workbench.case.Case`, a case dict or a ``[geometry]`` dict.

    ``x_overhang_m`` (wedge only): how far the walls and valve reach beyond the periodic box on each side in x;
    default one (largest) particle diameter, or half the depth when no particle size is known (always enough
    since a particle is narrower than the depth). A negative value insets them (LIGGGHTS' ``fix mesh/surface``
    wants meshes inside the box: e.g. -1e-4). ``exit_depth_m``: particles below z = -exit_depth_m have exited;
    default max(0.1 m, 3 outlet sizes).
    Raises :class:`GeometryError` for geometry that cannot be built (see :func:`check_geometry`).
    """
    _, dmax, _ = _split_input(case)
    g = check_geometry(case)
    kind = g["kind"]
    b = g["outlet_m"]
    exit_depth = exit_depth_m if exit_depth_m is not None else max(0.1, 3.0 * b)
    if exit_depth <= 0:
        raise ValueError(f"exit_depth_m = {exit_depth!r}; allowed: > 0")
    if kind == "mesh":
        return _with_internals(_build_mesh(g, exit_depth), case, dmax)

    a = g["half_angle_deg"]
    W = g["top_width_m"]
    Hb = g["bin_height_m"]
    s0, sT = b / 2.0, W / 2.0
    zc = 0.0 if a == 90.0 else (sT - s0) / math.tan(math.radians(a))
    H = zc + Hb
    flat = a == 90.0
    margin = 0.0 if flat else max(0.001, VALVE_MARGIN_FRACTION * b)
    prof = _Profile(s0, sT, zc, H)
    mz = max(0.05, 0.05 * H)
    mxy = max(0.005, 0.05 * W)
    info = {"kind": kind, "half_angle_deg": float(a), "outlet_m": float(b), "outlet_kind": OUTLET_KIND[kind],
            "axis_x_m": None, "axis_y_m": None, "periodic_depth_m": None, "top_width_m": float(W),
            "converging_height_m": float(zc), "bin_height_m": float(Hb)}
    plates = []

    if kind == "wedge":
        D = g["depth_m"]
        ov = x_overhang_m if x_overhang_m is not None else (dmax if dmax is not None else 0.5 * D)
        if ov <= -0.5 * D:
            raise ValueError(f"x_overhang_m = {ov!r}; allowed: > {-0.5 * D:.4g} m (minus half the depth)")
        ax, ay = D / 2.0, W / 2.0
        x0, x1 = -ov, D + ov
        tris = []
        # left wall (y < ay): profile points (ay - s, z); normal into the hopper = +y (and +z on the slope)
        lo_l = ((ay - s0, 0.0), (ay - sT, zc), (ay - sT, H))
        lo_r = ((ay + s0, 0.0), (ay + sT, zc), (ay + sT, H))
        for (ya, za), (yb, zb) in zip(lo_l, lo_l[1:]):
            if (ya, za) != (yb, zb):
                tris += _quad((x0, ya, za), (x0, yb, zb), (x1, yb, zb), (x1, ya, za))
        for (ya, za), (yb, zb) in zip(lo_r, lo_r[1:]):
            if (ya, za) != (yb, zb):
                tris += _quad((x0, ya, za), (x1, ya, za), (x1, yb, zb), (x0, yb, zb))
        walls = _mesh_from_triangles(tris)
        yv0, yv1 = ay - s0 - margin, ay + s0 + margin
        valve = _mesh_from_triangles(_quad((x0, yv0, 0.0), (x1, yv0, 0.0), (x1, yv1, 0.0), (x0, yv1, 0.0)))
        box_lo = np.array([0.0, -mxy, -exit_depth])
        box_hi = np.array([D, W + mxy, H + mz])
        periodic = (True, False, False)
        info["periodic_depth_m"] = float(D)
        segments, depth = 0, D
        if g.get("depth_walls", "periodic") == "plates":
            plates = _depth_plates(D, -mxy, W + mxy, -exit_depth, H + mz)
            periodic = (False, False, False)
            box_lo[0], box_hi[0] = x0, x1
            info["depth_walls"] = "plates"
    else:
        shape = SHAPE[kind]
        n = g.get("segments", 4) if shape == "circle" else 4
        ax = ay = W / 2.0
        r0 = _ring(shape, s0, n, ax, ay, 0.0)
        r1 = _ring(shape, sT, n, ax, ay, zc)
        tris = _ring_band(r0, r1)
        if Hb > 0:
            tris += _ring_band(r1, _ring(shape, sT, n, ax, ay, H))
        walls = _mesh_from_triangles(tris)
        valve = _mesh_from_triangles(_fan((ax, ay, 0.0), _ring(shape, s0 + margin, n, ax, ay, 0.0)))
        box_lo = np.array([-mxy, -mxy, -exit_depth])
        box_hi = np.array([W + mxy, W + mxy, H + mz])
        periodic = (False, False, False)
        segments, depth = n, None
    info["axis_x_m"], info["axis_y_m"] = float(ax), float(ay)
    n_sec = sector_count(g)
    if n_sec > 1:
        # the sector 0 <= phi < 360/n deg about the axis: keep the wall and valve triangles within reach of it
        # (two largest diameters: a contact radius, the list's skin and the drift between rebuilds), the box
        # around them
        from dem.sector import Sector, triangles_near_wedge

        reach = 2.0 * (dmax if dmax is not None else 0.05 * W)
        sec = Sector(n_sec, (float(ax), float(ay)))
        _check_walls_sector_symmetry(kind, {"walls": walls, "valve": valve}, sec, g["sector_deg"], dmax)
        cut = []
        for mesh in (walls, valve):
            keep = triangles_near_wedge(mesh.vertices, mesh.faces, sec, reach)
            cut.append(trimesh.Trimesh(vertices=mesh.vertices.copy(), faces=mesh.faces[keep].copy(), process=True,
                                       validate=False))
        walls, valve = cut
        lo_xy = np.minimum(walls.bounds[0, :2], valve.bounds[0, :2]) - mxy
        hi_xy = np.maximum(walls.bounds[1, :2], valve.bounds[1, :2]) + mxy
        box_lo = np.array([lo_xy[0], lo_xy[1], box_lo[2]])
        box_hi = np.array([hi_xy[0], hi_xy[1], box_hi[2]])
        info["sector_deg"] = float(g["sector_deg"])
        info["sector_count"] = n_sec
    warnings = []
    chord = b * math.sin(math.pi / n_sec) if n_sec > 1 else None
    if chord is not None and dmax is not None and chord < SECTOR_ACCURATE_CHORD_DIAMETERS * dmax:
        warnings.append(f"geometry.sector_deg = {g['sector_deg']:g}: the sector's chord of the outlet rim is "
                        f"{chord / dmax:.2f} particle diameters (< {SECTOR_ACCURATE_CHORD_DIAMETERS:g}): the n-fold "
                        "symmetry imposed on the beads near the axis lowers the rate (measured, "
                        "benchmarks/sector_accuracy.py: -6% at 4 d, -17% at 3 d, -2.4% at 5.7 d); use fewer sectors "
                        "or a full hopper for rates")
    return _with_internals(Hopper(kind=kind, walls=walls, valve=valve, periodic=periodic, box_lo=box_lo,
                                  box_hi=box_hi, axis_xy=np.array([ax, ay]), info=info, top_z_m=float(H),
                                  _profile=prof, _segments=segments, _depth=depth, sector_n=n_sec,
                                  warnings=warnings, plates=plates), case, dmax)


def _check_walls_sector_symmetry(kind: str, meshes: Mapping[str, Any], sector, sector_deg: float,
                                 dmax: float | None) -> None:
    """GeometryError (field geometry.sector_deg) unless the full hopper's wall and valve meshes map onto themselves
    under the rotation by the sector angle about the axis (the sector's images are rotated copies of it:
    :func:`workbench.build.internals.sector_symmetry_defect`, tolerance SECTOR_SYMMETRY_TOL_DIAMETERS x the
    largest particle diameter, 1 mm without one). The schema already allows only symmetric angles (square kinds:
    180 or 90 deg; round: n dividing geometry.segments): this guards the meshes themselves."""
    from workbench.build.internals import SECTOR_SYMMETRY_TOL_DIAMETERS, sector_symmetry_defect

    tol = SECTOR_SYMMETRY_TOL_DIAMETERS * (dmax if dmax else 1e-3)
    for name, mesh in meshes.items():
        bad = sector_symmetry_defect(mesh, sector, tol)
        if bad is None:
            continue
        dist, p = bad
        far = f"{dist:.4g} m" if math.isfinite(dist) else f"more than {10.0 * tol:.3g} m"
        raise GeometryError([("geometry.sector_deg",
                              f"geometry.sector_deg = {sector_deg!r}: the {kind} hopper's {name} mesh does not map "
                              f"onto itself under a rotation by {sector_deg:g} deg about the axis (the point "
                              f"({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m lands {far} from it), so the other sectors "
                              f"would not be rotated copies of the simulated one; allowed: a sector angle under "
                              f"which the hopper is symmetric (pyramid, bin_square: 180 or 90; cone, bin_cylinder: "
                              f"360/n with n dividing geometry.segments) or the full hopper (remove "
                              f"geometry.sector_deg)", sector_deg)])


def _with_internals(h: Hopper, case, dmax: float | None) -> Hopper:
    """Attach the case's ``[[inserts]]`` (workbench.build.internals) to a built hopper."""
    if isinstance(case, Case):
        inserts = case.inserts
    elif isinstance(case, Mapping) and case.get("inserts"):
        from workbench.case.schema import _validate_inserts

        errors: list = []
        inserts = _validate_inserts(case["inserts"], Path("."), errors)
        if errors:
            raise GeometryError(errors)
    else:
        inserts = []
    if inserts:
        from workbench.build.internals import build_internals

        h.internals = build_internals(h, inserts, dmax)
    return h


def _depth_plates(D: float, y0: float, y1: float, z0: float, z1: float) -> list:
    """The lab slab's front (x = 0, normal +x) and back (x = D, normal -x) plates over y0..y1, z0..z1 [m]."""
    front = _mesh_from_triangles(_quad((0.0, y0, z0), (0.0, y1, z0), (0.0, y1, z1), (0.0, y0, z1)))
    back = _mesh_from_triangles(_quad((D, y0, z0), (D, y0, z1), (D, y1, z1), (D, y1, z0)))
    return [("plate_front", front), ("plate_back", back)]


def _build_mesh(g: Mapping[str, Any], exit_depth: float) -> Hopper:
    m = _orient_inward(_load_mesh(g))
    measured, warnings = check_mesh_against_metadata(m, g)
    V = m.vertices
    tol = 1e-6 * float(np.ptp(m.bounds, axis=0).max())
    at0 = V[np.abs(V[:, 2]) <= tol]
    ref = at0 if len(at0) else V
    ax = 0.5 * (ref[:, 0].min() + ref[:, 0].max())
    ay = 0.5 * (ref[:, 1].min() + ref[:, 1].max())
    b = g["outlet_m"]
    top = float(m.bounds[1, 2])
    W = g.get("top_width_m", float(max(np.ptp(V[:, 0]), np.ptp(V[:, 1]))))
    kind_out = g["outlet_kind"]
    margin = max(0.001, VALVE_MARGIN_FRACTION * b)
    shape = {"slot": "square", "square": "square", "circle": "circle"}[kind_out]
    valve = _mesh_from_triangles(_fan((ax, ay, 0.0), _ring(shape, b / 2 + margin, 64, ax, ay, 0.0)))
    lo, hi = m.bounds
    mxy = max(0.005, 0.05 * float(np.ptp(V[:, :2], axis=0).max()))
    box_lo = np.array([lo[0] - mxy, lo[1] - mxy, -exit_depth])
    box_hi = np.array([hi[0] + mxy, hi[1] + mxy, top + max(0.05, 0.05 * top)])
    a = g.get("half_angle_deg")
    info = {"kind": "mesh", "half_angle_deg": a, "outlet_m": float(b), "outlet_kind": kind_out,
            "axis_x_m": float(ax), "axis_y_m": float(ay), "periodic_depth_m": None, "top_width_m": float(W),
            "converging_height_m": None, "bin_height_m": None}
    return Hopper(kind="mesh", warnings=warnings, outlet_measured_m=float(measured), walls=m, valve=valve, periodic=(False, False, False), box_lo=box_lo, box_hi=box_hi,
                  axis_xy=np.array([ax, ay]), info=info, top_z_m=top, _tri=np.asarray(m.triangles, dtype=float))
