"""The compiled run loop: the steps between two Python events in one compiled call (no Python per step).

:func:`run_steps` advances up to K steps entirely in compiled code: first half kick and drift, exit crossings
and removals (logged into preallocated buffers the Python side turns into :class:`dem.simulation.RemovedLog`),
the rebuild decision and the rebuild itself (prologue, cell sort, in-place reorder, pair list, history
transfer, wall list, chunk bounds), forces, walls, the second half kick and the blow-up bounds. It returns
early with a status when something needs Python: a list's capacity is exceeded (Python grows it, finishes the
rebuild and resumes with the step's forces), a mesh moved (its triangle grid is rebuilt in Python), or a bound
was exceeded (Python raises the same :class:`dem.errors.BlowUpError` as the Python loop, through
:func:`dem.guards.check_bounds` / :func:`dem.guards.raise_blowup`). :class:`dem.simulation.Simulation` decides
K from the writers' triggers (:func:`dem.trigger.next_fire`) and the stop criterion's period.

The step sequence lives here once: :func:`forces_and_kick` is the force stage of both loops (the Python loop
of :class:`~dem.simulation.Simulation` calls it too), and :func:`run_steps` is the compiled twin of
``Simulation._one_step`` (a new per-step kernel goes into both: they are tested equal, tests/test_dem_loop.py).
The rebuild's helpers :func:`cell_grid` and :func:`balanced_bounds` are shared by both loops, so their lists
and chunks are the same to the bit.

Kernel tables travel as one tuple ``tabs`` (E_eff, G_eff, damp_n, damp_t, hooke_damp, mu, mu_roll, and any
table a new law adds), unpacked with ``*tabs`` where the kernels are called.
"""
import math

import numpy as np
from numba import njit, prange

from dem.config import NJIT, NJIT_PARALLEL
from dem.contact import ROLL_EPSD
from dem.forces import diag_summary, pair_forces, pair_forces_scalar, walls_reduce_kick
from dem.integrate import drift_summary, kick_drift, lists_expired
from dem.neighbors import build_pair_list, cell_sort, rebuild_prologue, transfer_history
from dem.seam import seam_forces, seam_stage, sector_prologue
from dem.walls import build_wall_list

# exact arithmetic (no fastmath): both loops compute the same grid and chunks from the same numbers
NJIT_EXACT = dict(cache=True, error_model="numpy")

# statuses of run_steps
DONE = 0            # all K steps done
NEED_LIST = 1       # the pair list overflowed during a rebuild: Python grows it and finishes the rebuild
NEED_WALL_LIST = 2  # the wall list overflowed: Python grows it and finishes the rebuild (pair lists are done)
BLOWUP = 3          # a per-step bound was exceeded (the step is complete): Python raises via check_bounds
NONFINITE = 4       # a non-finite position before a rebuild: Python raises "non-finite position"
NEED_REBUILD = 5    # a rebuild is due after a mesh moved (its triangle grid is rebuilt in Python)
NEED_SECTOR = 6     # a sector's ghost rows, seam list or force rows must grow: Python finishes the rebuild from
                    # the seam stage on (the real-real list is done; run_steps returns the history table)
                    # (the wedge's wrap, ghosts and seam list are dem.sector's Python tier): Python rebuilds

# phases to start in
PH_STEP = 0    # a new step
PH_FORCES = 1  # the current step's forces (after Python finished its rebuild)

# ist (int64) slots: in/out counters of run_steps
I_STEP, I_REBUILDS, I_SWAPS, I_N, I_UNIFORM, I_MONO, I_PSTEPS, I_LOG, I_STATUS, I_WANT, I_DONE = range(11)
N_IST = 11
# fst (float64) slots
F_TIME, F_MESH_DISP = 0, 1


@njit(**NJIT_EXACT)
def cell_grid(lo_hi, box_lo, box_len, periodic, cut, n, grid_f, grid_i):
    """The rebuild's cell grid: periodic axes exactly the period, the others the alive particles' bounding box
    ``lo_hi`` (2, 3) [m] grown by 1e-9 m; cells of at least ``cut`` [m], at most max(8 n, 1000) of them (halved
    until they fit). Writes ``grid_f`` (6,) = origin glo [m] (3), cells per metre ginv (3) and ``grid_i`` (6,) =
    cells per axis ncell (3), cell-id strides (3) with the axis of most cells varying slowest (ties: the lower
    axis slower), as :func:`dem.neighbors.cell_strides`."""
    ext = np.empty(3)
    for a in range(3):
        if periodic[a]:
            grid_f[a] = box_lo[a]
            ext[a] = box_len[a]
        else:
            grid_f[a] = lo_hi[0, a] - 1e-9
            ext[a] = max(lo_hi[1, a] - lo_hi[0, a], 0.0) + 2e-9
        grid_i[a] = max(np.int64(math.floor(ext[a] / cut)), 1)
    lim = max(8 * n, 1000)
    while grid_i[0] * grid_i[1] * grid_i[2] > lim:
        for a in range(3):
            grid_i[a] = max(grid_i[a] // 2, 1)
    for a in range(3):
        grid_f[3 + a] = grid_i[a] / ext[a]
    o = np.array([0, 1, 2])  # axes slowest first: a stable sort on -ncell
    for _ in range(2):
        for k in range(2):
            if grid_i[o[k]] < grid_i[o[k + 1]]:
                t = o[k]
                o[k] = o[k + 1]
                o[k + 1] = t
    s = 1
    for k in range(2, -1, -1):
        grid_i[3 + o[k]] = s
        s *= grid_i[o[k]]


@njit(**NJIT_EXACT)
def balanced_bounds(count, add, mul, out):
    """Chunk starts ``out`` (T + 1,) int64 splitting particles 0..n-1 (n = len(count)) into T contiguous chunks
    of about equal total work ``add + mul * count[i]`` (non-negative): chunk k starts at the first particle
    whose cumulative work reaches k / T of the total."""
    threads = out.shape[0] - 1
    n = count.shape[0]
    out[0] = 0
    if n == 0:
        for k in range(threads + 1):
            out[k] = 0
        return
    total = 0
    for i in range(n):
        total += add + mul * count[i]
    q = total / threads
    c = 0
    i = 0
    for k in range(1, threads):
        target = k * q
        while i < n:
            ci = c + add + mul * count[i]
            if ci >= target:
                break
            c = ci
            i += 1
        out[k] = i
    out[threads] = n


@njit(**NJIT)
def material_flags(mat, radius, mass, inertia):
    """(uniform material index or -1, all spheres identical in radius, mass and inertia) of the particles."""
    n = mat.shape[0]
    uniform = -1
    mono = n > 0
    if n:
        uniform = mat[0]
        for i in range(n):
            if mat[i] != mat[0]:
                uniform = -1
            if radius[i] != radius[0] or mass[i] != mass[0] or inertia[i] != inertia[0]:
                mono = False
    return uniform, mono


@njit(**NJIT)
def forces_and_kick(scalar, bounds, bounds_walls, S, L, WL, WG, tabs, shift, gravity, model, rolling, history,
                    v_char, dt, kick_dt, BUF, cdt_cap, uniform, mono, fuse, KD, SEC):
    """The force stage of a step (both loops): pair forces over the half list (blocked or ``scalar`` kernel),
    a sector's seam contacts (``SEC``: :func:`dem.seam.seam_forces`; :func:`dem.seam.no_sector_tuple`
    without a sector), then the walls, the reduction of the per-thread buffers, gravity and the second half kick
    with ``kick_dt``
    (see :func:`dem.forces.pair_forces` and :func:`dem.forces.walls_reduce_kick` for the arrays). ``S`` is the
    particle state tuple (x, v, w, f, tq, radius, mass, inertia, mat, pid, alive, exit_time), ``L`` (nl,
    nl_count, hist_t, hist_r, wh_n, wh_t, wh_r, wh_touch), ``WL`` the wall list, ``WG`` the wall set's arrays,
    ``BUF`` (fbuf, tbuf, pair_diag, wall_diag, mesh_force, cbuf, cibuf). With ``fuse`` the walls' pass also does
    the next step's first half kick and drift (``KD`` = (x_ref, exit_time, exit z [m], removal z [m], the next
    step's start time [s], kd_out), :func:`dem.integrate.kick_drift`'s arguments): the compiled loop's steps
    that are followed by another step in the same call."""
    x, v, w, f, tq, radius, mass, inertia, mat, pid, alive, exit_t = S
    nl, nlc, ht, hr, wh_n, wh_t, wh_r, wh_touch = L
    wl_tri, wl_code, wl_count = WL
    verts, tris, topo_tris, tri_mesh, edge_nb, vt_start, vt_tris, mesh_active, mesh_vel, mesh_mat, one_sided = WG
    fbuf, tbuf, pair_diag, wall_diag, mesh_force, cbuf, cibuf = BUF
    if scalar:
        pair_forces_scalar(bounds, x, v, w, radius, mass, inertia, mat, alive, nl, nlc, shift, ht, hr, *tabs, model,
                           rolling, history, v_char, dt, fbuf, tbuf, pair_diag, cdt_cap)
    else:
        pair_forces(bounds, x, v, w, radius, mass, inertia, mat, alive, nl, nlc, shift, ht, hr, *tabs, model,
                    rolling, history, v_char, dt, fbuf, tbuf, pair_diag, cdt_cap, uniform, mono, cbuf, cibuf)
    seam_forces(scalar, SEC, shift, tabs, model, rolling, history, v_char, dt, fbuf, tbuf, pair_diag, cdt_cap,
                uniform, mono, cbuf, cibuf)
    walls_reduce_kick(bounds_walls, x, v, w, f, tq, radius, mass, inertia, mat, alive, fbuf, tbuf, wl_tri, wl_code,
                      wl_count, shift, verts, tris, topo_tris, tri_mesh, edge_nb, vt_start, vt_tris, mesh_active,
                      mesh_vel, mesh_mat, one_sided, wh_n, wh_t, wh_r, wh_touch, *tabs, model, rolling, history,
                      v_char, kick_dt, gravity, wall_diag, mesh_force, cdt_cap, fuse, *KD)


@njit(**NJIT)
def harvest(n, alive, logged, pid, exit_t, v, x, time_s, LOG, nlog):
    """Log particles 0..n-1 that died and were not logged yet into the buffers ``LOG`` (id, exit time [s] (the
    removal time when no exit plane was crossed), removal time [s], velocity (3) [m/s], position (3) [m]) from
    entry ``nlog`` on; returns the new count. Mutates ``logged`` and ``LOG``."""
    log_id, log_exit, log_rem, log_v, log_x = LOG
    for i in range(n):
        if not alive[i] and not logged[i]:
            log_id[nlog] = pid[i]
            log_exit[nlog] = exit_t[i] if exit_t[i] >= 0 else time_s
            log_rem[nlog] = time_s
            for a in range(3):
                log_v[nlog, a] = v[i, a]
                log_x[nlog, a] = x[i, a]
            logged[i] = True
            nlog += 1
    return nlog


@njit(**NJIT_PARALLEL)
def _permute_in_place(n, order, F, FW, wh_touch, I32, I64, alive, tmpf, tmpi):
    """Rows 0..n-1 of every array become their rows ``order`` (a permutation of 0..n-1): the float arrays ``F``
    (a tuple of (N, w) views) through ``tmpf`` (>= n rows, sum of the widths of F and FW), the integer ones
    (``I32`` (N, w) int32 views, ``I64`` (N, w) int64 views, ``alive``) through ``tmpi``. The wall histories
    ``FW`` only for particles with a wall contact (a slot in use in ``wh_touch``, which is in ``I32``): a free
    slot is never read (the wall loop starts a contact from zero), and most beads touch no wall, so their
    wall rows (18 doubles per history) are not moved. Two parallel passes: gather all, write back."""
    for i in prange(n):
        o = order[i]
        c = 0
        for k in range(len(F)):
            a = F[k]
            for q in range(a.shape[1]):
                tmpf[i, c] = a[o, q]
                c += 1
        touched = False
        for q in range(wh_touch.shape[1]):
            if wh_touch[o, q] != 0:
                touched = True
        if touched:
            for k in range(len(FW)):
                a = FW[k]
                for q in range(a.shape[1]):
                    tmpf[i, c] = a[o, q]
                    c += 1
        c = 0
        for k in range(len(I32)):
            a = I32[k]
            for q in range(a.shape[1]):
                tmpi[i, c] = a[o, q]
                c += 1
        for k in range(len(I64)):
            a = I64[k]
            for q in range(a.shape[1]):
                tmpi[i, c] = a[o, q]
                c += 1
        tmpi[i, c] = alive[o]
    for i in prange(n):
        c = 0
        for k in range(len(F)):
            a = F[k]
            for q in range(a.shape[1]):
                a[i, q] = tmpf[i, c]
                c += 1
        c = 0
        for k in range(len(I32)):
            a = I32[k]
            for q in range(a.shape[1]):
                a[i, q] = tmpi[i, c]
                c += 1
        for k in range(len(I64)):
            a = I64[k]
            for q in range(a.shape[1]):
                a[i, q] = tmpi[i, c]
                c += 1
        alive[i] = tmpi[i, c] != 0
        touched = False
        for q in range(wh_touch.shape[1]):
            if wh_touch[i, q] != 0:  # (already the new row)
                touched = True
        if touched:
            c = 0
            for k in range(len(F)):
                c += F[k].shape[1]
            for k in range(len(FW)):
                a = FW[k]
                for q in range(a.shape[1]):
                    a[i, q] = tmpf[i, c]
                    c += 1


@njit(**NJIT)
def _col(a):
    """(N,) array as an (N, 1) view."""
    return a.reshape((a.shape[0], 1))


@njit(**NJIT)
def _rows(a):
    """(N, K, 3) array as an (N, 3K) view."""
    return a.reshape((a.shape[0], a.shape[1] * a.shape[2]))


@njit(**NJIT)
def rebuild_sort(n, S, WH, AUX, GEO, cut, rolling, history, time_s, LOG, nlog, grid_f, grid_i):
    """First half of a rebuild in place: kill particles beyond the open faces (logged), wrap periodic axes, the
    cell grid (:func:`cell_grid`), the cell sort, and every per-particle array reordered in place so that the
    m alive particles come first in cell order and the dead ones after them (compacted out by the caller's
    views of the first m rows). Returns (m, nlog, cell_start); ``AUX[2]`` (order) holds the old index of each
    new particle, ``AUX[1]`` (wrap) the periods subtracted (new order)."""
    x, v, w, f, tq, radius, mass, inertia, mat, pid, alive, exit_t = S
    wh_n, wh_t, wh_r, wh_touch = WH
    x_ref, wrap, order_full, logged, lo_hi, tmpf, tmpi = AUX
    box_lo, box_hi, box_len, periodic, shift, gravity = GEO
    _, killed = rebuild_prologue(x[:n], alive[:n], box_lo, box_hi, box_len, periodic, wrap[:n], lo_hi)
    if killed:
        nlog = harvest(n, alive, logged, pid, exit_t, v, x, time_s, LOG, nlog)
    cell_grid(lo_hi, box_lo, box_len, periodic, cut, n, grid_f, grid_i)
    order, cell_start = cell_sort(x[:n], alive[:n], grid_f[0:3], grid_f[3:6], grid_i[0:3], grid_i[3:6])
    m = order.shape[0]
    for i in range(m):
        order_full[i] = order[i]
    k = m
    for i in range(n):
        if not alive[i]:
            order_full[k] = i
            k += 1
    # the model's unused wall springs / rolling torques stay all zero: not reordered (as the Python loop)
    none = np.empty((n, 0))
    wt = _rows(wh_t) if history else none
    wr = _rows(wh_r) if rolling == ROLL_EPSD else none
    F = (x, v, w, f, tq, _col(radius), _col(mass), _col(inertia), _col(exit_t))
    _permute_in_place(n, order_full, F, (_rows(wh_n), wt, wr), wh_touch, (_col(mat), wh_touch), (_col(pid), wrap),
                      alive, tmpf, tmpi)
    for i in range(n):
        logged[i] = i >= m
    return m, nlog, cell_start


@njit(**NJIT)
def rebuild_pairs(m, n_old, S, L_old, L_new, AUX, skin, periodic, box_len, grid_f, grid_i, cell_start, rolling,
                  history):
    """Second stage: the half list of the m (sorted) particles into ``L_new`` (nl, nl_count, hist_t, hist_r)
    and the contact histories carried over from ``L_old`` (rows 0..n_old-1, old order). Returns the largest
    row length wanted; when it exceeds the capacity nothing is transferred (the caller grows the list)."""
    x, v, w, f, tq, radius, mass, inertia, mat, pid, alive, exit_t = S
    onl, onlc, oht, ohr = L_old
    nnl, nnlc, nht, nhr = L_new
    x_ref, wrap, order_full, logged, lo_hi, tmpf, tmpi = AUX
    want = build_pair_list(x[:m], radius[:m], skin, periodic, box_len, grid_f[0:3], grid_f[3:6], grid_i[0:3],
                           grid_i[3:6], cell_start, nnl[:m], nnlc[:m])
    if want > nnl.shape[1] or m == 0:
        return want
    if history:
        transfer_history(order_full[:m], wrap[:m], nnl[:m], nnlc[:m], onl[:n_old], onlc[:n_old], oht, nht)
    if rolling == ROLL_EPSD:
        transfer_history(order_full[:m], wrap[:m], nnl[:m], nnlc[:m], onl[:n_old], onlc[:n_old], ohr, nhr)
    return want


@njit(**NJIT)
def rebuild_walls(m, S, WL, WG, TG, GEO, skin):
    """Third stage: the wall list of the m particles. Returns the largest row length wanted (> capacity: the
    caller grows it)."""
    x, v, w, f, tq, radius, mass, inertia, mat, pid, alive, exit_t = S
    wl_tri, wl_code, wl_count = WL
    verts, tris = WG[0], WG[1]
    g_lo, g_inv, g_ncell, g_start, g_items = TG
    box_lo, box_hi, box_len, periodic, shift, gravity = GEO
    if tris.shape[0] == 0:
        for i in range(m):
            wl_count[i] = 0
        return 0
    return build_wall_list(x[:m], radius[:m], alive[:m], skin, periodic, box_lo, box_len, g_lo, g_inv, g_ncell,
                           g_start, g_items, verts, tris, wl_tri[:m], wl_code[:m], wl_count[:m])


@njit(**NJIT)
def chunk_bounds(nl_count, wl_count, wall_weight, B):
    """The per-kernel chunks ``B`` = (pair, wall, even) bounds of the particles 0..n-1 (n = len(nl_count)),
    balanced on each kernel's work: list entries + 1, 1 + wall_weight x wall-list entries, one per particle."""
    balanced_bounds(nl_count, 1, 1, B[0])
    balanced_bounds(wl_count, 1, wall_weight, B[1])
    balanced_bounds(nl_count, 1, 0, B[2])


@njit(**NJIT)
def run_steps(k_steps, phase, S, L, LS, WL, WG, TG, tabs, B, BUF, AUX, LOG, GEO, ip, fp, ist, fst, grid_f, grid_i,
              SEC):
    """Advance up to ``k_steps`` steps of velocity Verlet with the rebuilds they need, without Python.

    Arrays (mutated in place, rows 0..n-1 in use, n = ``ist[I_N]``): ``S`` particle state (x, v, w, f, tq,
    radius, mass, inertia, mat, pid, alive, exit_time); ``L`` (nl, nl_count, hist_t, hist_r, wh_n, wh_t, wh_r,
    wh_touch) the current lists and wall histories, ``LS`` (nl, nl_count, hist_t, hist_r) the spare list a
    rebuild writes into (then the two swap: ``ist[I_SWAPS]`` counts the swaps); ``WL`` (wl_tri, wl_code,
    wl_count); ``WG`` the wall set's arrays; ``TG`` the triangle grid (lo, inv, ncell, start, items); ``tabs``
    the pair tables; ``B`` (pair, wall, even) chunk bounds; ``BUF`` (fbuf, tbuf, pair_diag, wall_diag,
    mesh_force, cbuf, cibuf, kd_out); ``AUX`` (x_ref, wrap, order, logged, lo_hi, tmpf, tmpi); ``LOG`` removal
    log buffers (>= n rows; entry count ``ist[I_LOG]``); ``GEO`` (box lo, hi, length, periodic, shift, gravity).
    ``SEC`` a sector's seam arrays (:meth:`dem.sector.SectorImages.kernel_tuple`, or
    :func:`dem.seam.no_sector_tuple`). ``ip`` int64 = [model, rolling, history, scalar pair kernel, wall-entry
    weight, sector]: with a sector a rebuild wraps the particles into the wedge and tables their histories
    first (:func:`dem.seam.sector_prologue`) and builds the ghosts and the seam list after the real-real list
    (:func:`dem.seam.seam_stage`; status NEED_SECTOR when one of them must grow), and the lists expire when
    displacements rotated about the axis may differ by a skin (:func:`dem.integrate.drift_summary` with
    ``about_z``); ``fp`` float64 = [dt [s], exit plane z [m], removal z [m], skin [m], cell size [m], max
    overlap fraction, max speed [m/s], v_char [m/s], CDT cap]; ``ist``/``fst`` the counters (I_/F_ slots); ``grid_f``/``grid_i`` the last cell grid.

    ``phase`` PH_STEP starts a new step, PH_FORCES the current step's forces (Python finished its rebuild).
    Sets ``ist[I_STATUS]`` (DONE or the reason for Python), ``ist[I_DONE]`` the steps completed and
    ``ist[I_WANT]`` a list's wanted capacity. Returns a sector's history table (keys, values) of the last
    rebuild (empty without one), which Python needs when it finishes a rebuild (NEED_LIST, NEED_SECTOR)."""
    x, v, w, f, tq, radius, mass, inertia, mat, pid, alive, exit_t = S
    nl, nlc, ht, hr, wh_n, wh_t, wh_r, wh_touch = L
    snl, snlc, sht, shr = LS
    fbuf, tbuf, pair_diag, wall_diag, mesh_force, cbuf, cibuf, kd_out = BUF
    x_ref, wrap, order_full, logged, lo_hi, tmpf, tmpi = AUX
    box_lo, box_hi, box_len, periodic, shift, gravity = GEO
    model = ip[0]
    rolling = ip[1]
    history = ip[2] != 0
    scalar = ip[3] != 0
    wall_weight = ip[4]
    sector = ip[5] != 0
    dt = fp[0]
    exit_z = fp[1]
    remove_z = fp[2]
    skin = fp[3]
    cut = fp[4]
    max_ovl = fp[5]
    max_speed = fp[6]
    v_char = fp[7]
    cdt_cap = fp[8]
    step = ist[I_STEP]
    n = ist[I_N]
    uniform = ist[I_UNIFORM]
    mono = ist[I_MONO] != 0
    psteps = ist[I_PSTEPS]
    nlog = ist[I_LOG]
    time_s = fst[F_TIME]
    mesh_disp = fst[F_MESH_DISP]
    have_tris = WG[1].shape[0] > 0
    done = 0
    status = DONE
    want = 0
    BUFF = (fbuf, tbuf, pair_diag, wall_diag, mesh_force, cbuf, cibuf)
    drifted = False  # this step's first half kick and drift were done by the previous step's walls pass
    carry = history or rolling == ROLL_EPSD   # a sector carries its seam histories
    r_max = 0.5 * (cut - skin)
    keys = np.empty(0, np.int64)
    vals = np.empty((0, 6))
    while done < k_steps:
        if phase == PH_STEP:
            if not drifted:
                kick_drift(B[2], x, v, w, f, tq, mass, inertia, alive, x_ref, exit_t, exit_z, remove_z, time_s, dt,
                           kd_out)
            drifted = False
            time_s += dt
            step += 1
            psteps += n
            dmax2, removed, spread2 = drift_summary(kd_out, sector)
            if n and removed:
                nlog = harvest(n, alive, logged, pid, exit_t, v, x, time_s, LOG, nlog)
            if n and lists_expired(dmax2, spread2, mesh_disp, skin, have_tris):
                if not math.isfinite(dmax2):
                    status = NONFINITE
                    break
                if mesh_disp > 0.0 and have_tris:
                    status = NEED_REBUILD
                    break
                n_old = n
                if sector:
                    keys, vals = sector_prologue(n, x, v, w, f, tq, alive, pid, wh_n, wh_t, wh_r, nl, nlc, ht, hr,
                                                 carry, SEC)
                n, nlog, cell_start = rebuild_sort(n, S, (wh_n, wh_t, wh_r, wh_touch), AUX, GEO, cut, rolling,
                                                   history, time_s, LOG, nlog, grid_f, grid_i)
                want = rebuild_pairs(n, n_old, S, (nl, nlc, ht, hr), LS, AUX, skin, periodic, box_len, grid_f,
                                     grid_i, cell_start, rolling, history)
                if want > snl.shape[1]:
                    status = NEED_LIST
                    break
                # the new list is current; the old one is the next rebuild's spare
                nl, snl = snl, nl
                nlc, snlc = snlc, nlc
                ht, sht = sht, ht
                hr, shr = shr, hr
                LS = (snl, snlc, sht, shr)
                ist[I_SWAPS] += 1
                if sector:
                    if seam_stage(n, pid, nl, nlc, ht, hr, order_full, keys, vals, carry, skin, r_max, fbuf, tbuf,
                                  True, SEC) != 0:
                        status = NEED_SECTOR
                        break
                    balanced_bounds(SEC[10][:n], 1, 1, SEC[13])
                want = rebuild_walls(n, S, WL, WG, TG, GEO, skin)
                if want > WL[0].shape[1]:
                    status = NEED_WALL_LIST
                    break
                uniform, mono = material_flags(mat[:n], radius[:n], mass[:n], inertia[:n])
                for i in range(n):
                    for a in range(3):
                        x_ref[i, a] = x[i, a]
                mesh_disp = 0.0
                ist[I_REBUILDS] += 1
                chunk_bounds(nlc[:n], WL[2][:n], wall_weight, B)
        phase = PH_STEP
        # a next step in this call: its first half kick and drift ride on the walls' pass (the same arithmetic,
        # one sweep over the particle arrays fewer); the last step leaves the totals in f/tq for the writers
        fuse = done + 1 < k_steps
        forces_and_kick(scalar, B[0], B[1], S, (nl, nlc, ht, hr, wh_n, wh_t, wh_r, wh_touch), WL, WG, tabs, shift,
                        gravity, model, rolling, history, v_char, dt, dt, BUFF, cdt_cap, uniform, mono, fuse,
                        (x_ref, exit_t, exit_z, remove_z, time_s, kd_out), SEC)
        drifted = fuse
        done += 1
        wp, ww, v2, behind = diag_summary(pair_diag, wall_diag)
        if not (wp <= max_ovl and ww <= max_ovl and behind == 0.0 and v2 <= max_speed * max_speed):
            status = BLOWUP
            break
    ist[I_STEP] = step
    ist[I_N] = n
    ist[I_UNIFORM] = uniform
    ist[I_MONO] = 1 if mono else 0
    ist[I_PSTEPS] = psteps
    ist[I_LOG] = nlog
    ist[I_STATUS] = status
    ist[I_WANT] = want
    ist[I_DONE] = done
    fst[F_TIME] = time_s
    fst[F_MESH_DISP] = mesh_disp
    return keys, vals
