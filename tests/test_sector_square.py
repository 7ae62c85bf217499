"""Angled-periodic sectors of square hoppers (``pyramid``, ``bin_square``; issue 18 item 4, issue 16 item 6).

A square cross-section has 4-fold rotational symmetry about the hopper axis (W/2, W/2), so a 180 deg (n = 2) or
90 deg (n = 4) sector with rotational periodic images (dem.sector) is exact for it, as for a cone whose
tessellation repeats every sector; any other angle is refused. The walls and valve must map onto themselves
under the sector rotation (the helper that checks the inserts does this for the hopper too); the fill puts
count/n beads inside the sector; rates are reported for the full hopper (x n); the LIGGGHTS export is the full
hopper. The drain accuracy against the full pyramid (3 seeds) is measured by benchmarks/sector_accuracy.py
(``--geometries pyramid18 --n 2,4``); here a smoke drain and a one-seed comparison with a tolerance from that
measured seed scatter.
"""
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent.parent
R = 0.0025  # m, bead radius of the small cases


def _case(kind="pyramid", sector_deg=None, count=600, **geo):
    """A small square hopper: 18 deg walls (pyramid) or a flat-bottomed bin, 40 mm outlet (8 d of 5 mm beads:
    the quarter sector's outlet chord b sin(45 deg) = 5.7 d, above the 5 d at which a sector biases the rate)."""
    from workbench.case import case_from_dict

    g = {"kind": kind, "half_angle_deg": 18.0 if kind == "pyramid" else 90.0, "outlet_m": 0.04,
         "top_width_m": 0.1, "bin_height_m": 0.06 if kind == "pyramid" else 0.1}
    g.update(geo)
    if sector_deg is not None:
        g["sector_deg"] = sector_deg
    return case_from_dict({"name": f"sq_{kind}", "seed": 1, "geometry": g,
                           "particles": {"count": count, "diameter_m": 2 * R, "mu": 0.3, "mu_roll": 0.05},
                           "walls": {"mu": 0.3, "mu_roll": 0.05},
                           "contact": {"model": "hertz", "rolling": "cdt"},
                           "settle": {"max_time_s": 0.5, "min_time_s": 0.15, "ke_per_particle_j": 1e-8},
                           "drain": {"max_time_s": 4.0}, "output": {"mass_interval_s": 0.01},
                           "engine": {"threads": 1}})


@pytest.mark.parametrize("kind", ["pyramid", "bin_square"])
def test_square_sector_angles(kind):
    """geometry.sector_deg on a square hopper: 180 and 90 (and 360, the full hopper) are accepted; 120, 45, 72
    and a non-divisor (50) are refused naming the field, the value, the allowed values and why."""
    from workbench.case import CaseError

    for deg, n in ((180.0, 2), (90.0, 4), (360.0, 1)):
        c = _case(kind, deg)
        assert c.sector_count == n and c.sector_particles == 600 // n
    for deg in (120.0, 45.0, 72.0, 50.0):
        with pytest.raises(CaseError, match=rf"geometry.sector_deg = {deg!r} with geometry.kind = '{kind}': a square "
                                            r"hopper maps onto itself only under rotations by 90, 180 and 270 deg.*"
                                            r"allowed: sector_deg in \[180, 90\]"):
            _case(kind, deg)


def test_lab_pyramid_half_sector_loads():
    """The lab pyramid as built is simulated as one 180 deg sector (its case files): 26,700 beads of 53,400; its
    outlet chord (the whole 38.1 mm side, 5.4 d) draws no warning, while a quarter (3.85 d) warns of the measured
    rate bias."""
    from workbench.build.geometry import build_hopper
    from workbench.case import load_case

    lab = ROOT / "cases" / "lab" / "lab_pyramid_asbuilt_smooth.toml"
    half = load_case(lab)
    assert half.geometry["sector_deg"] == 180.0 and half.sector_particles == 26700
    assert load_case(ROOT / "cases" / "lab" / "lab_pyramid_asbuilt_rough.toml").sector_count == 2
    assert not build_hopper(half).warnings
    quarter = build_hopper(load_case(lab, overrides=["geometry.sector_deg=90"]))
    assert any("chord of the outlet rim is 3.85 particle diameters" in w for w in quarter.warnings)


@pytest.mark.parametrize("kind", ["pyramid", "bin_square"])
def test_square_walls_map_onto_themselves(kind):
    """The full hopper's walls and valve, rotated by 180 or 90 deg about the axis the Sector is built with
    (W/2, W/2), lie on themselves (sector_symmetry_defect: None, to 1e-3 d); rotated by 120 or 45 deg they do not
    (a corner lands centimetres off), and the walls check raises a GeometryError naming geometry.sector_deg."""
    from dem.sector import Sector
    from workbench.build.geometry import GeometryError, _check_walls_sector_symmetry, build_hopper
    from workbench.build.internals import sector_symmetry_defect

    full = build_hopper(_case(kind))
    assert tuple(full.axis_xy) == (0.05, 0.05)
    for deg in (180.0, 90.0):
        hop = build_hopper(_case(kind, deg))
        sec = hop.sector()
        assert sec.n == round(360 / deg) and sec.axis_xy_m == (0.05, 0.05)
        for mesh in (full.walls, full.valve):
            assert sector_symmetry_defect(mesh, sec, 1e-3 * 2 * R) is None
        # the valve and walls are cut the same way (the triangles within reach of the sector): every point of the
        # sector's share of the outlet lies on the cut valve
        rng = np.random.default_rng(3)
        pts = np.column_stack([rng.uniform(0.03, 0.07, (4000, 2)), np.zeros(4000)])
        pts = pts[sec.image_index(pts) == 0]
        from workbench.build.internals import near_distance

        assert len(pts) > 500 and np.all(near_distance(pts, np.asarray(hop.valve.triangles), 1e-3) < 1e-12)
        assert len(hop.walls.faces) <= len(full.walls.faces)
    for n in (3, 8):
        sec = Sector(n, (0.05, 0.05))
        dist, _ = sector_symmetry_defect(full.walls, sec, 1e-3 * 2 * R)
        assert dist > 1e-3   # m: far off the walls, not round-off
        with pytest.raises(GeometryError, match=rf"geometry.sector_deg = {360 / n!r}: the {kind} hopper's walls mesh "
                                                r"does not map onto itself"):
            _check_walls_sector_symmetry(kind, {"walls": full.walls, "valve": full.valve}, sec, 360 / n, 2 * R)


@pytest.mark.parametrize("kind,deg", [("pyramid", 180.0), ("pyramid", 90.0), ("bin_square", 180.0)])
def test_fill_places_count_over_n_in_a_square_sector(kind, deg):
    """The fill of a square sector: count/n beads, every one inside the sector (image index 0) and inside the
    walls a radius clear of them and of both cut planes, none overlapping a rotated image of another; the
    sector's volume (the square's w^2 / n at every height) is 1/n of the full hopper's."""
    from workbench.build.fill import fill_hopper
    from workbench.build.geometry import build_hopper

    n = round(360 / deg)
    case = _case(kind, deg, count=1200)
    full = build_hopper(_case(kind, count=1200))
    hop = build_hopper(case)
    assert hop.volume_m3 == pytest.approx(full.volume_m3 / n, rel=1e-12)
    r = np.full(case.sector_particles, R)
    pos = fill_hopper(hop, len(r), r, np.random.default_rng(1))
    assert len(pos) == 1200 // n
    sec = hop.sector()
    assert np.all(sec.image_index(pos) == 0)
    assert np.all(hop.inside(pos, R * 0.999))                      # walls and cut planes
    assert np.all(full.inside(pos, R * 0.999))                     # and inside the full hopper's walls
    images = np.concatenate([sec.rotate(pos, k) for k in range(n)])
    assert not cKDTree(images).query_pairs(2 * R * 0.999)


def test_export_liggghts_of_a_pyramid_sector_is_the_full_pyramid(tmp_path):
    """LIGGGHTS 3.8 has no angled periodic boundary: a half-pyramid case exports the full pyramid, and says so."""
    from workbench.engines.liggghts import prepare_deck

    info = prepare_deck(_case("pyramid", 180.0), tmp_path / "deck")
    assert info.n_particles == 600
    assert any("FULL hopper" in note and "no rotational" in note for note in info.notes)


def test_half_pyramid_drains_with_full_hopper_keys(tmp_path):
    """600 beads in a half pyramid (300 simulated) drain to empty through the runner: every bead leaves through
    the outlet, some cross the seam, result.json has the full hopper's rate (x 2) and particle count, no NaN."""
    import json

    from workbench.build.runner import run_case
    from workbench.store import runfolder

    run_case(_case("pyramid", 180.0), tmp_path / "h", threads=1, progress=False)
    data = json.loads((tmp_path / "h" / runfolder.RESULT_JSON).read_text())
    assert runfolder.find_nonfinite(data) is None
    assert data["n_particles"] == 300 and data["n_exited"] == 300 and data["n_left_elsewhere"] == 0
    assert data["full_hopper_n_particles"] == 600 and data["sector"]["sectors"] == 2
    assert data["sector"]["seam_crossings"] > 0
    assert data["full_hopper_mass_flow_rate_kg_s"] == pytest.approx(2 * data["mass_flow_rate_kg_s"], rel=1e-12)
    assert data["dem_rate"]["rate_kg_s"] == pytest.approx(data["full_hopper_mass_flow_rate_kg_s"])


@pytest.mark.slow
def test_half_pyramid_rate_matches_the_full_pyramid(tmp_path):
    """3,000 beads in the small 18 deg pyramid (benchmarks/sector_accuracy.py case ``pyramid18``), seed 1, drained
    to empty as the full pyramid and as a half (1,500 beads simulated): the half's full-hopper rate (x 2, the
    85% -> 15% load-cell slope as every run) within 8.5% of the full run's, and the same regime verdict. The
    tolerance is 3 standard deviations of a one-seed difference measured by that benchmark (6 seeds each,
    benchmarks/results/sector-accuracy-20261217-062226.md: relative seed scatter 1.6% full, 2.3% half, so
    hypot = 2.8%); over the 6 seeds the mean difference was -0.4% +- 1.2% (standard error)."""
    from workbench.build.runner import run_case

    full = run_case(_case("pyramid", count=3000), tmp_path / "full", threads=1, progress=False)
    half = run_case(_case("pyramid", 180.0, count=3000), tmp_path / "half", threads=1, progress=False)
    assert full["n_exited"] == 3000 and half["n_exited"] == 1500
    rel = half["full_hopper_mass_flow_rate_kg_s"] / full["full_hopper_mass_flow_rate_kg_s"] - 1.0
    assert abs(rel) <= 0.085, rel
    assert half["regime"]["verdict"] == full["regime"]["verdict"] == "mass"
