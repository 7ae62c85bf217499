"""Small DEM systems shared by the engine tests (jax-md / STUMPY style fixtures)."""
import numpy as np

from dem import Box, MaterialTable, Mesh, ParticleState, Simulation

R_BEAD = 0.0035  # m, the thesis' 7 mm glass beads
RHO_GLASS = 2500.0  # kg/m^3


def materials(E=1e7, nu=0.25, e=0.9, mu=0.0, mu_r=0.0, E_wall=None, e_wall=None, mu_wall=None, mu_r_wall=None):
    """Two materials: 0 = particle, 1 = wall."""
    E_wall = E if E_wall is None else E_wall
    e_wall = e if e_wall is None else e_wall
    mu_wall = mu if mu_wall is None else mu_wall
    mu_r_wall = mu_r if mu_r_wall is None else mu_r_wall
    return MaterialTable(names=["particle", "wall"], youngs_modulus_pa=[E, E_wall], poisson_ratio=[nu, 0.3],
                         density_kg_m3=[RHO_GLASS, 7800.0], restitution=[[e, e_wall], [e_wall, e_wall]],
                         friction=[[mu, mu_wall], [mu_wall, mu_wall]],
                         rolling_friction=[[mu_r, mu_r_wall], [mu_r_wall, mu_r_wall]])


def tessellated_plane(half_size=0.1, n=20, z=0.0, material=1, name="floor", jitter=0.0, seed=0):
    """A square plane z = const made of 2 n^2 triangles (optionally with in-plane vertex jitter so edges run
    at all angles), normals +z."""
    g = np.linspace(-half_size, half_size, n + 1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], axis=1)
    if jitter:
        rng = np.random.default_rng(seed)
        inner = (np.abs(V[:, 0]) < half_size) & (np.abs(V[:, 1]) < half_size)
        V[inner, :2] += rng.uniform(-jitter, jitter, (inner.sum(), 2)) * (g[1] - g[0])
    F = []
    for i in range(n):
        for j in range(n):
            a = i * (n + 1) + j
            b, c, d = a + (n + 1), a + (n + 1) + 1, a + 1
            F += [(a, b, c), (a, c, d)]
    return Mesh(V, np.array(F), material=material, name=name)


def two_particles(model="hertz", e=0.9, v=1.0, E=1e7, mu=0.0, dt_fraction=1 / 400, threads=1, gap=1e-5):
    """Two beads approaching head-on along x at relative speed v [m/s], no gravity. dt = fraction of the Hertz
    contact time."""
    from dem.timestep import estimate

    mats = materials(E=E, e=e, mu=mu)
    st = ParticleState.from_spheres([[0, 0, 0], [2 * R_BEAD + gap, 0, 0]], R_BEAD, RHO_GLASS,
                                    velocity_m_s=[[v / 2, 0, 0], [-v / 2, 0, 0]])
    rep = estimate(mats, st.radius_m, st.material, [], model, v)
    dt = rep.pairs[0].hertz_time_s * dt_fraction
    sim = Simulation(st, mats, Box([-1, -1, -1], [1, 1, 1]), dt_s=dt, gravity_m_s2=(0, 0, 0), model=model,
                     threads=threads, v_char_m_s=v)
    return sim, rep.pairs[0].hertz_time_s


def particle_on_floor(model="hertz", e=0.9, v=1.0, E=1e7, mu=0.0, mu_r=0.0, rolling="off", height=None,
                      velocity=(0, 0, -1.0), omega=(0, 0, 0), gravity=(0, 0, 0), dt=None, n_tess=20, jitter=0.0,
                      inertia_scale=1.0, threads=1, dt_fraction=1 / 400):
    """One bead above a tessellated floor (z = 0). dt = ``dt_fraction`` of the Hertz contact time (1/400 is 1/100
    of the Rayleigh bound; the long rolling and sliding runs use 1/100)."""
    mats = materials(E=E, e=e, mu=mu, mu_r=mu_r)
    h = R_BEAD + 1e-5 if height is None else height
    st = ParticleState.from_spheres([[0.0123, -0.0071, h]], R_BEAD, RHO_GLASS, velocity_m_s=[velocity],
                                    angular_velocity_rad_s=[omega])
    st.inertia_kg_m2 *= inertia_scale
    floor = tessellated_plane(n=n_tess, jitter=jitter)
    if dt is None:
        from dem.timestep import estimate

        rep = estimate(mats, st.radius_m, st.material, [1], model, max(v, 0.1))
        dt = rep.pairs[-1].hertz_time_s * dt_fraction
    sim = Simulation(st, mats, Box([-0.1, -0.1, -0.05], [0.1, 0.1, 0.2]), [floor], dt_s=dt, gravity_m_s2=gravity,
                     model=model, rolling=rolling, threads=threads, v_char_m_s=max(v, 0.1))
    return sim


def random_gas(n=64, L=0.05, r=R_BEAD, seed=0, v=0.5, periodic=(True, True, True), E=1e7, e=1.0, mu=0.0,
               dt=None, threads=1, model="hertz", box_lo_z_m=0.0, gravity_m_s2=(0, 0, 0), loop="auto"):
    """n beads at random non-overlapping positions in a periodic cube [0, L]^3 with random velocities; the box's
    floor at ``box_lo_z_m`` [m] (below 0 to leave room under the gas when z is open)."""
    rng = np.random.default_rng(seed)
    pos = []
    while len(pos) < n:
        p = rng.uniform(0, L, 3)
        ok = True
        for q in pos:
            d = p - q
            d -= L * np.round(d / L)
            if np.dot(d, d) < (2.05 * r) ** 2:
                ok = False
                break
        if ok:
            pos.append(p)
    vel = rng.normal(0, v, (n, 3))
    vel -= vel.mean(axis=0)
    mats = materials(E=E, e=e, mu=mu)
    st = ParticleState.from_spheres(np.array(pos), r, RHO_GLASS, velocity_m_s=vel)
    if dt is None:
        from dem.timestep import estimate

        dt = estimate(mats, st.radius_m, st.material, [], model, 4 * v).pairs[0].hertz_time_s / 100
    return Simulation(st, mats, Box([0, 0, box_lo_z_m], [L, L, L], periodic), dt_s=dt, gravity_m_s2=gravity_m_s2,
                      threads=threads, model=model, v_char_m_s=4 * v, loop=loop)


def history_by_ids(sim):
    """The engine's pair history as {(id_lo, id_hi): (tangential spring [m], EPSD torque [N m])}, each vector
    as seen from the lower id (the list keeps a pair in the row of its lower array index, which need not be the
    lower id: such rows are flipped), for the pairs currently touching."""
    from dem.neighbors import CODE_MASK, entry_partners

    s = sim.state
    out = {}
    for i in range(s.n):
        for k in range(sim.nl_count[i]):
            j = int(entry_partners(sim.nl[i, k]))
            d = s.position_m[j] + sim.shift[sim.nl[i, k] & CODE_MASK] - s.position_m[i]
            if np.linalg.norm(d) >= s.radius_m[i] + s.radius_m[j]:
                continue
            a, b = int(s.particle_id[i]), int(s.particle_id[j])
            sgn = 1.0 if a < b else -1.0
            out[(min(a, b), max(a, b))] = (sgn * sim.hist_t[i, k].copy(), sgn * sim.hist_r[i, k].copy())
    return out
