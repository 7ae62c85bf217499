"""The run loop (HOOMD style): integrate, then the writers whose triggers fire.

:class:`Simulation` is the plain-Python wrapper tier: it validates, allocates, owns the neighbour lists and
histories, and unpacks arrays into the kernels. Mass logging, snapshots and progress are writers
(callables ``writer(sim)``) gated by triggers, never code inside the loop.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np

from dem import contact as C
from dem.box import Box
from dem.errors import DEMInputError, require
from dem import loop as LP
from dem.forces import pair_buffers
from dem.guards import EnergyGuard, check_bounds, raise_blowup
from dem.integrate import KD_COLS, drift_summary, energy_terms, kick_drift, lists_expired
from dem.materials import MaterialTable
from dem.neighbors import (MAX_PARTICLES, build_pair_list, cell_sort, permuted_many, rebuild_prologue, shift_table,
                           transfer_history)
from dem.sector import Sector, SectorImages
from dem.seam import no_sector_tuple
from dem.state import ParticleState
from dem.timestep import check_dt, estimate
from dem.trigger import Periodic, next_fire
from dem.walls import Mesh, TriangleGrid, WallSet, build_wall_list

WALL_SLOTS = 6
#: fewer steps than this between two Python events run in the Python loop: packing a compiled call's ~80
#: arguments costs ~55 us, about the Python overhead of 3 steps (64-bead gas, one thread: 31 us/step Python,
#: 12 us/step compiled with calls of 100 steps, 65 us/step with calls of one step); the two loops are the same
COMPILED_MIN_STEPS = 3
#: standard gravity [m/s^2], the default of :class:`Simulation` and the workbench's one value of g (the thesis' 9.81)
G_M_S2 = 9.81


@dataclass
class RemovedLog:
    """Particles removed through an open face: id, exit time [s] (first crossing of the exit plane, or the
    removal time when no exit plane was crossed), removal time [s], velocity at removal [m/s] and position at
    removal [m] (:meth:`positions`: where a particle left, e.g. through the outlet or a hole in the walls)."""

    particle_id: list = field(default_factory=list)
    exit_time_s: list = field(default_factory=list)
    removal_time_s: list = field(default_factory=list)
    velocity_m_s: list = field(default_factory=list)
    position_m: list = field(default_factory=list)

    def positions(self) -> np.ndarray:
        """(n, 3) positions at removal [m], in the order of :meth:`arrays`."""
        return np.asarray(self.position_m, float).reshape(-1, 3)

    def arrays(self):
        return (np.asarray(self.particle_id, np.int64), np.asarray(self.exit_time_s, float),
                np.asarray(self.removal_time_s, float), np.asarray(self.velocity_m_s, float).reshape(-1, 3))


class Simulation:
    """A DEM simulation of spheres with optional triangle-mesh walls.

    Parameters (SI): ``state`` (:class:`ParticleState`), ``materials`` (:class:`MaterialTable`), ``box``
    (:class:`Box`), ``meshes`` (list of :class:`Mesh`), ``dt_s`` [s], ``gravity_m_s2`` (3,), ``model``
    "hertz" | "hooke", ``rolling`` "off" | "cdt" | "epsd", ``skin_m`` Verlet skin [m] (default 0.3 of the
    mean diameter), ``v_char_m_s`` characteristic velocity for Hooke's k_n and the dt checks, ``threads``
    (None = all), ``exit_plane_z_m`` (a particle's first downward crossing is its exit time),
    ``remove_below_z_m`` (particles below are removed immediately; default box.lo z), ``max_overlap_fraction``
    and ``max_speed_m_s`` (blow-up bounds), ``check_timestep`` (validate dt against the stability bound),
    ``cdt_limiter`` (cap the CDT rolling torque so it never reverses a relative rotation within a step;
    False = LIGGGHTS 3.8's plain CDT, which chatters around zero relative rotation), ``pair_kernel``
    "blocked" (vectorised block laws, default) | "scalar" (one contact at a time; the same physics, for
    debugging and comparison), ``energy_guard`` (True:
    a default :class:`dem.guards.EnergyGuard` writer raises a BlowUpError when the total energy grows, as past
    the stability bound; an EnergyGuard instance: that one; False: none; pass False when writers prescribe
    particle velocities, which do work the guard cannot see), ``energy_guard_every`` (its call period in
    steps, default 100; the guard is then ``sim.energy_guard``), ``loop`` "auto" (default: the compiled loop) |
    "compiled" (the steps between writer / stop / event steps run in one compiled call, :mod:`dem.loop`) | "python" (one Python iteration per step, the reference the compiled loop is
    tested equal to). The compiled loop was opt-in until 2026-12-17: (a) it blew up in the virtual shear cell,
    because the cell's plate writer cached particle rows on the id array's identity, which the compiled loop's
    in-place reorder keeps (rows are now cached per :attr:`n_rebuilds`, see :meth:`rows_of`); (b) its 2-thread
    step looked slower than the Python loop's, which interleaved A/B runs on a quiet machine did not confirm
    (the earlier figures were taken beside other agents, where a 2-thread parallel region waits for a
    descheduled thread; BENCHMARKS.md section 10),
    ``sector`` (a :class:`dem.sector.Sector`: the particles are one 1/n wedge of an axisymmetric system with
    rotational periodic images across its two cut planes; the box must not be periodic; the meshes are the walls
    near the wedge, see dem.sector; in the compiled loop its steps and rebuilds are compiled, and Python is
    entered only when its ghost rows or seam list must grow).
    """

    def __init__(self, state: ParticleState, materials: MaterialTable, box: Box, meshes=(), dt_s=None,
                 gravity_m_s2=(0.0, 0.0, -G_M_S2), model="hertz", rolling="off", skin_m=None, v_char_m_s=1.0,
                 threads=None, exit_plane_z_m=None, remove_below_z_m=None, max_overlap_fraction=0.5,
                 max_speed_m_s=None, check_timestep=True, cdt_limiter=True,
                 pair_kernel="blocked", energy_guard=True, energy_guard_every=100, loop="auto",
                 sector=None):
        self.state = state
        require(loop in ("auto", "compiled", "python"), "loop", loop, "'auto' | 'compiled' | 'python'")
        self.loop_requested = loop
        require(isinstance(energy_guard, (bool, EnergyGuard)), "energy_guard", energy_guard,
                "True | False | an EnergyGuard")
        require(isinstance(energy_guard_every, (int, np.integer)) and not isinstance(energy_guard_every, bool)
                and energy_guard_every >= 1, "energy_guard_every", energy_guard_every, ">= 1 steps (an integer)")
        self.materials = materials
        self.box = box
        require(model in ("hertz", "hooke"), "model", model, "'hertz' | 'hooke'")
        require(rolling in ("off", "cdt", "epsd"), "rolling", rolling, "'off' | 'cdt' | 'epsd'")
        self.model, self.rolling = model, rolling
        require(pair_kernel in ("blocked", "scalar"), "pair_kernel", pair_kernel, "'blocked' | 'scalar'")
        self.pair_kernel = pair_kernel
        if state.n and state.material.max() >= materials.n:
            raise DEMInputError(f"particle material index {int(state.material.max())} is out of range: allowed 0..{materials.n - 1}")
        for m in meshes:
            require(0 <= m.material < materials.n, f"mesh '{m.name}' material", m.material, f"0..{materials.n - 1}")
        require(state.n < MAX_PARTICLES, "number of particles", state.n,
                f"< {MAX_PARTICLES} (the packed list entries)")
        self.walls = WallSet(list(meshes))
        self.gravity = np.asarray(gravity_m_s2, dtype=np.float64).reshape(3)
        require(np.all(np.isfinite(self.gravity)), "gravity_m_s2", tuple(self.gravity), "finite")
        require(np.isfinite(v_char_m_s) and v_char_m_s > 0, "v_char_m_s", v_char_m_s, "> 0 m/s")
        self.v_char = float(v_char_m_s)
        r = state.radius_m
        self.r_max = float(r.max()) if state.n else 0.0
        if skin_m is None:
            skin_m = 0.3 * 2.0 * float(r.mean()) if state.n else 1e-3
        require(np.isfinite(skin_m) and skin_m > 0, "skin_m", skin_m, "> 0 m")
        self.skin = float(skin_m)
        for a in range(3):
            if box.periodic[a]:
                need = 2.0 * self.r_max + self.skin
                require(box.length[a] >= need, f"box length on periodic axis {a}", float(box.length[a]),
                        f">= 2 r_max + skin = {need:.4g} m")
        tabs = materials.kernel_tables()
        self._tabs = tuple(tabs[k] for k in ("E_eff", "G_eff", "damp_n", "damp_t", "hooke_damp", "mu", "mu_roll",
                                             "k_c"))
        self.cohesion = materials.cohesive
        # skip what a scene doesn't need: no history bookkeeping without friction, no rolling without mu_r
        self.history = bool(np.any(materials.friction > 0))
        if rolling != "off" and not np.any(materials.rolling_friction > 0):
            rolling = "off"
        self.rolling_active = rolling
        self._model_i = C.MODEL_HERTZ if model == "hertz" else C.MODEL_HOOKE
        self._roll_i = {"off": C.ROLL_OFF, "cdt": C.ROLL_CDT, "epsd": C.ROLL_EPSD}[rolling]
        self.timestep_report = estimate(materials, r, state.material, [m.material for m in meshes], model,
                                        self.v_char) if state.n else None
        if self.cohesion and self.timestep_report is not None:
            for p in self.timestep_report.pairs:
                require(p.cohesive_overlap_fraction < max_overlap_fraction,
                        f"static SJKR cohesive overlap of the {p.pair} contact (fraction of the radius)",
                        p.cohesive_overlap_fraction, f"< max_overlap_fraction = {max_overlap_fraction} (cohesion "
                        "k_c too strong for this E: the contact would sink past the blow-up bound; lower "
                        "cohesion_energy_density or raise E)")
        require(dt_s is not None, "dt_s", dt_s, "> 0 s (give a time step)")
        self.dt_warnings = []
        if check_timestep and self.timestep_report is not None:
            self.dt_warnings = check_dt(float(dt_s), self.timestep_report)
        else:
            require(np.isfinite(dt_s) and dt_s > 0, "dt_s", dt_s, "> 0 s")
        self.dt = float(dt_s)
        self.exit_z = -np.inf if exit_plane_z_m is None else float(exit_plane_z_m)
        if remove_below_z_m is None:
            remove_below_z_m = -np.inf if box.periodic[2] else float(box.lo[2])
        elif box.periodic[2]:
            raise DEMInputError("remove_below_z_m is given but z is periodic: allowed only with an open z axis")
        self.remove_z = float(remove_below_z_m)
        require(max_overlap_fraction > 0, "max_overlap_fraction", max_overlap_fraction, "> 0 (inf disables)")
        self.max_overlap_fraction = float(max_overlap_fraction)
        if max_speed_m_s is None:
            # free fall across the whole box plus a generous margin
            max_speed_m_s = 10.0 * math.sqrt(2.0 * max(np.linalg.norm(self.gravity), 1.0) * float(np.max(box.length))) + 10.0
        self.max_speed = float(max_speed_m_s)
        self.threads = numba.config.NUMBA_NUM_THREADS if threads in (None, 0) else int(threads)
        require(1 <= self.threads <= numba.config.NUMBA_NUM_THREADS, "threads", threads,
                f"1..{numba.config.NUMBA_NUM_THREADS}")
        self._sector = None
        if sector is not None:
            require(isinstance(sector, Sector), "sector", sector, "a dem.sector.Sector or None")
            require(not any(box.periodic), "box.periodic with a sector", box.periodic,
                    "(False, False, False) (a sector's images are rotations; periodic boxes are not supported with them)")
        self.sector = sector
        # "auto" = the compiled loop (with a sector too, dem.loop.run_steps)
        self.loop = "compiled" if loop == "auto" else loop
        self._cdt_cap = 1.0 if cdt_limiter else 1e200  # finite 'no cap' (the block law needs min() finite)
        self.shift = shift_table(box.length, np.array(box.periodic))
        self._periodic = np.array(box.periodic, dtype=np.bool_)
        self.step = 0
        self.time_s = 0.0
        self.removed = RemovedLog()
        self.writers = []
        # move_mesh calls and meshes switched on: wall changes whose work no contact force sees (the energy
        # guard re-arms on them)
        self.wall_changes = 0
        self.n_rebuilds = 0
        self.timings = {"rebuild_s": 0.0, "force_s": 0.0, "writers_s": 0.0}
        self.particle_steps = 0
        self._mesh_disp = 0.0
        self._nl_cap = 16
        self._wl_cap = 4
        n = state.n
        self.wh_n = np.zeros((n, WALL_SLOTS, 3))
        self.wh_t = np.zeros((n, WALL_SLOTS, 3))
        self.wh_r = np.zeros((n, WALL_SLOTS, 3))
        self.wh_touch = np.zeros((n, WALL_SLOTS), np.int32)
        self._tri_grid = None
        self._logged = np.zeros(n, bool)
        self._have_list = False
        self._spare_hist = None
        self._spare_list = None
        self.x_ref = None
        self.bounds = self.bounds_walls = self.bounds_even = None
        self.wall_entry_weight = 4  # wall-loop cost of one wall-list entry / of one particle's reduce + kick
        self._grid_f = np.zeros(6)
        self._grid_i = np.zeros(6, np.int64)
        self._drv = None  # the compiled loop's buffers (allocated at its first call)
        self.fbuf = None
        self._mesh_force = None
        self._no_sector = no_sector_tuple(self.threads)
        if sector is not None:
            self._sector = SectorImages(self, sector)
        self._rebuild()
        self._compute_forces_initial()
        self.energy_guard = EnergyGuard() if energy_guard is True else (energy_guard or None)
        if self.energy_guard is not None:
            self.energy_guard.arm(self)
            self.add_writer(self.energy_guard, Periodic(int(energy_guard_every)))

    # ------------------------------------------------------------------ public API
    @property
    def n(self):
        """Particles in the arrays (alive ones; dead ones are compacted out at rebuilds)."""
        return self.state.n

    def rows_of(self, particle_ids) -> np.ndarray:
        """Row indices [-] in the current arrays of the particles whose ids are in ``particle_ids`` (alive and not
        yet compacted out). Rows change at every rebuild (compaction and the cell-order sort; the compiled loop
        permutes the arrays in place, so an array's identity does not tell): a writer that caches rows must
        recompute them when :attr:`n_rebuilds` changed."""
        return np.nonzero(np.isin(self.state.particle_id, particle_ids))[0]

    def add_writer(self, writer, trigger):
        """Register ``writer(sim)`` to run after every step on which ``trigger(step)`` is true."""
        self.writers.append((trigger, writer))

    def set_mesh_active(self, name, active: bool):
        """Switch a wall on or off (removing the valve). Takes effect on the next step."""
        m = self.walls.meshes[self.walls.mesh_index(name)]
        if active and not m.active:
            self.wall_changes += 1
        m.active = bool(active)
        self.walls.refresh_state()

    def move_mesh(self, name, displacement_m):
        """Translate a wall by ``displacement_m`` (3,) [m]; the lists are rebuilt when a wall and a particle
        together have moved a skin (:func:`dem.integrate.lists_expired`)."""
        k = self.walls.mesh_index(name)
        self.walls.translate(k, displacement_m)
        self.wall_changes += 1
        self._mesh_disp += float(np.linalg.norm(displacement_m))

    def set_mesh_velocity(self, name, velocity_m_s):
        """Set the velocity [m/s] a wall has in its contacts (move it with :meth:`move_mesh` or a writer)."""
        self.walls.meshes[self.walls.mesh_index(name)].velocity_m_s = np.asarray(velocity_m_s, float).reshape(3)
        self.walls.refresh_state()

    def run(self, steps: int, stop=None, stop_every=None):
        """Advance ``steps`` steps (or until ``stop(sim)`` is true, checked after the writers on every
        ``stop_every``-th step of this run: default the stop object's ``every`` attribute, else 1 = every step).
        Returns the number of steps done.

        The compiled loop (``loop="compiled"``) runs the steps up to the next one on which a writer's trigger
        may fire (:func:`dem.trigger.next_fire`; a plain callable trigger: every step) or ``stop`` is due in
        one compiled call; the trajectory is the Python loop's (tests/test_dem_loop.py)."""
        steps = int(steps)
        require(steps >= 0, "steps", steps, ">= 0")
        if stop_every is None:
            stop_every = getattr(stop, "every", 1) if stop is not None else 1
        ok = isinstance(stop_every, (int, np.integer)) and not isinstance(stop_every, bool) and stop_every >= 1
        require(ok, "stop_every", stop_every, ">= 1 steps (an integer)")
        stop_every = int(stop_every)
        guard = self.energy_guard
        if guard is not None:
            guard.run_starting(self)
        done = 0
        compiled = self.loop == "compiled"
        while done < steps:
            k = 1
            if compiled:
                k = steps - done
                if stop is not None:
                    k = min(k, stop_every - done % stop_every)
                for trig, _ in self.writers:
                    nf = next_fire(trig, self.step)
                    if nf is not None:
                        k = min(k, max(nf - self.step, 1))
                if k >= COMPILED_MIN_STEPS:
                    self._advance(k)
                else:  # a compiled call costs ~3 Python steps (its arguments): the same steps in Python
                    for _ in range(k):
                        self._one_step()
            else:
                self._one_step()
            done += k
            if self.writers:
                t0 = time.perf_counter()
                for trig, w in self.writers:
                    if trig(self.step):
                        w(self)
                self.timings["writers_s"] += time.perf_counter() - t0
            if stop is not None and done % stop_every == 0 and stop(self):
                break
        if guard is not None:
            guard.run_ended(self)
        return done

    def mesh_force_n(self, name) -> np.ndarray:
        """Total force [N] (3,) the particles exert on mesh ``name`` in the last step (contact forces only)."""
        return self._mesh_force[:, self.walls.mesh_index(name), :].sum(axis=0)

    def kinetic_energy_j(self):
        """Translational + rotational kinetic energy [J] of the alive particles."""
        s = self.state
        return float(energy_terms(s.mass_kg, s.inertia_kg_m2, s.velocity_m_s, s.angular_velocity_rad_s,
                                  s.position_m, s.alive, self.gravity)[0])

    def elastic_energy_j(self):
        """Energy [J] stored in the normal springs of the particle-particle and particle-wall contacts at the last
        force evaluation (Hertz: 8/15 E* sqrt(R*) delta^(5/2) = 2/5 F_n delta; Hooke: 1/2 k_n delta^2)."""
        return float(self._pair_diag[:, 3].sum() + self._wall_diag[:, 6].sum())

    def cohesion_energy_j(self):
        """Potential energy [J] (<= 0) of the SJKR cohesion of the particle-particle and particle-wall contacts at
        the last force evaluation: U = -k_c int_0^delta A ds (:func:`dem.contact.sjkr_pair`, :func:`dem.contact.
        sjkr_wall`); 0 without cohesion. The force k_c A(delta) depends on the overlap only and vanishes at
        delta = 0, so it is conservative: E + U is what a collision conserves (less the damping)."""
        return float(self._pair_diag[:, 4].sum() + self._wall_diag[:, 7].sum())

    def potential_energy_j(self):
        """Gravitational potential energy [J] of the alive particles, -sum m g.x (zero at the origin)."""
        s = self.state
        return float(energy_terms(s.mass_kg, s.inertia_kg_m2, s.velocity_m_s, s.angular_velocity_rad_s,
                                  s.position_m, s.alive, self.gravity)[1])

    def n_alive(self):
        return int(np.count_nonzero(self.state.alive))

    # ------------------------------------------------------------------ internals
    def _one_step(self):
        s = self.state
        t0 = time.perf_counter()
        kick_drift(self.bounds_even, s.position_m, s.velocity_m_s, s.angular_velocity_rad_s, s.force_n, s.torque_n_m,
                   s.mass_kg, s.inertia_kg_m2, s.alive, self.x_ref, s.exit_time_s, self.exit_z, self.remove_z,
                   self.time_s, self.dt, self._kd_out)
        self.time_s += self.dt
        self.step += 1
        self.particle_steps += s.n
        dmax2, removed, spread2 = drift_summary(self._kd_out, self._sector is not None)
        if s.n and removed:
            self._harvest_dead()
        if s.n and lists_expired(dmax2, spread2, self._mesh_disp, self.skin, self.walls.n_triangles > 0):
            if not np.isfinite(dmax2):
                self._raise_blowup("non-finite position")
            t1 = time.perf_counter()
            self.timings["force_s"] += t1 - t0
            self._rebuild()
            t0 = time.perf_counter()
            self.timings["rebuild_s"] += t0 - t1
        self._forces_and_kick()
        self.timings["force_s"] += time.perf_counter() - t0

    def _forces_and_kick(self, kick=True):
        # kick=False: forces only (F(0)); a vanishing, not zero, dt keeps the CDT cap's |w| I / dt finite
        kick_dt = self.dt if kick else 1e-300
        s = self.state
        LP.forces_and_kick(self.pair_kernel == "scalar", self.bounds, self.bounds_walls, self._state_tuple(),
                           (self.nl, self.nl_count, self.hist_t, self.hist_r, self.wh_n, self.wh_t, self.wh_r,
                            self.wh_touch), (self.wl_tri, self.wl_code, self.wl_count), self._wall_tuple(),
                           self._tabs, self.shift, self.gravity, self._model_i, self._roll_i, self.history,
                           self.v_char, self.dt, kick_dt,
                           (self.fbuf, self.tbuf, self._pair_diag, self._wall_diag, self._mesh_force,
                            *self._pair_scratch), self._cdt_cap, self._uniform_material, self._mono, False,
                           (self.x_ref, s.exit_time_s, self.exit_z, self.remove_z, self.time_s, self._kd_out),
                           self._sector_tuple())
        self._check_blowup()

    def _sector_tuple(self):
        """The force stage's ``SEC`` argument (dem.seam.seam_forces): the sector's seam arrays, or none."""
        if self._sector is not None:
            return self._sector.kernel_tuple()
        return self._no_sector

    def _state_tuple(self):
        s = self.state
        return tuple(getattr(s, nm) for nm in s.PER_PARTICLE)

    def _wall_tuple(self):
        W = self.walls
        return (W.verts, W.tris, W.topo_tris, W.tri_mesh, W.edge_nb, W.vt_start, W.vt_tris, W.mesh_active,
                W.mesh_vel, W.mesh_mat, W.mesh_one_sided)

    def _compute_forces_initial(self):
        """Forces at t = 0 without a kick (velocity Verlet needs F(0) for the first half kick)."""
        s = self.state
        v0 = s.velocity_m_s.copy()
        w0 = s.angular_velocity_rad_s.copy()
        self.fbuf[:] = 0.0
        self.tbuf[:] = 0.0
        ht, hr, wt, wr, wn, wtouch = (self.hist_t.copy(), self.hist_r.copy(), self.wh_t.copy(), self.wh_r.copy(),
                                      self.wh_n.copy(), self.wh_touch.copy())
        nl = self.nl.copy()  # with the entries' stored-springs flags (dem.neighbors.STORED_BIT)
        sec = self._sector
        if sec is not None:
            sht, shr, snl = sec.sht.copy(), sec.shr.copy(), sec.snl.copy()
        self._forces_and_kick(kick=False)
        self.nl[:] = nl
        if sec is not None:
            sec.sht[:], sec.shr[:], sec.snl[:] = sht, shr, snl
        s.velocity_m_s[:] = v0
        s.angular_velocity_rad_s[:] = w0
        # the history increments of this evaluation used dt; restore so step 1 starts from the given state
        self.hist_t[:], self.hist_r[:], self.wh_t[:], self.wh_r[:], self.wh_n[:], self.wh_touch[:] = ht, hr, wt, wr, wn, wtouch

    def _check_blowup(self):
        check_bounds(self)

    def _raise_blowup(self, what, index=None, cause=None):
        raise_blowup(self, what, index=index, cause=cause)

    def _harvest_dead(self):
        """Log particles that died since the last harvest (their arrays are compacted at the next rebuild)."""
        s = self.state
        if len(self._logged) != s.n:
            self._logged = np.zeros(s.n, bool)
        idx = np.nonzero(~s.alive & ~self._logged)[0]
        if len(idx):
            self.removed.particle_id.extend(s.particle_id[idx].tolist())
            et = np.where(s.exit_time_s[idx] >= 0, s.exit_time_s[idx], self.time_s)
            self.removed.exit_time_s.extend(et.tolist())
            self.removed.removal_time_s.extend([self.time_s] * len(idx))
            self.removed.velocity_m_s.extend(s.velocity_m_s[idx].tolist())
            self.removed.position_m.extend(s.position_m[idx].tolist())
            self._logged[idx] = True

    def _rebuild(self):
        """Compact out dead particles and sort by cell, wrap periodic axes, rebuild the Verlet and wall lists
        and carry the contact histories over."""
        s = self.state
        box = self.box
        # ---- sector (dem.seam.sector_prologue): particles that left the wedge rotate back in
        if self._sector is not None:
            self._sector.wrap(self, self._have_list)
        # particles beyond the open faces leave; periodic axes wrap; the alive particles' bounding box
        wrap = np.empty((s.n, 3), np.int64)
        lo_hi = np.empty((2, 3))
        _, killed = rebuild_prologue(s.position_m, s.alive, box.lo, box.hi, box.length, self._periodic, wrap, lo_hi)
        if killed:
            self._harvest_dead()
        alive = s.alive
        # cell grid: periodic axes exactly the period; others span the alive particles (the compiled loop's)
        LP.cell_grid(lo_hi, box.lo, box.length, self._periodic, 2.0 * self.r_max + self.skin, s.n, self._grid_f,
                     self._grid_i)
        order, cell_start = cell_sort(s.position_m, alive, *self._grid_args())
        # reorder (and compact) everything per particle in cell order at every rebuild: the half list's rule
        # j > i is then a half stencil (dem.neighbors), and memory order follows space (~0.5 ms for 10^4 on
        # one thread); wall springs / rolling torques the model never keeps stay all zero: no reorder
        names = list(s.PER_PARTICLE)
        mine = self._wall_history_names()
        new = permuted_many([getattr(s, nm) for nm in names] + [getattr(self, nm) for nm in mine] + [wrap], order)
        for nm, a in zip(names, new):
            setattr(s, nm, a)
        for nm, a in zip(mine, new[len(names):]):
            setattr(self, nm, a)
        self._logged = np.zeros(s.n, bool)
        self._rebuild_lists(order, new[-1], cell_start)

    def _grid_args(self):
        g, gi = self._grid_f, self._grid_i
        return g[:3], g[3:], gi[:3], gi[3:]

    def _wall_history_names(self):
        """The wall-history arrays the model keeps (reordered at rebuilds; the others stay all zero)."""
        return (["wh_n", "wh_touch"] + (["wh_t"] if self.history else [])
                + (["wh_r"] if self._roll_i == C.ROLL_EPSD else []))

    def _rebuild_lists(self, order, wrap, cell_start):
        """The rebuild after the reorder: pair list (growing its capacity), history transfer from the old list
        (``order`` new -> old index, ``wrap`` the periods subtracted), then :meth:`_rebuild_tail`."""
        s = self.state
        have_old = self._have_list
        if have_old:
            old_nl, old_count = self.nl, self.nl_count
            old_ht, old_hr = self.hist_t, self.hist_r
        n = s.n
        while True:
            # reuse the list arrays of two rebuilds ago (the previous ones are still needed for the history
            # transfer): fresh 1-2 MB arrays every ~10 steps cost page faults
            sl = self._spare_list
            if sl is not None and sl[0].shape[0] >= n and sl[0].shape[1] == self._nl_cap:
                nl, nl_count = sl[0][:n], sl[1][:n]
            else:
                nl = np.empty((n, self._nl_cap), np.int32)  # (j << 5) | image: one int32 load per entry
                nl_count = np.empty(n, np.int64)
            self._spare_list = None
            want = build_pair_list(s.position_m, s.radius_m, self.skin, self._periodic, self.box.length,
                                   self._grid_f[:3], self._grid_f[3:], self._grid_i[:3], self._grid_i[3:],
                                   cell_start, nl, nl_count)
            if want <= self._nl_cap:
                break
            self._nl_cap = int(want + 4)
        self.nl, self.nl_count = nl, nl_count
        if have_old:
            self._spare_list = (old_nl, old_count)  # free for reuse once the histories moved
        # history arrays keep their full shape even when unused (kernels pass entries by index, never read)
        # rows beyond n are never touched: keep buffers while they are large enough (n only shrinks)
        shape = (max(n, 1), self._nl_cap, 3)
        sp = self._spare_hist
        spare = sp if sp is not None and sp[0].shape[0] >= shape[0] and sp[0].shape[1] == shape[1] else None
        self._spare_hist = (old_ht, old_hr) if have_old else None
        self.hist_t, self.hist_r = spare if spare is not None else (np.zeros(shape), np.zeros(shape))
        if have_old and n:
            if self.history:
                transfer_history(order, wrap, self.nl, self.nl_count, old_nl, old_count, old_ht, self.hist_t)
            if self._roll_i == C.ROLL_EPSD:
                transfer_history(order, wrap, self.nl, self.nl_count, old_nl, old_count, old_hr, self.hist_r)
        # ---- sector (dem.sector: make_ghosts, sort_ghosts_to_cells, build_seam_list, history_lookup): the ghosts
        # and the seam list, after the real-real list and its history transfer
        if self._sector is not None:
            self._sector.rebuild(self, order)
        self._rebuild_tail()

    def _rebuild_tail(self):
        """The rebuild's last stage: wall list, material flags, reference positions, chunk bounds, buffers."""
        s = self.state
        n = s.n
        self._build_wall_list()
        # one particle material: the pair kernel writes the pair constants once instead of per contact;
        # identical spheres (the thesis' 7 mm beads): it writes radius, mass and inertia once
        uniform, mono = LP.material_flags(s.material, s.radius_m, s.mass_kg, s.inertia_kg_m2)
        self._uniform_material, self._mono = int(uniform), bool(mono)
        if self.x_ref is None or self.x_ref.shape != s.position_m.shape:
            self.x_ref = s.position_m.copy()
        else:
            self.x_ref[:] = s.position_m
        self._mesh_disp = 0.0
        self._have_list = True
        self.n_rebuilds += 1
        T = self.threads
        # per-thread chunks, one set per kernel, each balanced on that kernel's work per particle (the arrays
        # are compact and in cell order here): the pair loop on its list entries, the wall loop on the wall
        # contacts it tests on top of the reduction and kick every particle costs, the drift evenly
        self.bounds, self.bounds_walls, self.bounds_even = (np.zeros(T + 1, np.int64) for _ in range(3))
        LP.chunk_bounds(self.nl_count, self.wl_count, self.wall_entry_weight,
                        (self.bounds, self.bounds_walls, self.bounds_even))
        rows = n + (self._sector.g if self._sector is not None else 0)  # the sector's ghosts have force rows too
        if self.fbuf is None or self.fbuf.shape[0] != T or self.fbuf.shape[1] < rows:
            rows = rows if self._sector is None else int(1.25 * rows) + 16
            self.fbuf = np.zeros((T, rows, 3))
            self.tbuf = np.zeros((T, rows, 3))
            self._pair_diag = np.zeros((T, 5))
            self._pair_scratch = pair_buffers(T)
            self._wall_diag = np.zeros((T, 8))
            self._kd_out = np.zeros((T, KD_COLS))
        # thread 0's force/torque buffer is the state's force/torque array itself (kick_drift zeroes it after the
        # first half kick, the pair loop accumulates into it, walls_reduce_kick writes the totals back): one
        # (N, 3) stream less per step than a separate buffer (the state arrays were just reordered: re-point)
        for buf, name in ((self.fbuf, "force_n"), (self.tbuf, "torque_n_m")):
            view = buf[0, :n]
            cur = getattr(s, name)
            if cur is not view:
                view[:] = cur
                setattr(s, name, view)
        if self._sector is not None:
            self._sector.clear_ghost_rows(self)
        if self._mesh_force is None or self._mesh_force.shape[0] != T:
            self._mesh_force = np.zeros((T, max(len(self.walls.meshes), 1), 3))
        if numba.get_num_threads() != T:
            numba.set_num_threads(T)

    def _build_wall_list(self):
        s = self.state
        W = self.walls
        n = s.n
        reach = self.r_max + self.skin
        if W.n_triangles == 0:
            self.wl_tri = np.zeros((n, 1), np.int64)
            self.wl_code = np.zeros((n, 1), np.int8)
            self.wl_count = np.zeros(n, np.int64)
            return
        if self._tri_grid is None or self._mesh_disp > 0:
            self._tri_grid = TriangleGrid(W.verts, W.tris, reach)
        g = self._tri_grid
        while True:
            self.wl_tri = np.empty((n, self._wl_cap), np.int64)
            self.wl_code = np.empty((n, self._wl_cap), np.int8)
            self.wl_count = np.empty(n, np.int64)
            want = build_wall_list(s.position_m, s.radius_m, s.alive, self.skin, self._periodic, self.box.lo,
                                   self.box.length, g.lo, g.inv, g.ncell, g.start, g.items, W.verts, W.tris,
                                   self.wl_tri, self.wl_code, self.wl_count)
            if want <= self._wl_cap:
                break
            self._wl_cap = int(want + 2)

    # ------------------------------------------------------------------ the compiled loop's wrapper
    def _advance(self, k):
        """``k`` steps in compiled code (:func:`dem.loop.run_steps`), handling its early exits: a list to grow
        (finished here, then the step's forces resume compiled), a rebuild after a mesh moved, a blow-up
        (raised here as the Python loop raises it)."""
        if self.threads != numba.get_num_threads():
            numba.set_num_threads(self.threads)
        t0 = time.perf_counter()
        phase = LP.PH_STEP
        left = int(k)
        try:
            while left > 0:
                st = self._driver_call(left, phase)
                left -= int(self._drv["ist"][LP.I_DONE])
                if st == LP.DONE:
                    break
                if st == LP.NONFINITE:
                    self._raise_blowup("non-finite position")
                if st == LP.BLOWUP:
                    check_bounds(self)
                    raise AssertionError("the compiled loop saw a bound exceeded that check_bounds does not")
                sec = self._sector
                if sec is not None and st in (LP.NEED_LIST, LP.NEED_SECTOR):   # the compiled wrap's table
                    sec.table = self._sector_table if sec.carries(self) else None
                if st == LP.NEED_REBUILD:
                    self._rebuild()
                elif st == LP.NEED_LIST:
                    self._nl_cap = int(self._drv["ist"][LP.I_WANT] + 4)
                    n = self.state.n
                    order = self._drv["order"][:n].copy()
                    wrap = self._drv["wrap"][:n].copy()
                    _, cell_start = cell_sort(self.state.position_m, self.state.alive, *self._grid_args())
                    self._rebuild_lists(order, wrap, cell_start)
                elif st == LP.NEED_SECTOR:
                    sec.rebuild(self, self._drv["order"][:self.state.n].copy())
                    self._rebuild_tail()
                elif st == LP.NEED_WALL_LIST:
                    self._rebuild_tail()
                phase = LP.PH_FORCES
        finally:
            self.timings["force_s"] += time.perf_counter() - t0

    def _driver_buffers(self):
        """The compiled loop's scratch, sized for the current particles (kept while large enough)."""
        s = self.state
        n = s.n
        wf = 15 + 4 + 18 * (1 + ("wh_t" in self._wall_history_names()) + ("wh_r" in self._wall_history_names()))
        d = self._drv
        if d is None or d["order"].shape[0] < n or d["tmpf"].shape[1] != wf:
            d = self._drv = {
                "order": np.zeros(max(n, 1), np.int64), "wrap": np.zeros((max(n, 1), 3), np.int64),
                "lo_hi": np.zeros((2, 3)), "tmpf": np.zeros((max(n, 1), wf)), "tmpi": np.zeros((max(n, 1), 12), np.int64),
                "log": (np.zeros(max(n, 1), np.int64), np.zeros(max(n, 1)), np.zeros(max(n, 1)),
                        np.zeros((max(n, 1), 3)), np.zeros((max(n, 1), 3))),
                "ist": np.zeros(LP.N_IST, np.int64), "fst": np.zeros(2),
            }
        # the spare list a compiled rebuild writes into (swapped with the current one)
        sl, sh = self._spare_list, self._spare_hist
        if (sl is None or sl[0].shape[0] < n or sl[0].shape[1] != self._nl_cap or sh is None
                or sh[0].shape[0] < max(n, 1) or sh[0].shape[1] != self._nl_cap):
            self._spare_list = (np.empty((n, self._nl_cap), np.int32), np.zeros(n, np.int64))
            self._spare_hist = (np.zeros((max(n, 1), self._nl_cap, 3)), np.zeros((max(n, 1), self._nl_cap, 3)))
        if len(self._logged) != n:
            self._logged = np.zeros(n, bool)
        return d

    def _driver_call(self, k, phase):
        s = self.state
        d = self._driver_buffers()
        ist, fst = d["ist"], d["fst"]
        ist[:] = 0
        ist[LP.I_STEP] = self.step
        ist[LP.I_REBUILDS] = self.n_rebuilds
        ist[LP.I_N] = s.n
        ist[LP.I_UNIFORM] = self._uniform_material
        ist[LP.I_MONO] = int(self._mono)
        ist[LP.I_PSTEPS] = self.particle_steps
        fst[LP.F_TIME] = self.time_s
        fst[LP.F_MESH_DISP] = self._mesh_disp
        g = self._tri_grid
        TG = ((g.lo, g.inv, g.ncell, g.start, g.items) if g is not None else
              (np.zeros(3), np.ones(3), np.ones(3, np.int64), np.zeros(2, np.int64), np.zeros(0, np.int64)))
        sl, sh = self._spare_list, self._spare_hist
        box = self.box
        self._sector_table = LP.run_steps(
            int(k), int(phase), self._state_tuple(),
            (self.nl, self.nl_count, self.hist_t, self.hist_r, self.wh_n, self.wh_t, self.wh_r, self.wh_touch),
            (sl[0], sl[1], sh[0], sh[1]), (self.wl_tri, self.wl_code, self.wl_count), self._wall_tuple(), TG,
            self._tabs, (self.bounds, self.bounds_walls, self.bounds_even),
            (self.fbuf, self.tbuf, self._pair_diag, self._wall_diag, self._mesh_force, *self._pair_scratch,
             self._kd_out),
            (self.x_ref, d["wrap"], d["order"], self._logged, d["lo_hi"], d["tmpf"], d["tmpi"]), d["log"],
            (box.lo, box.hi, box.length, self._periodic, self.shift, self.gravity),
            np.array([self._model_i, self._roll_i, int(self.history), int(self.pair_kernel == "scalar"),
                      self.wall_entry_weight, int(self._sector is not None)], np.int64),
            np.array([self.dt, self.exit_z, self.remove_z, self.skin, 2.0 * self.r_max + self.skin,
                      self.max_overlap_fraction, self.max_speed, self.v_char, self._cdt_cap]),
            ist, fst, self._grid_f, self._grid_i, self._sector_tuple())
        # back to the Python side: counters, the removal log, the swapped lists, the compacted arrays
        self.step = int(ist[LP.I_STEP])
        self.time_s = float(fst[LP.F_TIME])
        self._mesh_disp = float(fst[LP.F_MESH_DISP])
        self.n_rebuilds = int(ist[LP.I_REBUILDS])
        self.particle_steps = int(ist[LP.I_PSTEPS])
        self._uniform_material = int(ist[LP.I_UNIFORM])
        self._mono = bool(ist[LP.I_MONO])
        nlog = int(ist[LP.I_LOG])
        if nlog:
            log_id, log_exit, log_rem, log_v, log_x = d["log"]
            R = self.removed
            R.particle_id.extend(log_id[:nlog].tolist())
            R.exit_time_s.extend(log_exit[:nlog].tolist())
            R.removal_time_s.extend(log_rem[:nlog].tolist())
            R.velocity_m_s.extend(log_v[:nlog].tolist())
            R.position_m.extend(log_x[:nlog].tolist())
        if ist[LP.I_SWAPS] % 2:
            self._spare_list, (self.nl, self.nl_count) = (self.nl, self.nl_count), (sl[0], sl[1])
            self._spare_hist, (self.hist_t, self.hist_r) = (self.hist_t, self.hist_r), (sh[0], sh[1])
        m = int(ist[LP.I_N])
        if m != s.n:
            for nm in s.PER_PARTICLE:
                setattr(s, nm, getattr(s, nm)[:m])
            for nm in ("wh_n", "wh_t", "wh_r", "wh_touch", "x_ref", "_logged", "wl_tri", "wl_code", "wl_count"):
                setattr(self, nm, getattr(self, nm)[:m])
        # the list swapped in may be a spare allocated for more particles: its rows past m are stale (a Python
        # rebuild tail that balanced the pair loop on them sent it into a sector's ghost rows)
        self.nl, self.nl_count = self.nl[:m], self.nl_count[:m]
        return int(ist[LP.I_STATUS])


def warmup():
    """Compile every kernel on a tiny system (two spheres on a periodic two-triangle floor, Hertz with
    history and both rolling models, and Hooke), so compile time never pollutes a measurement."""
    mats = MaterialTable(names=["p", "w"], youngs_modulus_pa=[1e7, 1e7], poisson_ratio=[0.25, 0.3],
                         density_kg_m3=[2500, 7800], restitution=[[0.9, 0.5], [0.5, 0.5]],
                         friction=[[0.3, 0.3], [0.3, 0.3]], rolling_friction=[[0.1, 0.1], [0.1, 0.1]])
    floor = Mesh(np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], float),
                 np.array([[0, 1, 2], [0, 2, 3]]), material=1, name="floor")
    for model, rolling, kernel in (("hertz", "cdt", "blocked"), ("hertz", "epsd", "blocked"), ("hooke", "off", "blocked"),
                                   ("hertz", "cdt", "scalar")):
        st = ParticleState.from_spheres([[0.05, 0.05, 0.0051], [0.05, 0.05, 0.0152]], 0.005, 2500.0)
        sim = Simulation(st, mats, Box([0, 0, -0.05], [0.1, 0.1, 0.1], (True, True, False)), [floor],
                         dt_s=1e-5, model=model, rolling=rolling, threads=1, pair_kernel=kernel)
        sim.run(3)
    # a sector (dem.sector): two touching spheres across the seam of a quarter, one beyond it (wraps), a rebuild
    # with the histories carried
    st = ParticleState.from_spheres([[0.05, 0.004, 0.0051], [0.0055, 0.05, 0.0051], [0.03, -0.002, 0.0051]],
                                    0.005, 2500.0)
    sim = Simulation(st, mats, Box([-0.1, -0.1, -0.05], [0.1, 0.1, 0.1]), [floor], dt_s=1e-5, rolling="cdt",
                     threads=1, sector=Sector(4, (0.0, 0.0)))
    sim.run(3)
    sim._rebuild()
