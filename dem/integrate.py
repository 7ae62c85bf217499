"""Velocity Verlet for translation and rotation (as LIGGGHTS ``nve/sphere``).

A step is: :func:`kick_drift` (first half kick, drift, exit-plane crossings),
forces (:mod:`dem.forces`), and the second half kick inside :func:`dem.forces.walls_reduce_kick`. The
velocity-dependent contact damping sees the half-step velocity, as in LIGGGHTS. Between two steps with no Python
in between (inside the compiled loop, :mod:`dem.loop`) the second half kick of one step and the first half kick
and drift of the next run in the same pass over the particles (:func:`kick_drift_one` called by
walls_reduce_kick): the same arithmetic in the same order, one sweep over x, v, w, f, tq fewer per step.
"""
import math

import numpy as np
from numba import njit, prange

from dem.config import NJIT, NJIT_PARALLEL


@njit(inline="always", **NJIT)  # numba-IR inlined: an out-of-line call per particle cost +70% (measured)
def kick_drift_one(i, x, v, w, f, tq, mass, inertia, alive, x_ref, exit_time, exit_z, remove_z, time_s, dt):
    """:func:`kick_drift` for particle i (alive): first half kick, f/tq zeroed, drift, exit crossing, removal.
    Returns (squared displacement since the last rebuild [m^2] (inf when NaN), or -1.0 when the particle fell
    below ``remove_z`` (then marked dead); the displacement x - x_ref (3) [m]). Mutates row i of v, w, f, tq,
    x, exit_time, alive."""
    h = 0.5 * dt / mass[i]
    v[i, 0] += h * f[i, 0]
    v[i, 1] += h * f[i, 1]
    v[i, 2] += h * f[i, 2]
    hI = 0.5 * dt / inertia[i]
    w[i, 0] += hI * tq[i, 0]
    w[i, 1] += hI * tq[i, 1]
    w[i, 2] += hI * tq[i, 2]
    # f and tq are the pair loop's thread-0 force/torque accumulators (dem.simulation): zero them for it
    f[i, 0] = 0.0
    f[i, 1] = 0.0
    f[i, 2] = 0.0
    tq[i, 0] = 0.0
    tq[i, 1] = 0.0
    tq[i, 2] = 0.0
    z_old = x[i, 2]
    x[i, 0] += dt * v[i, 0]
    x[i, 1] += dt * v[i, 1]
    x[i, 2] += dt * v[i, 2]
    if exit_time[i] < 0.0 and z_old >= exit_z and x[i, 2] < exit_z:
        exit_time[i] = time_s + dt
    if x[i, 2] < remove_z:
        alive[i] = False
        return -1.0, 0.0, 0.0, 0.0
    e0 = x[i, 0] - x_ref[i, 0]
    e1 = x[i, 1] - x_ref[i, 1]
    e2 = x[i, 2] - x_ref[i, 2]
    d = e0 * e0 + e1 * e1 + e2 * e2
    if d != d:  # NaN positions force a rebuild, where the blow-up check names them
        return np.inf, 0.0, 0.0, 0.0
    return d, e0, e1, e2


#: columns of the per-thread drift summary ``out`` (T, KD_COLS) of :func:`kick_drift` (and of the fused pass of
#: dem.forces.walls_reduce_kick): max squared displacement [m^2], particles removed, min displacement per axis
#: (3) [m], max displacement per axis (3) [m] (displacements x - x_ref since the last rebuild, alive particles)
KD_COLS = 8


@njit(inline="always", **NJIT)
def drift_fold(d, e0, e1, e2, dmax, removed, lo0, lo1, lo2, hi0, hi1, hi2):
    """One particle's :func:`kick_drift_one` result (d, e0, e1, e2) folded into a thread's running drift summary
    (max squared displacement, removed count, per-axis min and max displacement): returns the updated eight."""
    if d < 0.0:
        return dmax, removed + 1.0, lo0, lo1, lo2, hi0, hi1, hi2
    return (d if d > dmax else dmax), removed, min(lo0, e0), min(lo1, e1), min(lo2, e2), max(hi0, e0), \
        max(hi1, e1), max(hi2, e2)


@njit(inline="always", **NJIT)
def drift_record(out, t, dmax, removed, lo0, lo1, lo2, hi0, hi1, hi2):
    """Write thread t's drift summary into row t of ``out`` (T, KD_COLS) (see :data:`KD_COLS`)."""
    out[t, 0] = dmax
    out[t, 1] = removed
    out[t, 2] = lo0
    out[t, 3] = lo1
    out[t, 4] = lo2
    out[t, 5] = hi0
    out[t, 6] = hi1
    out[t, 7] = hi2


@njit(**NJIT_PARALLEL)
def kick_drift(bounds, x, v, w, f, tq, mass, inertia, alive, x_ref, exit_time, exit_z, remove_z,
               time_s, dt, out):
    """First half kick and drift; records exit-plane crossings and marks particles below ``remove_z`` dead.

    Mutates: ``v``, ``w`` (+ dt/2 F/m, dt/2 T/I), ``f``, ``tq`` (zeroed after the kick: they are the pair
    loop's thread-0 force/torque accumulators), ``x`` (+ dt v), ``exit_time`` (time [s] of the first
    downward crossing of z = exit_z), ``alive`` (False below ``remove_z``; compacted out at the next rebuild),
    ``out`` (T, KD_COLS): the drift summary of :data:`KD_COLS` (alive particles, displacements since the last
    rebuild, particles removed this step).
    """
    nthreads = bounds.shape[0] - 1
    for t in prange(nthreads):
        dmax = 0.0
        removed = 0.0
        lo0 = lo1 = lo2 = np.inf
        hi0 = hi1 = hi2 = -np.inf
        for i in range(np.uint64(bounds[t]), np.uint64(bounds[t + 1])):  # unsigned: no wraparound code
            if not alive[i]:
                continue
            d, e0, e1, e2 = kick_drift_one(i, x, v, w, f, tq, mass, inertia, alive, x_ref, exit_time, exit_z,
                                           remove_z, time_s, dt)
            dmax, removed, lo0, lo1, lo2, hi0, hi1, hi2 = drift_fold(d, e0, e1, e2, dmax, removed, lo0, lo1, lo2,
                                                                     hi0, hi1, hi2)
        drift_record(out, t, dmax, removed, lo0, lo1, lo2, hi0, hi1, hi2)


@njit(cache=True)
def drift_summary(out, about_z):
    """(largest squared displacement since the last rebuild [m^2], particles removed, bound on the squared
    difference of any two displacements [m^2]) of :func:`kick_drift`'s per-thread ``out`` (T, KD_COLS): one
    compiled call per step instead of NumPy reductions (~10 us each).

    The bound is the squared diagonal of the displacements' bounding box; with ``about_z`` (a sector, whose
    ghosts move by displacements rotated about the vertical axis: :mod:`dem.sector`) it bounds |d_i - R d_j|
    for every rotation R about z as well: the horizontal parts differ by at most twice the largest horizontal
    displacement (each at most sqrt(max|d_x|^2 + max|d_y|^2)), the vertical ones by the box's height, which a
    rotation about z leaves alone. A bed settling or draining straight down keeps its list in a sector too."""
    dmax2 = 0.0
    removed = 0.0
    spread2 = 0.0
    for t in range(out.shape[0]):
        if not (out[t, 0] <= dmax2):  # NaN propagates (forces a rebuild, where the blow-up check names it)
            dmax2 = out[t, 0]
        removed += out[t, 1]
    for a in range(3):
        lo = np.inf
        hi = -np.inf
        for t in range(out.shape[0]):
            lo = min(lo, out[t, 2 + a])
            hi = max(hi, out[t, 5 + a])
        if not hi >= lo:
            continue   # no particle on any thread (or NaN, which dmax2 already carries)
        if about_z and a < 2:
            reach = max(abs(lo), abs(hi))
            spread2 += 4.0 * reach * reach
        else:
            spread2 += (hi - lo) * (hi - lo)
    return dmax2, removed, spread2


@njit(cache=True)
def lists_expired(dmax2, spread2, mesh_disp, skin, walls):
    """True when the pair or wall list may miss a contact (or a displacement is not finite), from
    :func:`drift_summary`'s numbers, the moving meshes' largest displacement ``mesh_disp`` [m] and ``skin`` [m].

    The pair list holds every pair within r_i + r_j + skin at the rebuild (a sector's seam list every pair of a
    particle and a ghost image, and its ghosts every image within r_max + skin of the wedge), so it stays
    complete while no two particles' displacements differ by more than the skin: the test is the smaller of
    drift_summary's bound and twice the largest displacement <= skin (a bed moving as a whole, or in free fall,
    keeps its list; a bed at rest with one part moving rebuilds after that part moved a full skin). The wall
    list holds every triangle within r_i + skin, so with ``walls`` (any triangle) it expires when a particle and
    a mesh together moved a skin. (A sector's triangles must reach r_max + skin past the wedge, which
    workbench.build's cut at two diameters does for any skin the case allows: a particle leaves the wedge by at
    most its displacement before the rebuild wraps it back.)"""
    dmax = math.sqrt(dmax2)
    if not math.isfinite(dmax):
        return True
    # two bounds on |d_i - d_j|: drift_summary's (tight for a bed moving together) and twice the largest
    # displacement (tight when particles move apart in several directions)
    return min(math.sqrt(spread2), 2.0 * dmax) > skin or (walls and dmax + mesh_disp > skin)


@njit(cache=True)
def energy_terms(mass, inertia, v, w, x, alive, g):
    """(kinetic (translational + rotational), gravitational potential -m g.x (zero at the origin)) [J] of the
    alive particles in one serial pass. Plain loops on purpose: NumPy's matmul/einsum would call the threaded
    BLAS, whose spinning threads take the cores from the engine's OpenMP threads (measured: a 10,000-bead
    2-thread settle 30% slower with the energy guard's sums written as matmuls)."""
    ke = 0.0
    pe = 0.0
    for i in range(mass.shape[0]):
        if alive[i]:
            ke += 0.5 * (mass[i] * (v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2])
                         + inertia[i] * (w[i, 0] * w[i, 0] + w[i, 1] * w[i, 1] + w[i, 2] * w[i, 2]))
            pe -= mass[i] * (g[0] * x[i, 0] + g[1] * x[i, 1] + g[2] * x[i, 2])
    return ke, pe
