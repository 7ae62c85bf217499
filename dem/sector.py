"""Angled-periodic sectors: a 1/n wedge of an axisymmetric system with rotational periodic images.

The wedge is ``0 <= phi < 2 pi / n`` about a vertical axis through ``(axis_x, axis_y)`` (phi from +x,
counter-clockwise seen from above); the rest of the full system is the n - 1 rotated copies of the wedge.
This module holds the geometry (:class:`Sector`, :func:`triangles_near_wedge`, :func:`angular_momentum_z`) and
the Python tier (:class:`SectorImages`: buffers, growth, the kernels' argument tuple); the compiled kernels
(ghost images, the seam list, carried histories, the seam contacts per step) and how they work are
:mod:`dem.seam`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dem.contact import ROLL_EPSD
from dem.errors import require
from dem.neighbors import ENTRY_SHIFT
from dem.seam import N_CNT, seam_stage, sector_prologue


@dataclass(frozen=True)
class Sector:
    """A 1/n wedge about the vertical axis through ``axis_xy_m`` (2,) [m]; ``n`` >= 2 images (sector angle
    360/n degrees). Read by :class:`dem.Simulation` (``sector=``)."""

    n: int
    axis_xy_m: tuple = (0.0, 0.0)

    def __post_init__(self):
        require(isinstance(self.n, (int, np.integer)) and not isinstance(self.n, bool) and self.n >= 2, "sector n",
                self.n, "an integer >= 2 (sector angle 360/n deg)")
        a = tuple(float(v) for v in np.asarray(self.axis_xy_m, float).reshape(2))
        require(all(math.isfinite(v) for v in a), "sector axis_xy_m", a, "finite")
        object.__setattr__(self, "n", int(self.n))
        object.__setattr__(self, "axis_xy_m", a)

    @property
    def angle_rad(self) -> float:
        """Sector angle 2 pi / n [rad]."""
        return 2.0 * math.pi / self.n

    def tables(self):
        """(cos, sin) of k 2 pi / n for k = 0 .. n-1 (n,) each."""
        k = np.arange(self.n)
        return np.cos(k * self.angle_rad), np.sin(k * self.angle_rad)

    def rotate(self, points, k: int):
        """Points (N, 3) [m] rotated by k sector angles about the axis (a NumPy helper for tests and callers)."""
        p = np.array(points, float).reshape(-1, 3)
        c, s = math.cos(k * self.angle_rad), math.sin(k * self.angle_rad)
        dx = p[:, 0] - self.axis_xy_m[0]
        dy = p[:, 1] - self.axis_xy_m[1]
        p[:, 0] = self.axis_xy_m[0] + c * dx - s * dy
        p[:, 1] = self.axis_xy_m[1] + s * dx + c * dy
        return p

    def rotate_vectors(self, vectors, k: int):
        """Vectors (N, 3) rotated by k sector angles about z."""
        v = np.array(vectors, float).reshape(-1, 3)
        c, s = math.cos(k * self.angle_rad), math.sin(k * self.angle_rad)
        out = v.copy()
        out[:, 0] = c * v[:, 0] - s * v[:, 1]
        out[:, 1] = s * v[:, 0] + c * v[:, 1]
        return out

    def image_index(self, points):
        """Which sector (0 .. n-1) each point (N, 3) lies in (0 = the simulated wedge)."""
        p = np.asarray(points, float).reshape(-1, 3)
        phi = np.mod(np.arctan2(p[:, 1] - self.axis_xy_m[1], p[:, 0] - self.axis_xy_m[0]), 2.0 * math.pi)
        return np.minimum((phi / self.angle_rad).astype(np.int64), self.n - 1)


def angular_momentum_z(sector_or_axis, x, v, w, mass, inertia, alive=None):
    """Angular momentum about the vertical axis [kg m^2/s]: sum m (dx v_y - dy v_x) + I w_z (alive particles)."""
    ax = sector_or_axis.axis_xy_m if isinstance(sector_or_axis, Sector) else tuple(sector_or_axis)
    x = np.asarray(x)
    sel = slice(None) if alive is None else np.asarray(alive, bool)
    dx = x[sel, 0] - ax[0]
    dy = x[sel, 1] - ax[1]
    v = np.asarray(v)[sel]
    return float(np.sum(np.asarray(mass)[sel] * (dx * v[:, 1] - dy * v[:, 0]))
                 + np.sum(np.asarray(inertia)[sel] * np.asarray(w)[sel, 2]))


def triangles_near_wedge(vertices, triangles, sector: Sector, margin_m: float, subdivisions: int = 12):
    """Boolean mask (F,) of the triangles that come within ``margin_m`` [m] of the wedge (in the xy plane: the
    wedge is infinite in z). Conservative: every triangle is sampled on a barycentric grid of
    ``subdivisions`` and kept when a sample lies within margin + (longest edge / subdivisions) of the wedge, so
    no triangle within the margin is ever dropped (a few slightly farther ones may be kept)."""
    V = np.asarray(vertices, float)
    F = np.asarray(triangles, np.int64)
    P = V[F]  # (F, 3, 3)
    N = int(subdivisions)
    ij = [(a, b) for a in range(N + 1) for b in range(N + 1 - a)]
    bary = np.array([(a / N, b / N, 1.0 - (a + b) / N) for a, b in ij])  # (S, 3)
    pts = np.einsum("sk,fkd->fsd", bary, P)  # (F, S, 3)
    edge = np.max(np.linalg.norm(P - np.roll(P, 1, axis=1), axis=2), axis=1)  # (F,)
    th = sector.angle_rad
    dx = pts[..., 0] - sector.axis_xy_m[0]
    dy = pts[..., 1] - sector.axis_xy_m[1]
    rho = np.hypot(dx, dy)
    inside = (dy >= 0.0) & (math.cos(th) * dy - math.sin(th) * dx <= 0.0)
    d0 = np.where(dx > 0.0, np.abs(dy), rho)
    t1 = dx * math.cos(th) + dy * math.sin(th)
    d1 = np.where(t1 > 0.0, np.abs(math.cos(th) * dy - math.sin(th) * dx), rho)
    d = np.where(inside, 0.0, np.minimum(d0, d1)).min(axis=1)
    return d <= margin_m + edge / N


# ------------------------------------------------------------------------------------------ the Python tier
#: per-particle state arrays that ghosts need (rows n .. n + g - 1 of the same buffers)
GHOST_FIELDS = ("position_m", "velocity_m_s", "angular_velocity_rad_s", "radius_m", "mass_kg", "inertia_kg_m2",
                "material", "alive")
_NO_FORCES = np.zeros((1, 0, 3))   # seam_stage's force buffers when it does not clear them


class SectorImages:
    """The ghost bookkeeping of one :class:`dem.Simulation` with a :class:`Sector` (the wrapper tier: it owns
    the buffers, the seam list and its histories, grows them, and calls the kernels above). A rebuild runs
    :func:`sector_prologue` first (:meth:`wrap` in the Python loop) and :func:`seam_stage` after the real-real
    list and its history transfer (:meth:`rebuild`); the compiled loop calls both itself (dem.loop.run_steps)
    and returns here only when something must grow. :func:`seam_forces` runs once per force evaluation right
    after the real-real pair loop, with :meth:`kernel_tuple`. The counts (seam entries, real particles, ghosts,
    particles wrapped) live in one small array the kernels update, read through the properties below."""

    def __init__(self, sim, sector: Sector):
        self.sector = sector
        self.n_img = sector.n
        self.cos_t, self.sin_t = sector.tables()
        self.cx, self.cy = sector.axis_xy_m
        n = sim.state.n
        pid = sim.state.particle_id
        self.pid_span = int(pid.max()) + 1 if n else 1
        require(self.pid_span * self.pid_span * self.n_img < (1 << 62), "largest particle_id", self.pid_span - 1,
                f"< sqrt(2^62 / {self.n_img}) (the seam history keys pack two ids and an image)")
        self.counts = np.zeros(N_CNT, np.int64)   # CNT: entries, real particles, ghosts, wrapped, -, wanted
        self.cap = 0
        self.buffers = {}
        self.gsrc = np.zeros(0, np.int64)
        self.gk = np.zeros(0, np.int64)
        self.gfold = np.zeros(0)
        self._scap = 4
        self.snl = np.zeros((n, self._scap), np.int32)
        self.scount = np.zeros(n, np.int64)
        self.sht = np.zeros((max(n, 1), self._scap, 3))
        self.shr = np.zeros((max(n, 1), self._scap, 3))
        self.wk = np.zeros(max(n, 1), np.int64)       # each particle's wrap (old order) at the last rebuild
        self.wk_new = np.zeros(max(n, 1), np.int64)   # ... in the new order
        self.table = None
        self.bounds = np.zeros(sim.threads + 1, np.int64)
        self.diag = np.zeros((sim.threads, 5))
        self._reach_extra = sim.r_max + sim.skin
        self._kernel_tuple = None

    @property
    def n_entries(self) -> int:
        """Seam-list entries."""
        return int(self.counts[0])

    @property
    def g(self) -> int:
        """Ghost images (rows n .. n + g - 1 of the buffers)."""
        return int(self.counts[2])

    @property
    def wrapped(self) -> int:
        """Particles wrapped across the seam so far (total, for diagnostics)."""
        return int(self.counts[3])

    @staticmethod
    def carries(sim) -> bool:
        """True when the model keeps contact springs or rolling torques (the seam histories are carried)."""
        return bool(sim.history or sim._roll_i == ROLL_EPSD)

    # -- rebuild
    def wrap(self, sim, have_old):
        """Rotate particles that left the wedge back into it and keep the histories a wrap would lose
        (:func:`sector_prologue`)."""
        s = sim.state
        self._pack(sim)
        carry = bool(have_old and self.carries(sim))
        if have_old:
            lists = (sim.nl, sim.nl_count, sim.hist_t, sim.hist_r)
        else:   # the first rebuild: no list yet
            h = np.zeros((0, 1, 3))
            lists = (np.zeros((0, 1), np.int32), np.zeros(0, np.int64), h, h)
        keys, vals = sector_prologue(s.n, s.position_m, s.velocity_m_s, s.angular_velocity_rad_s, s.force_n,
                                     s.torque_n_m, s.alive, s.particle_id, sim.wh_n, sim.wh_t, sim.wh_r, *lists,
                                     carry, self._kernel_tuple)
        self.table = (keys, vals) if carry else None

    def rebuild(self, sim, order):
        """After the real-real list (``order`` new -> old index): the ghosts, their buffers, the seam list and its
        histories (:func:`seam_stage`), growing whatever it asks for."""
        s = sim.state
        n = s.n
        self._adopt_state(sim, n + max(self.g, 1))
        if self.wk_new.shape[0] < max(n, 1):
            self.wk_new = np.zeros(max(n, 1), np.int64)
        keys, vals = self.table if self.table is not None else (np.empty(0, np.int64), np.empty((0, 6)))
        order = np.ascontiguousarray(order, np.int64)
        while True:
            self._pack(sim)
            # (the force buffers are the simulation's: grown and their ghost rows cleared after this)
            code = seam_stage(n, s.particle_id, sim.nl, sim.nl_count, sim.hist_t, sim.hist_r, order, keys, vals,
                              self.table is not None, sim.skin, sim.r_max, _NO_FORCES, _NO_FORCES, False,
                              self._kernel_tuple)
            if code == 0:
                break
            want = int(self.counts[5])
            require(code != 1 or want < (1 << (31 - ENTRY_SHIFT)), "particles + ghost images", want,
                    f"< {1 << (31 - ENTRY_SHIFT)} (the packed list entries)")
            if code == 1:
                self._adopt_state(sim, want)
            else:
                self._scap = max(int(want + 2), self._scap)
                self.snl = np.empty((max(n, 1), self._scap), np.int32)
                self.scount = np.zeros(max(n, 1), np.int64)
                self.sht = np.empty((max(n, 1), self._scap, 3))
                self.shr = np.empty((max(n, 1), self._scap, 3))
        self.table = None
        self._balance(sim)

    def _balance(self, sim):
        from dem.loop import balanced_bounds   # (dem.loop imports this module)

        n = sim.state.n
        if self.bounds.shape[0] != sim.threads + 1:
            self.bounds = np.zeros(sim.threads + 1, np.int64)
            self.diag = np.zeros((sim.threads, 5))
        balanced_bounds(self.scount[:n], 1, 1, self.bounds)

    def _adopt_state(self, sim, rows: int):
        """Make the state's per-particle arrays the first n rows of buffers with room for ``rows`` rows (real +
        ghost), growing them by a quarter when short; the ghost-list arrays and the wrap arrays likewise."""
        s = sim.state
        n = s.n
        if self.cap < rows:
            self.cap = int(rows * 1.25) + 16
            self.buffers = {nm: np.zeros((self.cap,) + getattr(s, nm).shape[1:], getattr(s, nm).dtype)
                            for nm in GHOST_FIELDS}
        for nm in GHOST_FIELDS:
            buf = self.buffers[nm]
            cur = getattr(s, nm)
            view = buf[:n]
            if not (cur.base is buf and cur.shape[0] == n and cur.ctypes.data == buf.ctypes.data):
                view[...] = cur   # (already the buffer's first rows after a compiled rebuild: nothing to copy)
                setattr(s, nm, view)
        gcap = max(self.cap - n, 16)
        if self.gsrc.shape[0] < gcap:
            self.gsrc = np.zeros(gcap, np.int64)
            self.gk = np.zeros(gcap, np.int64)
            self.gfold = np.zeros(gcap)
        if self.wk.shape[0] < max(n, 1):
            self.wk = np.zeros(max(n, 1), np.int64)

    def clear_ghost_rows(self, sim):
        """Zero the force/torque buffer rows of the ghosts (rows past n may hold a compacted particle's totals) and
        pack the kernels' arguments (fixed until something grows: no Python work per step but the calls)."""
        n = sim.state.n
        sim.fbuf[:, n:n + self.g] = 0.0
        sim.tbuf[:, n:n + self.g] = 0.0
        self._pack(sim)

    def _pack(self, sim):
        B = self.buffers
        if not B:   # before the first rebuild: empty buffers of the right types
            s = sim.state
            B = {nm: getattr(s, nm)[:0] for nm in GHOST_FIELDS}
        self._kernel_tuple = (self.counts, B["position_m"], B["velocity_m_s"], B["angular_velocity_rad_s"],
                              B["alive"], B["radius_m"], B["mass_kg"], B["inertia_kg_m2"], B["material"], self.snl,
                              self.scount, self.sht, self.shr, self.bounds, self.diag, self.gsrc, self.gk,
                              self.gfold, self.wk, self.wk_new, int(self.n_img), self.cos_t, self.sin_t,
                              float(self.cx), float(self.cy), int(self.pid_span), float(self._reach_extra))

    def kernel_tuple(self):
        """The ``SEC`` argument of :func:`seam_forces`, :func:`sector_prologue` and :func:`seam_stage` (packed by
        :meth:`clear_ghost_rows` at each rebuild the Python side finishes: the counts array, the ghost-holding
        buffers (x, v, w, alive, radius, mass, inertia, material), the seam list and springs, its chunks and
        diagnostics, the ghosts' sources, images and folds, the wraps (old and new order), the rotation tables,
        the axis, the id span of the history keys and the ghosts' reach beyond r_i [m])."""
        return self._kernel_tuple


__all__ = ["Sector", "SectorImages", "angular_momentum_z", "triangles_near_wedge", "GHOST_FIELDS"]
