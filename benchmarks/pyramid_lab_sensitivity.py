"""One-at-a-time sensitivities of the lab pyramid's rate in 3-D, on a 3,000-bead stand-in (issue 18 item 5).

    python3 benchmarks/pyramid_lab_sensitivity.py [--seeds 2 --workers 2 --out /tmp/pyramid_lab_sensitivity]

The lab's 3-D pyramid as built (53,400 beads) costs ~1.5 h of CPU per drain as a half sector. Its rate does not
depend on the bed height (Beverloo; measured: the 3,000-bead pyramid ``pyramid_lab`` of
``benchmarks/sector_accuracy.py``, 18 deg, the lab's 38.1 mm outlet and materials, 0.14 m wide, drains at
0.96 kg/s, the 53,400-bead half sector x 2 at 1.00 kg/s), so the sensitivities are run on that stand-in: the base
(the lab-consistent set: mu_r 0.05 on every contact, steel walls mu 0.364, E softened to 1.1 / 2.16 MPa, dt 5e-5 s)
and one change at a time — sandpaper walls (mu 0.799), mu_r = mu (the thesis' choice: 0.122 between beads, the
wall's mu on walls), no rolling friction, E x 10 (dt 2e-5 s), sandpaper walls with mu_r = mu, and bead mu_r 0.2 and
0.3 (walls 0.364: how much rolling friction brings the rate down to the lab's). Each run is a
full drain to empty on one thread (``--workers`` processes at once); rate = the load-cell slope of the whole
pyramid. Prints and writes a Markdown report with the change against the base (mean over seeds, with the seeds'
standard error) and the rough / smooth ratio for both rolling settings (the lab: 1.18).
"""
from __future__ import annotations

import argparse
import math
import multiprocessing
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from _common import header, load_average, metadata, out_paths, table, timed_warmup, write_results  # noqa: E402

LAB_RATE_KG_S = {"smooth": 0.604, "rough": 0.712}  # thesis Table 9 (means of n = 6)
VARIANTS = {
    "base": {},
    "rough_walls": {"walls": {"mu": 0.799}},
    "mu_r_eq_mu": {"particles": {"mu_roll": 0.122}, "walls": {"mu_roll": 0.364}},
    "mu_r_0": {"particles": {"mu_roll": 0.0}, "walls": {"mu_roll": 0.0}},
    "E_x10": {"particles": {"youngs_modulus_pa": 1.1e7}, "walls": {"youngs_modulus_pa": 2.16e7},
              "time": {"dt_s": 2e-5}},
    "rough_walls_mu_r_eq_mu": {"particles": {"mu_roll": 0.122}, "walls": {"mu": 0.799, "mu_roll": 0.799}},
    # how much rolling friction the 3-D rate needs to come down to the lab's (beyond the zero-repose bound 0.05)
    "mu_r_02": {"particles": {"mu_roll": 0.2}, "walls": {"mu_roll": 0.364}},
    "mu_r_03": {"particles": {"mu_roll": 0.3}, "walls": {"mu_roll": 0.364}},
}


def make_variant(name: str, seed: int):
    """The stand-in's case dict with variant ``name`` applied."""
    import sector_accuracy as sa

    d = {"name": f"pyramid_lab_{name}_s{seed}", "seed": seed, **{k: dict(v) for k, v in sa.COMMON.items()},
         **{k: dict(v) for k, v in sa.BASE["pyramid_lab"].items()}}
    d["drain"] = {"max_time_s": 8.0, "stop_mass_fraction": 0.0}
    for section, values in VARIANTS[name].items():
        d.setdefault(section, {}).update(values)
    return d


def run_one(name: str, seed: int, out: str) -> dict:
    """One drain in this (worker) process; returns its row."""
    from workbench.build.runner import run_case
    from workbench.case import case_from_dict
    from workbench.store.runfolder import load_run
    from workbench.store.staging import RunFolderDone

    case = case_from_dict(make_variant(name, seed))
    folder = Path(out) / case.name
    try:  # a complete run folder of this very case (an earlier invocation) is reused
        res = run_case(case, folder, threads=1, progress=False, overwrite=False)
    except RunFolderDone:
        res = load_run(folder).result
    split = res["wall_time_split_s"]
    return {"variant": name, "seed": seed, "rate_kg_s": res["full_hopper_mass_flow_rate_kg_s"],
            "stderr_kg_s": res["full_hopper_mass_flow_rate_stderr_kg_s"],
            "verdict": (res.get("regime") or {}).get("verdict"), "stop": res["stop_reason"],
            "run_s": split["settle_s"] + split["drain_s"], "particles": res["n_particles"]}


def _mean_se(xs):
    if not xs:
        return None, None
    return statistics.fmean(xs), (statistics.stdev(xs) / math.sqrt(len(xs)) if len(xs) > 1 else None)


def summarise(runs: list[dict]) -> list[dict]:
    """Per variant: mean rate, its standard error over the seeds, the change against the base."""
    base, base_se = _mean_se([r["rate_kg_s"] for r in runs if r["variant"] == "base"])
    rows = []
    for name in VARIANTS:
        m, se = _mean_se([r["rate_kg_s"] for r in runs if r["variant"] == name])
        if m is None:
            continue
        rows.append({"variant": name, "overrides": "; ".join(f"{s}.{k} = {v:g}" for s, kv in VARIANTS[name].items()
                                                             for k, v in kv.items()) or "(lab-consistent set)",
                     "rate_kg_s": m, "se_kg_s": se,
                     "change_pct": None if base is None else 100.0 * (m / base - 1.0),
                     "verdicts": ",".join(str(r["verdict"]) for r in runs if r["variant"] == name),
                     "seeds": sum(r["variant"] == name for r in runs)})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2, help="drains run at once (one thread each)")
    ap.add_argument("--out", default="/tmp/pyramid_lab_sensitivity", help="folder for the run folders")
    a = ap.parse_args(argv)
    meta = metadata("pyramid_lab_sensitivity", False)
    t_start = time.perf_counter()
    meta["compile_s"] = timed_warmup()
    jobs = [(name, seed) for seed in range(1, a.seeds + 1) for name in VARIANTS]
    # spawn, not fork: the parent's numba threading layer (OpenMP) must not be forked
    with ProcessPoolExecutor(max_workers=a.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        runs = list(pool.map(run_one, [j[0] for j in jobs], [j[1] for j in jobs], [a.out] * len(jobs)))
    rows = summarise(runs)
    by = {r["variant"]: r["rate_kg_s"] for r in rows}
    ratios = []
    for rough, smooth, label in (("rough_walls", "base", "mu_r 0.05"), ("rough_walls_mu_r_eq_mu", "mu_r_eq_mu",
                                                                         "mu_r = mu")):
        if rough in by and smooth in by:
            ratios.append(f"- rough / smooth at {label}: {by[rough] / by[smooth]:.3f} (lab, Table 9: "
                          f"{LAB_RATE_KG_S['rough'] / LAB_RATE_KG_S['smooth']:.3f})")
    meta["load_average_after"] = load_average()
    meta["wall_time_s"] = time.perf_counter() - t_start
    md = header(meta, "The lab pyramid's rate, one parameter at a time, on a 3,000-bead stand-in (issue 18)", [
        "- stand-in: 18 deg square pyramid, 38.1 mm outlet, 0.14 m wide, 3,000 beads of 7 mm (sector_accuracy.py "
        "'pyramid_lab'), full hopper, drained to empty, one thread per run",
        f"- lab (Table 9): smooth {LAB_RATE_KG_S['smooth']} kg/s, rough {LAB_RATE_KG_S['rough']} kg/s"])
    md += ["## Summary", ""] + table(rows, [("variant", "variant", ""), ("overrides", "change", ""),
                                            ("rate_kg_s", "rate [kg/s]", ".4f"), ("se_kg_s", "se [kg/s]", ".4f"),
                                            ("change_pct", "vs base [%]", "+.1f"), ("verdicts", "verdicts", ""),
                                            ("seeds", "seeds", "d")])
    md += [""] + ratios
    md += ["", "## Runs", ""] + table(runs, [("variant", "variant", ""), ("seed", "seed", "d"),
                                             ("rate_kg_s", "rate [kg/s]", ".4f"), ("stderr_kg_s", "slope se", ".5f"),
                                             ("verdict", "verdict", ""), ("run_s", "settle+drain [s]", ".1f"),
                                             ("stop", "stop", "")])
    write_results(out_paths("pyramid_lab_sensitivity", False), meta, md, {"rows": rows, "runs": runs})
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
