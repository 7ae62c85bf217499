"""The engine's contact history against the naive per-contact stepper of tests/naive.py (NaiveHertzDEM: plain
Python, all pairs every step, history in a dict keyed by particle ids, the laws written from thesis Eq. 20-23,
43-45, 48-53, 57, 59 and LIGGGHTS' epsd2). A compressed, spinning, drifting hexagonal layer of 12 beads of two
materials, periodic in x and y: every contact persists for the whole run, slides (Coulomb truncation) while the
spins are large and sticks later, the rolling torques go plastic, and the drift carries the layer across the
periodic boundaries so the engine rebuilds its neighbour list (re-sorting the particles, moving the stored
springs between rows, slots and periodic images) every few steps. Nothing of this exists in the naive stepper:
a lost, misplaced or unflipped spring, or a law that differs from the thesis, shows as an O(1) difference.
"""
import math

import numpy as np
import pytest

from dem import Box, MaterialTable, ParticleState, Simulation

from dem_fixtures import history_by_ids
from naive import NaiveHertzDEM

R_BEAD = 0.0035
E_PA, NU = [1e6, 3e6], [0.25, 0.3]
RHO = [2500.0, 7800.0]
RESTITUTION = [[0.9, 0.6], [0.6, 0.5]]
FRICTION = [[0.3, 0.45], [0.45, 0.15]]
ROLLING_FRICTION = [[0.1, 0.2], [0.2, 0.05]]
DT_S = 2e-5
STEPS = 400


def _layer(rolling, seed=5):
    """(engine Simulation, naive stepper) on the same start: a hexagonal layer (3 per row, 4 rows) at spacing
    0.985 x (2 r_max), radii 0.99-1.0 r, in-plane velocities 0.05 m/s plus a drift of (1.0, 0.6) m/s, spins
    about z of 40 rad/s (tangential slip ~ 0.15 m/s, far above the sticking limit at the start). Everything stays
    in the plane z = 0 (no force has a z part), so the compressed layer cannot buckle."""
    rng = np.random.default_rng(seed)
    a = 0.985 * 2 * R_BEAD
    pos = []
    for row in range(4):
        for col in range(3):
            pos.append([(col + 0.5 * (row % 2) + 0.25) * a, (row + 0.5) * a * math.sqrt(3) / 2, 0.0])
    pos = np.array(pos)
    n = len(pos)
    Lx, Ly = 3 * a, 2 * math.sqrt(3) * a
    radii = R_BEAD * rng.uniform(0.99, 1.0, n)
    vel = np.zeros((n, 3))
    vel[:, :2] = rng.normal(0, 0.05, (n, 2)) + np.array([1.0, 0.6])
    omg = np.zeros((n, 3))
    omg[:, 2] = rng.normal(0, 40.0, n)
    pid = rng.permutation(n) + 10
    material = np.zeros(n, int)
    material[::3] = 1
    rho = np.array(RHO)[material]
    mats = MaterialTable(names=["glass", "steel"], youngs_modulus_pa=E_PA, poisson_ratio=NU, density_kg_m3=RHO,
                         restitution=RESTITUTION, friction=FRICTION, rolling_friction=ROLLING_FRICTION)
    st = ParticleState.from_spheres(pos, radii, rho, material=material, velocity_m_s=vel,
                                    angular_velocity_rad_s=omg, particle_id=pid)
    box = Box([0, 0, -0.01], [Lx, Ly, 0.01], (True, True, False))
    sim = Simulation(st, mats, box, dt_s=DT_S, gravity_m_s2=(0, 0, 0), model="hertz", rolling=rolling,
                     skin_m=1e-4, max_overlap_fraction=1.0, check_timestep=False, threads=1, energy_guard=False)
    # (the engine re-sorts its arrays at every rebuild, so st is no longer in input order here)
    # the naive stepper gets the material values and the per-particle mass and inertia by hand
    mass = rho * 4.0 / 3.0 * math.pi * radii ** 3
    inertia = 0.4 * mass * radii ** 2
    ref = NaiveHertzDEM(pos, vel, omg, radii, mass, inertia, pid, material, E_PA, NU,
                        RESTITUTION, FRICTION, ROLLING_FRICTION, rolling, DT_S, (Lx, Ly, 0.02), (True, True, False))
    return sim, ref


def _engine_by_id(sim):
    s = sim.state
    o = np.argsort(s.particle_id)
    return s.particle_id[o], s.position_m[o], s.velocity_m_s[o], s.angular_velocity_rad_s[o]


@pytest.mark.parametrize("rolling", ["cdt", "epsd"])
def test_history_cdt_epsd_match_naive_stepper_over_many_steps_with_rebuilds(rolling):
    """400 steps (3 Hertz contact times) of the compressed drifting layer: positions within 1e-9 r (modulo
    the period), velocities and spins within 1e-7 of their scale, of the naive stepper; the engine rebuilt its
    list > 50 times; every contact slid for a while, rolling went plastic, and the layer crossed the periodic
    boundaries. A layer drifting as a whole keeps its list (dem.integrate.lists_expired: only relative
    displacements expire it), so the rebuilds that carry the histories over are forced every 5 steps."""
    sim, ref = _layer(rolling)
    rebuilds0 = sim.n_rebuilds
    x_start = {int(p): x.copy() for p, x in zip(sim.state.particle_id, sim.state.position_m)}
    for _ in range(STEPS // 5):
        sim.run(5)
        sim._rebuild()  # between steps: the arrays are permuted and the histories carried to the new list
        for _ in range(5):
            ref.step()
    pid, x, v, w = _engine_by_id(sim)
    o = np.argsort(ref.pid)
    assert np.array_equal(np.array(ref.pid)[o], pid)
    xr, vr, wr = (np.array(a)[o] for a in (ref.x, ref.v, ref.w))
    L = sim.box.length
    dx = x - xr
    dx[:, :2] -= np.round(dx[:, :2] / L[:2]) * L[:2]
    assert np.abs(dx).max() < 1e-9 * R_BEAD
    assert np.allclose(v, vr, rtol=0, atol=1e-7 * np.abs(vr).max())
    assert np.allclose(w, wr, rtol=0, atol=1e-7 * np.abs(wr).max())
    # the run exercised what it claims
    assert sim.n_rebuilds - rebuilds0 > 50
    c = ref.counts
    # 12 beads x 6 neighbours / 2 = 36 contacts; a few open and close again as the layer rings (their history
    # restarts from zero: also compared)
    assert 0.9 * STEPS * 36 < c["contact_steps"] <= STEPS * 36
    assert 0.05 * c["contact_steps"] < c["sliding_steps"] < 0.95 * c["contact_steps"]
    assert c["rolling_plastic_steps"] > 100
    if rolling == "cdt":
        assert c["cdt_stop_steps"] > 0
    crossed = [int(p) for p, xx in zip(sim.state.particle_id, sim.state.position_m)
               if np.any(np.abs(xx[:2] - x_start[int(p)][:2]) > 0.5 * L[:2])]
    assert len(crossed) >= 6
    # the stored springs themselves: the engine's history rows against the naive dict (as seen from the lower id)
    hist = history_by_ids(sim)
    assert len(ref.history) >= 30 and set(hist) == set(ref.history)
    s_scale = max(np.abs(np.array(h[0])).max() for h in ref.history.values())
    for key, (s_ref, m_ref) in ref.history.items():
        assert np.allclose(hist[key][0], s_ref, rtol=0, atol=1e-7 * s_scale)
        if rolling == "epsd":
            m_scale = max(np.abs(np.array(h[1])).max() for h in ref.history.values())
            assert np.allclose(hist[key][1], m_ref, rtol=0, atol=1e-7 * m_scale)
