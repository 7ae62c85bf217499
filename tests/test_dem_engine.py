"""Engine mechanics: neighbour lists vs brute force, conservation laws, threads, periodic slabs, time-step
checks, bad input and blow-up detection."""
import math

import numba
import numpy as np
import pytest

from dem import BlowUpError, Box, DEMInputError, MaterialTable, Mesh, ParticleState, Simulation
from dem.neighbors import CODE_MASK, entry_partners
from dem.timestep import check_dt, estimate, rayleigh_time_s

from dem_fixtures import R_BEAD, RHO_GLASS, materials, random_gas
from naive import brute_force_pairs, hertz_potential_energy


# E* of the fixtures' materials (tests/dem_fixtures.materials, E = 1e7 Pa; nu 0.25 particle, 0.3 wall) by hand,
# 1/E* = (1 - nu_i^2)/E_i + (1 - nu_j^2)/E_j (thesis Eq. 23), not from the engine's kernel tables
_E_EFF_PAIR = 1.0 / (2 * (1 - 0.25 ** 2) / 1e7)
_E_EFF_WALL = 1.0 / ((1 - 0.25 ** 2) / 1e7 + (1 - 0.3 ** 2) / 1e7)


def _list_as_set(sim):
    s = sim.state
    out = set()
    for i in range(s.n):
        for k in range(sim.nl_count[i]):
            j, c = int(entry_partners(sim.nl[i, k])), sim.nl[i, k] & CODE_MASK
            a, b, img = int(s.particle_id[i]), int(s.particle_id[j]), (c // 9 - 1, (c // 3) % 3 - 1, c % 3 - 1)
            if a > b:  # the list stores a pair in the row of its lower array index; compare by id
                a, b, img = b, a, tuple(-v for v in img)
            out.add((a, b, img))
    return out


@pytest.mark.parametrize("periodic, L", [((True, True, True), (0.05, 0.05, 0.05)),
                                         ((True, False, False), (0.016, 0.06, 0.06)),
                                         ((True, False, True), (0.0142, 0.05, 0.0223)),
                                         ((False, False, False), (0.05, 0.05, 0.05))])
@pytest.mark.parametrize("seed", [0, 1])
def test_verlet_list_equals_brute_force(periodic, L, seed):
    """The cell/Verlet list (periodic images included, even with only 1-2 cells along a periodic axis as in
    the thesis' 16 mm slab) equals an O(N^2) search over all images."""
    rng = np.random.default_rng(seed)
    L = np.array(L)
    n = 120
    pos = rng.uniform(0, 1, (n, 3)) * L
    radius = rng.uniform(0.6, 1.0, n) * R_BEAD
    mats = materials(E=1e7)
    st = ParticleState.from_spheres(pos, radius, RHO_GLASS, particle_id=rng.permutation(n) + 100)
    sim = Simulation(st, mats, Box([0, 0, 0], L, periodic), dt_s=1e-6, gravity_m_s2=(0, 0, 0), skin_m=0.001,
                     check_timestep=False, max_overlap_fraction=np.inf, threads=1)
    s = sim.state
    ref = brute_force_pairs(s.position_m, s.radius_m, s.particle_id, sim.skin, np.zeros(3), L, periodic)
    assert _list_as_set(sim) == ref
    assert int(sim.nl_count.sum()) == len(ref)  # and no pair twice (in both rows)
    assert len(ref) > 50


def test_energy_and_momentum_conservation_periodic_gas():
    """Elastic frictionless Hertz spheres in a periodic box: total energy (kinetic + 8/15 E* sqrt(R) d^(5/2))
    drifts < 0.1% over 10^5 steps; linear momentum is conserved to round-off."""
    sim = random_gas(n=40, L=0.04, v=0.5, e=1.0, mu=0.0, seed=2)
    E_eff = _E_EFF_PAIR  # by hand, thesis Eq. 23

    def energy():
        s = sim.state
        return sim.kinetic_energy_j() + hertz_potential_energy(s.position_m, s.radius_m, E_eff, sim.box.length,
                                                              sim.box.periodic)

    def momentum():
        s = sim.state
        return (s.mass_kg[:, None] * s.velocity_m_s).sum(axis=0)

    e0, p0 = energy(), momentum()
    scale = np.sum(sim.state.mass_kg) * 0.5
    contacts = 0
    for _ in range(20):
        sim.run(5000)
        contacts += sim._pair_diag[:, 2].sum()
        assert abs(energy() - e0) / e0 < 1e-3
        assert np.all(np.abs(momentum() - p0) < 1e-12 * scale)
    assert sim.step == 100_000
    assert contacts > 0  # collisions happened


def test_one_and_two_threads_agree():
    """Same trajectories with 1 and 2 threads (per-thread force buffers change only the summation order), on
    a gas where collisions happen and their tangential springs are carried: > 15 contacts at a time on average
    over 12 sampled steps (the same counts), > 20 pairs touching at the end with non-zero springs, the same pairs
    with the same springs (1e-9 of their scale)."""
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 numba threads")
    from dem_fixtures import history_by_ids

    res = []
    for threads in (1, 2):
        # a dense (solid fraction 0.22), fully periodic gas at dt ~ t_c/30: every bead collides a few times
        sim = random_gas(n=150, L=0.05, v=1.0, e=0.7, mu=0.3, seed=5, threads=threads, dt=2e-5)
        contacts = 0
        for _ in range(12):
            sim.run(50)
            contacts += sim._pair_diag[:, 2].sum()
        s = sim.state
        order = np.argsort(s.particle_id)
        res.append((s.position_m[order].copy(), s.velocity_m_s[order].copy(), contacts, history_by_ids(sim)))
    assert np.allclose(res[0][0], res[1][0], rtol=0, atol=1e-12)
    assert np.allclose(res[0][1], res[1][1], rtol=0, atol=1e-9)
    assert res[0][2] == res[1][2] and res[0][2] > 12 * 15  # contacts at the 12 sampled steps
    h1, h2 = res[0][3], res[1][3]
    assert set(h1) == set(h2) and len(h1) > 20
    scale = max(np.abs(s_t).max() for s_t, _ in h1.values())
    assert scale > 0 and sum(np.abs(s_t).max() > 0 for s_t, _ in h1.values()) > 20
    for key, (s_t, _) in h1.items():
        assert np.allclose(h2[key][0], s_t, rtol=0, atol=1e-9 * scale)


def test_thin_periodic_slab_runs():
    """A bed in a slab periodic in x only 2.3 diameters thick (the thesis' 16 mm slab; LIGGGHTS 3.8 aborts on
    it) settles on a floor without losing particles or blowing up."""
    rng = np.random.default_rng(0)
    Lx = 0.016
    g = np.arange(2) * 0.008 + 0.004
    gy = np.arange(8) * 0.0075 + 0.004
    gz = np.arange(12) * 0.0075 + 0.004
    X, Y, Z = np.meshgrid(g, gy, gz, indexing="ij")
    pos = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1) + rng.uniform(-2e-4, 2e-4, (X.size, 3))
    mats = materials(E=1e6, e=0.5, mu=0.3, mu_r=0.1)
    st = ParticleState.from_spheres(pos, R_BEAD, RHO_GLASS)
    floor = Mesh(np.array([[-0.01, -0.01, 0], [0.03, -0.01, 0], [0.03, 0.07, 0], [-0.01, 0.07, 0]]),
                 np.array([[0, 1, 2], [0, 2, 3]]), material=1, name="floor")
    walls = [floor, Mesh(np.array([[-0.01, 0, 0], [0.03, 0, 0], [0.03, 0, 0.2], [-0.01, 0, 0.2]]),
                         np.array([[0, 1, 2], [0, 2, 3]]), material=1, name="left"),
             Mesh(np.array([[-0.01, 0.0608, 0], [0.03, 0.0608, 0], [0.03, 0.0608, 0.2], [-0.01, 0.0608, 0.2]]),
                  np.array([[0, 1, 2], [0, 2, 3]]), material=1, name="right")]
    sim = Simulation(st, mats, Box([0, -0.01, -0.05], [Lx, 0.07, 0.3], (True, False, False)), walls, dt_s=5e-5,
                     rolling="cdt", threads=1)
    sim.run(int(0.5 / sim.dt))
    s = sim.state
    assert s.n == pos.shape[0] and sim.removed.particle_id == []
    assert np.all(s.position_m[:, 2] > R_BEAD * 0.7)
    assert np.all((s.position_m[:, 1] > 0) & (s.position_m[:, 1] < 0.0608))
    assert sim.kinetic_energy_j() / s.n < 1e-6


def test_rayleigh_time_value():
    """Rayleigh time of the thesis' softened glass bead (r 3.5 mm, 2500 kg/m3, E 1.1 MPa, nu 0.25):
    pi r sqrt(rho/G)/(0.1631 nu + 0.8766) = 9.04e-4 s (hand calculation)."""
    assert rayleigh_time_s(0.0035, 2500, 1.1e6, 0.25) == pytest.approx(9.04e-4, rel=2e-3)


def test_timestep_checks_warn_and_error():
    mats = materials(E=1e7)
    rep = estimate(mats, np.full(3, R_BEAD), np.zeros(3, int), [1], "hertz", 1.0)
    t_r = rep.rayleigh_min_s
    assert check_dt(0.1 * t_r, rep, warn=False) == []
    msgs = check_dt(0.3 * t_r, rep, warn=False)
    assert msgs and "Rayleigh" in msgs[0] and "particle" in msgs[0]
    with pytest.raises(DEMInputError, match="stability bound.*particle"):
        check_dt(5 * rep.binding_pair.critical_dt_s, rep)
    with pytest.raises(DEMInputError, match="dt_s"):
        check_dt(-1.0, rep)


@pytest.mark.parametrize("kwargs, match", [
    (dict(youngs_modulus_pa=[0.0, 1e7]), "youngs_modulus_pa"),
    (dict(poisson_ratio=[0.5, 0.3]), "poisson_ratio"),
    (dict(density_kg_m3=[-1.0, 1.0]), "density_kg_m3"),
    (dict(restitution=[[0.0, 0.5], [0.5, 0.5]]), "restitution"),
    (dict(restitution=[[1.2, 0.5], [0.5, 0.5]]), "restitution"),
    (dict(friction=[[-0.1, 0.5], [0.5, 0.5]]), "friction"),
    (dict(rolling_friction=[[0.1, -0.5], [-0.5, 0.5]]), "rolling_friction"),
])
def test_bad_material_input(kwargs, match):
    base = dict(names=["p", "w"], youngs_modulus_pa=[1e7, 1e7], poisson_ratio=[0.25, 0.3], density_kg_m3=[2500, 7800],
                restitution=[[0.9, 0.5], [0.5, 0.5]], friction=0.3, rolling_friction=0.0)
    base.update(kwargs)
    with pytest.raises(DEMInputError, match=match):
        MaterialTable(**base)


def test_bad_particle_and_run_input(tmp_path):
    with pytest.raises(DEMInputError, match="radius_m"):
        ParticleState.from_spheres([[0, 0, 0]], 0.0, 2500)
    with pytest.raises(DEMInputError, match="density_kg_m3"):
        ParticleState.from_spheres([[0, 0, 0]], 0.001, -5)
    st = ParticleState.from_spheres([[0, 0, 0]], 0.001, 2500)
    with pytest.raises(DEMInputError, match="dt_s"):
        Simulation(st, materials(), Box([-1, -1, -1], [1, 1, 1]), dt_s=0.0)
    with pytest.raises(DEMInputError, match="model"):
        Simulation(st, materials(), Box([-1, -1, -1], [1, 1, 1]), dt_s=1e-6, model="linear")
    from dem import load_mesh
    with pytest.raises(DEMInputError, match="does not exist"):
        load_mesh(tmp_path / "missing.stl")
    (tmp_path / "empty.stl").write_text("solid x\nendsolid x\n")
    with pytest.raises(DEMInputError, match="empty|no triangles|could not be read"):
        load_mesh(tmp_path / "empty.stl")
    with pytest.raises(DEMInputError, match="faces"):
        Mesh(np.zeros((3, 3)), np.zeros((0, 3), int))


def test_blow_up_is_detected_and_named():
    """dt far above the stability bound (timestep check disabled): the run stops with a BlowUpError naming the
    step, the particle and the likely cause - never NaN in the state."""
    sim = random_gas(n=40, L=0.04, v=2.0, e=0.9, mu=0.3, seed=1)
    sim2 = Simulation(sim.state, sim.materials, sim.box, dt_s=sim.timestep_report.binding_pair.critical_dt_s * 30,
                      gravity_m_s2=(0, 0, 0), check_timestep=False, threads=1)
    with pytest.raises(BlowUpError) as exc:
        sim2.run(20000)
    msg = str(exc.value)
    assert "step" in msg and "particle id" in msg and "likely cause" in msg
    assert exc.value.step is not None and exc.value.particle_id is not None


def test_overlapping_start_is_reported():
    st = ParticleState.from_spheres([[0, 0, 0], [0.3 * R_BEAD, 0, 0]], R_BEAD, RHO_GLASS)
    with pytest.raises(BlowUpError, match="started overlapping"):
        Simulation(st, materials(), Box([-1, -1, -1], [1, 1, 1]), dt_s=1e-6, gravity_m_s2=(0, 0, 0))


def test_particles_leaving_open_face_are_removed_and_logged():
    """Particles falling out through the open bottom are compacted out; id, exit time (first crossing of the
    exit plane) and velocity are recorded, and the exit time matches free fall t = sqrt(2 h / g)."""
    pos = np.array([[0.0, 0.0, 0.1], [0.02, 0.0, 0.2], [0.04, 0, 0.3]])
    st = ParticleState.from_spheres(pos, R_BEAD, RHO_GLASS, particle_id=[7, 8, 9])
    sim = Simulation(st, materials(), Box([-0.1, -0.1, -0.05], [0.1, 0.1, 0.5]), dt_s=1e-5, exit_plane_z_m=0.0,
                     remove_below_z_m=-0.02, threads=1)
    sim.run(int(0.3 / sim.dt))   # the last (from 0.3 m) is below -0.02 m after sqrt(2 0.32 / g) = 0.255 s
    sim.run(1)
    ids, t_exit, t_rem, vel = sim.removed.arrays()
    assert sorted(ids.tolist()) == [7, 8, 9] and sim.n_alive() == 0
    where = sim.removed.positions()              # where each left: straight down (free fall), below the plane
    x0 = {7: 0.0, 8: 0.02, 9: 0.04}
    assert np.allclose(where[:, 0], [x0[int(i)] for i in ids], atol=1e-9) and np.all(where[:, 2] < -0.02)
    for pid, t in zip(ids, t_exit):
        h = {7: 0.1, 8: 0.2, 9: 0.3}[int(pid)]
        assert t == pytest.approx(math.sqrt(2 * h / 9.81), abs=2e-5)


def test_mesh_force_is_the_weight_of_a_resting_bead():
    """The force a resting bead exerts on the floor mesh equals its weight m g (Newton's third law) within
    0.1%."""
    from dem_fixtures import particle_on_floor

    sim = particle_on_floor(model="hertz", e=0.3, mu=0.3, velocity=(0, 0, 0), gravity=(0, 0, -9.81),
                            height=R_BEAD, n_tess=20, v=0.2)
    sim.run(int(0.05 / sim.dt))
    F = sim.mesh_force_n("floor")
    w = sim.state.mass_kg[0] * 9.81
    assert F[2] == pytest.approx(-w, rel=1e-3)
    assert abs(F[0]) < 1e-6 * w and abs(F[1]) < 1e-6 * w


def test_moving_a_mesh_moves_only_that_mesh():
    """move_mesh translates the named wall only: the caller's vertex array and another mesh built from the same
    array stay where they were (a Mesh owns copies of its arrays; they were once shared, so one test's lowered
    floor moved the next run's floor and a side wall sharing the vertex array)."""
    V = np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], float)
    F = np.array([[0, 1, 2], [0, 2, 3]])
    floor, other = Mesh(V, F, material=1, name="floor"), Mesh(V, F, material=1, name="other")
    st = ParticleState.from_spheres([[0.05, 0.05, 0.05]], R_BEAD, RHO_GLASS)
    sim = Simulation(st, materials(), Box([0, 0, -0.1], [0.1, 0.1, 0.1], (True, True, False)), [floor, other],
                     dt_s=1e-5)
    sim.move_mesh("floor", (0.0, 0.0, -0.01))
    assert np.array_equal(V[:, 2], np.zeros(4)) and np.array_equal(other.vertices[:, 2], np.zeros(4))
    assert np.allclose(floor.vertices[:, 2], -0.01, rtol=0, atol=1e-15)
    W = sim.walls
    assert np.allclose(W.verts[W.vert_offset[0]:W.vert_offset[1], 2], -0.01, atol=1e-15)
    assert np.array_equal(W.verts[W.vert_offset[1]:W.vert_offset[2], 2], np.zeros(4))


def test_elastic_energy_matches_naive_hertz_potential():
    """``Simulation.elastic_energy_j`` (accumulated in the pair loop) equals the brute-force Hertz potential
    sum 8/15 E* sqrt(R*) delta^(5/2) (Johnson, Contact Mechanics, 1985, Eq. 4.23 integrated) within 1e-9, and
    kinetic + elastic energy of an elastic gas stays constant through collisions (< 0.1%)."""
    sim = random_gas(n=40, L=0.04, v=0.5, e=1.0, mu=0.0, seed=2)
    E_eff = _E_EFF_PAIR  # by hand, thesis Eq. 23
    seen = 0
    e0 = sim.kinetic_energy_j() + sim.elastic_energy_j()
    for _ in range(200):
        sim.run(50)
        s = sim.state
        # the kernel's value is for the positions of the last force evaluation: the current ones
        ref = hertz_potential_energy(s.position_m, s.radius_m, E_eff, sim.box.length, sim.box.periodic)
        assert sim.elastic_energy_j() == pytest.approx(ref, rel=1e-9, abs=1e-18)
        seen += ref > 0
        assert abs(sim.kinetic_energy_j() + sim.elastic_energy_j() - e0) / e0 < 1e-3
    assert seen > 5


def test_wall_elastic_energy_of_a_resting_bead():
    """A bead resting on a floor stores 8/15 E* sqrt(r) delta^(5/2) with delta the static Hertz overlap
    (m g = 4/3 E* sqrt(r) delta^(3/2)); the kernel's wall energy matches within 1%."""
    from dem_fixtures import particle_on_floor

    sim = particle_on_floor(model="hertz", e=0.3, mu=0.3, velocity=(0, 0, 0), gravity=(0, 0, -9.81),
                            height=R_BEAD, n_tess=20, v=0.2)
    sim.run(int(0.05 / sim.dt))
    E_eff = _E_EFF_WALL  # by hand, thesis Eq. 23
    w = sim.state.mass_kg[0] * 9.81
    delta = (w / (4.0 / 3.0 * E_eff * math.sqrt(R_BEAD))) ** (2.0 / 3.0)
    expect = 8.0 / 15.0 * E_eff * math.sqrt(R_BEAD) * delta ** 2.5
    assert sim.elastic_energy_j() == pytest.approx(expect, rel=1e-2)
    assert sim.potential_energy_j() == pytest.approx(w * sim.state.position_m[0, 2], rel=1e-12)  # -m g.x, g = -9.81 z
