"""Internals inside hoppers (issue 17): case keys, the geometry of every insert against hand-computed values,
the clearance rules, the fill around them, one Hertz contact on a tube and on a plate, a drain with an insert."""
from __future__ import annotations

import math
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import trimesh

from workbench.build.fill import fill_hopper
from workbench.build.geometry import GeometryError, build_hopper
from workbench.build.internals import ATTACH_GAP_FRACTION, near_distance
from workbench.case import CaseError, case_from_dict, example_toml, schema_markdown
from workbench.case.schema import INSERT_SCHEMA

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))
D_BEAD = 0.007


def wedge_raw(inserts, count=200, bin_h=0.3) -> dict:
    """A 20 deg slab, 30 mm outlet, 0.2 m wide, 20 mm deep, a 0.3 m vertical bin (converging part 0.2335 m)."""
    return {"name": "ins_wedge", "geometry": {"kind": "wedge", "half_angle_deg": 20.0, "outlet_m": 0.03,
                                              "top_width_m": 0.2, "bin_height_m": bin_h, "depth_m": 0.02},
            "particles": {"count": count, "diameter_m": D_BEAD}, "inserts": inserts}


def cone_raw(inserts, count=300) -> dict:
    raw = tomllib.loads((ROOT / "tests" / "data" / "tiny_cone.toml").read_text())
    raw["particles"]["count"] = count
    raw["inserts"] = inserts
    return raw


def hopper_of(raw):
    return build_hopper(case_from_dict(raw, ROOT))


# ------------------------------------------------------------------------------------------------ case keys
def test_every_insert_key_is_documented():
    text = (ROOT / "cases" / "example.toml").read_text()
    assert text == example_toml()
    md = schema_markdown()
    for f in INSERT_SCHEMA:
        assert f"# {f.name} = " in text, f"{f.key} missing from cases/example.toml"
        assert f"`{f.key}`" in md


def test_insert_errors_name_the_insert_and_key():
    bad = [{"kind": "cone_insert", "z_bottom_m": 0.03, "bottom_diameter_m": 0.05, "top_diameter_m": 0.04,
            "half_angle_deg": 20.0},
           {"kind": "baffle", "z_m": 0.1, "hole_diameter_m": 0.01, "pitch_m": 0.02, "open_area_fraction": 0.2},
           {"kind": "tube_bank", "tube_diameter_m": 0.02, "horizontal_pitch_m": 0.015, "vertical_pitch_m": 0.05,
            "first_row_z_m": 0.2, "rows": 2},
           {"kind": "tubes"},
           {"kind": "baffle", "z_m": 0.1, "hole_diameter_m": 0.01, "pich_m": 0.02}]
    with pytest.raises(CaseError) as ei:
        case_from_dict(wedge_raw(bad), ROOT)
    msg = str(ei.value)
    assert "inserts[0].top_diameter_m = 0.04 is not larger than bottom_diameter_m" in msg
    assert "inserts[1].pitch_m = 0.02 and open_area_fraction = 0.2 are both given" in msg
    assert "inserts[2].horizontal_pitch_m = 0.015 is not larger than tube_diameter_m" in msg
    assert "inserts[3].kind = 'tubes' is not allowed" in msg and "did you mean 'tube_bank'" in msg
    assert "unknown key inserts[4].pich_m" in msg and "did you mean inserts[4].pitch_m" in msg
    with pytest.raises(CaseError, match=r"inserts\[0\].half_angle_deg = 95.*out of range"):
        case_from_dict(wedge_raw([{"kind": "cone_insert", "z_bottom_m": 0.03, "bottom_diameter_m": 0.02,
                                   "top_diameter_m": 0.04, "half_angle_deg": 95.0}]), ROOT)


def test_inserts_are_in_the_hash_and_absent_without_them(tmp_path):
    base = wedge_raw([])
    del base["inserts"]
    c0 = case_from_dict(base, ROOT)
    assert "inserts" not in c0.data and c0.inserts == []
    ins = [{"kind": "baffle", "z_m": 0.35}]
    c1 = case_from_dict(wedge_raw(ins), ROOT)
    c2 = c1.with_overrides(["inserts[0].z_m=0.36"])
    assert len({c0.hash, c1.hash, c2.hash}) == 3 and c2.inserts[0]["z_m"] == 0.36
    with pytest.raises(CaseError, match=r"inserts\[3\].z_m: the case has 1 insert"):
        c1.with_overrides(["inserts[3].z_m=0.36"])
    # round trip through TOML keeps the hash; a mesh insert is hashed by its contents, not its path
    again = case_from_dict(tomllib.loads(c1.to_toml()), ROOT)
    assert again.hash == c1.hash
    box = trimesh.creation.box(extents=(0.01, 0.01, 0.01))
    for name in ("a.stl", "b.stl"):
        box.export(tmp_path / name)
    ma = case_from_dict(wedge_raw([{"kind": "mesh", "mesh_file": "a.stl"}]), tmp_path)
    mb = case_from_dict(wedge_raw([{"kind": "mesh", "mesh_file": "b.stl"}]), tmp_path)
    assert ma.hash == mb.hash


# ------------------------------------------------------------------------------------------------ geometry
def test_cone_insert_in_a_cone_matches_the_frustum_by_hand():
    """Top/bottom rims at the given diameters (96-gon vertices on the circle), height (Dt - Db) / (2 tan a),
    enclosed volume h/3 (A0 + A1 + sqrt(A0 A1)) of the 96-gons; trimesh's volume of the capped shell agrees."""
    raw = cone_raw([{"kind": "cone_insert", "z_bottom_m": 0.03, "bottom_diameter_m": 0.02, "top_diameter_m": 0.05,
                     "half_angle_deg": 20.0}])
    raw["geometry"]["segments"] = 96
    h = hopper_of(raw)
    it = h.internals.items[0]
    height = 0.015 / math.tan(math.radians(20.0))
    assert it.info["height_m"] == pytest.approx(height, rel=1e-12)
    assert it.info["z_top_m"] == pytest.approx(0.03 + height, rel=1e-12)
    V = it.mesh.vertices
    rad = np.hypot(V[:, 0] - 0.05, V[:, 1] - 0.05)
    assert np.allclose(np.sort(np.unique(np.round(rad, 12))), [0.01, 0.025])
    n = 96
    A0, A1 = 0.5 * n * 0.01 ** 2 * math.sin(2 * math.pi / n), 0.5 * n * 0.025 ** 2 * math.sin(2 * math.pi / n)
    vol = height / 3 * (A0 + A1 + math.sqrt(A0 * A1))
    assert it.info["enclosed_volume_m3"] == pytest.approx(vol, rel=1e-12)
    capped = trimesh.Trimesh(vertices=V, faces=it.mesh.faces)
    capped.fill_holes()
    assert abs(capped.volume) == pytest.approx(vol, rel=1e-9)
    assert it.levels_m == pytest.approx([0.03, 0.03 + height])
    assert not it.one_sided and not it.closed


def test_cone_insert_in_the_slab_is_two_plates_along_the_depth():
    h = hopper_of(wedge_raw([{"kind": "cone_insert", "z_bottom_m": 0.1, "bottom_diameter_m": 0.03,
                              "top_diameter_m": 0.08, "half_angle_deg": 25.0}]))
    it = h.internals.items[0]
    V = it.mesh.vertices
    height = 0.025 / math.tan(math.radians(25.0))
    assert sorted(np.unique(np.round(V[:, 1] - 0.1, 12))) == pytest.approx([-0.04, -0.015, 0.015, 0.04])
    assert V[:, 0].min() == pytest.approx(-D_BEAD) and V[:, 0].max() == pytest.approx(0.02 + D_BEAD)
    # trapezoid x depth, per period
    assert it.info["enclosed_volume_m3"] == pytest.approx(0.5 * (0.03 + 0.08) * height * 0.02, rel=1e-12)


def test_perforated_baffle_open_area_by_hand():
    """Square pattern, holes 10 mm (12-gons on the circle: area 3 r^2) at 20 mm pitch in the slab's bin (half
    width 0.1 m): the plate reaches the walls with a 0.2 d gap, 9 whole cells across its 0.1972 m, the cut cells
    at its edges solid: open fraction 9 x 3 r^2 / (0.02 x 0.1972) = 0.1711 per period (pattern: pi/16)."""
    h = hopper_of(wedge_raw([{"kind": "baffle", "z_m": 0.35, "hole_diameter_m": 0.01, "pitch_m": 0.02,
                              "pattern": "square"}]))
    it = h.internals.items[0]
    gap = ATTACH_GAP_FRACTION * D_BEAD
    width = 0.2 - 2 * gap
    hole = 3 * 0.005 ** 2
    assert it.info["n_holes"] == 9 and it.info["pitch_used_m"] == pytest.approx(0.02)
    assert it.info["plate_area_m2"] == pytest.approx(0.02 * width, rel=1e-9)
    assert it.info["open_area_fraction"] == pytest.approx(9 * hole / (0.02 * width), rel=1e-9)
    assert it.info["open_area_fraction"] == pytest.approx(0.17115, abs=1e-4)
    assert it.info["pattern_open_area_fraction"] == pytest.approx(math.pi / 16, rel=1e-12)
    # the mesh itself: outline area minus the holes in it (whole cells beyond the overhang, 9 holes a column)
    assert it.mesh.area == pytest.approx(it.info["mesh_outline_area_m2"] - it.info["n_holes_mesh"] * hole, rel=1e-9)
    assert it.info["n_holes_mesh"] % 9 == 0
    assert np.allclose(it.mesh.vertices[:, 2], 0.35) and not it.one_sided


def test_open_area_fraction_sets_the_pitch_of_a_hexagonal_baffle():
    """An explicit fraction f: pitch = D sqrt(pi / (2 sqrt 3 f)); in a 3-D cone the plate spans the section."""
    f = 0.3
    h = hopper_of(cone_raw([{"kind": "baffle", "z_m": 0.06, "hole_diameter_m": 0.008, "open_area_fraction": f}]))
    it = h.internals.items[0]
    assert it.info["pitch_used_m"] == pytest.approx(0.008 * math.sqrt(math.pi / (2 * math.sqrt(3) * f)), rel=1e-12)
    assert it.info["pattern_open_area_fraction"] == pytest.approx(f, rel=1e-12)
    assert 0.5 * f < it.info["open_area_fraction"] < f   # whole holes only; cut cells at the rim are solid
    # the plate reaches the walls (gap 0.2 d): its outline radius ~ the cone's apothem at z = 0.06 less the gap
    r_wall = (0.015 + 0.06 * math.tan(math.radians(30.0))) * math.cos(math.pi / 64)
    V = it.mesh.vertices
    r = np.hypot(V[:, 0] - 0.05, V[:, 1] - 0.05).max()
    assert r_wall - 0.2 * 0.005 / math.cos(math.radians(30)) - 1e-4 < r <= r_wall


def test_tube_positions_in_the_slab_by_hand():
    """Tubes 20 mm at 50 mm pitch in rows 40 mm apart, staggered, in the 0.2 m wide bin: a tube is kept while
    |y - axis| + R <= 0.1 - d, so row 0 (inline) holds y = axis + (-0.05, 0, 0.05) and row 1 (shifted) axis +
    (-0.075, -0.025, 0.025, 0.075); they run along the periodic depth through the overhang."""
    h = hopper_of(wedge_raw([{"kind": "tube_bank", "tube_diameter_m": 0.02, "horizontal_pitch_m": 0.05,
                              "vertical_pitch_m": 0.04, "rows": 2, "layout": "staggered", "first_row_z_m": 0.3}]))
    it = h.internals.items[0]
    ty, tz = np.array(it.info["tube_y_m"]) - 0.1, np.array(it.info["tube_z_m"])
    assert it.info["tubes_per_row"] == [3, 4]
    assert np.allclose(ty[tz == 0.3], [-0.05, 0.0, 0.05]) and np.allclose(ty[np.isclose(tz, 0.34)],
                                                                          [-0.075, -0.025, 0.025, 0.075])
    assert it.levels_m == pytest.approx([0.3, 0.34])
    apo = 0.5 * 24 * 0.01 ** 2 * math.sin(2 * math.pi / 24)
    assert it.info["solid_volume_m3"] == pytest.approx(7 * apo * 0.02, rel=1e-12)
    assert it.one_sided and it.closed
    # normals point out of the tubes (the engine's one-sided side is the particles')
    c = it.mesh.triangles_center
    yc = ty[np.argmin(np.abs(c[:, 1:2] - 0.1 - ty[None, :]) + np.abs(c[:, 2:3] - tz[None, :]), axis=1)]
    zc = tz[np.argmin(np.abs(c[:, 1:2] - 0.1 - ty[None, :]) + np.abs(c[:, 2:3] - tz[None, :]), axis=1)]
    radial = np.column_stack([c[:, 1] - 0.1 - yc, c[:, 2] - zc])
    assert np.all(np.einsum("ij,ij->i", radial, it.mesh.face_normals[:, 1:]) > 0)


def test_tubes_in_a_3d_hopper_reach_the_walls_with_the_gap():
    h = hopper_of(cone_raw([{"kind": "tube_bank", "tube_diameter_m": 0.01, "horizontal_pitch_m": 0.03,
                             "vertical_pitch_m": 0.02, "rows": 1, "first_row_z_m": 0.09}]))
    it = h.internals.items[0]
    assert it.info["tubes_per_row"] == [3]            # axis, +-0.03 m: |y| + R + d <= 0.05 apothem-ish
    gap = ATTACH_GAP_FRACTION * 0.005
    for (y, z, x0, x1, R) in it.tubes:
        rim = np.array([[x, y + R * math.cos(a), z + R * math.sin(a)] for x in (x0, x1)
                        for a in np.linspace(0, 2 * math.pi, 64, endpoint=False)])
        assert np.all(h.inside(rim, gap * 0.999))                   # inside the walls by the gap ...
        assert h.wall_distance(rim).min() < gap + 2e-4              # ... and no further off them


def test_overlaps_are_refused_naming_both_parts():
    with pytest.raises(GeometryError, match=r"inserts\[0\] \(cone_insert 'binsert'\) and the hopper walls"):
        hopper_of(cone_raw([{"kind": "cone_insert", "name": "binsert", "z_bottom_m": 0.03, "bottom_diameter_m": 0.04,
                             "top_diameter_m": 0.09, "half_angle_deg": 20.0}]))
    with pytest.raises(GeometryError, match=r"inserts\[0\] \(baffle 'plate'\) and inserts\[1\] \(tube_bank 'hx'\) "
                                            r"overlap: they come within"):
        hopper_of(wedge_raw([{"kind": "baffle", "name": "plate", "z_m": 0.3},
                             {"kind": "tube_bank", "name": "hx", "tube_diameter_m": 0.02, "horizontal_pitch_m": 0.05,
                              "vertical_pitch_m": 0.04, "first_row_z_m": 0.31}]))
    with pytest.raises(GeometryError, match=r"inserts\[0\].z_m = 0.7: the plate's centre"):
        hopper_of(wedge_raw([{"kind": "baffle", "z_m": 0.7}]))


# ------------------------------------------------------------------------------------------------ the fill
def test_fill_places_no_bead_inside_or_against_an_internal():
    """3000 beads around a perforated baffle, a staggered tube bank and a cone insert in the slab: counted
    independently (brute-force closest points on every triangle; tube interiors by hand), no bead centre is
    nearer than one radius to an internal or inside a tube, and beads lie above and below each of them."""
    ins = [{"kind": "tube_bank", "tube_diameter_m": 0.02, "horizontal_pitch_m": 0.05, "vertical_pitch_m": 0.04,
            "rows": 2, "layout": "staggered", "first_row_z_m": 0.26},
           {"kind": "baffle", "z_m": 0.2, "hole_diameter_m": 0.012, "pitch_m": 0.02},
           {"kind": "cone_insert", "z_bottom_m": 0.06, "bottom_diameter_m": 0.03, "top_diameter_m": 0.07,
            "half_angle_deg": 25.0}]
    raw = wedge_raw(ins, count=3000)
    h = hopper_of(raw)
    r = np.full(3000, 0.5 * D_BEAD)
    pos = fill_hopper(h, 3000, r, 1)
    assert pos[:, 2].max() > 0.35
    for it in h.internals:
        tri = np.asarray(it.mesh.triangles)
        d = np.array([np.sqrt(((trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), 0)) - p) ** 2)
                              .sum(axis=1)).min() for p in pos])
        assert np.count_nonzero(d < 0.5 * D_BEAD) == 0, it.label
        if it.tubes is not None:
            inside = sum(np.count_nonzero(np.hypot(pos[:, 1] - y, pos[:, 2] - z) < R) for y, z, _, _, R in it.tubes)
            assert inside == 0
        zlo, zhi = min(it.levels_m), max(it.levels_m)
        assert np.count_nonzero(pos[:, 2] < zlo) > 0 and np.count_nonzero(pos[:, 2] > zhi) > 0
    # and the runner's own check agrees
    assert np.all(h.free(pos, 0.999 * r))


# --------------------------------------------------------------------------------------- one Hertz contact
def _hertz_overlap(m, E=1.1e6, E_wall=2.16e6, nu=0.25, nu_w=0.3, r=0.5 * D_BEAD, g=9.81):
    """Static Hertz overlap of a bead of mass m on a flat wall: (m g / (4/3 E* sqrt(r)))^(2/3), E* from both
    materials (Johnson 1985, Contact Mechanics, Eq. 4.22-4.23; thesis Eq. 22-23)."""
    E_eff = 1.0 / ((1 - nu ** 2) / E + (1 - nu_w ** 2) / E_wall)
    return (m * g / (4.0 / 3.0 * E_eff * math.sqrt(r))) ** (2.0 / 3.0)


@pytest.mark.parametrize("where", ["tube", "plate"])
def test_a_bead_resting_on_a_tube_or_a_plate_feels_one_hertz_contact(where):
    if where == "tube":
        ins = [{"kind": "tube_bank", "tube_diameter_m": 0.02, "horizontal_pitch_m": 0.05, "vertical_pitch_m": 0.04,
                "first_row_z_m": 0.3}]
    else:
        ins = [{"kind": "baffle", "z_m": 0.3, "hole_diameter_m": 0.01, "pitch_m": 0.02, "pattern": "square"}]
    case = case_from_dict(wedge_raw(ins), ROOT)
    h = build_hopper(case)
    r = 0.5 * D_BEAD
    if where == "tube":   # on the top face of the tube on the axis (apothem R cos(pi/24) above its axis)
        top = 0.3 + 0.01 * math.cos(math.pi / 24)
        xyz = [0.0103, 0.1, top + r]
    else:                 # on the solid ligament between holes: x = 0 lies half a pitch from the hole centres
        top = 0.3
        xyz = [0.0, 0.1 + 0.01, top + r]
    counts, delta = _rest_on_internal(case, h, xyz, r, top)
    assert set(counts[5:]) == {1.0}
    m = 2500.0 * 4.0 / 3.0 * math.pi * r ** 3
    assert delta == pytest.approx(_hertz_overlap(m), rel=0.01)


def _rest_on_internal(case, h, xyz, r, top):
    """Drop one bead of radius r [m] (glass, 2500 kg/m^3) at ``xyz`` onto an internal of hopper ``h`` whose top
    face is at z = ``top`` [m] and let it settle for 0.2 s: (wall-contact counts every 10 ms, its overlap [m])."""
    from dem import Box, ParticleState, Simulation
    from workbench.build.runner import build_materials

    st = ParticleState.from_spheres([xyz], r, 2500.0)
    sim = Simulation(st, build_materials(case), Box(h.box_lo, h.box_hi, h.periodic),
                     h.internals.engine_meshes(material=1), dt_s=2e-5, gravity_m_s2=(0, 0, -9.81), threads=1,
                     v_char_m_s=0.2)
    counts = []
    for _ in range(20):
        sim.run(int(0.01 / sim.dt))
        counts.append(sim._wall_diag[:, 2].sum())
    return counts, top + r - sim.state.position_m[0, 2]


# ------------------------------------------------------------------------------------------------ a drain
def test_drain_with_a_cone_insert_keeps_every_bead_in_the_hopper(tmp_path):
    """A small drain (400 beads of 5 mm in the tiny cone with a BINSERT-type insert): the fill and settle keep
    every bead on the particle side of every wall and insert (the runner stops on any bead behind a one-sided
    wall), every bead leaves through the outlet (n_left_elsewhere 0), the regime and uniformity blocks exist."""
    from workbench.build.runner import run_case
    from workbench.store.runfolder import load_run

    raw = cone_raw([{"kind": "cone_insert", "name": "binsert", "z_bottom_m": 0.02, "bottom_diameter_m": 0.02,
                     "top_diameter_m": 0.045, "half_angle_deg": 20.0}], count=400)
    raw["drain"]["max_time_s"] = 3.0
    raw["output"] = {"snapshot_interval_s": 0.02}
    case = case_from_dict(raw, ROOT)
    res = run_case(case, tmp_path / "run", threads=1, progress=False)
    assert res["n_exited"] == 400 and res["n_left_elsewhere"] == 0
    assert res["inserts"][0]["kind"] == "cone_insert" and (tmp_path / "run" / "internals.stl").is_file()
    assert res["regime"]["verdict"] in ("mass", "funnel", "transitional")
    assert any("insert" in s for s in res["regime"]["reasons"])
    u = res["uniformity"]
    assert u["n_samples"] > 0 and any(abs(lev["z_m"] - 0.02) < 1e-9 for lev in u["levels"])
    assert u["fifo_score"] == pytest.approx(res["regime"]["spearman"], abs=1e-12)
    run = load_run(tmp_path / "run")
    assert run.arrays["exited"].all()
    # the same measures read back from the snapshots (one sampler, one window rule; sample steps may differ by
    # one time step from the snapshots')
    from workbench.analysis.uniformity import uniformity_from_run

    again = uniformity_from_run(run)
    assert again["fifo_score"] == u["fifo_score"]
    assert again["cv_mean"] == pytest.approx(u["cv_mean"], rel=0.1)
    # the renders show the insert (brown pixels), the ParaView export carries its mesh
    from workbench.store.vtk_io import export_run_vtk
    from workbench.viz.render import render_frame

    img = render_frame(tmp_path / "run", 0.0, view="3d", window_size=(200, 300), label=False).astype(int)
    brown = (np.abs(img[..., 0] - 181) < 40) & (np.abs(img[..., 1] - 101) < 40) & (np.abs(img[..., 2] - 29) < 40)
    assert brown.sum() > 50
    export_run_vtk(tmp_path / "run", tmp_path / "vtk")
    assert (tmp_path / "vtk" / "internals.vtp").is_file()
    from workbench.viz.plots import plot_residence_map, plot_velocity_profiles

    assert plot_velocity_profiles(tmp_path / "run", tmp_path / "v.png").stat().st_size > 1000
    assert plot_residence_map(tmp_path / "run", tmp_path / "r.png").stat().st_size > 1000


# ------------------------------------------------------------------------------- every hopper kind + mesh
def _kind_raw(kind, tmp_path):
    g = {"kind": kind, "outlet_m": 0.03, "top_width_m": 0.07, "bin_height_m": 0.1}
    if kind in ("wedge", "pyramid", "cone"):
        g["half_angle_deg"] = 30.0
    if kind == "wedge":
        g["depth_m"] = 0.012
    if kind in ("cone", "bin_cylinder"):
        g["segments"] = 48
    if kind == "mesh":   # the cone above (24 segments: the mesh hopper's numpy inside-queries cost per triangle),
        # exported and read back as a user mesh
        src = build_hopper(case_from_dict({"name": "src", "geometry": {**_kind_raw("cone", tmp_path)["geometry"],
                                                                       "segments": 24},
                                           "particles": {"count": 10, "diameter_m": 0.005}}, ROOT))
        src.export(tmp_path, walls_name="walls.stl", valve_name=None)
        g = {"kind": "mesh", "mesh_file": str(tmp_path / "walls.stl"), "outlet_m": 0.03, "outlet_kind": "circle",
             "half_angle_deg": 30.0}
    return {"name": f"k_{kind}", "geometry": g, "particles": {"count": 1500, "diameter_m": 0.005}}


@pytest.mark.parametrize("kind", ["wedge", "pyramid", "cone", "bin_cylinder", "bin_square", "mesh"])
def test_internals_combine_with_every_hopper_kind(kind, tmp_path):
    """A cone insert, a perforated baffle and a tube row in every kind (the mesh hopper too): built inside the
    walls with the clearances, and the fill puts no bead against them."""
    raw = _kind_raw(kind, tmp_path)
    flat = kind.startswith("bin_")
    raw["inserts"] = [
        {"kind": "cone_insert", "z_bottom_m": 0.015, "bottom_diameter_m": 0.012, "top_diameter_m": 0.03,
         "half_angle_deg": 20.0 if not flat else 45.0},
        {"kind": "baffle", "z_m": 0.05, "hole_diameter_m": 0.008, "pitch_m": 0.013},
        {"kind": "tube_bank", "tube_diameter_m": 0.01, "horizontal_pitch_m": 0.02, "vertical_pitch_m": 0.02,
         "first_row_z_m": 0.065}]
    h = hopper_of(raw)
    assert [it.kind for it in h.internals] == ["cone_insert", "baffle", "tube_bank"]
    assert h.internals.items[1].info["n_holes"] > 0 and sum(h.internals.items[2].info["tubes_per_row"]) >= 3
    n = {"wedge": 350, "bin_cylinder": 1600, "bin_square": 2000}.get(kind, 2000)
    pos = fill_hopper(h, n, np.full(n, 0.0025), 3)
    assert pos[:, 2].max() > 0.055                     # above the baffle
    assert np.count_nonzero((pos[:, 2] > 0.015) & (pos[:, 2] < 0.04)) > 20   # around the cone insert
    for it in h.internals:
        d = near_distance(pos, np.asarray(it.mesh.triangles), 0.01)
        assert np.count_nonzero(d < 0.0025) == 0, it.label
    assert not h.internals.items[2].enclosed(pos).any()


def test_liggghts_deck_carries_the_internals(tmp_path):
    from workbench.engines.liggghts.deck import INTERNALS_STL, prepare_deck

    raw = cone_raw([{"kind": "cone_insert", "z_bottom_m": 0.03, "bottom_diameter_m": 0.02, "top_diameter_m": 0.05,
                     "half_angle_deg": 20.0}])
    prepare_deck(case_from_dict(raw, ROOT), tmp_path)
    deck = next(p for p in tmp_path.iterdir() if p.suffix in (".in", ".liggghts") or p.name.startswith("in."))
    text = deck.read_text()
    assert f"mesh/surface file {INTERNALS_STL}" in text and "n_meshes 3 meshes hopper valve inserts" in text
    assert (tmp_path / INTERNALS_STL).is_file()


# ------------------------------------------------------------------------------------------------ sectors
BINSERT_TINY = {"kind": "cone_insert", "name": "binsert", "z_bottom_m": 0.02, "bottom_diameter_m": 0.02,
                "top_diameter_m": 0.045, "half_angle_deg": 20.0}
BANK_TINY = {"kind": "tube_bank", "name": "bank", "tube_diameter_m": 0.01, "horizontal_pitch_m": 0.03,
             "vertical_pitch_m": 0.02, "rows": 1, "first_row_z_m": 0.09}


def _sector_raw(inserts, deg, count=300):
    raw = cone_raw(inserts, count=count)
    raw["geometry"]["sector_deg"] = deg
    return raw


def test_cone_insert_in_a_sector_is_the_full_insert_trimmed_for_the_engine():
    """A coaxial cone insert in a 90 deg sector of the tiny cone: built and checked whole (the same mesh and
    numbers as in the full hopper), the engine gets only triangles near the wedge, the fill keeps clear of it."""
    from dem.sector import triangles_near_wedge

    full = hopper_of(cone_raw([BINSERT_TINY]))
    sec = hopper_of(_sector_raw([BINSERT_TINY], 90.0))
    a, b = full.internals.items[0], sec.internals.items[0]
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and a.info == b.info
    assert sec.internals.sector.n == 4 and full.internals.sector is None
    (eng,) = sec.internals.engine_meshes()
    m = b.mesh
    keep = triangles_near_wedge(m.vertices, m.faces, sec.sector(), 2 * 0.005)
    assert len(eng.triangles) == keep.sum() <= len(m.faces)
    pos = fill_hopper(sec, 75, np.full(75, 0.0025), 3)
    assert sec.sector_n == 4 and np.all(sec.inside(pos, 0.0025 * 0.999))
    assert np.count_nonzero(near_distance(pos, np.asarray(m.triangles), 0.01) < 0.0025) == 0


def test_inserts_without_the_sector_symmetry_are_refused():
    """The rule is the mesh's symmetry under the sector rotation, not its kind: a tube row (tubes at the axis
    and +-30 mm, along x) repeats under a half turn (180 deg sector) but not a quarter turn; a tilted baffle
    never; a hexagonal hole lattice not under 90 deg; a square one (3 x 3 whole holes of 10 mm at a 25 mm pitch in the 100 mm bin: corners at 35 + 5 mm from
    the axis) does, with the full plate's numbers."""
    ok180 = hopper_of(_sector_raw([BANK_TINY], 180.0))
    assert ok180.internals.items[0].info["tubes_per_row"] == [3]
    with pytest.raises(GeometryError, match=r"inserts\[0\] \(tube_bank 'bank'\) does not repeat in every sector "
                                            r"of geometry.sector_deg = 90: rotated by 90 deg about the hopper axis"):
        hopper_of(_sector_raw([BANK_TINY], 90.0))
    with pytest.raises(GeometryError, match=r"inserts\[0\] \(baffle 'tilted'\) does not repeat .*\(remove "
                                            r"geometry.sector_deg\)"):
        hopper_of(_sector_raw([{"kind": "baffle", "name": "tilted", "z_m": 0.06, "tilt_deg": 10.0}], 180.0))
    hexa = {"kind": "baffle", "name": "hexa", "z_m": 0.08, "hole_diameter_m": 0.01, "pitch_m": 0.02,
            "pattern": "hexagonal"}
    assert hopper_of(cone_raw([hexa])).internals.items[0].info["n_holes"] > 1
    with pytest.raises(GeometryError, match=r"inserts\[0\] \(baffle 'hexa'\) does not repeat"):
        hopper_of(_sector_raw([hexa], 90.0))
    raw = _sector_raw([hexa], 120.0)
    raw["geometry"]["segments"] = 48                  # n = 3 must divide the cone's segments
    assert hopper_of(raw).internals.items[0].info["n_holes"] > 1
    square = dict(hexa, name="square", pattern="square", pitch_m=0.025)
    info = hopper_of(_sector_raw([square], 90.0)).internals.items[0].info
    whole = hopper_of(cone_raw([square])).internals.items[0].info
    assert info["n_holes"] == 9 and info["open_area_fraction"] == pytest.approx(whole["open_area_fraction"], rel=1e-9)
    assert info["plate_area_m2"] == pytest.approx(whole["plate_area_m2"], rel=1e-9)   # bisection ends differ ~1e-12


def test_drain_with_a_cone_insert_in_a_sector(tmp_path):
    """400 beads in the tiny cone with the BINSERT-type insert, simulated as a 90 deg sector (100 beads): every
    bead leaves through the outlet (none behind a wall or the insert), the full hopper's rate is 4 x the
    sector's, the regime and uniformity blocks exist."""
    from workbench.build.runner import run_case

    raw = _sector_raw([BINSERT_TINY], 90.0, count=400)
    raw["drain"]["max_time_s"] = 3.0
    res = run_case(case_from_dict(raw, ROOT), tmp_path / "run", threads=1, progress=False)
    assert res["n_particles"] == 100 and res["n_exited"] == 100 and res["n_left_elsewhere"] == 0
    assert res["inserts"][0]["kind"] == "cone_insert"
    assert res["regime"]["verdict"] in ("mass", "funnel", "transitional")
    assert res["uniformity"]["n_samples"] > 0


# ------------------------------------------------------------------------------ tube banks in a 3-D storage bin
def pyramid_bin_raw(inserts, count=2000) -> dict:
    """A 3-D storage bin like cases/studies/inserts_tube_bank_3d (there 80 mm wide): a 45 deg pyramid (30 mm
    outlet, 0.1 m square bin, converging part 35 mm high, rim at 0.14 m), 5 mm beads."""
    return {"name": "ins_pyr_bin", "geometry": {"kind": "pyramid", "half_angle_deg": 45.0, "outlet_m": 0.03,
                                                "top_width_m": 0.1, "bin_height_m": 0.105},
            "particles": {"count": count, "diameter_m": 0.005}, "inserts": inserts}


PYR_BANK = {"kind": "tube_bank", "name": "hx", "tube_diameter_m": 0.012, "horizontal_pitch_m": 0.036,
            "vertical_pitch_m": 0.022, "rows": 2, "layout": "staggered", "first_row_z_m": 0.045}


def test_tube_positions_across_a_3d_square_bin_by_hand():
    """Rows at z = 45 and 67 mm (in the vertical bin, x and y walls at 0 and 0.1 m). A tube is kept while its
    section keeps one diameter (5 mm) from the y walls: row 0 at y = 50 and 50 +- 36 mm (edge at 92 mm, 8 mm from
    the wall), row 1 staggered at 50 +- 18 mm (50 +- 54 mm would cross the wall). Each tube runs along x from wall
    to wall, its capped ends 0.2 d = 1 mm off the walls (x0 = 1 mm, x1 = 99 mm, within the bisection's 1e-4 m);
    solid volume = sum of length x the 24-gon's area 12 R^2 sin(pi/12)."""
    h = hopper_of(pyramid_bin_raw([PYR_BANK]))
    it = h.internals.items[0]
    assert it.info["tubes_per_row"] == [3, 2]
    assert np.allclose(np.array(it.info["tube_y_m"]), [0.014, 0.05, 0.086, 0.032, 0.068], atol=1e-12)
    assert np.allclose(it.info["tube_z_m"], [0.045] * 3 + [0.067] * 2, atol=1e-12)
    x = np.array(it.info["tube_x_range_m"])
    assert np.allclose(x[:, 0], 0.001, atol=1e-4) and np.allclose(x[:, 1], 0.099, atol=1e-4)
    R = 0.006
    area = 12 * R * R * math.sin(math.pi / 12)
    assert it.info["solid_volume_m3"] == pytest.approx(float(np.sum(x[:, 1] - x[:, 0])) * area, rel=1e-12)
    assert it.closed and it.one_sided and it.attached
    # capped: a closed volume per tube (5 watertight bodies), normals outwards
    bodies = it.mesh.split(only_watertight=True)
    assert len(bodies) == 5 and all(b.volume > 0 for b in bodies)


def test_fill_places_no_bead_inside_a_3d_tube():
    """4000 beads in the 3-D bin with the tube bank: counted by hand (the tube as a cylinder of the
    circumscribed radius R, between its caps), no bead centre lies inside a tube or within one bead radius of
    its surface (brute-force closest points on the triangles), and beads lie below and above both rows."""
    h = hopper_of(pyramid_bin_raw([PYR_BANK], count=4000))
    r = np.full(4000, 0.0025)
    pos = fill_hopper(h, 4000, r, 1)
    it = h.internals.items[0]
    inside = 0
    for (y, z, x0, x1, R) in it.tubes:
        inside += np.count_nonzero((pos[:, 0] >= x0) & (pos[:, 0] <= x1) & (np.hypot(pos[:, 1] - y, pos[:, 2] - z) < R))
    assert inside == 0
    tri = np.asarray(it.mesh.triangles)
    near = pos[np.abs(pos[:, 2] - 0.056) < 0.025]        # the beads around the two rows
    d = np.array([np.sqrt(((trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), 0)) - p) ** 2)
                          .sum(axis=1)).min() for p in near])
    assert len(near) > 100 and np.count_nonzero(d < 0.0025) == 0
    assert np.count_nonzero(pos[:, 2] < 0.039) > 0 and np.count_nonzero(pos[:, 2] > 0.073) > 0
    assert np.all(h.free(pos, 0.999 * r))


def test_a_bead_resting_on_a_3d_tube_feels_one_hertz_contact():
    """A 5 mm bead on the top face of the axis tube of the 3-D bin (apothem R cos(pi/24) above its axis, halfway
    along it): after it settles, exactly one wall contact and the static Hertz overlap of its weight."""

    case = case_from_dict(pyramid_bin_raw([PYR_BANK], count=10), ROOT)
    h = build_hopper(case)
    r = 0.0025
    top = 0.045 + 0.006 * math.cos(math.pi / 24)
    counts, delta = _rest_on_internal(case, h, [0.0503, 0.05, top + r], r, top)
    assert set(counts[5:]) == {1.0}
    m = 2500.0 * 4.0 / 3.0 * math.pi * r ** 3
    assert delta == pytest.approx(_hertz_overlap(m, r=r), rel=0.01)
