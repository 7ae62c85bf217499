"""The "without -> with insert" comparison page (issue 17): two synthetic run folders whose result.json hold
hand-chosen numbers; every number on the page must be the one in its result.json (no recomputation), the
rate change is worked out by hand here, and mismatched pairs are refused with the run named."""
from __future__ import annotations

import argparse
import html
import re

import pytest

from workbench.analysis.comparison import insert_pair, pair_values
from workbench.store.runfolder import write_json_atomic
from workbench.viz import report

CASE = {"name": "funnel_cone", "seed": 1, "geometry": {"kind": "cone", "half_angle_deg": 35.0, "outlet_m": 0.03},
        "particles": {"count": 4000, "diameter_m": 0.005}}
BAFFLE = {"kind": "baffle", "name": "baffle", "z_m": 0.045, "hole_diameter_m": 0.025, "open_area_fraction": 0.365}


def _result(name, *, rate, ci, verdict, spearman, ratio, mfi, cv, cv_max, slow, never, fifo, spread, levels,
            inserts=None, seed=1):
    case = dict(CASE, name=name, seed=seed)
    if inserts:
        case["inserts"] = inserts
    r = {"case": case, "case_name": name, "case_hash": f"{abs(hash(name)) % 16**8:08x}", "n_particles": 4000,
         "n_exited": 3600, "stop_reason": "empty",
         "dem_rate": {"rate_kg_s": rate, "ci95_kg_s": ci, "method": "fit"},
         "regime": {"verdict": verdict, "spearman": spearman, "wall_core_ratio": ratio, "mass_flow_index": mfi,
                    "fraction_exited": 0.9},
         "uniformity": {"cv_mean": cv, "cv_max": cv_max, "slow_fraction": slow, "never_exited_fraction": never,
                        "fifo_score": fifo, "residence_spread": spread,
                        "levels": [{"z_m": z, "cv": c} for z, c in levels]}}
    if inserts:
        r["inserts"] = inserts
    return r


WITHOUT = dict(rate=0.2091, ci=[0.2071, 0.2111], verdict="funnel", spearman=0.7213, ratio=3.842, mfi=0.2481,
               cv=0.4137, cv_max=0.6622, slow=0.1875, never=0.0125, fifo=0.7213, spread=1.5814,
               levels=[(0.0085, 0.5121), (0.0425, 0.3311)])
WITH = dict(rate=0.1915, ci=[0.1897, 0.1933], verdict="mass", spearman=0.9132, ratio=1.174, mfi=0.6317,
            cv=0.1742, cv_max=0.2936, slow=0.0412, never=0.0018, fifo=0.9132, spread=0.8421,
            levels=[(0.0085, 0.2231), (0.045, 0.1207)])


@pytest.fixture
def pair_dirs(tmp_path):
    a, b = tmp_path / "without", tmp_path / "with"
    for d, name, kw, ins in ((a, "funnel_cone", WITHOUT, None), (b, "cone_baffle", WITH, [BAFFLE])):
        d.mkdir()
        write_json_atomic(d / "result.json", _result(name, inserts=ins, **kw))
    return a, b


def _cells(page: str) -> dict:
    """quantity -> (without cell, with cell, change cell) from the page's side-by-side table."""
    out = {}
    for row in re.findall(r"<tr>(.*?)</tr>", page, flags=re.S):
        cells = [html.unescape(re.sub(r"<[^>]+>", "", c)) for c in re.findall(r"<td[^>]*>(.*?)</td>", row, re.S)]
        if len(cells) == 4:
            out[cells[0]] = tuple(cells[1:])
    return out


def test_pair_values_are_the_result_json_numbers(pair_dirs):
    for kw in (WITHOUT, WITH):
        v = pair_values(_result("x", **kw))
        assert v["rate_kg_s"] == kw["rate"] and v["verdict"] == kw["verdict"]
        assert (v["cv_mean"], v["cv_max"], v["slow_fraction"], v["never_exited_fraction"], v["fifo_score"],
                v["residence_spread"]) == (kw["cv"], kw["cv_max"], kw["slow"], kw["never"], kw["fifo"], kw["spread"])
        assert (v["spearman"], v["wall_core_ratio"], v["mass_flow_index"]) == (kw["spearman"], kw["ratio"], kw["mfi"])
        assert v["levels"] == kw["levels"]


def test_page_shows_both_runs_side_by_side(pair_dirs, tmp_path):
    a, b = pair_dirs
    page = report.build_insert_pair_page(a, b, tmp_path / "page")
    assert page["html"] == tmp_path / "page" / report.PAIR_PAGE_NAME
    text = page["html"].read_text()
    cells = _cells(text)
    assert cells["Flow regime verdict"] == ("funnel", "mass", "funnel -> mass")
    # the rate with the run's own 95 % interval [lo, hi] (symmetric: printed as +- half width); change by hand:
    # (0.1915 - 0.2091) / 0.2091 = -8.417 % (the lab's -8 %, thesis Fig. 44)
    assert cells["DEM discharge rate [kg/s]"] == ("0.2091 ± 0.0020 kg/s", "0.1915 ± 0.0018 kg/s", "-8.4%")
    assert cells["Velocity CV across the sections (mean over levels)"] == ("0.414", "0.174", "-0.240")
    assert cells["Velocity CV, worst level"] == ("0.662", "0.294", "-0.369")
    assert cells["Stagnant fraction (beads < 10 % of their band's mean speed)"] == ("0.188", "0.041", "-0.146")
    assert cells["Stagnant fraction (beads that never left)"] == ("0.013", "0.002", "-0.011")
    assert cells["FIFO score (uniformity block)"] == ("0.721", "0.913", "+0.192")
    assert cells["Residence-time spread (t90 - t10) / mean"] == ("1.581", "0.842", "-0.739")
    assert cells["Wall/core residence-time ratio"] == ("3.84", "1.17", "-2.668")
    assert cells["Beads discharged"] == ("90.0%", "90.0%", "+0.0 points")
    # per-section CVs of both runs, the insert listed, no residence maps in these folders (said so)
    assert "0.0450" in text and "0.121" in text and "0.512" in text
    assert "baffle 'baffle'" in html.unescape(text) and "hole_diameter_m = 0.025" in text
    assert text.count("no residence_map.png") == 2
    assert "also differ" not in text          # same case apart from names and inserts


def test_case_differences_are_listed(tmp_path):
    wo, wi = _result("a", **WITHOUT), _result("b", inserts=[BAFFLE], seed=2, **WITH)
    pair = insert_pair(wo, wi)
    assert pair["differences"] == ["seed"]


def test_mismatched_pairs_are_refused():
    wo, wi = _result("funnel_cone", **WITHOUT), _result("cone_baffle", inserts=[BAFFLE], **WITH)
    with pytest.raises(ValueError, match="without-insert run 'cone_baffle': it has inserts \\(baffle\\)"):
        insert_pair(wi, wi)
    with pytest.raises(ValueError, match="with-insert run 'funnel_cone': its case has no \\[\\[inserts\\]\\]"):
        insert_pair(wo, wo)


def test_a_without_run_with_some_of_the_inserts_compares_the_added_ones():
    """Tubes without -> tubes with an insert below them (issue 17, the storage bin): the page is about the added
    insert; a without-run with an insert the with-run lacks, or with all of them and no more, is refused."""
    tubes = {"kind": "tube_bank", "name": "hx", "tube_diameter_m": 0.012}
    cone = {"kind": "cone_insert", "name": "binsert", "z_bottom_m": 0.025}
    wo, wi = _result("bin_tubes", inserts=[tubes], **WITHOUT), _result("bin_tubes_insert", inserts=[tubes, cone], **WITH)
    pair = insert_pair(wo, wi)
    assert pair["inserts"] == [cone] and pair["common_inserts"] == [tubes]
    assert pair["summary"].startswith("With cone_insert 'binsert' (added to tube_bank 'hx'): verdict funnel -> mass")
    other = _result("bin_baffle", inserts=[BAFFLE], **WITHOUT)
    with pytest.raises(ValueError, match="without-insert run 'bin_baffle': it has inserts \\(baffle\\); allowed: "
                                         "a run whose case has no \\[\\[inserts\\]\\], or only some"):
        insert_pair(other, wi)
    with pytest.raises(ValueError, match="without-insert run 'bin_tubes_insert': it has inserts \\(hx, binsert\\)"):
        insert_pair(wi, wi)


def test_cli_without_option(pair_dirs, capsys):
    from workbench.cli import compare

    a, b = pair_dirs
    p = argparse.ArgumentParser()
    compare.configure_parser(p)
    assert compare.run(p.parse_args([str(b), "--without", str(a)])) == 0
    out = capsys.readouterr().out
    assert "With baffle 'baffle': verdict funnel -> mass" in out and "(-8.4%)" in out
    assert (b / report.PAIR_PAGE_NAME).is_file()
    with pytest.raises(FileNotFoundError, match="--without .*no result.json"):
        compare.run(p.parse_args([str(b), "--without", str(b.parent / "nothing")]))
