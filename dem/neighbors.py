"""Cell list + Verlet list with a skin, periodic on any axis (even a box only ~2 diameters thick).

The list is a half list in ELL layout: row i holds partners j > i (array indices; the particles are sorted
into cell order at every rebuild, so this is a half stencil), each entry packing j and an image code c in
0..26 into one int32 ``(j << ENTRY_SHIFT) | c``:
the partner's position is ``x[j] + shift[c]`` with ``shift[c] = (sx Lx, sy Ly, sz Lz)``, c = 9(sx+1) +
3(sy+1) + (sz+1). Positions are wrapped into the box only when the list is rebuilt, so the stored codes stay
valid between rebuilds and non-periodic axes never pay for wrapping. With fewer than three cells along a
periodic axis the stencil visits the same cell with different images, which is exactly the set of images
that can be within the cut-off (box length >= cut-off is required).

Bit 31 of an entry (its sign, :data:`STORED_BIT`) marks an entry whose stored springs (tangential spring,
EPSD rolling torque) may be non-zero: the pair loop sets it when the pair touches and clears it (zeroing the
springs) when the pair separates, and :func:`transfer_history` sets it on new entries that receive a non-zero
history. An entry without it has all-zero springs, so the pair loop reads the springs of touching entries
only (nearly all entries of a loose or falling system do not touch). Decode entries with
:func:`entry_partner` / ``e & CODE_MASK``; compare entries with :data:`ENTRY_MASK` applied.
"""
import math

import numpy as np
from numba import njit, prange

from dem.config import NJIT, NJIT_PARALLEL

ENTRY_SHIFT = 5  # a list entry is (j << ENTRY_SHIFT) | image code (codes 0..26 < 32)
CODE_MASK = 31
MAX_PARTICLES = 1 << (31 - ENTRY_SHIFT)  # j must fit the int32 entry (bits 5..30)
ENTRY_MASK = 0x7FFFFFFF  # partner and image code of an entry, without its stored-springs flag
STORED_BIT = -(1 << 31)  # bit 31 of the int32 entry: its springs may be non-zero (``e < 0``; ``e ^ STORED_BIT`` flips)


@njit(**NJIT, inline="always")
def entry_partner(e):
    """The partner index j of a packed list entry ``e`` (int32, with or without its stored-springs flag)."""
    return (np.int64(e) & ENTRY_MASK) >> ENTRY_SHIFT


def entry_partners(entries):
    """NumPy twin of :func:`entry_partner` for an array of entries (tests, diagnostics)."""
    return (np.asarray(entries).astype(np.int64) & ENTRY_MASK) >> ENTRY_SHIFT


def shift_table(box_len, periodic):
    """(27, 3) image shifts [m] for the codes (zero on non-periodic axes)."""
    t = np.zeros((27, 3))
    for c in range(27):
        s = np.array([c // 9 - 1, (c // 3) % 3 - 1, c % 3 - 1], dtype=np.float64)
        t[c] = np.where(periodic, s * box_len, 0.0)
    return t


def cell_strides(ncell):
    """Cell-id strides with the axis of most cells varying slowest, so the cells a particle's stencil visits
    (and hence its neighbours in memory after sorting) lie within the product of the two smaller extents
    rather than the two larger ones: better cache locality in the pair loop (a tall hopper: z slowest)."""
    ncell = np.asarray(ncell, dtype=np.int64)
    order = np.argsort(-ncell, kind="stable")  # slowest first
    stride = np.zeros(3, np.int64)
    s = 1
    for a in order[::-1]:
        stride[a] = s
        s *= ncell[a]
    return stride


@njit(**NJIT)
def rebuild_prologue(x, alive, box_lo, box_hi, box_len, periodic, wrap_count, lo_hi):
    """First pass of a list rebuild over the particles: kill alive particles beyond an open face (outside
    [lo, hi] on a non-periodic axis), wrap periodic axes into [lo, lo + L) and find the bounding box of the
    alive particles. Mutates ``alive``, ``x``, ``wrap_count`` (N, 3) int64 (the periods subtracted: x_new =
    x_old - count L) and ``lo_hi`` (2, 3) = [min, max] of the alive positions [m] (the box where none is
    alive). Returns (number alive, number killed)."""
    n = x.shape[0]
    killed = 0
    n_alive = 0
    for a in range(3):
        lo_hi[0, a] = np.inf
        lo_hi[1, a] = -np.inf
    for i in range(n):
        for a in range(3):
            wrap_count[i, a] = 0
        if not alive[i]:
            continue
        out = False
        for a in range(3):
            if not periodic[a] and (x[i, a] < box_lo[a] or x[i, a] > box_hi[a]):
                out = True
        if out:
            alive[i] = False
            killed += 1
            continue
        n_alive += 1
        for a in range(3):
            if periodic[a]:
                k = math.floor((x[i, a] - box_lo[a]) / box_len[a])
                if k != 0:
                    x[i, a] -= k * box_len[a]
                    wrap_count[i, a] = k
                    if x[i, a] >= box_lo[a] + box_len[a]:  # round-off can leave x == lo + L
                        x[i, a] -= box_len[a]
                        wrap_count[i, a] += 1
            lo_hi[0, a] = min(lo_hi[0, a], x[i, a])
            lo_hi[1, a] = max(lo_hi[1, a], x[i, a])
    if n_alive == 0:
        for a in range(3):
            lo_hi[0, a] = box_lo[a]
            lo_hi[1, a] = box_hi[a]
    return n_alive, killed


@njit(**NJIT_PARALLEL)
def take_rows_many(srcs, order, dsts):
    """dsts[k][i] = srcs[k][order[i]] for a tuple of 2-D arrays of one dtype (one parallel region for all of
    them). Mutates every array of ``dsts``."""
    for i in prange(order.shape[0]):
        o = order[i]
        for k in range(len(srcs)):
            src = srcs[k]
            dst = dsts[k]
            for c in range(src.shape[1]):
                dst[i, c] = src[o, c]


def permuted_many(arrays, order):
    """New C-contiguous arrays ``a[order]`` (along axis 0) for every array of the list, gathered by one
    compiled parallel call per dtype (NumPy's fancy indexing, or one call per array at ~20 us each, cost
    ~1.5 / 0.4 ms per rebuild for 10^4 particles)."""
    m = order.shape[0]
    out = [np.empty((m,) + a.shape[1:], a.dtype) for a in arrays]
    if m == 0:
        return out
    groups = {}
    for a, o in zip(arrays, out):
        a = np.ascontiguousarray(a)
        groups.setdefault(a.dtype.str, []).append((a.reshape(a.shape[0], -1), o.reshape(m, -1)))
    for pairs in groups.values():
        take_rows_many(tuple(p[0] for p in pairs), order, tuple(p[1] for p in pairs))
    return out


@njit(**NJIT)
def cell_sort(x, alive, glo, ginv, gncell, gstride):
    """Counting sort of the alive particles by cell id c0 gstride[0] + c1 gstride[1] + c2 gstride[2] (see
    :func:`cell_strides`). Returns (order, cell_start): ``order`` lists the alive particles in cell order;
    ``cell_start`` (ncells + 1,) is the CSR start into it."""
    n = x.shape[0]
    ncells = gncell[0] * gncell[1] * gncell[2]
    cell = np.empty(n, np.int64)
    counts = np.zeros(ncells + 1, np.int64)
    for i in range(n):
        if not alive[i]:
            cell[i] = -1
            continue
        c0 = min(max(int((x[i, 0] - glo[0]) * ginv[0]), 0), gncell[0] - 1)
        c1 = min(max(int((x[i, 1] - glo[1]) * ginv[1]), 0), gncell[1] - 1)
        c2 = min(max(int((x[i, 2] - glo[2]) * ginv[2]), 0), gncell[2] - 1)
        c = c0 * gstride[0] + c1 * gstride[1] + c2 * gstride[2]
        cell[i] = c
        counts[c + 1] += 1
    for c in range(ncells):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    m = counts[ncells]
    order = np.empty(m, np.int64)
    for i in range(n):
        c = cell[i]
        if c >= 0:
            order[fill[c]] = i
            fill[c] += 1
    return order, counts


@njit(**NJIT)
def _neighbour_cell(c, ncell, periodic):
    """Cell coordinate c (may be -1 or ncell) on one axis: (wrapped coordinate, image -1/0/+1), or (-1, 0) when
    it is outside a non-periodic grid."""
    if c < 0:
        if not periodic:
            return -1, 0
        return c + ncell, -1
    if c >= ncell:
        if not periodic:
            return -1, 0
        return c - ncell, 1
    return c, 0


@njit(**NJIT)
def _scan_range(i, first, last, x, radius, xs, xm, xf, ri, skin, aS, aM, aF, sh_s, sh_m, sh_f, code, cnt, cap, nl):
    """Append to row i the particles j in [first, last) within r_i + r_j + skin of particle i (image shift
    (sh_s, sh_m, sh_f) along axes aS, aM, aF, image code ``code``); returns the new count. Mutates ``nl``."""
    for j in range(first, last):
        # branch-free: a random half of the candidates fail the distance test; unpredictable branches cost
        # more than always writing the slot (overwritten unless kept; an overflowing row is rebuilt larger)
        d0 = x[j, aS] + sh_s - xs
        d1 = x[j, aM] + sh_m - xm
        d2 = x[j, aF] + sh_f - xf
        cut = ri + radius[j] + skin
        keep = d0 * d0 + d1 * d1 + d2 * d2 < cut * cut
        nl[i, min(cnt, cap - 1)] = (j << ENTRY_SHIFT) | code
        cnt += keep
    return cnt


@njit(**NJIT)
def _fast_runs(cf, nf, pf):
    """The fast-axis cells cf - 1, cf, cf + 1 as up to three runs of consecutive cells with one image each:
    (number of runs, lo0, hi0, im0, lo1, hi1, im1, lo2, hi2, im2), cells lo..hi inclusive."""
    nr = 0
    lo0 = hi0 = im0 = lo1 = hi1 = im1 = lo2 = hi2 = im2 = 0
    for of in range(-1, 2):
        kf, imf = _neighbour_cell(cf + of, nf, pf)
        if kf < 0:
            continue
        if nr == 1 and imf == im0 and kf == hi0 + 1:
            hi0 = kf
        elif nr == 2 and imf == im1 and kf == hi1 + 1:
            hi1 = kf
        elif nr == 0:
            lo0, hi0, im0, nr = kf, kf, imf, 1
        elif nr == 1:
            lo1, hi1, im1, nr = kf, kf, imf, 2
        else:
            lo2, hi2, im2, nr = kf, kf, imf, 3
    return nr, lo0, hi0, im0, lo1, hi1, im1, lo2, hi2, im2


@njit(**NJIT_PARALLEL)
def build_pair_list(x, radius, skin, periodic, box_len, glo, ginv, gncell, gstride, cell_start, nl, nl_count):
    """Half Verlet list from a cell list. The particles must be compacted (all alive) and in cell order:
    ``cell_start`` (ncells + 1,) is the CSR start of each cell's particles in the arrays themselves, as
    :func:`cell_sort` returns it after the arrays were permuted by its ``order``; ``gstride`` from
    :func:`cell_strides`.

    Entry (i, j, c) is kept when j > i and |x_j + shift_c - x_i| < r_i + r_j + skin, stored packed as
    ``(j << ENTRY_SHIFT) | c`` (one int32 load per entry in the pair loop). Because the particles are in cell
    order, j > i holds for every particle of a stencil cell of higher id and for none of a lower one, so
    scanning j from i + 1 is a half stencil. The three cells of a stencil row along the fastest axis (stride 1)
    are consecutive in memory and scanned as one range (split where the row wraps a periodic boundary): 9
    ranges instead of 27 cells. Mutates ``nl`` (N, cap) int32 and ``nl_count`` (N,). Returns the largest row
    length wanted (> cap means overflow: call again with a larger cap)."""
    n = x.shape[0]
    cap = nl.shape[1]
    want = np.zeros(n, np.int64)
    # axes by stride: slow, middle, fast (stride 1; an axis of one cell adds nothing to a cell id)
    aS = 0
    aF = 0
    for a in range(3):
        if gstride[a] > gstride[aS]:
            aS = a
        if gstride[a] < gstride[aF]:
            aF = a
    aM = 3 - aS - aF
    if aS == aF:  # all strides equal: at most one axis has more than one cell
        aS, aM, aF = 0, 1, 2
    mult_s = 9 if aS == 0 else (3 if aS == 1 else 1)
    mult_m = 9 if aM == 0 else (3 if aM == 1 else 1)
    mult_f = 9 if aF == 0 else (3 if aF == 1 else 1)
    ns = gncell[aS]
    nm = gncell[aM]
    nf = gncell[aF]
    ps = periodic[aS]
    pm = periodic[aM]
    pf = periodic[aF]
    Lf = box_len[aF]
    for i in prange(n):
        cs = min(max(int((x[i, aS] - glo[aS]) * ginv[aS]), 0), ns - 1)
        cm = min(max(int((x[i, aM] - glo[aM]) * ginv[aM]), 0), nm - 1)
        cf = min(max(int((x[i, aF] - glo[aF]) * ginv[aF]), 0), nf - 1)
        nr, lo0, hi0, im0, lo1, hi1, im1, lo2, hi2, im2 = _fast_runs(cf, nf, pf)
        ri = radius[i]
        xs = x[i, aS]
        xm = x[i, aM]
        xf = x[i, aF]
        cnt = 0
        for os_ in range(-1, 2):
            ks, ims = _neighbour_cell(cs + os_, ns, ps)
            if ks < 0:
                continue
            for om in range(-1, 2):
                km, imm = _neighbour_cell(cm + om, nm, pm)
                if km < 0:
                    continue
                row = ks * gstride[aS] + km * gstride[aM]
                if cell_start[row + nf] <= i + 1:
                    continue  # the whole row lies below i (its pairs are in the partners' rows)
                code = 13 + ims * mult_s + imm * mult_m
                sh_s = ims * box_len[aS]
                sh_m = imm * box_len[aM]
                cnt = _scan_range(i, max(cell_start[row + lo0], i + 1), cell_start[row + hi0 + 1], x, radius, xs, xm,
                                  xf, ri, skin, aS, aM, aF, sh_s, sh_m, im0 * Lf, code + im0 * mult_f, cnt, cap, nl)
                if nr > 1:
                    cnt = _scan_range(i, max(cell_start[row + lo1], i + 1), cell_start[row + hi1 + 1], x, radius, xs,
                                      xm, xf, ri, skin, aS, aM, aF, sh_s, sh_m, im1 * Lf, code + im1 * mult_f, cnt,
                                      cap, nl)
                if nr > 2:
                    cnt = _scan_range(i, max(cell_start[row + lo2], i + 1), cell_start[row + hi2 + 1], x, radius, xs,
                                      xm, xf, ri, skin, aS, aM, aF, sh_s, sh_m, im2 * Lf, code + im2 * mult_f, cnt,
                                      cap, nl)
        want[i] = cnt
        nl_count[i] = min(cnt, cap)
    best = 0
    for i in range(n):
        if want[i] > best:
            best = want[i]
    return best


@njit(**NJIT_PARALLEL)
def transfer_history(order, wrap_new, nl, nl_count, old_nl, old_count, old_hist, new_hist):
    """Carry per-contact history from the old list to the new one (entries packed as in
    :func:`build_pair_list`).

    ``order[i]`` is the old index of new particle i (old entries have old indices); ``wrap_new`` (N, 3) the
    periods subtracted from each particle at this rebuild (new order). An old entry with image shift S matches
    the new entry with S + (wrap_j - wrap_i). A pair whose two particles swapped order is found in the
    partner's old row with the mirrored image, and its stored vector changes sign (the spring of j relative to
    i is minus that of i relative to j; likewise the rolling torque). Mutates ``new_hist`` (N, cap, H) and
    sets the stored-springs flag (:data:`STORED_BIT`) of the entries of ``nl`` that receive a non-zero
    vector (old entries without the flag hold zeros and are not read)."""
    n = nl.shape[0]
    hdim = new_hist.shape[2]
    for i in prange(n):
        oi = order[i]
        for k in range(nl_count[i]):
            for h in range(hdim):
                new_hist[i, k, h] = 0.0
            e = nl[i, k]
            j = entry_partner(e)
            c = e & CODE_MASK
            oj = order[j]
            sx = c // 9 - 1 - (wrap_new[j, 0] - wrap_new[i, 0])
            sy = (c // 3) % 3 - 1 - (wrap_new[j, 1] - wrap_new[i, 1])
            sz = c % 3 - 1 - (wrap_new[j, 2] - wrap_new[i, 2])
            if sx < -1 or sx > 1 or sy < -1 or sy > 1 or sz < -1 or sz > 1:
                continue
            want_code = (sx + 1) * 9 + (sy + 1) * 3 + (sz + 1)
            row = oi
            partner = oj
            sign = 1.0
            if oj < oi:
                row = oj
                partner = oi
                want_code = 26 - want_code  # the image seen from the other particle
                sign = -1.0
            target = (partner << ENTRY_SHIFT) | want_code
            cnt = old_count[row]
            # the same slot first: most particles keep their order and the stencil visits cells in the same
            # order, so most entries keep their slot
            m = -1
            if k < cnt and (old_nl[row, k] & ENTRY_MASK) == target:
                m = k
            else:
                for q in range(cnt):
                    if (old_nl[row, q] & ENTRY_MASK) == target:
                        m = q
                        break
            # only a flagged old entry can hold non-zero springs (the flag is set with them)
            if m >= 0 and old_nl[row, m] < 0:
                nz = False
                for h in range(hdim):
                    val = sign * old_hist[row, m, h]
                    new_hist[i, k, h] = val
                    nz |= val != 0.0
                if nz and nl[i, k] >= 0:
                    nl[i, k] = nl[i, k] ^ STORED_BIT
