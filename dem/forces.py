"""The one pair loop and the one wall loop (STUMPY three tiers: serial helpers, parallel kernels; the Python
wrapper lives in :mod:`dem.simulation`).

The pair loop comes in two forms with the same physics: :func:`pair_forces` (default) gathers the touching
pairs of a thread's chunk into blocks of ``BLOCK`` contacts and runs the vectorised block laws of
:mod:`dem.contact` on them (a new contact law = a new block function called from :func:`_pair_block`);
:func:`pair_forces_scalar` calls the scalar laws per contact (the reference the tests compare with, and
``Simulation(pair_kernel="scalar")`` for debugging).

Parallel scheme: particle i owns its half-list entries (pairs with id_j > id_i) and their history; thread t
processes a contiguous chunk of i and accumulates forces on i and j into its own buffer ``fbuf[t]``
(per-thread buffers, summed serially per particle in :func:`walls_reduce_kick`), so there are no races.
``fbuf[0]``/``tbuf[0]`` are the state's force/torque arrays themselves (zeroed by the first half kick).
Wall contacts are owner-computes: only particle i is written.
"""
import math

import numpy as np
from numba import njit, prange

from dem.config import NJIT, NJIT_PARALLEL
from dem import contact as K
from dem.contact import (BLOCK, MODEL_HERTZ, NROWS, ROLL_CDT, ROLL_EPSD, cdt_block, cdt_torque, epsd_block,
                         epsd_torque, finish_block, geometry_block, hertz_block, hertz_coefficients, hooke_block,
                         hooke_coefficients, sjkr_block, sjkr_pair, sjkr_wall, tangential_history,
                         tangential_history_block)
from dem.integrate import drift_fold, drift_record, kick_drift_one
from dem.neighbors import CODE_MASK, ENTRY_MASK, ENTRY_SHIFT, STORED_BIT, entry_partner
from dem.walls import behind_face, closest_point_on_triangle, feature_is_covered, feature_is_owned


@njit(**NJIT)
def contact_law(n0, n1, n2, delta, vr0, vr1, vr2, wr0, wr1, wr2, R_eff, m_eff, R_roll, I_eff,
                E_eff, G_eff, damp_n, damp_t, hooke_damp, mu, mu_roll, model, rolling, history, v_char, dt,
                s0, s1, s2, q0, q1, q2, f_coh):
    """Force on i and rolling torque on i for one contact, with the updated tangential spring s and rolling
    torque store q. ``vr`` is the velocity of i's contact point relative to the partner's [m/s], ``wr`` =
    w_i - w_j [rad/s], ``f_coh`` the attractive cohesive force [N] (:func:`dem.contact.sjkr_pair`, 0 without
    cohesion), subtracted from the normal force before the Coulomb limit sees it (LIGGGHTS 3.8
    ``tangential_reduce off``). Returns (F (3), M_roll (3), s (3), q (3), fn_elastic)."""
    vn = vr0 * n0 + vr1 * n1 + vr2 * n2
    vt0 = vr0 - vn * n0
    vt1 = vr1 - vn * n1
    vt2 = vr2 - vn * n2
    if model == MODEL_HERTZ:
        fel, gn, kt, gt, kn = hertz_coefficients(delta, R_eff, m_eff, E_eff, G_eff, damp_n, damp_t)
    else:
        fel, gn, kt, gt, kn = hooke_coefficients(delta, R_eff, m_eff, E_eff, v_char, hooke_damp)
    fn = fel + gn * vn
    if f_coh != 0.0:
        fn -= f_coh
    f0 = -fn * n0
    f1 = -fn * n1
    f2 = -fn * n2
    if history and mu > 0.0:
        ft0, ft1, ft2, s0, s1, s2 = tangential_history(s0, s1, s2, n0, n1, n2, vt0, vt1, vt2, dt, kt, gt, mu, fn)
        f0 += ft0
        f1 += ft1
        f2 += ft2
    m0 = 0.0
    m1 = 0.0
    m2 = 0.0
    if rolling == ROLL_CDT and mu_roll > 0.0:
        m0, m1, m2 = cdt_torque(wr0, wr1, wr2, fel, R_roll, mu_roll, I_eff, dt)
    elif rolling == ROLL_EPSD and mu_roll > 0.0:
        m0, m1, m2, q0, q1, q2 = epsd_torque(q0, q1, q2, n0, n1, n2, wr0, wr1, wr2, dt, kn, fel, R_roll, mu_roll)
    return f0, f1, f2, m0, m1, m2, s0, s1, s2, q0, q1, q2, fel


@njit(**NJIT_PARALLEL)
def pair_forces_scalar(bounds, x, v, w, radius, mass, inertia, mat, alive, nl, nl_count, shift,
                hist_t, hist_r, E_tab, G_tab, dn_tab, dt_tab, hd_tab, mu_tab, mur_tab, kc_tab, model, rolling,
                history, v_char, dt, fbuf, tbuf, diag, cdt_cap):
    """Pair contact forces over the half Verlet list (ELL layout: row i holds ``nl_count[i]`` partners), one
    contact at a time with the scalar laws (same arguments, results and mutations as :func:`pair_forces`,
    which is ~2x faster).

    Mutates: ``fbuf`` (T, N, 3) and ``tbuf`` (T, N, 3) per-thread force/torque accumulators (must be zero on
    entry), ``hist_t``/``hist_r`` (N, cap, 3) tangential spring [m] / rolling torque [N m] per list entry
    (zeroed when a contact opens), the stored-springs flag of the entries of ``nl`` (set while the pair
    touches, :data:`dem.neighbors.STORED_BIT`), ``diag`` (T, 5): [max overlap / min radius, index i of that pair,
    number of contacts, elastic energy of the normal springs [J] (Hertz 2/5 F_n delta, Hooke 1/2 F_n delta),
    cohesive potential energy [J] (<= 0)]. ``kc_tab`` (M, M) SJKR cohesion energy density [J/m^3]: the
    cohesion law runs only when some entry is > 0. ``cdt_cap`` scales the CDT anti-reversal cap (1; inf =
    LIGGGHTS' plain CDT).
    """
    nthreads = bounds.shape[0] - 1
    cohesion = kc_tab.max() > 0.0
    tracked = history or rolling == ROLL_EPSD  # the model keeps springs per entry
    for t in prange(nthreads):
        worst = 0.0
        worst_i = -1.0
        ncontacts = 0.0
        e_el = 0.0
        e_coh = 0.0
        for i in range(bounds[t], bounds[t + 1]):
            if not alive[i]:
                continue
            xi0 = x[i, 0]
            xi1 = x[i, 1]
            xi2 = x[i, 2]
            ri = radius[i]
            mi = mass[i]
            fi0 = 0.0
            fi1 = 0.0
            fi2 = 0.0
            ti0 = 0.0
            ti1 = 0.0
            ti2 = 0.0
            for k in range(nl_count[i]):
                e = nl[i, k]
                j = entry_partner(e)
                c = e & CODE_MASK
                d0 = x[j, 0] + shift[c, 0] - xi0
                d1 = x[j, 1] + shift[c, 1] - xi1
                d2 = x[j, 2] + shift[c, 2] - xi2
                rj = radius[j]
                rs = ri + rj
                dist2 = d0 * d0 + d1 * d1 + d2 * d2
                if dist2 >= rs * rs or not alive[j]:
                    if e < 0:  # it separated: its springs start from zero (dem.neighbors: STORED_BIT)
                        nl[i, k] = e ^ STORED_BIT
                        for h in range(3):
                            hist_t[i, k, h] = 0.0
                            hist_r[i, k, h] = 0.0
                    continue
                if e >= 0 and tracked:
                    nl[i, k] = e ^ STORED_BIT  # it touches: its springs are written below
                dist = math.sqrt(dist2)
                inv = 1.0 / dist
                n0 = d0 * inv
                n1 = d1 * inv
                n2 = d2 * inv
                delta = rs - dist
                rmin = min(ri, rj)
                ncontacts += 1.0
                if delta > worst * rmin:  # (no division per contact)
                    worst = delta / rmin
                    worst_i = i
                mj = mass[j]
                R_eff = ri * rj / rs
                m_eff = mi * mj / (mi + mj)
                # rotational velocity part of the contact-point velocity: (ri wi + rj wj) x n
                a0 = ri * w[i, 0] + rj * w[j, 0]
                a1 = ri * w[i, 1] + rj * w[j, 1]
                a2 = ri * w[i, 2] + rj * w[j, 2]
                vr0 = v[i, 0] - v[j, 0] + (a1 * n2 - a2 * n1)
                vr1 = v[i, 1] - v[j, 1] + (a2 * n0 - a0 * n2)
                vr2 = v[i, 2] - v[j, 2] + (a0 * n1 - a1 * n0)
                wr0 = w[i, 0] - w[j, 0]
                wr1 = w[i, 1] - w[j, 1]
                wr2 = w[i, 2] - w[j, 2]
                I_eff = 0.0
                if rolling == ROLL_CDT:
                    Ii = inertia[i]
                    Ij = inertia[j]
                    I_eff = cdt_cap * Ii * Ij / (Ii + Ij)
                a = mat[i]
                b = mat[j]
                # read stored springs only when the model keeps them (skip the memory traffic otherwise)
                s0 = 0.0
                s1 = 0.0
                s2 = 0.0
                if history:
                    s0 = hist_t[i, k, 0]
                    s1 = hist_t[i, k, 1]
                    s2 = hist_t[i, k, 2]
                q0 = 0.0
                q1 = 0.0
                q2 = 0.0
                if rolling == ROLL_EPSD:
                    q0 = hist_r[i, k, 0]
                    q1 = hist_r[i, k, 1]
                    q2 = hist_r[i, k, 2]
                f_coh = 0.0
                if cohesion:
                    f_coh, u_coh = sjkr_pair(kc_tab[a, b], delta, ri, rj)
                    e_coh += u_coh
                f0, f1, f2, m0, m1, m2, s0, s1, s2, q0, q1, q2, fel = contact_law(
                    n0, n1, n2, delta, vr0, vr1, vr2, wr0, wr1, wr2, R_eff, m_eff, R_eff, I_eff,
                    E_tab[a, b], G_tab[a, b], dn_tab[a, b], dt_tab[a, b], hd_tab[a, b], mu_tab[a, b], mur_tab[a, b],
                    model, rolling, history, v_char, dt, s0, s1, s2, q0, q1, q2, f_coh)
                e_el += fel * delta
                if history:
                    hist_t[i, k, 0] = s0
                    hist_t[i, k, 1] = s1
                    hist_t[i, k, 2] = s2
                if rolling == ROLL_EPSD:
                    hist_r[i, k, 0] = q0
                    hist_r[i, k, 1] = q1
                    hist_r[i, k, 2] = q2
                fi0 += f0
                fi1 += f1
                fi2 += f2
                fbuf[t, j, 0] -= f0
                fbuf[t, j, 1] -= f1
                fbuf[t, j, 2] -= f2
                # torque of the tangential force: r_i n x F on i and r_j n x F on j; rolling torque +M / -M
                c0 = n1 * f2 - n2 * f1
                c1 = n2 * f0 - n0 * f2
                c2 = n0 * f1 - n1 * f0
                ti0 += ri * c0 + m0
                ti1 += ri * c1 + m1
                ti2 += ri * c2 + m2
                tbuf[t, j, 0] += rj * c0 - m0
                tbuf[t, j, 1] += rj * c1 - m1
                tbuf[t, j, 2] += rj * c2 - m2
            fbuf[t, i, 0] += fi0
            fbuf[t, i, 1] += fi1
            fbuf[t, i, 2] += fi2
            tbuf[t, i, 0] += ti0
            tbuf[t, i, 1] += ti1
            tbuf[t, i, 2] += ti2
        diag[t, 0] = worst
        diag[t, 1] = worst_i
        diag[t, 2] = ncontacts
        diag[t, 3] = e_el * (0.4 if model == MODEL_HERTZ else 0.5)
        diag[t, 4] = e_coh


@njit(**NJIT)
def _pair_block(t, nc, cb, ci, fbuf, tbuf, hist_t, hist_r, model, rolling, history, v_char, dt, cdt_cap, acc,
                cohesion, kc_uniform):
    """Run the block laws on the ``nc`` gathered contacts of ``cb`` and scatter the results: forces/torques into
    ``fbuf[t]``/``tbuf[t]``, springs into ``hist_t``/``hist_r`` at (i, k) from ``ci`` (3, BLOCK) = (i, j, k).
    Updates ``acc`` = [max overlap / min radius, its i, contacts, sum F_el delta, cohesive potential]."""
    geometry_block(nc, cb)
    if model == MODEL_HERTZ:
        hertz_block(nc, cb)
    else:
        hooke_block(nc, cb, v_char)
    if cohesion:
        acc[4] += sjkr_block(nc, cb, kc_uniform)
    if history:
        tangential_history_block(nc, cb, dt)
    if rolling == ROLL_CDT:
        cdt_block(nc, cb, dt, cdt_cap)
    elif rolling == ROLL_EPSD:
        epsd_block(nc, cb, dt)
    finish_block(nc, cb)
    worst = acc[0]
    worst_i = acc[1]
    e_el = acc[3]
    for c in range(np.uint64(nc)):
        i = ci[0, c]
        j = ci[1, c]
        f0 = cb[K.O_F0 + c]
        f1 = cb[K.O_F1 + c]
        f2 = cb[K.O_F2 + c]
        fbuf[t, i, 0] += f0
        fbuf[t, i, 1] += f1
        fbuf[t, i, 2] += f2
        fbuf[t, j, 0] -= f0
        fbuf[t, j, 1] -= f1
        fbuf[t, j, 2] -= f2
        # torque of the tangential force r n x F on both (same sign), rolling torque +M on i, -M on j
        ri = cb[K.O_RI + c]
        rj = cb[K.O_RJ + c]
        c0 = cb[K.O_C0 + c]
        c1 = cb[K.O_C1 + c]
        c2 = cb[K.O_C2 + c]
        if rolling != 0:
            m0 = cb[K.O_M0 + c]
            m1 = cb[K.O_M1 + c]
            m2 = cb[K.O_M2 + c]
        else:
            m0 = 0.0
            m1 = 0.0
            m2 = 0.0
        tbuf[t, i, 0] += ri * c0 + m0
        tbuf[t, i, 1] += ri * c1 + m1
        tbuf[t, i, 2] += ri * c2 + m2
        tbuf[t, j, 0] += rj * c0 - m0
        tbuf[t, j, 1] += rj * c1 - m1
        tbuf[t, j, 2] += rj * c2 - m2
        if history:
            k = ci[2, c]
            hist_t[i, k, 0] = cb[K.O_S0 + c]
            hist_t[i, k, 1] = cb[K.O_S1 + c]
            hist_t[i, k, 2] = cb[K.O_S2 + c]
        if rolling == ROLL_EPSD:
            k = ci[2, c]
            hist_r[i, k, 0] = cb[K.O_Q0 + c]
            hist_r[i, k, 1] = cb[K.O_Q1 + c]
            hist_r[i, k, 2] = cb[K.O_Q2 + c]
        fr = cb[K.O_FRAC + c]
        if fr > worst:
            worst = fr
            worst_i = i
        e_el += cb[K.O_EEL + c]
    acc[0] = worst
    acc[1] = worst_i
    acc[2] += nc
    acc[3] = e_el


@njit(**NJIT)
def _pair_constants(cb, c, E_tab, G_tab, dn_tab, dt_tab, hd_tab, mu_tab, mur_tab, kc_tab, a, b):
    """Write the constants of material pair (a, b) into contact slot c of the block buffer."""
    cb[K.O_E + c] = E_tab[a, b]
    cb[K.O_G + c] = G_tab[a, b]
    cb[K.O_DN + c] = dn_tab[a, b]
    cb[K.O_DT + c] = dt_tab[a, b]
    cb[K.O_HD + c] = hd_tab[a, b]
    cb[K.O_MU + c] = mu_tab[a, b]
    cb[K.O_MUR + c] = mur_tab[a, b]
    cb[K.O_KC + c] = kc_tab[a, b]


@njit(**NJIT)
def _fill_block(nc, cb, ci, v, w, radius, mass, inertia, mat, E_tab, G_tab, dn_tab, dt_tab, hd_tab, mu_tab, mur_tab,
                kc_tab, rolling, uniform, mono, history, hist_t, hist_r):
    """Second gather pass, over the ``nc`` touching contacts of a block only (the scan wrote their distance
    vectors and (i, j, k) into ``cb``/``ci``): stored springs, relative velocities, r_i w_i + r_j w_j, relative
    spins, and, unless every sphere is identical / of one material, radii, masses, inertias and the pair
    constants. Entries that do not touch (30-40% of a dense bed's list, nearly all of a falling one) never pay
    for these loads and stores. Mutates ``cb``."""
    for c in range(np.uint64(nc)):
        i = ci[0, c]
        j = ci[1, c]
        if history:  # zero unless the pair touched before (the flag's invariant, dem.neighbors.STORED_BIT)
            k = ci[2, c]
            cb[K.O_S0 + c] = hist_t[i, k, 0]
            cb[K.O_S1 + c] = hist_t[i, k, 1]
            cb[K.O_S2 + c] = hist_t[i, k, 2]
        if rolling == ROLL_EPSD:
            k = ci[2, c]
            cb[K.O_Q0 + c] = hist_r[i, k, 0]
            cb[K.O_Q1 + c] = hist_r[i, k, 1]
            cb[K.O_Q2 + c] = hist_r[i, k, 2]
        ri = radius[i]
        rj = radius[j]
        cb[K.O_DV0 + c] = v[i, 0] - v[j, 0]
        cb[K.O_DV1 + c] = v[i, 1] - v[j, 1]
        cb[K.O_DV2 + c] = v[i, 2] - v[j, 2]
        wi0 = w[i, 0]
        wi1 = w[i, 1]
        wi2 = w[i, 2]
        wj0 = w[j, 0]
        wj1 = w[j, 1]
        wj2 = w[j, 2]
        cb[K.O_A0 + c] = ri * wi0 + rj * wj0
        cb[K.O_A1 + c] = ri * wi1 + rj * wj1
        cb[K.O_A2 + c] = ri * wi2 + rj * wj2
        if rolling != 0:
            cb[K.O_WR0 + c] = wi0 - wj0
            cb[K.O_WR1 + c] = wi1 - wj1
            cb[K.O_WR2 + c] = wi2 - wj2
        if not mono:
            cb[K.O_RI + c] = ri
            cb[K.O_RJ + c] = rj
            cb[K.O_MI + c] = mass[i]
            cb[K.O_MJ + c] = mass[j]
            if rolling == ROLL_CDT:
                cb[K.O_II + c] = inertia[i]
                cb[K.O_IJ + c] = inertia[j]
        if uniform < 0:  # mixed materials: the pair's constants per contact (else filled once per chunk)
            _pair_constants(cb, c, E_tab, G_tab, dn_tab, dt_tab, hd_tab, mu_tab, mur_tab, kc_tab, mat[i], mat[j])


@njit(**NJIT)
def _pair_chunk(t, lo, hi, x, v, w, radius, mass, inertia, mat, alive, nl, nl_count, shift, hist_t, hist_r,
                E_tab, G_tab, dn_tab, dt_tab, hd_tab, mu_tab, mur_tab, kc_tab, model, rolling, history, v_char, dt,
                fbuf, tbuf, diag, cdt_cap, uniform, mono, cb, ci, cohesion):
    """Serial tier of :func:`pair_forces`: particles lo..hi-1 of thread t. Particle, partner and slot indices
    are unsigned (np.uint64): numba wraps negative signed indices, a compare and select on each of the ~25 array
    accesses per entry that LLVM cannot prove away (-7% for the kernel). Scans the list branch-free (every
    entry is written to the next slot, which advances only when it touches: ~30% of the entries do not, at
    random, and mispredicted branches cost more than the stores), zeroes the springs of pairs that separate,
    and runs :func:`_fill_block` (the rest of the touching contacts' inputs) and :func:`_pair_block` every BLOCK contacts.
    Mutates ``fbuf[t]``, ``tbuf[t]``, ``hist_t``, ``hist_r``, the stored-springs flags of rows lo..hi-1 of ``nl``,
    ``diag[t]``, ``cb``, ``ci``."""
    B = BLOCK
    tracked = history or rolling == ROLL_EPSD  # the model keeps springs per entry
    acc = np.zeros(5)
    acc[1] = -1.0
    kc_uniform = kc_tab[uniform, uniform] if uniform >= 0 else -1.0  # (the row R_KC is not kept across blocks)
    nc = np.uint64(0)
    if uniform >= 0:  # one material: every contact has the same constants; fill their rows once
        for c in range(np.uint64(B)):
            _pair_constants(cb, c, E_tab, G_tab, dn_tab, dt_tab, hd_tab, mu_tab, mur_tab, kc_tab, uniform, uniform)
    if mono and hi > lo:  # identical spheres: radii, masses and inertias too (6 stores per entry fewer)
        for c in range(np.uint64(B)):
            cb[K.O_RI + c] = radius[lo]
            cb[K.O_RJ + c] = radius[lo]
            cb[K.O_MI + c] = mass[lo]
            cb[K.O_MJ + c] = mass[lo]
            cb[K.O_II + c] = inertia[lo]
            cb[K.O_IJ + c] = inertia[lo]
    for i in range(np.uint64(lo), np.uint64(hi)):
        if not alive[i]:
            continue
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        ri = radius[i]
        for k in range(nl_count[i]):
            e = nl[i, k]
            ue = np.uint64(e) & np.uint64(ENTRY_MASK)
            j = ue >> np.uint64(ENTRY_SHIFT)
            cc = ue & np.uint64(CODE_MASK)
            d0 = x[j, 0] + shift[cc, 0] - xi0
            d1 = x[j, 1] + shift[cc, 1] - xi1
            d2 = x[j, 2] + shift[cc, 2] - xi2
            rj = radius[j]
            rs = ri + rj
            touching = (d0 * d0 + d1 * d1 + d2 * d2 < rs * rs) & alive[j]
            # the stored-springs flag (dem.neighbors.STORED_BIT) follows touching; the branch is taken only in
            # the step a contact opens or closes, so it predicts well. A separating pair's springs are zeroed
            # here; a touching pair's are read by _fill_block and written by the scatter, so the springs of the
            # entries that do not touch (nearly all of a falling system's) are never loaded
            if tracked and (e < 0) != touching:
                nl[i, k] = e ^ STORED_BIT
                if e < 0:
                    if history:
                        hist_t[i, k, 0] = 0.0
                        hist_t[i, k, 1] = 0.0
                        hist_t[i, k, 2] = 0.0
                    if rolling == ROLL_EPSD:
                        hist_r[i, k, 0] = 0.0
                        hist_r[i, k, 1] = 0.0
                        hist_r[i, k, 2] = 0.0
            # branch-free otherwise: every entry is written to slot nc, which advances only when it touches
            cb[K.O_D0 + nc] = d0
            cb[K.O_D1 + nc] = d1
            cb[K.O_D2 + nc] = d2
            ci[0, nc] = i
            ci[1, nc] = j
            ci[2, nc] = k
            nc += np.uint64(touching)
            if nc == np.uint64(B):
                _fill_block(nc, cb, ci, v, w, radius, mass, inertia, mat, E_tab, G_tab, dn_tab, dt_tab, hd_tab, mu_tab,
                            mur_tab, kc_tab, rolling, uniform, mono, history, hist_t, hist_r)
                _pair_block(t, nc, cb, ci, fbuf, tbuf, hist_t, hist_r, model, rolling, history, v_char, dt, cdt_cap,
                            acc, cohesion, kc_uniform)
                nc = np.uint64(0)
    if nc > 0:
        _fill_block(nc, cb, ci, v, w, radius, mass, inertia, mat, E_tab, G_tab, dn_tab, dt_tab, hd_tab, mu_tab, mur_tab,
                    kc_tab, rolling, uniform, mono, history, hist_t, hist_r)
        _pair_block(t, nc, cb, ci, fbuf, tbuf, hist_t, hist_r, model, rolling, history, v_char, dt, cdt_cap, acc,
                    cohesion, kc_uniform)
    diag[t, 0] = acc[0]
    diag[t, 1] = acc[1]
    diag[t, 2] = acc[2]
    diag[t, 3] = acc[3] * (0.4 if model == MODEL_HERTZ else 0.5)
    diag[t, 4] = acc[4]


@njit(**NJIT_PARALLEL)
def pair_forces(bounds, x, v, w, radius, mass, inertia, mat, alive, nl, nl_count, shift,
                hist_t, hist_r, E_tab, G_tab, dn_tab, dt_tab, hd_tab, mu_tab, mur_tab, kc_tab, model, rolling, history,
                v_char, dt, fbuf, tbuf, diag, cdt_cap, uniform, mono, cbuf, cibuf):
    """Pair contact forces over the half Verlet list, vectorised in blocks of BLOCK contacts per thread.

    Same arguments, results and mutations as :func:`pair_forces_scalar`, plus the per-thread gather buffers
    ``cbuf`` (T, NROWS * BLOCK) float64 and ``cibuf`` (T, 3, BLOCK) int64 (scratch). ``cdt_cap`` must be
    finite (1e200 = no CDT cap). ``uniform``: the material index when every particle has it (the pair constants
    are then written once, not per contact), else -1. ``mono``: every particle has the same radius, mass and
    inertia (those rows are then written once)."""
    nthreads = bounds.shape[0] - 1
    cohesion = kc_tab.max() > 0.0
    for t in prange(nthreads):
        _pair_chunk(t, bounds[t], bounds[t + 1], x, v, w, radius, mass, inertia, mat, alive, nl,
                    nl_count, shift, hist_t, hist_r, E_tab, G_tab, dn_tab, dt_tab, hd_tab, mu_tab, mur_tab, kc_tab,
                    model, rolling, history, v_char, dt, fbuf, tbuf, diag, cdt_cap, uniform, mono, cbuf[t], cibuf[t],
                    cohesion)


def pair_buffers(threads):
    """Per-thread scratch of :func:`pair_forces`: (cbuf (T, NROWS * BLOCK + 16), cibuf (T, 3, BLOCK + 16)). The 16
    spare doubles per thread keep the threads' buffers on separate cache lines (the first and last rows are
    written per contact; a shared line would bounce between the cores)."""
    return np.zeros((threads, NROWS * BLOCK + 16)), np.zeros((threads, 3, BLOCK + 16), np.uint64)


@njit(**NJIT)
def _wall_slot(wh_n, wh_used, i, n0, n1, n2, mesh):
    """History slot of particle i for a wall contact with normal n on ``mesh``: the slot whose stored normal
    is within ~18 deg on the same mesh (so the spring survives rolling across triangle edges), else a free
    slot, else -1 (too many wall contacts: the contact runs without history)."""
    kmax = wh_used.shape[1]
    free = -1
    for s in range(kmax):
        u = wh_used[i, s]
        if u > 0:
            if u - 1 == mesh:
                if wh_n[i, s, 0] * n0 + wh_n[i, s, 1] * n1 + wh_n[i, s, 2] * n2 > 0.95:
                    return s
        elif free < 0:
            free = s
    return free


@njit(**NJIT, inline="always")   # inlined in Numba IR (as a plain call the drain step looked ~8% slower)
def take_rows(fbuf, tbuf, i):
    """Row ``i`` of the per-thread force and torque buffers ``fbuf``/``tbuf`` (T, N, 3) summed over the threads,
    read and cleared in one pass (the lines are in cache then; the buffers are zero between steps, ready for the
    next pair loop, with no separate zeroing sweep). Returns (F0, F1, F2, T0, T1, T2) [N], [N m]. Used by
    :func:`walls_reduce_kick` (real particles) and :func:`dem.seam.fold_ghosts` (ghost rows)."""
    F0 = 0.0
    F1 = 0.0
    F2 = 0.0
    T0 = 0.0
    T1 = 0.0
    T2 = 0.0
    for b in range(fbuf.shape[0]):
        F0 += fbuf[b, i, 0]
        F1 += fbuf[b, i, 1]
        F2 += fbuf[b, i, 2]
        T0 += tbuf[b, i, 0]
        T1 += tbuf[b, i, 1]
        T2 += tbuf[b, i, 2]
        fbuf[b, i, 0] = 0.0
        fbuf[b, i, 1] = 0.0
        fbuf[b, i, 2] = 0.0
        tbuf[b, i, 0] = 0.0
        tbuf[b, i, 1] = 0.0
        tbuf[b, i, 2] = 0.0
    return F0, F1, F2, T0, T1, T2


@njit(**NJIT_PARALLEL)
def walls_reduce_kick(bounds, x, v, w, f, tq, radius, mass, inertia, mat, alive, fbuf, tbuf,
                      wl_tri, wl_code, wl_count, shift, verts, tris, topo_tris, tri_mesh, edge_nb, vt_start, vt_tris,
                      mesh_active, mesh_vel, mesh_mat, mesh_one_sided, wh_n, wh_t, wh_r, wh_touch,
                      E_tab, G_tab, dn_tab, dt_tab, hd_tab, mu_tab, mur_tab, kc_tab, model, rolling, history, v_char,
                      dt, gravity, diag, mesh_force, cdt_cap, fuse, x_ref, exit_time, exit_z, remove_z, time_s,
                      kd_out):
    """Wall contacts, reduction of the per-thread pair buffers, gravity and the second half kick; with ``fuse``
    also the next step's first half kick and drift (:func:`dem.integrate.kick_drift_one`, its arguments
    ``x_ref`` .. ``time_s`` (the next step's start time [s]) and per-thread ``kd_out`` (T, KD_COLS) as
    :func:`dem.integrate.kick_drift`'s ``out``; only between two steps with no Python in between: ``f``/``tq``
    then hold zeros, not the totals, when the call returns).

    Mutates: ``f``/``tq`` (N, 3) total force [N] / torque [N m] (the simulation passes ``fbuf[0]``/``tbuf[0]``
    as these very arrays: the reduction reads and clears them before the totals are written back); ``v``/``w``
    (second half kick of velocity Verlet); ``fbuf``/``tbuf`` cleared for the alive particles after their sum is
    taken (a dead particle's rows are never written, so the buffers are all zero between steps); wall history
    ``wh_n`` (N, K, 3) contact normal, ``wh_t`` spring [m], ``wh_r`` rolling torque [N m], ``wh_touch`` (N, K)
    int32 mesh id + 1 of an active slot (0 = free); ``diag`` (T, 8):
    [max wall overlap / radius, its particle index, wall contacts, max speed^2, particles behind a one-sided
    wall, the index of one, elastic energy of the wall contacts' normal springs [J], their cohesive potential
    energy [J] (<= 0; SJKR, :func:`dem.contact.sjkr_wall`, only when some ``kc_tab`` entry is > 0)];
    ``mesh_force`` (T, M, 3)
    per-thread force the particles exert on each mesh [N] (summed by the caller: wall load, load cells).
    """
    nthreads = bounds.shape[0] - 1
    kslots = wh_touch.shape[1]
    cohesion = kc_tab.max() > 0.0
    for t in prange(nthreads):
        worst = 0.0
        worst_i = -1.0
        nwc = 0.0
        vmax2 = 0.0
        n_behind = 0.0
        behind_i = -1.0
        e_el = 0.0
        e_coh = 0.0
        kd_dmax = 0.0
        kd_removed = 0.0
        lo0 = lo1 = lo2 = np.inf
        hi0 = hi1 = hi2 = -np.inf
        used = np.zeros(kslots, np.bool_)
        # the thread's mesh loads summed in a private array, copied out once: mesh_force[t] rows of different
        # threads share a cache line, and writing them per contact made the line bounce between the cores
        mf = np.zeros((mesh_force.shape[1], 3))
        for i in range(np.uint64(bounds[t]), np.uint64(bounds[t + 1])):  # unsigned: no wraparound code
            if not alive[i]:
                continue
            F0, F1, F2, T0, T1, T2 = take_rows(fbuf, tbuf, i)   # the pair loop's sums, buffers cleared
            ri = radius[i]
            mi = mass[i]
            nw = wl_count[i]
            if nw > 0:
                for s in range(kslots):
                    used[s] = False
                for k in range(nw):
                    tri = wl_tri[i, k]
                    mesh = tri_mesh[tri]
                    if not mesh_active[mesh]:
                        continue
                    c = wl_code[i, k]
                    p0 = x[i, 0] + shift[c, 0]
                    p1 = x[i, 1] + shift[c, 1]
                    p2 = x[i, 2] + shift[c, 2]
                    q0, q1, q2, feat = closest_point_on_triangle(p0, p1, p2, verts, tris, tri)
                    d0 = q0 - p0
                    d1 = q1 - p1
                    d2 = q2 - p2
                    dist2 = d0 * d0 + d1 * d1 + d2 * d2
                    if dist2 >= ri * ri:
                        continue
                    if feat != 0 and (not feature_is_owned(p0, p1, p2, dist2, tri, feat, verts, tris, topo_tris,
                                                           edge_nb, vt_start, vt_tris, tri_mesh, mesh_active)
                                      or feature_is_covered(i, k, q0, q1, q2, dist2, tri, x, wl_tri, wl_code,
                                                            wl_count, shift, verts, tris, tri_mesh, mesh_active)):
                        continue
                    if feat == 0 and mesh_one_sided[mesh] and behind_face(p0, p1, p2, q0, q1, q2, verts, tris, tri):
                        n_behind += 1.0
                        behind_i = i
                    dist = math.sqrt(dist2)
                    if dist <= 1e-12 * ri:
                        continue  # centre on the wall plane: no defined normal (a blow-up check catches this)
                    n0 = d0 / dist
                    n1 = d1 / dist
                    n2 = d2 / dist
                    delta = ri - dist
                    nwc += 1.0
                    if delta / ri > worst:
                        worst = delta / ri
                        worst_i = i
                    vr0 = v[i, 0] - mesh_vel[mesh, 0] + ri * (w[i, 1] * n2 - w[i, 2] * n1)
                    vr1 = v[i, 1] - mesh_vel[mesh, 1] + ri * (w[i, 2] * n0 - w[i, 0] * n2)
                    vr2 = v[i, 2] - mesh_vel[mesh, 2] + ri * (w[i, 0] * n1 - w[i, 1] * n0)
                    slot = _wall_slot(wh_n, wh_touch, i, n0, n1, n2, mesh)
                    if slot >= 0 and used[slot]:
                        slot = -1  # two contacts with the same normal in one step: the second runs history-free
                    s0 = 0.0
                    s1 = 0.0
                    s2 = 0.0
                    r0 = 0.0
                    r1 = 0.0
                    r2 = 0.0
                    if slot >= 0:
                        if wh_touch[i, slot] > 0:
                            s0 = wh_t[i, slot, 0]
                            s1 = wh_t[i, slot, 1]
                            s2 = wh_t[i, slot, 2]
                            r0 = wh_r[i, slot, 0]
                            r1 = wh_r[i, slot, 1]
                            r2 = wh_r[i, slot, 2]
                    a = mat[i]
                    bm = mesh_mat[mesh]
                    f_coh = 0.0
                    if cohesion:
                        f_coh, u_coh = sjkr_wall(kc_tab[a, bm], delta, ri)
                        e_coh += u_coh
                    f0, f1, f2, m0, m1, m2, s0, s1, s2, r0, r1, r2, fel = contact_law(
                        n0, n1, n2, delta, vr0, vr1, vr2, w[i, 0], w[i, 1], w[i, 2], ri, mi, ri, cdt_cap * inertia[i],
                        E_tab[a, bm], G_tab[a, bm], dn_tab[a, bm], dt_tab[a, bm], hd_tab[a, bm], mu_tab[a, bm],
                        mur_tab[a, bm], model, rolling, history, v_char, dt, s0, s1, s2, r0, r1, r2, f_coh)
                    e_el += fel * delta
                    if slot >= 0:
                        used[slot] = True
                        wh_touch[i, slot] = mesh + 1
                        wh_n[i, slot, 0] = n0
                        wh_n[i, slot, 1] = n1
                        wh_n[i, slot, 2] = n2
                        wh_t[i, slot, 0] = s0
                        wh_t[i, slot, 1] = s1
                        wh_t[i, slot, 2] = s2
                        wh_r[i, slot, 0] = r0
                        wh_r[i, slot, 1] = r1
                        wh_r[i, slot, 2] = r2
                    F0 += f0
                    F1 += f1
                    F2 += f2
                    mf[mesh, 0] -= f0
                    mf[mesh, 1] -= f1
                    mf[mesh, 2] -= f2
                    T0 += ri * (n1 * f2 - n2 * f1) + m0
                    T1 += ri * (n2 * f0 - n0 * f2) + m1
                    T2 += ri * (n0 * f1 - n1 * f0) + m2
                for s in range(kslots):
                    if not used[s]:
                        wh_touch[i, s] = 0
            else:
                for s in range(kslots):
                    wh_touch[i, s] = 0
            F0 += mi * gravity[0]
            F1 += mi * gravity[1]
            F2 += mi * gravity[2]
            f[i, 0] = F0
            f[i, 1] = F1
            f[i, 2] = F2
            tq[i, 0] = T0
            tq[i, 1] = T1
            tq[i, 2] = T2
            h = 0.5 * dt / mi
            v[i, 0] += h * F0
            v[i, 1] += h * F1
            v[i, 2] += h * F2
            hI = 0.5 * dt / inertia[i]
            w[i, 0] += hI * T0
            w[i, 1] += hI * T1
            w[i, 2] += hI * T2
            sp2 = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
            if not (sp2 <= vmax2):  # catches NaN too
                vmax2 = sp2
                if not (sp2 == sp2):
                    vmax2 = np.inf
            if fuse:  # the next step's first half kick and drift while the row is in cache
                d, e0, e1, e2 = kick_drift_one(i, x, v, w, f, tq, mass, inertia, alive, x_ref, exit_time, exit_z,
                                               remove_z, time_s, dt)
                kd_dmax, kd_removed, lo0, lo1, lo2, hi0, hi1, hi2 = drift_fold(d, e0, e1, e2, kd_dmax, kd_removed,
                                                                               lo0, lo1, lo2, hi0, hi1, hi2)
        if fuse:
            drift_record(kd_out, t, kd_dmax, kd_removed, lo0, lo1, lo2, hi0, hi1, hi2)
        for mm in range(mesh_force.shape[1]):
            mesh_force[t, mm, 0] = mf[mm, 0]
            mesh_force[t, mm, 1] = mf[mm, 1]
            mesh_force[t, mm, 2] = mf[mm, 2]
        diag[t, 0] = worst
        diag[t, 1] = worst_i
        diag[t, 2] = nwc
        diag[t, 3] = vmax2
        diag[t, 4] = n_behind
        diag[t, 5] = behind_i
        diag[t, 6] = e_el * (0.4 if model == MODEL_HERTZ else 0.5)
        diag[t, 7] = e_coh


@njit(cache=True)
def diag_summary(pair_diag, wall_diag):
    """(max pair overlap / radius, max wall overlap / radius, max speed^2 [m^2/s^2], particles behind a one-sided
    wall) over the threads' diagnostics of :func:`pair_forces` and :func:`walls_reduce_kick`; NaN propagates."""
    wp = 0.0
    for t in range(pair_diag.shape[0]):
        if not (pair_diag[t, 0] <= wp):
            wp = pair_diag[t, 0]
    ww = 0.0
    v2 = 0.0
    behind = 0.0
    for t in range(wall_diag.shape[0]):
        if not (wall_diag[t, 0] <= ww):
            ww = wall_diag[t, 0]
        if not (wall_diag[t, 3] <= v2):
            v2 = wall_diag[t, 3]
        behind += wall_diag[t, 4]
    return wp, ww, v2, behind
