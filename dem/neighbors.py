"""Cell list + Verlet list with a skin, periodic on any axis (even a box only ~2 diameters thick).

The list is a half list in ELL layout: row i holds partners j > i (array indices; the particles are sorted
into cell order at every rebuild, so this is a half stencil) and an image code c in 0..26 per entry:
the partner's position is ``x[j] + shift[c]`` with ``shift[c] = (sx Lx, sy Ly, sz Lz)``, c = 9(sx+1) +
3(sy+1) + (sz+1). Positions are wrapped into the box only when the list is rebuilt, so the stored codes stay
valid between rebuilds and non-periodic axes never pay for wrapping. With fewer than three cells along a
periodic axis the stencil visits the same cell with different images, which is exactly the set of images
that can be within the cut-off (box length >= cut-off is required).
"""
import math

import numpy as np
from numba import njit, prange

from dem.config import NJIT, NJIT_PARALLEL

CODE_NONE = 13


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
def wrap_positions(x, box_lo, box_len, periodic, wrap_count):
    """Wrap positions into [lo, lo + L) on periodic axes. Mutates ``x`` and writes ``wrap_count`` (N, 3) int64:
    the number of periods subtracted (x_new = x_old - count L)."""
    n = x.shape[0]
    for i in range(n):
        for a in range(3):
            wrap_count[i, a] = 0
            if periodic[a]:
                k = math.floor((x[i, a] - box_lo[a]) / box_len[a])
                if k != 0:
                    x[i, a] -= k * box_len[a]
                    wrap_count[i, a] = k
                    # round-off can leave x == lo + L
                    if x[i, a] >= box_lo[a] + box_len[a]:
                        x[i, a] -= box_len[a]
                        wrap_count[i, a] += 1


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


@njit(**NJIT_PARALLEL)
def build_pair_list(x, radius, alive, skin, periodic, box_len, glo, ginv, gncell, gstride, cell_start,
                    nl_j, nl_code, nl_count):
    """Half Verlet list from a cell list; the particles must be in cell order (``cell_start`` (ncells + 1,) is
    the CSR start of each cell's particles in the arrays themselves, as :func:`cell_sort` returns it after the
    arrays were permuted by its ``order``).

    Entry (i, j, c) is kept when j > i and |x_j + shift_c - x_i| < r_i + r_j + skin. Because the particles are
    in cell order, j > i holds for every particle of a stencil cell of higher id and for none of a lower one:
    cells of lower id are skipped and the own cell starts at i + 1 (a half stencil without an id test per
    candidate). Mutates ``nl_j``, ``nl_code`` (N, cap), ``nl_count`` (N,). Returns the largest row length
    wanted (> cap means overflow: call again with a larger cap)."""
    n = x.shape[0]
    cap = nl_j.shape[1]
    want = np.zeros(n, np.int64)
    for i in prange(n):
        if not alive[i]:
            nl_count[i] = 0
            continue
        c0 = min(max(int((x[i, 0] - glo[0]) * ginv[0]), 0), gncell[0] - 1)
        c1 = min(max(int((x[i, 1] - glo[1]) * ginv[1]), 0), gncell[1] - 1)
        c2 = min(max(int((x[i, 2] - glo[2]) * ginv[2]), 0), gncell[2] - 1)
        own = c0 * gstride[0] + c1 * gstride[1] + c2 * gstride[2]
        ri = radius[i]
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        cnt = 0
        for ox in range(-1, 2):
            nx = c0 + ox
            sx = 0
            if nx < 0:
                if not periodic[0]:
                    continue
                nx += gncell[0]
                sx = -1
            elif nx >= gncell[0]:
                if not periodic[0]:
                    continue
                nx -= gncell[0]
                sx = 1
            for oy in range(-1, 2):
                ny = c1 + oy
                sy = 0
                if ny < 0:
                    if not periodic[1]:
                        continue
                    ny += gncell[1]
                    sy = -1
                elif ny >= gncell[1]:
                    if not periodic[1]:
                        continue
                    ny -= gncell[1]
                    sy = 1
                for oz in range(-1, 2):
                    nz = c2 + oz
                    sz = 0
                    if nz < 0:
                        if not periodic[2]:
                            continue
                        nz += gncell[2]
                        sz = -1
                    elif nz >= gncell[2]:
                        if not periodic[2]:
                            continue
                        nz -= gncell[2]
                        sz = 1
                    cell = nx * gstride[0] + ny * gstride[1] + nz * gstride[2]
                    if cell < own:
                        continue  # its particles all have lower indices: the pair is in their rows
                    code = (sx + 1) * 9 + (sy + 1) * 3 + (sz + 1)
                    s0 = sx * box_len[0]
                    s1 = sy * box_len[1]
                    s2 = sz * box_len[2]
                    first = cell_start[cell] if cell > own else i + 1
                    for j in range(first, cell_start[cell + 1]):
                        # branch-free: a random half of the candidates fail the distance test; unpredictable
                        # branches cost more than always writing the slot (overwritten unless kept; an
                        # overflowing row is rebuilt larger)
                        d0 = x[j, 0] + s0 - xi0
                        d1 = x[j, 1] + s1 - xi1
                        d2 = x[j, 2] + s2 - xi2
                        cut = ri + radius[j] + skin
                        keep = (d0 * d0 + d1 * d1 + d2 * d2 < cut * cut) & alive[j]
                        slot = min(cnt, cap - 1)
                        nl_j[i, slot] = j
                        nl_code[i, slot] = code
                        cnt += keep
        want[i] = cnt
        nl_count[i] = min(cnt, cap)
    best = 0
    for i in range(n):
        if want[i] > best:
            best = want[i]
    return best


@njit(**NJIT_PARALLEL)
def transfer_history(order, wrap_new, nl_j, nl_code, nl_count, old_nl_j, old_code, old_count, old_hist, new_hist):
    """Carry per-contact history from the old list to the new one.

    ``order[i]`` is the old index of new particle i (old entries have old indices); ``wrap_new`` (N, 3) the
    periods subtracted from each particle at this rebuild (new order). An old entry with image shift S matches
    the new entry with S + (wrap_j - wrap_i). A pair whose two particles swapped order is found in the
    partner's old row with the mirrored image, and its stored vector changes sign (the spring of j relative to
    i is minus that of i relative to j; likewise the rolling torque). Mutates ``new_hist`` (N, cap, H)."""
    n = nl_j.shape[0]
    hdim = new_hist.shape[2]
    for i in prange(n):
        oi = order[i]
        for k in range(nl_count[i]):
            for h in range(hdim):
                new_hist[i, k, h] = 0.0
            j = nl_j[i, k]
            oj = order[j]
            c = nl_code[i, k]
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
            cnt = old_count[row]
            # the same slot first: most particles keep their order and the stencil visits cells in the same
            # order, so most entries keep their slot
            if k < cnt and old_nl_j[row, k] == partner and old_code[row, k] == want_code:
                for h in range(hdim):
                    new_hist[i, k, h] = sign * old_hist[row, k, h]
                continue
            for m in range(cnt):
                if old_nl_j[row, m] == partner and old_code[row, m] == want_code:
                    for h in range(hdim):
                        new_hist[i, k, h] = sign * old_hist[row, m, h]
                    break
