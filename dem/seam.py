"""The compiled kernels of an angled-periodic sector (:mod:`dem.sector`): its rebuild stages and its per-step seam
contacts.

The wedge is ``0 <= phi < 2 pi / n`` about a vertical axis through ``(axis_x, axis_y)`` (phi from +x,
counter-clockwise seen from above). The rest of the full system is the n - 1 rotated copies of the wedge.

Ghost particles (the least invasive way into the engine: the pair kernels of :mod:`dem.forces` are not
touched). At every list rebuild:

1. :func:`wrap_into_sector` rotates every particle that left the wedge back into it (x about the axis,
   v, w and its wall-contact normals, springs and rolling torques by the same rotation);
2. :func:`make_ghosts` lists (a first call only counts) the images R^k x_i (k = 1 .. n-1) that lie within reach of
   the wedge (near the two cut planes; near the axis several images of one particle, its own included), plus,
   for even n, the half-turn image of a particle that touches its own half-turn image (a "no-fold" ghost, see
   below). Ghosts are rows ``n .. n + g - 1`` of the per-particle buffers whose first n rows are the state's
   arrays;
3. :func:`build_seam_list` builds a second half list, real rows i -> ghost partners, with every physical
   contact of the full system once: the orbit pair {(a, R^k b), (b, R^-k a)} is kept as the entry whose row
   has the smaller particle id; a particle and its own image R^k a (k != n/2) as k < n/2; the half-turn self
   contact through the no-fold ghost only. No ghost-ghost entries exist (ghosts have no rows);
4. contact histories are carried across wraps and between the two lists by :func:`history_table` /
   :func:`history_lookup`, keyed by the pair's particle ids and image (so they survive rebuilds, the ghosts'
   renumbering and the seam crossings), springs and rolling torques rotated with the pair.

Per step (after the real-real pair loop): :func:`update_ghosts` copies x, v, w (rotated) and ``alive`` from
the sources; the existing pair kernel runs on the seam list; :func:`fold_ghosts` adds the ghosts' forces and
torques, rotated back, onto their sources (a no-fold ghost's are dropped: the reaction of a particle's
half-turn self contact acts on its own image, which is the particle itself already counted once) and clears
the ghosts' buffer rows.

Conservation (tests/test_sector.py): the folded reaction has the same axial moment as the ghost's, so the
total angular momentum about the axis (orbital + spin) of the wedge is conserved by every contact; energy
like the full system. Linear momentum in x and y is not a conserved quantity of a wedge.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from dem.config import NJIT, NJIT_PARALLEL
from dem.forces import pair_forces, pair_forces_scalar, take_rows
from dem.neighbors import ENTRY_SHIFT, STORED_BIT, entry_partner

NO_SHIFT_CODE = 13  # image code of the zero translation (dem.neighbors.shift_table)
#: the sector's counters (SEC[0]): seam entries, real particles, ghosts, particles wrapped (total), -, wanted
N_CNT = 6


# ------------------------------------------------------------------------------------------ small helpers
@njit(**NJIT)
def _rot(c, s, a0, a1):
    return c * a0 - s * a1, s * a0 + c * a1


@njit(**NJIT)
def _rot_in_place(c, s, vec):
    """Rotate the vector ``vec`` (3,) about z (cos, sin = c, s). Mutates ``vec``."""
    a, b = _rot(c, s, vec[0], vec[1])
    vec[0] = a
    vec[1] = b


@njit(**NJIT)
def wedge_distance(px, py, c1, s1):
    """Distance [m] in the xy plane from (px, py) (relative to the axis) to the wedge 0 <= phi <= theta
    (cos theta = c1, sin theta = s1; theta <= pi); 0 inside."""
    cross0 = py                     # side of the ray phi = 0 (> 0: towards the wedge)
    cross1 = c1 * py - s1 * px      # side of the ray phi = theta (< 0: towards the wedge)
    if cross0 >= 0.0 and cross1 <= 0.0:  # inside both half-planes (theta <= pi)
        return 0.0
    rho = math.sqrt(px * px + py * py)
    d0 = abs(py) if px > 0.0 else rho
    d1 = abs(cross1) if px * c1 + py * s1 > 0.0 else rho
    return min(d0, d1)


# ------------------------------------------------------------------------------------------ rebuild kernels
@njit(**NJIT)
def wrap_into_sector(x, v, w, f, tq, alive, wh_n, wh_t, wh_r, cx, cy, n_img, cos_t, sin_t, wk):
    """Rotate every alive particle outside the wedge into it: k = floor(phi / theta), x about the axis, v, w,
    the force and torque ``f``, ``tq`` and its wall-contact normals/springs/rolling torques about z by -k theta
    (the force too: a rebuild between two steps, after the forces and before the next half kick, must not kick
    a wrapped particle along its old frame). Mutates those arrays and ``wk`` (N,) int64 (the k of each
    particle, 0 when it stayed). Returns the number wrapped."""
    theta = 2.0 * math.pi / n_img
    count = 0
    for i in range(x.shape[0]):
        wk[i] = 0
        if not alive[i]:
            continue
        dx = x[i, 0] - cx
        dy = x[i, 1] - cy
        phi = math.atan2(dy, dx)
        if phi < 0.0:
            phi += 2.0 * math.pi
        k = int(math.floor(phi / theta))
        if k <= 0:
            continue
        if k >= n_img:
            k = n_img - 1
        wk[i] = k
        count += 1
        r = n_img - k  # rotation by -k theta
        c = cos_t[r]
        s = sin_t[r]
        a, b = _rot(c, s, dx, dy)
        x[i, 0] = cx + a
        x[i, 1] = cy + b
        _rot_in_place(c, s, v[i])
        _rot_in_place(c, s, w[i])
        _rot_in_place(c, s, f[i])
        _rot_in_place(c, s, tq[i])
        for q in range(wh_n.shape[1]):
            _rot_in_place(c, s, wh_n[i, q])
            _rot_in_place(c, s, wh_t[i, q])
            _rot_in_place(c, s, wh_r[i, q])
    return count


@njit(**NJIT)
def make_ghosts(x, radius, n_real, cx, cy, n_img, cos_t, sin_t, reach_extra, gsrc, gk, gfold):
    """List the ghost images of particles 0 .. n_real-1: image k (1 .. n-1) when it lies within
    r_i + ``reach_extra`` (= r_max + skin) of the wedge; for even n also a no-fold half-turn image (fold 0)
    when the particle is within (2 r_i + skin)/2 ... of the axis (it touches its own half-turn image within
    the list's reach). With ``gsrc`` of length 0 only counts. Returns the number of ghosts."""
    c1 = cos_t[1]
    s1 = sin_t[1]
    cap = gsrc.shape[0]
    g = 0
    half = n_img // 2 if n_img % 2 == 0 else -1
    for i in range(n_real):
        dx = x[i, 0] - cx
        dy = x[i, 1] - cy
        lim = radius[i] + reach_extra
        for k in range(1, n_img):
            px, py = _rot(cos_t[k], sin_t[k], dx, dy)
            if wedge_distance(px, py, c1, s1) < lim:
                if g < cap:
                    gsrc[g] = i
                    gk[g] = k
                    gfold[g] = 1.0
                g += 1
        if half > 0:
            # the half-turn image of i lies 2 rho from it: within the list's cut 2 r_i + skin
            rho = math.sqrt(dx * dx + dy * dy)
            if 2.0 * rho < radius[i] + lim:
                if g < cap:
                    gsrc[g] = i
                    gk[g] = half
                    gfold[g] = 0.0
                g += 1
    return g


@njit(**NJIT)
def sort_ghosts_to_cells(x, n_real, g, glo, ginv, gncell):
    """Counting sort of ghost rows n_real .. n_real+g-1 into a grid (clamped at its faces). Returns (order of
    ghost numbers 0..g-1 by cell, CSR cell start (ncells + 1,))."""
    ncells = gncell[0] * gncell[1] * gncell[2]
    cell = np.empty(g, np.int64)
    counts = np.zeros(ncells + 1, np.int64)
    for q in range(g):
        i = n_real + q
        c0 = min(max(int((x[i, 0] - glo[0]) * ginv[0]), 0), gncell[0] - 1)
        c1 = min(max(int((x[i, 1] - glo[1]) * ginv[1]), 0), gncell[1] - 1)
        c2 = min(max(int((x[i, 2] - glo[2]) * ginv[2]), 0), gncell[2] - 1)
        c = (c0 * gncell[1] + c1) * gncell[2] + c2
        cell[q] = c
        counts[c + 1] += 1
    for c in range(ncells):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    order = np.empty(g, np.int64)
    for q in range(g):
        c = cell[q]
        order[fill[c]] = q
        fill[c] += 1
    return order, counts


@njit(**NJIT_PARALLEL)
def build_seam_list(x, radius, pid, n_real, skin, n_img, gsrc, gk, gfold, glo, ginv, gncell, gorder, gstart,
                    snl, scount, cx, cy, cos1, sin1, r_max):
    """Seam half list: row i (real) -> ghost partners ``n_real + q`` within r_i + r_q + skin, each physical
    contact once (module docstring: the row of the smaller particle id; a particle's own image k as k < n/2;
    the half-turn self contact through the no-fold ghost only). Entries packed as in dem.neighbors with the
    zero-shift code. Mutates ``snl`` (n_real, cap) int32 and ``scount`` (n_real,). Returns the longest row
    wanted (> cap: call again with a larger cap)."""
    cap = snl.shape[1]
    want = np.zeros(n_real, np.int64)
    for i in prange(n_real):
        # every ghost lies outside the wedge: a particle farther than its reach from the wedge's boundary (both
        # cut planes) has no ghost partner
        px = x[i, 0] - cx
        py = x[i, 1] - cy
        # (cos1, sin1 are the cut plane's; the cell indices below must not reuse their names: a name assigned
        # in a prange body is read here from the previous iteration, which dropped seam contacts)
        t1 = px * cos1 + py * sin1
        b0 = py if px > 0.0 else math.sqrt(px * px + py * py)
        b1 = (sin1 * px - cos1 * py) if t1 > 0.0 else math.sqrt(px * px + py * py)
        if min(b0, b1) >= radius[i] + r_max + skin:
            want[i] = 0
            scount[i] = 0
            continue
        ci0 = min(max(int((x[i, 0] - glo[0]) * ginv[0]), 0), gncell[0] - 1)
        ci1 = min(max(int((x[i, 1] - glo[1]) * ginv[1]), 0), gncell[1] - 1)
        ci2 = min(max(int((x[i, 2] - glo[2]) * ginv[2]), 0), gncell[2] - 1)
        pi = pid[i]
        ri = radius[i]
        cnt = 0
        for a in range(max(ci0 - 1, 0), min(ci0 + 2, gncell[0])):
            for b in range(max(ci1 - 1, 0), min(ci1 + 2, gncell[1])):
                for cz in range(max(ci2 - 1, 0), min(ci2 + 2, gncell[2])):
                    c = (a * gncell[1] + b) * gncell[2] + cz
                    for m in range(gstart[c], gstart[c + 1]):
                        q = gorder[m]
                        s = gsrc[q]
                        ps = pid[s]
                        k = gk[q]
                        if ps < pi:
                            continue
                        if ps == pi:
                            if gfold[q] == 0.0:
                                pass  # the half-turn self contact: through the no-fold ghost only
                            elif 2 * k >= n_img:
                                continue  # k > n/2 is the same contact as n - k; k = n/2 is the no-fold's
                        elif gfold[q] == 0.0:
                            continue  # a no-fold ghost is a partner of its own source only
                        j = n_real + q
                        d0 = x[j, 0] - x[i, 0]
                        d1 = x[j, 1] - x[i, 1]
                        d2 = x[j, 2] - x[i, 2]
                        cut = ri + radius[j] + skin
                        if d0 * d0 + d1 * d1 + d2 * d2 < cut * cut:
                            if cnt < cap:
                                snl[i, cnt] = (j << ENTRY_SHIFT) | NO_SHIFT_CODE
                            cnt += 1
        want[i] = cnt
        scount[i] = min(cnt, cap)
    best = 0
    for i in range(n_real):
        if want[i] > best:
            best = want[i]
    return best


@njit(**NJIT)
def _canonical(pa, pb, k, n_img):
    """(pid row, pid partner, k, swapped) of the canonical form of the contact (a, R^k b): row = smaller id;
    for a == b the image k <= n/2."""
    if pa > pb or (pa == pb and 2 * k > n_img):
        return pb, pa, (n_img - k) % n_img, True
    return pa, pb, k, False


@njit(**NJIT)
def _table_pass(fill, old_nl, old_count, old_ht, old_hr, old_snl, old_scount, old_sht, old_shr, n_old, old_gsrc,
                old_gk, wk, pid, n_img, cos_t, sin_t, pid_span, keys, vals):
    """One pass of :func:`history_table`: count the entries (``fill`` False) or write them. Returns the count."""
    m = 0
    any_wrap = False
    for i in range(wk.shape[0]):
        if wk[i] != 0:
            any_wrap = True
            break
    for which in range(0 if any_wrap else 1, 2):  # the real-real list matters only when a particle wrapped
        nrows = old_count.shape[0] if which == 0 else old_scount.shape[0]
        for i in range(nrows):
            cnt = old_count[i] if which == 0 else old_scount[i]
            for e_k in range(cnt):
                if which == 0:
                    b = entry_partner(old_nl[i, e_k])
                    k_old = 0
                    if wk[i] == 0 and wk[b] == 0:
                        continue
                    h0 = old_ht[i, e_k, 0]
                    h1 = old_ht[i, e_k, 1]
                    h2 = old_ht[i, e_k, 2]
                    g0 = old_hr[i, e_k, 0]
                    g1 = old_hr[i, e_k, 1]
                    g2 = old_hr[i, e_k, 2]
                else:
                    q = entry_partner(old_snl[i, e_k]) - n_old
                    b = old_gsrc[q]
                    k_old = old_gk[q]
                    h0 = old_sht[i, e_k, 0]
                    h1 = old_sht[i, e_k, 1]
                    h2 = old_sht[i, e_k, 2]
                    g0 = old_shr[i, e_k, 0]
                    g1 = old_shr[i, e_k, 1]
                    g2 = old_shr[i, e_k, 2]
                if h0 == 0.0 and h1 == 0.0 and h2 == 0.0 and g0 == 0.0 and g1 == 0.0 and g2 == 0.0:
                    continue
                if not fill:
                    m += 1
                    continue
                k_new = (k_old + wk[b] - wk[i]) % n_img
                r = (n_img - wk[i]) % n_img
                s0, s1 = _rot(cos_t[r], sin_t[r], h0, h1)
                q0, q1 = _rot(cos_t[r], sin_t[r], g0, g1)
                s2 = h2
                q2 = g2
                pa, pb, kc, swapped = _canonical(pid[i], pid[b], k_new, n_img)
                if swapped:  # the partner's view: minus the vectors, rotated by -k into its frame
                    r2 = (n_img - k_new) % n_img
                    s0, s1 = _rot(cos_t[r2], sin_t[r2], s0, s1)
                    q0, q1 = _rot(cos_t[r2], sin_t[r2], q0, q1)
                    s0, s1, s2, q0, q1, q2 = -s0, -s1, -s2, -q0, -q1, -q2
                keys[m] = (pa * pid_span + pb) * n_img + kc
                vals[m, 0] = s0
                vals[m, 1] = s1
                vals[m, 2] = s2
                vals[m, 3] = q0
                vals[m, 4] = q1
                vals[m, 5] = q2
                m += 1
    return m


@njit(**NJIT)
def history_table(old_nl, old_count, old_ht, old_hr, old_snl, old_scount, old_sht, old_shr, n_old, old_gsrc,
                  old_gk, wk, pid, n_img, cos_t, sin_t, pid_span):
    """Old contact histories that a wrap or the ghost renumbering would lose, in canonical form (keyed by
    particle ids and image, vectors in the frame after this rebuild's wraps ``wk`` (old order)): every old
    seam entry and every old real-real entry of a particle that wrapped, with a non-zero spring or rolling
    torque. Returns (sorted keys (M,) int64, values (M, 6): spring [m], rolling torque [N m])."""
    keys = np.empty(0, np.int64)
    vals = np.empty((0, 6))
    m = _table_pass(False, old_nl, old_count, old_ht, old_hr, old_snl, old_scount, old_sht, old_shr, n_old, old_gsrc,
                    old_gk, wk, pid, n_img, cos_t, sin_t, pid_span, keys, vals)
    keys = np.empty(m, np.int64)
    vals = np.empty((m, 6))
    _table_pass(True, old_nl, old_count, old_ht, old_hr, old_snl, old_scount, old_sht, old_shr, n_old, old_gsrc,
                old_gk, wk, pid, n_img, cos_t, sin_t, pid_span, keys, vals)
    o = np.argsort(keys)
    return keys[o], vals[o]


@njit(**NJIT)
def _lookup_into(keys, vals, pa, pb, k, n_img, cos_t, sin_t, pid_span, ht, hr, nl, i, e_k):
    """Entry ``e_k`` of row ``i``: its history from the table (zero when absent), and the entry's stored-springs
    flag (dem.neighbors.STORED_BIT) set when the history is non-zero. Mutates ``ht``, ``hr``, ``nl``."""
    cpa, cpb, kc, swapped = _canonical(pa, pb, k, n_img)
    key = (cpa * pid_span + cpb) * n_img + kc
    p = np.searchsorted(keys, key)
    if p < keys.shape[0] and keys[p] == key:
        s0 = vals[p, 0]
        s1 = vals[p, 1]
        s2 = vals[p, 2]
        q0 = vals[p, 3]
        q1 = vals[p, 4]
        q2 = vals[p, 5]
        if swapped:
            s0, s1 = _rot(cos_t[k], sin_t[k], s0, s1)
            q0, q1 = _rot(cos_t[k], sin_t[k], q0, q1)
            s0, s1, s2, q0, q1, q2 = -s0, -s1, -s2, -q0, -q1, -q2
    else:
        s0 = s1 = s2 = q0 = q1 = q2 = 0.0
    ht[i, e_k, 0] = s0
    ht[i, e_k, 1] = s1
    ht[i, e_k, 2] = s2
    hr[i, e_k, 0] = q0
    hr[i, e_k, 1] = q1
    hr[i, e_k, 2] = q2
    if nl[i, e_k] >= 0 and (s0 != 0.0 or s1 != 0.0 or s2 != 0.0 or q0 != 0.0 or q1 != 0.0 or q2 != 0.0):
        nl[i, e_k] = nl[i, e_k] ^ STORED_BIT


@njit(**NJIT)
def history_lookup(keys, vals, nl, nl_count, ht, hr, snl, scount, sht, shr, n_real, gsrc, gk, wk, pid, n_img, cos_t,
                   sin_t, pid_span):
    """Fill the histories the table holds: every new seam entry, and every new real-real entry of a particle
    that wrapped at this rebuild (``wk`` in new order; :func:`dem.neighbors.transfer_history` matched those by
    index, which is right only without a wrap). Entries not found start from zero; an entry given a non-zero
    history gets its stored-springs flag (dem.neighbors.STORED_BIT). Mutates ``ht``, ``hr``, ``sht``, ``shr``
    and the flags in ``nl``, ``snl``."""
    any_wrap = False
    for i in range(wk.shape[0]):
        if wk[i] != 0:
            any_wrap = True
            break
    for i in range(nl_count.shape[0] if any_wrap else 0):
        for e_k in range(nl_count[i]):
            j = entry_partner(nl[i, e_k])
            if wk[i] != 0 or wk[j] != 0:
                _lookup_into(keys, vals, pid[i], pid[j], 0, n_img, cos_t, sin_t, pid_span, ht, hr, nl, i, e_k)
    for i in range(scount.shape[0]):
        for e_k in range(scount[i]):
            q = entry_partner(snl[i, e_k]) - n_real
            _lookup_into(keys, vals, pid[i], pid[gsrc[q]], gk[q], n_img, cos_t, sin_t, pid_span, sht, shr, snl, i,
                         e_k)


@njit(**NJIT)
def seam_grid_box(x, m, out):
    """The bounding box of rows 0 .. m-1 of ``x`` (the particles and their ghosts), padded by 1e-9 m: ``out``
    (2, 3) = (lower corner [m], extent [m]); (0, 1) for m = 0. One serial pass (NumPy's min and max along an
    axis cost ~1 ms each for 5e4 rows). Mutates ``out``."""
    if m == 0:
        for a in range(3):
            out[0, a] = 0.0
            out[1, a] = 1.0
        return
    for a in range(3):
        out[0, a] = x[0, a]
        out[1, a] = x[0, a]
    for i in range(1, m):
        for a in range(3):
            v = x[i, a]
            if v < out[0, a]:
                out[0, a] = v
            elif v > out[1, a]:
                out[1, a] = v
    for a in range(3):
        lo = out[0, a] - 1e-9
        out[1, a] = max(out[1, a] - lo, 0.0) + 2e-9
        out[0, a] = lo


@njit(**NJIT)
def zero_seam_entries(scount, sht, shr):
    """Zero the springs of the seam entries in use (row i, entries < scount[i]): a new list with no history to
    carry starts from zero without clearing the whole (n, cap, 3) buffers. Mutates ``sht``, ``shr``."""
    for i in range(scount.shape[0]):
        for e in range(scount[i]):
            for a in range(3):
                sht[i, e, a] = 0.0
                shr[i, e, a] = 0.0


@njit(**NJIT)
def sector_prologue(n, x, v, w, f, tq, alive, pid, wh_n, wh_t, wh_r, nl, nlc, ht, hr, carry, SEC):
    """A rebuild's first sector stage (before the real-real list): :func:`wrap_into_sector` on rows 0..n-1
    (``SEC``'s wrap counts in ``wk``, old order; the total wrapped added to ``CNT[3]``), then, with ``carry``
    (an old list exists and the model keeps springs or rolling torques), the :func:`history_table` of the old
    real-real list (``nl``, ``nlc``, ``ht``, ``hr``) and the old seam list. Returns (keys, values) (empty
    without ``carry``). Mutates the wrapped particles' rows, ``wk`` and ``CNT``."""
    (CNT, X, V, Wv, ALIVE, RAD, MASS, INERTIA, MAT, snl, scount, sht, shr, sbounds, sdiag, gsrc, gk, gfold, wk,
     wk_new, n_img, cos_t, sin_t, cx, cy, pid_span, reach_extra) = SEC
    CNT[3] += wrap_into_sector(x[:n], v[:n], w[:n], f[:n], tq[:n], alive[:n], wh_n[:n], wh_t[:n], wh_r[:n], cx,
                               cy, n_img, cos_t, sin_t, wk[:n])
    if carry and n > 0:
        n_old = CNT[1]
        return history_table(nl[:n], nlc[:n], ht, hr, snl[:n_old], scount[:n_old], sht, shr, n_old, gsrc, gk,
                             wk[:n], pid, n_img, cos_t, sin_t, pid_span)
    return np.empty(0, np.int64), np.empty((0, 6))


@njit(**NJIT)
def seam_stage(m, pid, nl, nlc, ht, hr, order, keys, vals, carry, skin, r_max, fbuf, tbuf, clear_force_rows, SEC):
    """A rebuild's second sector stage (after the real-real list of the m sorted particles and its history
    transfer; ``order`` new -> old index): the ghosts (:func:`make_ghosts`, their rows filled and placed), the
    seam list on a grid of cells >= the cut-off over the particles and their ghosts (:func:`build_seam_list`),
    its springs from the table ``keys``/``vals`` (:func:`history_lookup`, with ``carry``) or zero, and, with
    ``clear_force_rows`` (the compiled loop), the ghosts' rows of ``fbuf``/``tbuf`` cleared. The same code for
    both loops.

    Returns 0, or what must grow first (nothing needed is lost: call again after growing): 1 the ghost rows
    (the buffers in ``SEC``, ``gsrc``/``gk``/``gfold``; ``CNT[5]`` = real + ghost rows wanted), 2 the seam
    list's rows or capacity (``CNT[5]`` = the longest row wanted), 3 the force buffers' rows (``CNT[5]`` as for
    1). Mutates the ghost rows of ``SEC``'s buffers, ``gsrc``, ``gk``, ``gfold``, ``wk_new``, the seam list,
    springs and flags, the real-real springs and flags of wrapped particles, ``CNT`` (n_entries, n_real, g)."""
    (CNT, X, V, Wv, ALIVE, RAD, MASS, INERTIA, MAT, snl, scount, sht, shr, sbounds, sdiag, gsrc, gk, gfold, wk,
     wk_new, n_img, cos_t, sin_t, cx, cy, pid_span, reach_extra) = SEC
    ng = make_ghosts(X, RAD, m, cx, cy, n_img, cos_t, sin_t, reach_extra, gsrc[:0], gk[:0], gfold[:0])
    need = m + ng
    if need > X.shape[0] or ng > gsrc.shape[0] or m > wk_new.shape[0]:
        CNT[5] = need
        return 1
    if clear_force_rows and fbuf.shape[1] < need:
        CNT[5] = need
        return 3
    if m > snl.shape[0] or m > sht.shape[0] or sht.shape[1] != snl.shape[1]:
        CNT[5] = snl.shape[1]
        return 2
    for i in range(m):
        wk_new[i] = wk[order[i]]
    make_ghosts(X, RAD, m, cx, cy, n_img, cos_t, sin_t, reach_extra, gsrc, gk, gfold)
    for q in range(ng):
        src = gsrc[q]
        RAD[m + q] = RAD[src]
        MASS[m + q] = MASS[src]
        INERTIA[m + q] = INERTIA[src]
        MAT[m + q] = MAT[src]
    update_ghosts(X, V, Wv, ALIVE, m, ng, gsrc, gk, cx, cy, cos_t, sin_t)
    # the seam list on a grid of cells >= the cut-off over the particles and their ghosts
    cut = 2.0 * r_max + skin
    box = np.empty((2, 3))
    seam_grid_box(X, need, box)
    glo = box[0].copy()
    ext = box[1].copy()
    ncell = np.empty(3, np.int64)
    for a in range(3):
        ncell[a] = max(int(math.floor(ext[a] / cut)), 1)
    while ncell[0] * ncell[1] * ncell[2] > max(8 * need, 1000):
        for a in range(3):
            ncell[a] = max(ncell[a] // 2, 1)
    ginv = np.empty(3)
    for a in range(3):
        ginv[a] = ncell[a] / ext[a]
    gorder, gstart = sort_ghosts_to_cells(X, m, ng, glo, ginv, ncell)
    want = build_seam_list(X, RAD, pid, m, skin, n_img, gsrc, gk, gfold, glo, ginv, ncell, gorder, gstart, snl[:m],
                           scount[:m], cx, cy, cos_t[1], sin_t[1], r_max)
    if want > snl.shape[1]:
        CNT[5] = want
        return 2
    if carry:
        history_lookup(keys, vals, nl[:m], nlc[:m], ht, hr, snl[:m], scount[:m], sht, shr, m, gsrc, gk, wk_new[:m],
                       pid, n_img, cos_t, sin_t, pid_span)
    else:
        zero_seam_entries(scount[:m], sht, shr)
    entries = 0
    for i in range(m):
        entries += scount[i]
    for t in range(fbuf.shape[0] if clear_force_rows else 0):
        for j in range(m, need):
            for a in range(3):
                fbuf[t, j, a] = 0.0
                tbuf[t, j, a] = 0.0
    CNT[0] = entries
    CNT[1] = m
    CNT[2] = ng
    return 0


# ------------------------------------------------------------------------------------------ per-step kernels
@njit(**NJIT)
def update_ghosts(x, v, w, alive, n_real, g, gsrc, gk, cx, cy, cos_t, sin_t):
    """Ghost rows n_real + q from their sources: x rotated about the axis, v and w about z by k theta, alive
    copied. Mutates rows n_real .. n_real + g - 1 of ``x``, ``v``, ``w``, ``alive``."""
    for q in prange(g):
        s = gsrc[q]
        j = n_real + q
        c = cos_t[gk[q]]
        sn = sin_t[gk[q]]
        a, b = _rot(c, sn, x[s, 0] - cx, x[s, 1] - cy)
        x[j, 0] = cx + a
        x[j, 1] = cy + b
        x[j, 2] = x[s, 2]
        a, b = _rot(c, sn, v[s, 0], v[s, 1])
        v[j, 0] = a
        v[j, 1] = b
        v[j, 2] = v[s, 2]
        a, b = _rot(c, sn, w[s, 0], w[s, 1])
        w[j, 0] = a
        w[j, 1] = b
        w[j, 2] = w[s, 2]
        alive[j] = alive[s]


@njit(**NJIT)
def fold_ghosts(fbuf, tbuf, n_real, g, gsrc, gk, gfold, n_img, cos_t, sin_t):
    """Add each ghost's force and torque (summed over the thread buffers), rotated back by -k theta and weighted
    by its fold (1, or 0 for a no-fold ghost), onto its source in ``fbuf[0]``/``tbuf[0]``; clear the ghost
    rows of every buffer. Serial (several ghosts share a source). Mutates ``fbuf``, ``tbuf``."""
    for q in range(g):
        f0, f1, f2, t0, t1, t2 = take_rows(fbuf, tbuf, n_real + q)   # the ghost row's sums, cleared
        if gfold[q] == 0.0:
            continue
        r = (n_img - gk[q]) % n_img
        c = cos_t[r]
        sn = sin_t[r]
        s = gsrc[q]
        a, bb = _rot(c, sn, f0, f1)
        fbuf[0, s, 0] += a
        fbuf[0, s, 1] += bb
        fbuf[0, s, 2] += f2
        a, bb = _rot(c, sn, t0, t1)
        tbuf[0, s, 0] += a
        tbuf[0, s, 1] += bb
        tbuf[0, s, 2] += t2


@njit(**NJIT)
def seam_forces(scalar, SEC, shift, tabs, model, rolling, history, v_char, dt, fbuf, tbuf, pair_diag, cdt_cap,
                uniform, mono, cbuf, cibuf):
    """The seam contacts of one force evaluation, compiled (both loops call it from
    :func:`dem.loop.forces_and_kick`, right after the real-real pair loop): the ghosts from their sources
    (:func:`update_ghosts`), the pair kernel on the seam list, the ghosts' forces folded back
    (:func:`fold_ghosts`) and the seam diagnostics merged (:func:`merge_pair_diag`). ``SEC`` is
    :meth:`SectorImages.kernel_tuple` (no seam entries: nothing is done). Mutates the ghost rows of the buffers
    in ``SEC``, the seam springs, ``fbuf``, ``tbuf`` and ``pair_diag``."""
    (CNT, X, V, Wv, ALIVE, RAD, MASS, INERTIA, MAT, snl, scount, sht, shr, sbounds, sdiag, gsrc, gk, gfold, wk,
     wk_new, n_img, cos_t, sin_t, cx, cy, pid_span, reach_extra) = SEC
    if CNT[0] == 0:
        return
    n_real = CNT[1]
    g = CNT[2]
    update_ghosts(X, V, Wv, ALIVE, n_real, g, gsrc, gk, cx, cy, cos_t, sin_t)
    if scalar:
        pair_forces_scalar(sbounds, X, V, Wv, RAD, MASS, INERTIA, MAT, ALIVE, snl, scount, shift, sht, shr, *tabs,
                           model, rolling, history, v_char, dt, fbuf, tbuf, sdiag, cdt_cap)
    else:
        pair_forces(sbounds, X, V, Wv, RAD, MASS, INERTIA, MAT, ALIVE, snl, scount, shift, sht, shr, *tabs, model,
                    rolling, history, v_char, dt, fbuf, tbuf, sdiag, cdt_cap, uniform, mono, cbuf, cibuf)
    fold_ghosts(fbuf, tbuf, n_real, g, gsrc, gk, gfold, n_img, cos_t, sin_t)
    merge_pair_diag(pair_diag, sdiag)


def no_sector_tuple(threads: int):
    """The ``SEC`` argument of :func:`seam_forces` for a system without a sector (nothing to do; the same
    types as :meth:`SectorImages.kernel_tuple`, so the force stage compiles once)."""
    f3 = np.zeros((0, 3))
    f1 = np.zeros(0)
    i1 = np.zeros(0, np.int64)
    h = np.zeros((0, 1, 3))
    return (np.zeros(N_CNT, np.int64), f3, f3, f3, np.zeros(0, np.bool_), f1, f1, f1, np.zeros(0, np.int32),
            np.zeros((0, 1), np.int32), i1, h, h, np.zeros(threads + 1, np.int64), np.zeros((threads, 5)), i1, i1,
            f1, i1, i1, 2, f1, f1, 0.0, 0.0, 1, 0.0)


@njit(cache=True)
def merge_pair_diag(diag, seam_diag):
    """Fold the seam pair loop's diagnostics (T, 5) into the real-real loop's: max overlap (and its particle),
    contacts, elastic and cohesive energy added. Mutates ``diag``."""
    for t in range(diag.shape[0]):
        if not (seam_diag[t, 0] <= diag[t, 0]):
            diag[t, 0] = seam_diag[t, 0]
            diag[t, 1] = seam_diag[t, 1]
        diag[t, 2] += seam_diag[t, 2]
        diag[t, 3] += seam_diag[t, 3]
        diag[t, 4] += seam_diag[t, 4]


__all__ = ["wrap_into_sector", "make_ghosts", "sort_ghosts_to_cells", "build_seam_list", "history_table",
           "history_lookup", "seam_grid_box", "zero_seam_entries", "sector_prologue", "seam_stage", "update_ghosts",
           "fold_ghosts", "seam_forces", "no_sector_tuple", "merge_pair_diag", "wedge_distance", "N_CNT"]
