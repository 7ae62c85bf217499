"""When the neighbour lists expire (dem.integrate.lists_expired) and the stored-springs flag of the list entries
(dem.neighbors.STORED_BIT): the rule by hand, no contact missed against a run that rebuilds at every step, a
gas moving as a whole that keeps its list, and the flag's invariant (an entry without it holds zero springs)."""
import math

import numpy as np
import pytest

from dem.integrate import drift_summary, lists_expired
from dem.neighbors import ENTRY_MASK

from dem_fixtures import random_gas

SKIN = 1e-3


def _summary(displacements, about_z=False):
    """drift_summary's (dmax2, removed, spread2) of one thread's row built from a list of displacements [m]."""
    d = np.asarray(displacements, float)
    out = np.zeros((1, 8))
    out[0, 0] = (d ** 2).sum(axis=1).max()
    out[0, 2:5] = d.min(axis=0)
    out[0, 5:8] = d.max(axis=0)
    return drift_summary(out, about_z)


@pytest.mark.parametrize("disp, walls, mesh, want", [
    # the whole bed moved 10 skins together: no two particles moved apart; with no wall nothing can be missed
    ([[0, 0, -10 * SKIN], [0, 0, -10 * SKIN]], False, 0.0, False),
    # ... but a wall is then a skin closer to some particle: the wall list expires
    ([[0, 0, -10 * SKIN], [0, 0, -10 * SKIN]], True, 0.0, True),
    # one particle moved 0.9 skin, the rest stayed: pairs approach by at most 0.9 skin (the old rule rebuilt at 0.5)
    ([[0, 0, -0.9 * SKIN], [0, 0, 0]], True, 0.0, False),
    # ... and a wall moved 0.2 skin towards it: together 1.1 skin
    ([[0, 0, -0.9 * SKIN], [0, 0, 0]], True, 0.2 * SKIN, True),
    # two particles moved 0.51 skin apart along x: 1.02 skin relative
    ([[0.51 * SKIN, 0, 0], [-0.51 * SKIN, 0, 0]], False, 0.0, True),
    # four particles 0.45 skin out along +-x and +-z: the box diagonal (1.27 skin) is loose, 2 dmax (0.9) holds
    ([[0.45 * SKIN, 0, 0], [-0.45 * SKIN, 0, 0], [0, 0, 0.45 * SKIN], [0, 0, -0.45 * SKIN]], False, 0.0, False),
])
def test_lists_expire_by_relative_displacement(disp, walls, mesh, want):
    """The rule of dem.integrate.lists_expired on hand-made displacements (skin 1 mm): a pair list built with a
    skin misses no pair while no two displacements differ by more than the skin; a wall list (triangles within
    r + skin) none while a particle and a mesh together moved less than a skin."""
    dmax2, removed, spread2 = _summary(disp)
    assert lists_expired(dmax2, spread2, mesh, SKIN, walls) == want


@pytest.mark.parametrize("disp, want", [
    # a sector's bed settling straight down 10 skins: a rotation about z leaves vertical displacements alone
    ([[0, 0, -10 * SKIN], [0, 0, -10 * SKIN]], False),
    # the bed moving 0.51 skin along x together: a ghost image moves along the rotated x, up to 1.02 skin away
    ([[0.51 * SKIN, 0, 0], [0.51 * SKIN, 0, 0]], True),
    # ... 0.49 skin: at most 0.98 skin apart, whatever the rotation
    ([[0.49 * SKIN, 0, 0], [0.49 * SKIN, 0, 0]], False),
    # 0.31 skin sideways and 0.8 skin down against a bead at rest: sqrt(0.62^2 + 0.8^2) = 1.01 skin: expires
    ([[0.31 * SKIN, 0, -0.8 * SKIN], [0, 0, 0]], True),
    ([[0.29 * SKIN, 0, -0.8 * SKIN], [0, 0, 0]], False),
])
def test_sector_rule_bounds_every_rotated_displacement(disp, want):
    """A sector's ghosts move by their sources' displacements rotated about z (dem.sector), so the rule must
    bound |d_i - R d_j| for every such R: |horizontal difference| <= 2 max |d_xy|, vertical <= the box's
    height (drift_summary with about_z). Checked against a brute-force maximum over 3,600 rotations."""
    d = np.asarray(disp, float)
    dmax2, _, spread2 = _summary(d, about_z=True)
    assert lists_expired(dmax2, spread2, 0.0, SKIN, False) == want
    worst = 0.0
    for phi in np.linspace(0, 2 * math.pi, 3600, endpoint=False):
        c, s = math.cos(phi), math.sin(phi)
        rot = d @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
        worst = max(worst, np.linalg.norm(d[:, None, :] - rot[None, :, :], axis=2).max())
    assert worst <= math.sqrt(spread2) * (1 + 1e-12)        # the bound holds ...
    assert math.sqrt(spread2) <= 2.0 * worst + 1e-18           # ... and is at most twice the truth


def test_a_non_finite_displacement_expires_the_lists():
    """A non-finite displacement always expires the lists (the rebuild's blow-up check names it)."""
    assert lists_expired(math.inf, 0.0, 0.0, SKIN, False)
    assert lists_expired(math.nan, 0.0, 0.0, SKIN, False)


def _gas(drift_m_s):
    """A frictional Hertz gas (tangential springs carried) in a periodic cube, given a common velocity."""
    sim = random_gas(n=60, L=0.04, v=0.5, e=0.8, mu=0.5, seed=4)
    sim.state.velocity_m_s[:] += np.asarray(drift_m_s)
    return sim


def _by_id(sim):
    s = sim.state
    o = np.argsort(s.particle_id)
    return s.position_m[o], s.velocity_m_s[o], s.angular_velocity_rad_s[o]


def test_no_contact_is_missed_against_a_rebuild_at_every_step():
    """A drifting frictional gas run with the lists' own rebuild rule follows the same run rebuilt at every
    step (which cannot miss a contact) to round-off over 3,000 steps, with fewer rebuilds; collisions happened."""
    a = _gas((2.0, 0.0, -1.0))
    b = _gas((2.0, 0.0, -1.0))
    contacts = 0.0
    for _ in range(300):
        a.run(10)
        for _ in range(10):
            b.run(1)
            b._rebuild()
        contacts += a._pair_diag[:, 2].sum()
    xa, va, wa = _by_id(a)
    xb, vb, wb = _by_id(b)
    scale_v = np.abs(vb).max()
    L = a.box.length
    dx = xa - xb
    dx -= np.round(dx / L) * L  # positions are wrapped into the periodic box only at rebuilds
    assert np.abs(dx).max() < 1e-9 * a.state.radius_m[0]
    assert np.abs(va - vb).max() < 1e-8 * scale_v
    assert np.abs(wa - wb).max() < 1e-8 * max(np.abs(wb).max(), 1e-12)
    assert contacts > 100
    assert a.n_rebuilds < b.n_rebuilds / 5


def test_a_gas_moving_as_a_whole_keeps_its_list():
    """The same gas with its thermal motion removed, moving at 3 m/s through the periodic box for 4,000 steps
    (36 skins): no pair moves relative to another, so the list is never rebuilt (the half-skin rule rebuilt
    every ~skin / (2 v dt) steps)."""
    sim = _gas((0.0, 0.0, 0.0))
    s = sim.state
    s.velocity_m_s[:] = (3.0, 0.0, 0.0)
    s.angular_velocity_rad_s[:] = 0.0
    r0 = sim.n_rebuilds
    sim.run(4000)
    travelled = 3.0 * sim.dt * 4000
    assert travelled > 20 * sim.skin
    assert sim.n_rebuilds == r0


def test_entries_without_the_flag_hold_zero_springs():
    """After a frictional gas has collided for a while (and through rebuilds), every list entry whose
    stored-springs flag is clear has an all-zero tangential spring, and the touching pairs' springs are
    non-zero and flagged."""
    sim = _gas((1.0, -0.5, 0.0))
    flagged_nonzero = 0
    for _ in range(40):
        sim.run(25)
        for i in range(sim.state.n):
            for k in range(sim.nl_count[i]):
                e = sim.nl[i, k]
                h = sim.hist_t[i, k]
                if e >= 0:
                    assert not np.any(h != 0.0), (i, k, e & ENTRY_MASK, h)
                elif np.any(h != 0.0):
                    flagged_nonzero += 1
    assert flagged_nonzero > 20
    assert sim.n_rebuilds > 5
