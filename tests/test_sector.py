"""Angled-periodic sectors (dem.sector; issue 16 item 6).

A 1/n wedge with rotational ghost images must behave exactly like the full axisymmetric system started from the
n-fold symmetric state: same trajectories to round-off (the seam contacts see the same relative positions,
velocities and histories, only rotated), so the same conservation laws: angular momentum about the axis
(orbital + spin, exact for every contact: the folded reaction has the ghost's axial moment) and energy
(elastic: velocity Verlet's O(dt^2) fluctuation, the same in both runs). References: the full-cylinder run of
the same state (computed here); MercuryDPM's AngledPeriodicBoundary for the idea of rotating the contact
histories with a particle that crosses the seam.
"""
import math

import numpy as np
import pytest

from dem import Box, DEMInputError, Mesh, On, ParticleState, Periodic, Simulation
from dem.sector import Sector, angular_momentum_z, triangles_near_wedge
from dem_fixtures import history_by_ids, materials

R = 0.004  # m


def _cylinder_mesh(radius=0.05, height=0.04, segments=48, rings=5, side=True):
    """Closed cylinder about the z axis, normals inwards: floor and lid are polar grids (a central fan and
    ``rings`` - 1 annuli, so a sector cut drops the outer triangles), the side (optional) one band."""
    ang = 2 * np.pi * np.arange(segments) / segments
    V = [(0.0, 0.0, 0.0), (0.0, 0.0, height)]
    ring_idx = {}
    for z_i, z in enumerate((0.0, height)):
        for q in range(1, rings + 1):
            rq = radius * q / rings
            ring_idx[z_i, q] = len(V) + np.arange(segments)
            V += [(rq * math.cos(t), rq * math.sin(t), z) for t in ang]
    F = []
    for i in range(segments):
        j = (i + 1) % segments
        for z_i, up in ((0, True), (1, False)):
            c = z_i
            r1 = ring_idx[z_i, 1]
            tri = [(c, r1[i], r1[j])]
            for q in range(1, rings):
                a, b = ring_idx[z_i, q], ring_idx[z_i, q + 1]
                tri += [(a[i], b[i], b[j]), (a[i], b[j], a[j])]
            F += tri if up else [t[::-1] for t in tri]      # floor normal +z, lid normal -z
        if side:
            lo, hi = ring_idx[0, rings], ring_idx[1, rings]
            F += [(lo[i], hi[i], hi[j]), (lo[i], hi[j], lo[j])]    # normal towards the axis
    return np.array(V), np.array(F)


def _gas_in_wedge(sector, count, seed, radius=0.04, height=0.04):
    """``count`` non-overlapping spheres in the wedge (>= R from its cut planes and the walls), random v and w."""
    rng = np.random.default_rng(seed)
    pts = []
    th = sector.angle_rad
    while len(pts) < count:
        rho = rng.uniform(0, radius - 1.05 * R)
        phi = rng.uniform(0, th)
        z = rng.uniform(1.05 * R, height - 1.05 * R)
        p = np.array([rho * math.cos(phi), rho * math.sin(phi), z])
        # clear of both cut planes (so no sphere overlaps an image) and of the other spheres
        d0 = p[1] if p[0] > 0 else rho
        d1 = abs(math.cos(th) * p[1] - math.sin(th) * p[0]) if p[0] * math.cos(th) + p[1] * math.sin(th) > 0 else rho
        if min(d0, d1) < 1.05 * R or any(np.linalg.norm(p - q) < 2.05 * R for q in pts):
            continue
        pts.append(p)
    x = np.array(pts)
    v = rng.normal(0, 1.0, (count, 3))
    w = rng.normal(0, 30.0, (count, 3))
    return x, v, w


def _run_pair(sector, full, x, v, w, mats, steps, rolling="off", meshes=None, dt=5e-6):
    """Run the wedge state (sector run) or its n rotated copies (full run); returns (sim, x, v, w of the wedge
    particles by id, rotated back into the wedge frame for the full run's copy 0)."""
    if full:
        x = np.concatenate([sector.rotate(x, k) for k in range(sector.n)])
        v = np.concatenate([sector.rotate_vectors(v, k) for k in range(sector.n)])
        w = np.concatenate([sector.rotate_vectors(w, k) for k in range(sector.n)])
    st = ParticleState.from_spheres(x, R, 2500.0, velocity_m_s=v, angular_velocity_rad_s=w)
    sim = Simulation(st, mats, Box([-0.1, -0.1, -0.05], [0.1, 0.1, 0.1]), meshes or [], dt_s=dt,
                     gravity_m_s2=(0, 0, 0), rolling=rolling, threads=1, sector=None if full else sector,
                     energy_guard=False)
    return sim


def _by_id(sim, n0):
    s = sim.state
    o = np.argsort(s.particle_id)[:n0]
    return s.position_m[o], s.velocity_m_s[o], s.angular_velocity_rad_s[o]


def _unwrap(sector, xs, vs, ws, xf):
    """Rotate each sector particle into the image that matches the full run's copy 0 of it."""
    out = [np.empty_like(xs), np.empty_like(vs), np.empty_like(ws)]
    for p in range(len(xs)):
        k = min(range(sector.n), key=lambda k: np.linalg.norm(sector.rotate(xs[p], k)[0] - xf[p]))
        out[0][p] = sector.rotate(xs[p], k)[0]
        out[1][p] = sector.rotate_vectors(vs[p], k)[0]
        out[2][p] = sector.rotate_vectors(ws[p], k)[0]
    return out


def _energy(sim):
    return sim.kinetic_energy_j() + sim.elastic_energy_j()


def _lz(sim):
    s = sim.state
    return angular_momentum_z((0.0, 0.0), s.position_m, s.velocity_m_s, s.angular_velocity_rad_s, s.mass_kg,
                              s.inertia_kg_m2, s.alive)


@pytest.mark.parametrize("n_img,mu,rolling", [(4, 0.0, "off"), (6, 0.4, "epsd"), (8, 0.4, "cdt")])
def test_gas_in_sector_equals_full_cylinder(n_img, mu, rolling):
    """An elastic (e = 1) gas between a frictionless floor and lid (fans of triangles, cut to the wedge for the
    sector: their forces are axial, no torque about the axis; a tessellated side wall would exert one), frictionless
    or frictional between the spheres. The wedge run equals the full run to round-off after 4,000 steps with
    tens of seam crossings and seam contacts;
    frictionless: L_z (orbital + spin) conserved to 1e-12 relative in both, the total energy's change the same in
    both (velocity Verlet's fluctuation, < 1e-4 relative); frictional: L_z and E change exactly as in the full
    system (a contact's tangential force has the net moment delta n x F there too)."""
    sec = Sector(n_img, (0.0, 0.0))
    V, F = _cylinder_mesh(side=False)
    mats = materials(E=1e7, e=1.0, mu=mu, mu_r=0.1 if rolling != "off" else 0.0, mu_wall=0.0, mu_r_wall=0.0)
    wall_full = Mesh(V, F, material=1, name="cyl")
    keep = triangles_near_wedge(V, F, sec, 3 * R)
    assert keep.sum() < len(F)  # the sector's wall really is cut
    wall_sec = Mesh(V, F[keep], material=1, name="cyl")
    x, v, w = _gas_in_wedge(sec, 160 // n_img, seed=n_img)
    n0 = len(x)
    steps = 4000
    sims = {}
    for full in (False, True):
        sim = _run_pair(sec, full, x, v, w, mats, steps, rolling=rolling, meshes=[wall_full if full else wall_sec])
        e0, l0 = _energy(sim), _lz(sim)
        sim.run(steps)
        sims[full] = (sim, e0, l0, _energy(sim), _lz(sim))
    sim_s, e0s, l0s, e1s, l1s = sims[False]
    sim_f, e0f, l0f, e1f, l1f = sims[True]
    assert sim_s._sector.wrapped > 5
    xs, vs, ws = _by_id(sim_s, n0)
    xf, vf, wf = _by_id(sim_f, n0)
    xs, vs, ws = _unwrap(sec, xs, vs, ws, xf)
    np.testing.assert_allclose(xs, xf, rtol=0, atol=1e-11)
    np.testing.assert_allclose(vs, vf, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ws, wf, rtol=0, atol=1e-6)
    # the full system is n copies: its energy and L_z are n times the wedge's, at the start and at the end
    assert e0f == pytest.approx(n_img * e0s, rel=1e-12)
    assert e1f == pytest.approx(n_img * e1s, rel=1e-9)
    assert l1f == pytest.approx(n_img * l1s, rel=1e-9)
    if mu == 0.0:
        # central forces only: L_z exact to round-off; energy: Verlet's fluctuation, the same in both runs
        assert abs(l1s - l0s) <= 1e-12 * abs(l0s)
        assert abs(l1f - l0f) <= 1e-12 * abs(l0f)
        assert abs(e1s - e0s) / e0s < 1e-4
        assert (e1s - e0s) / e0s == pytest.approx((e1f - e0f) / e0f, rel=1e-6, abs=1e-12)
    else:
        # tangential forces act at the overlap's midpoint: a contact's net moment is delta (n x F), not zero, in
        # the full system too (as in LIGGGHTS); the wedge changes L_z and E exactly as the full system does
        assert (l1s - l0s) / l0s == pytest.approx((l1f - l0f) / l0f, rel=1e-6)
        assert (e1s - e0s) / e0s == pytest.approx((e1f - e0f) / e0f, rel=1e-9)
        assert e1s < e0s  # friction dissipates


@pytest.mark.parametrize("n_img,rolling", [
    (4, "epsd"), (4, "cdt"),
    # n = 8 failed after the rebase onto the cell-ordered rebuild (2026-12-17): build_seam_list's cell index c1
    # shadowed the cut plane's cosine c1 in its prange body, so every row after the first tested its distance to
    # the seam with a cell number for cos(theta) and the pair's seam contact (and its history) was dropped; id
    # order had hidden it (the contact's row came first). n = 4 survived because cos 90 deg ~ 0 and the cell
    # index was 0. Caught directly by test_seam_list_holds_every_image_contact_once.
    (8, "cdt"), (8, "epsd"), (6, "epsd"),
])
def test_sliding_pair_keeps_its_history_across_the_seam(n_img, rolling):
    """Two spheres in a long, soft, frictional contact (sliding and spinning, EPSD rolling spring) fly across the
    seam together: B crosses first (the real-real contact becomes a seam contact), then A (it becomes real-real
    again, with both wrapped). The wedge run equals the full run (n copies) to round-off; dropping the carried
    histories (the wrap's history table thrown away) changes the spins by O(0.1) rad/s (checked here), so the
    match is the history, not luck."""
    import dem.sector as S

    def run(full, drop=False):
        r = 0.005
        sec = Sector(n_img, (0.0, 0.0))
        rho = 0.06
        phiB = sec.angle_rad - 0.002 / rho
        tB = np.array([-np.sin(phiB), np.cos(phiB), 0.0])
        xB = np.array([rho * np.cos(phiB), rho * np.sin(phiB), 0.1])
        xA = xB - tB * (2 * r - 2e-5)
        x = np.array([xA, xB])
        v = np.array([1.005 * tB + [0, 0, 0.05], 0.995 * tB])
        w = np.array([[0, 0, 3.0], [5.0, 0, 0]])
        if full:
            x = np.concatenate([sec.rotate(x, k) for k in range(n_img)])
            v = np.concatenate([sec.rotate_vectors(v, k) for k in range(n_img)])
            w = np.concatenate([sec.rotate_vectors(w, k) for k in range(n_img)])
        st = ParticleState.from_spheres(x, r, 2500.0, velocity_m_s=v, angular_velocity_rad_s=w)
        sim = Simulation(st, materials(E=1e5, e=0.7, mu=0.5, mu_r=0.2), Box([-0.3, -0.3, -0.3], [0.3, 0.3, 0.5]),
                         dt_s=1e-5, gravity_m_s2=(0, 0, 0), rolling=rolling, threads=1,
                         sector=None if full else sec, energy_guard=False, loop="python" if drop else "auto")
        saved = S.SectorImages.wrap
        if drop:   # the Python loop's rebuild with the wrap's history table thrown away
            def wrap_and_forget(self, sim, have_old):
                saved(self, sim, have_old)
                self.table = None
            S.SectorImages.wrap = wrap_and_forget
        try:
            sim.run(2500)
        finally:
            S.SectorImages.wrap = saved
        return sim, sec

    sim_s, sec = run(False)
    sim_f, _ = run(True)
    sim_d, _ = run(False, drop=True)
    assert sim_s._sector.wrapped == 2
    xf, vf, wf = _by_id(sim_f, 2)
    xs, vs, ws = _unwrap(sec, *_by_id(sim_s, 2), xf)
    assert np.linalg.norm(vs[0] - [0, 0, 0.05] - vf[0]) > 0  # sanity
    assert abs(np.dot(vf[0] - vf[1], xf[1] - xf[0])) > 0
    np.testing.assert_allclose(xs, xf, rtol=0, atol=1e-13)
    np.testing.assert_allclose(vs, vf, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ws, wf, rtol=0, atol=1e-10)
    xd, vd, wd = _unwrap(sec, *_by_id(sim_d, 2), xf)
    assert np.abs(wd - wf).max() > 0.05


@pytest.mark.parametrize("n_img", [2, 3, 4, 6, 8])
def test_seam_list_holds_every_image_contact_once(n_img):
    """The seam list after a rebuild (dem.seam.build_seam_list) against a brute-force search of the full
    system (tests/naive.py brute_force_seam_contacts): 150 polydisperse, partly overlapping spheres anywhere in
    the wedge (crowded at both cut planes and the axis); the list's (row id, ghost source id, image k) are
    exactly the physical seam contacts, each once, on one thread and on two. (A cell index that shadowed the cut
    plane's cosine in the prange body lost seam contacts of the rows after the first, every n here, and with them the
    contacts' histories: the n = 8 case of test_sliding_pair_keeps_its_history_across_the_seam.)"""
    import numba

    from dem.neighbors import entry_partners
    from naive import brute_force_seam_contacts

    sec = Sector(n_img, (0.01, -0.02))
    rng = np.random.default_rng(n_img)
    m = 150
    rho = 0.03 * np.sqrt(rng.uniform(0, 1, m))
    phi = np.where(rng.uniform(0, 1, m) < 0.6, rng.choice([0.0, 1.0], m) * sec.angle_rad
                   + rng.normal(0, 0.003, m) / np.maximum(rho, 1e-3), rng.uniform(0, sec.angle_rad, m))
    phi = np.clip(phi, 1e-9, sec.angle_rad * (1 - 1e-9))
    x = np.column_stack([0.01 + rho * np.cos(phi), -0.02 + rho * np.sin(phi), rng.uniform(0, 0.02, m)])
    radius = rng.uniform(0.0015, 0.003, m)
    for threads in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
        st = ParticleState.from_spheres(x, radius, 2500.0)
        sim = Simulation(st, materials(E=1e6), Box([-0.1, -0.1, -0.1], [0.1, 0.1, 0.1]), dt_s=1e-6,
                         gravity_m_s2=(0, 0, 0), threads=threads, sector=sec, energy_guard=False,
                         max_overlap_fraction=np.inf)   # a list test: the crowd may overlap
        S = sim._sector
        assert sim._sector.wrapped == 0
        s = sim.state
        pid = s.particle_id
        got = []
        for i in range(s.n):
            for e in S.snl[i, :S.scount[i]]:
                q = int(entry_partners(e)) - s.n
                got.append((int(pid[i]), int(pid[S.gsrc[q]]), int(S.gk[q])))
        want = brute_force_seam_contacts(s.position_m[:s.n], s.radius_m[:s.n], pid, sim.skin, n_img,
                                         sec.axis_xy_m)
        assert len(want) > 40   # crowded seams: many contacts, several self-image ones near the axis
        assert any(a == b for a, b, _ in want)
        assert len(got) == len(set(got)), "a seam contact listed twice"
        assert set(got) == want, (threads, sorted(want - set(got))[:5], sorted(set(got) - want)[:5])


def test_sector_input_errors():
    st = ParticleState.from_spheres([[0.02, 0.001, 0.0]], R, 2500.0)
    mats = materials()
    with pytest.raises(DEMInputError, match="sector n"):
        Sector(1)
    with pytest.raises(DEMInputError, match="sector n"):
        Sector(4.5)
    with pytest.raises(DEMInputError, match="periodic"):
        Simulation(st, mats, Box([-1, -1, -1], [1, 1, 1], (False, False, True)), dt_s=1e-6, sector=Sector(4))
    with pytest.raises(DEMInputError, match="sector"):
        Simulation(st, mats, Box([-1, -1, -1], [1, 1, 1]), dt_s=1e-6, sector=4)


# ------------------------------------------------------------------------------------------ the workbench
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TINY = ROOT / "tests" / "data" / "tiny_cone.toml"   # 300 beads of 5 mm, 64 segments
FUNNEL_BIN = ROOT / "cases" / "validation" / "drain_funnel_bin.toml"  # 1300 beads, 48 segments


def test_sector_case_key_errors():
    """geometry.sector_deg: cone, bin_cylinder, pyramid and bin_square only (the square kinds' angles:
    tests/test_sector_square.py); 360/sector_deg an integer n (>= 2, or 360 = full) dividing geometry.segments;
    particles.count >= n; too thin a sector (its chord of the outlet rim narrower than 3 bead diameters, the
    smallest outlet allowed) is a geometry error naming the smallest allowed angle."""
    from workbench.build.geometry import GeometryError, check_geometry
    from workbench.case import CaseError, load_case

    wedge = ROOT / "cases" / "thesis" / "wedge16_demo.toml"
    with pytest.raises(CaseError, match=r"sector_deg.*applies only to geometry.kind = 'cone' \| 'bin_cylinder' \| "
                                        r"'pyramid' \| 'bin_square', not 'wedge'"):
        load_case(wedge, overrides=["geometry.sector_deg=90"])
    with pytest.raises(CaseError, match=r"360/sector_deg = 7.2 is not an integer; allowed: 360/n"):
        load_case(TINY, overrides=["geometry.sector_deg=50"])
    with pytest.raises(CaseError, match=r"sector_deg = 0"):
        load_case(TINY, overrides=["geometry.sector_deg=0"])
    with pytest.raises(CaseError, match=r"does not divide geometry.segments = 48.*allowed: n dividing segments"):
        load_case(FUNNEL_BIN, overrides=["geometry.sector_deg=72"])   # n = 5
    with pytest.raises(CaseError, match=r"particles.count = 3 is smaller than the 4 sectors"):
        load_case(TINY, overrides=["geometry.sector_deg=90", "particles.count=3"])
    # 30 mm outlet, 5 mm beads: the chord b sin(180/n) >= 3 d up to n = 6; n = 8 (45 deg) is too thin
    thin = load_case(TINY, overrides=["geometry.sector_deg=45"])
    with pytest.raises(GeometryError, match=r"sector_deg = 45.0 is too thin.*allowed: sector_deg >= 60 \(n <= 6\)"):
        check_geometry(thin)
    check_geometry(load_case(TINY, overrides=["geometry.sector_deg=60", "geometry.segments=48"]))  # n = 6: chord 3 d
    # a chord below 5 d runs with a warning (the rate bias measured by benchmarks/sector_accuracy.py)
    from workbench.build.geometry import build_hopper

    assert any("chord of the outlet rim is 4.24 particle diameters" in w
               for w in build_hopper(load_case(TINY, overrides=["geometry.sector_deg=90"])).warnings)
    assert not build_hopper(load_case(TINY, overrides=["geometry.sector_deg=180"])).warnings
    full = load_case(TINY, overrides=["geometry.sector_deg=360"])
    assert full.sector_count == 1 and full.sector_particles == 300
    q = load_case(TINY, overrides=["geometry.sector_deg=90"])
    assert q.sector_count == 4 and q.sector_particles == 75
    assert q.hash != load_case(TINY).hash   # the key is in the case hash; absent keeps the old hashes


@pytest.mark.parametrize("n_img", [4, 6, 8])
def test_fill_places_count_over_n_in_the_sector(n_img):
    """The fill puts particles.count / n beads in the sector, each a radius clear of both cut planes, so no bead
    overlaps another's rotated image (checked against all n - 1 images); the sector's volume is 1/n of the
    hopper's and its walls are cut (fewer triangles, all within reach of the sector)."""
    from workbench.build.fill import fill_hopper
    from workbench.build.geometry import build_hopper
    from workbench.case import load_case

    # a 40 mm outlet: the sector's chord of it, outlet sin(180/n), stays >= 3 bead diameters up to n = 8 (thinner
    # sectors are refused: test_sector_case_key_errors)
    wide = ["geometry.outlet_m=0.04", "particles.count=600"]
    case = load_case(FUNNEL_BIN, overrides=[f"geometry.sector_deg={360 / n_img}", *wide])
    full = build_hopper(load_case(FUNNEL_BIN, overrides=wide))
    hop = build_hopper(case)
    assert hop.sector_n == n_img and hop.info["sector_count"] == n_img
    assert hop.volume_m3 == pytest.approx(full.volume_m3 / n_img, rel=1e-12)
    assert len(hop.walls.faces) < len(full.walls.faces)
    r = np.full(case.sector_particles, 0.0025)
    pos = fill_hopper(hop, len(r), r, np.random.default_rng(1))
    assert len(pos) == round(600 / n_img)
    sec = hop.sector()
    assert np.all(sec.image_index(pos) == 0)
    images = np.concatenate([sec.rotate(pos, k) for k in range(n_img)])
    from scipy.spatial import cKDTree

    assert not cKDTree(images).query_pairs(2 * 0.0025 * 0.999)   # no overlap with any image
    assert np.all(hop.inside(pos, 0.0025 * 0.999))


def test_sector_drain_result_keys(tmp_path):
    """A quarter of the tiny cone drained through the runner: result.json keeps the sector's rate and masses under
    the usual keys and the full hopper's (x 4) under full_hopper_*; Beverloo compares the full hopper's rate; the
    regime verdict exists; no NaN anywhere."""
    import json

    from workbench.build.runner import run_case
    from workbench.case import load_case
    from workbench.store import runfolder

    case = load_case(TINY, overrides=["geometry.sector_deg=90", "drain.max_time_s=3.0"])
    res = run_case(case, tmp_path / "q", threads=1, progress=False)
    data = json.loads((tmp_path / "q" / runfolder.RESULT_JSON).read_text())
    assert runfolder.find_nonfinite(data) is None
    assert data["n_particles"] == 75 and data["full_hopper_n_particles"] == 300
    assert data["sector"]["sectors"] == 4 and data["sector"]["sector_deg"] == 90.0
    assert data["sector"]["seam_crossings"] > 0
    assert data["full_hopper_mass_flow_rate_kg_s"] == pytest.approx(4 * data["mass_flow_rate_kg_s"], rel=1e-12)
    assert data["full_hopper_mass_initial_kg"] == pytest.approx(4 * data["mass_initial_kg"], rel=1e-12)
    assert data["dem_rate"]["rate_kg_s"] == pytest.approx(data["full_hopper_mass_flow_rate_kg_s"])
    assert "x 4" in data["dem_rate"]["method"]
    assert data["n_exited"] == 75 and res["regime"]["verdict"] in ("mass", "funnel", "mixed", "inconclusive")
    assert data["geometry"]["sector_deg"] == 90.0


@pytest.mark.parametrize("deg", [180.0, 120.0])
def test_wide_sectors_drain_without_a_blow_up(deg, tmp_path):
    """A half and a third of the tiny cone (600 beads, 48 segments) drain through the runner: every bead leaves
    through the outlet. Regression: build_seam_list used ``c1`` both for the cosine of the sector angle (its
    early exit, 'no ghost partner') and for a cell index inside its prange loop; with n = 2 and 3 the settle
    blew up at t ~ 0.05 s (overlap > 0.5 radius) on every seed."""
    from workbench.build.runner import run_case
    from workbench.case import load_case

    case = load_case(TINY, overrides=[f"geometry.sector_deg={deg}", "geometry.segments=48", "particles.count=600",
                                      "drain.max_time_s=3.0"])
    res = run_case(case, tmp_path / "w", threads=1, progress=False)
    n = int(round(600 * deg / 360.0))
    assert res["n_particles"] == n and res["n_exited"] == n and res["n_left_elsewhere"] == 0
    assert res["sector"]["seam_crossings"] > 0


def test_export_liggghts_of_a_sector_case_is_the_full_hopper(tmp_path):
    """LIGGGHTS 3.8 has no angled periodic boundary: the deck of a sector case is its full hopper, and says so."""
    from workbench.case import load_case
    from workbench.engines.liggghts import prepare_deck

    info = prepare_deck(load_case(TINY, overrides=["geometry.sector_deg=90"]), tmp_path / "deck")
    assert info.n_particles == 300
    assert any("FULL hopper" in note and "no rotational" in note for note in info.notes)


@pytest.mark.parametrize("n_img", [2, 4, 8])
def test_particles_meeting_at_the_axis_see_their_own_images(n_img):
    """Two spheres aimed (slightly off) at the axis, spinning, with friction: near the axis each touches its own
    images (k = 1 .. n-1, the half-turn one through the no-fold ghost) and the other's. The full system is n
    copies converging on the axis at once; the wedge run equals it to round-off through the collision."""
    sec = Sector(n_img, (0.0, 0.0))
    r = 0.004
    th = sec.angle_rad
    x = np.array([[0.03 * math.cos(0.5 * th), 0.03 * math.sin(0.5 * th), 0.0],
                  [0.05 * math.cos(0.3 * th), 0.05 * math.sin(0.3 * th), 0.003]])
    v = -np.array([[x[0, 0], x[0, 1] + 0.001, 0.0], [x[1, 0], x[1, 1], 0.0]]) / np.linalg.norm(x[:, :2], axis=1)[:, None]
    w = np.array([[0.0, 0.0, 20.0], [10.0, 0.0, -5.0]])
    sims = {}
    for full in (False, True):
        xs, vs, ws = x, v, w
        if full:
            xs = np.concatenate([sec.rotate(x, k) for k in range(n_img)])
            vs = np.concatenate([sec.rotate_vectors(v, k) for k in range(n_img)])
            ws = np.concatenate([sec.rotate_vectors(w, k) for k in range(n_img)])
        st = ParticleState.from_spheres(xs, r, 2500.0, velocity_m_s=vs, angular_velocity_rad_s=ws)
        sim = Simulation(st, materials(E=1e6, e=0.8, mu=0.4, mu_r=0.1), Box([-0.2, -0.2, -0.2], [0.2, 0.2, 0.2]),
                         dt_s=5e-6, gravity_m_s2=(0, 0, 0), rolling="epsd", threads=1,
                         sector=None if full else sec, energy_guard=False)
        sim.run(12000)   # 60 ms: in, through the pile-up at the axis and out again
        sims[full] = sim
    xf, vf, wf = _by_id(sims[True], 2)
    xs, vs, ws = _unwrap(sec, *_by_id(sims[False], 2), xf)
    assert np.linalg.norm(vf[0] + v[0]) > 0.1   # they did collide (the velocity changed)
    np.testing.assert_allclose(xs, xf, rtol=0, atol=1e-10)
    np.testing.assert_allclose(vs, vf, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ws, wf, rtol=0, atol=1e-5)


def _seam_springs(sim):
    """The seam list's springs {(row id, source id of the ghost, image k): (tangential [m], EPSD [N m])} of the
    touching seam contacts."""
    from dem.neighbors import entry_partners

    sec, s = sim._sector, sim.state
    X, rad = sec.buffers["position_m"], sec.buffers["radius_m"]
    out = {}
    for i in range(s.n):
        for k in range(sec.scount[i]):
            j = int(entry_partners(sec.snl[i, k]))
            if np.linalg.norm(X[j] - X[i]) >= rad[i] + rad[j]:
                continue
            q = j - s.n
            out[(int(s.particle_id[i]), int(s.particle_id[sec.gsrc[q]]), int(sec.gk[q]))] = (
                sec.sht[i, k].copy(), sec.shr[i, k].copy())
    return out


@pytest.mark.parametrize("n_img,rolling", [(4, "cdt"), (6, "epsd")])
def test_compiled_loop_equals_python_loop_with_a_sector(n_img, rolling):
    """A frictional gas falling in a wedge of a cylinder onto a floor that is lowered 0.1 mm (a moved mesh) and
    then switched off (the beads leave through the open bottom): the compiled loop, whose steps and rebuilds
    run compiled with the seam contacts (dem.seam.seam_forces, sector_prologue, seam_stage; the lowered floor's
    rebuild is Python's; twice a compiled rebuild hands over to Python to grow the sector's arrays), reproduces
    the Python loop to round-off: positions 1e-12 m, velocities 1e-9 m/s, spins, the real-real and the seam
    springs, the removal log, wraps, rebuilds and the writers' calls."""
    sec = Sector(n_img, (0.0, 0.0))
    V, F = _cylinder_mesh(side=True)
    keep = triangles_near_wedge(V, F, sec, 3 * R)
    floor_tris = np.abs(V[F][:, :, 2]).max(axis=1) < 1e-12
    mats = materials(E=1e7, e=0.3, mu=0.3, mu_r=0.1, mu_wall=0.3, mu_r_wall=0.1)
    x, v, w = _gas_in_wedge(sec, 100 // n_img, seed=11 + n_img)
    v *= 0.3  # the beads settle into a layer on the floor (contacts across the seam) before it opens
    res = []
    for loop in ("python", "compiled"):
        side = Mesh(V, F[keep & ~floor_tris], material=1, name="side")
        floor = Mesh(V, F[keep & floor_tris], material=1, name="floor")
        st = ParticleState.from_spheres(x, R, 2500.0, velocity_m_s=v, angular_velocity_rad_s=w)
        sim = Simulation(st, mats, Box([-0.1, -0.1, -0.05], [0.1, 0.1, 0.1]), [side, floor], dt_s=2e-5,
                         rolling=rolling, threads=1, sector=sec, loop=loop, exit_plane_z_m=0.0,
                         remove_below_z_m=-0.01, energy_guard=False)
        sim._nl_cap = 2  # the lists outgrow their capacity during the run
        seen = []
        sim.add_writer(lambda s: seen.append((s.step, s.n_alive(), len(_seam_springs(s)))), Periodic(41, phase=3))
        sim.add_writer(lambda s: s.move_mesh("floor", (0.0, 0.0, -1e-4)), On(500))
        sim.add_writer(lambda s: s.set_mesh_active("floor", False), On(1500))
        sim.run(1400)
        mid = (_by_id(sim, len(x)), history_by_ids(sim), _seam_springs(sim))
        sim.run(3000)
        o = np.argsort(sim.state.particle_id)
        res.append(dict(sim=sim, seen=seen, mid=mid, ids=sim.state.particle_id[o], x=sim.state.position_m[o],
                        v=sim.state.velocity_m_s[o], w=sim.state.angular_velocity_rad_s[o],
                        removed=sim.removed.arrays(), hist=history_by_ids(sim), seam=_seam_springs(sim)))
    a, b = res
    assert a["seen"] == b["seen"]
    for p, q in zip(a["mid"][0], b["mid"][0]):
        np.testing.assert_allclose(p, q, rtol=0, atol=1e-9)
    for ha, hb in ((a["mid"][1], b["mid"][1]), (a["mid"][2], b["mid"][2]), (a["hist"], b["hist"]),
                   (a["seam"], b["seam"])):
        assert set(ha) == set(hb)
        for key in ha:
            np.testing.assert_allclose(ha[key][0], hb[key][0], rtol=0, atol=1e-12)
            np.testing.assert_allclose(ha[key][1], hb[key][1], rtol=0, atol=1e-12)
    assert np.array_equal(a["ids"], b["ids"])
    np.testing.assert_allclose(a["x"], b["x"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a["v"], b["v"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(a["w"], b["w"], rtol=0, atol=1e-6)
    for ra, rb in zip(a["removed"], b["removed"]):
        np.testing.assert_allclose(ra, rb, rtol=0, atol=1e-9)
    sa, sb = a["sim"], b["sim"]
    assert (sa.step, sa.n_rebuilds, sa.particle_steps, sa._sector.wrapped) == (
        sb.step, sb.n_rebuilds, sb.particle_steps, sb._sector.wrapped)
    # the scene did what it is meant to: seam contacts with springs, wraps, rebuilds, removals
    assert sum(c for _, _, c in a["seen"]) >= 5
    assert sa._sector.wrapped > 3 and sa.n_rebuilds > 30 and len(a["removed"][0]) > len(x) // 4


def _drifting_gas(sec, drift_m_s, seed=5, thermal=True, walls=True):
    """A frictional Hertz gas (tangential springs, EPSD rolling springs) in the wedge between a frictionless
    floor and lid cut to it (``walls``), given a common velocity [m/s]."""
    V, F = _cylinder_mesh(side=False)
    keep = triangles_near_wedge(V, F, sec, 3 * R)
    x, v, w = _gas_in_wedge(sec, 24, seed=seed)
    if not thermal:
        v[:] = 0.0
        w[:] = 0.0
    v += np.asarray(drift_m_s)
    st = ParticleState.from_spheres(x, R, 2500.0, velocity_m_s=v, angular_velocity_rad_s=w)
    mats = materials(E=1e7, e=0.8, mu=0.5, mu_r=0.1, mu_wall=0.0, mu_r_wall=0.0)
    meshes = [Mesh(V, F[keep], material=1)] if walls else []
    return Simulation(st, mats, Box([-0.1, -0.1, -0.05], [0.1, 0.1, 0.1]), meshes,
                      dt_s=5e-6, gravity_m_s2=(0, 0, 0), rolling="epsd", threads=1, sector=sec, energy_guard=False)


@pytest.mark.parametrize("n_img", [4, 6])
def test_sector_lists_miss_no_contact_against_a_rebuild_at_every_step(n_img):
    """The sector's rebuild rule (dem.integrate.drift_summary with about_z: displacements rotated about the
    axis may differ by a skin) against the same wedge rebuilt at every step, which cannot miss a seam or wall
    contact: the same state to round-off after 3,000 steps of a gas drifting down onto the floor and back up
    (seam crossings, seam contacts, wall contacts), with a fraction of the rebuilds. (n = 6 found that a wrap
    left the force and torque in the old frame: a rebuild between two steps, as here, then kicked a wrapped bead
    by its unrotated force, 1.6e-3 m/s off the full cylinder's run at step 1,878; dem.seam.wrap_into_sector
    rotates them now.)"""
    sec = Sector(n_img, (0.0, 0.0))
    a = _drifting_gas(sec, (0.0, 0.0, -0.5))
    b = _drifting_gas(sec, (0.0, 0.0, -0.5))
    seam = 0.0
    for _ in range(300):
        a.run(10)
        seam += a._sector.n_entries
        for _ in range(10):
            b.run(1)
            b._rebuild()
    assert a._sector.wrapped > 3 and seam > 0
    xb, vb, wb = _by_id(b, 24)
    xa, va, wa = _unwrap(sec, *_by_id(a, 24), xb)
    np.testing.assert_allclose(xa, xb, rtol=0, atol=1e-9 * R)
    np.testing.assert_allclose(va, vb, rtol=0, atol=1e-8 * np.abs(vb).max())
    np.testing.assert_allclose(wa, wb, rtol=0, atol=1e-8 * np.abs(wb).max())
    assert a.n_rebuilds < b.n_rebuilds / 4


def test_a_sector_bed_falling_straight_down_keeps_its_list():
    """A quarter's gas with no thermal motion (and no walls) falling at 2 m/s as a whole for 2,000 steps (8
    skins): a rotation about the axis leaves vertical displacements unchanged, so no ghost image moves relative
    to a real particle and the list is never rebuilt (the half-skin rule before 2026-12-17 rebuilt every
    skin / (2 v dt) = 120 steps); it still expires for a sideways drift, whose images move apart."""
    sec = Sector(4, (0.0, 0.0))
    down = _drifting_gas(sec, (0.0, 0.0, -2.0), thermal=False, walls=False)
    r0 = down.n_rebuilds
    down.run(2000)
    assert 2.0 * down.dt * 2000 > 8 * down.skin
    assert down.n_rebuilds == r0
    side = _drifting_gas(sec, (0.6, 0.6, 0.0), thermal=False, walls=False)
    r0 = side.n_rebuilds
    side.run(2000)
    assert side.n_rebuilds > r0 + 2
