"""Angled-periodic sectors (issue 16 item 6): the full hopper's rate from a 1/n sector vs the full simulation,
the regime verdict, and the cost.

Two round hoppers of 3,000 5 mm beads with an 8 d outlet (a smooth-walled 30 deg cone, mass flow; a
flat-bottomed bin, funnel flow) and a square one (``pyramid18``: the lab pyramid's 18 deg and square outlet, 8 d,
n = 2 and 4 only: ``--geometries pyramid18 --n 2,4``), each drained to empty as the full hopper
and as 1/n sectors (``geometry.sector_deg`` = 360/n), ``--seeds`` seeds each, one thread per run
(``NUMBA_NUM_THREADS=1``, run it under ``nice``). Per geometry and n: the mean full-hopper rate over the seeds
(``full_hopper_mass_flow_rate_kg_s`` = sector rate x n) against the full runs' mean, the difference with the
standard error of the difference of the means (seed scatter), every seed's regime verdict, and the cost ratio
(settle + drain wall time of the sector run / of the full run of the same seed; compile time apart). Targets
(issue 16): rate within 3%, same verdict, cost <= 1.2/n.

Writes ``benchmarks/results/sector-accuracy-<date>.md/.json``; the run folders go to ``--out`` (a complete run
folder of the same case there is reused, so adding an n re-runs only the new sectors). Usage::

    NUMBA_NUM_THREADS=1 nice -n 10 python3 benchmarks/sector_accuracy.py --out /tmp/sector_runs
    NUMBA_NUM_THREADS=1 nice -n 10 python3 benchmarks/sector_accuracy.py --quick     # 600 beads, 1 seed, n = 4
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from _common import header, jsonable, load_average, metadata, out_paths, table, timed_warmup, write_results  # noqa: E402

# the two hoppers: 5 mm beads, outlet 8 d (so that n = 8 keeps 3 d of outlet chord per sector; at 6 d and
# particle mu 0.5 the full bin itself flowed intermittently: rates 0.050 / 0.026 / 0.019 kg/s over three seeds)
BASE = {
    "cone30": {
        "geometry": {"kind": "cone", "half_angle_deg": 30.0, "outlet_m": 0.04, "top_width_m": 0.12,
                     "bin_height_m": 0.06, "segments": 48},
        "particles": {"count": 3000, "diameter_m": 0.005, "mu": 0.3, "mu_roll": 0.05},
        "walls": {"mu": 0.1, "mu_roll": 0.01},
    },
    # the lab pyramid's 18 deg walls and square outlet, scaled to 3,000 beads (issue 18 item 4): square hoppers
    # allow n = 2 and 4 only (--geometries pyramid18 --n 2,4); the outlet's quarter chord b sin(45 deg) = 5.7 d
    "pyramid18": {
        "geometry": {"kind": "pyramid", "half_angle_deg": 18.0, "outlet_m": 0.04, "top_width_m": 0.1,
                     "bin_height_m": 0.06},
        "particles": {"count": 3000, "diameter_m": 0.005, "mu": 0.3, "mu_roll": 0.05},
        "walls": {"mu": 0.3, "mu_roll": 0.05},
    },
    # the lab pyramid's materials and outlet (cases/lab/lab_pyramid_asbuilt_smooth.toml: 7 mm glass, mu 0.122,
    # steel walls 0.364, mu_r 0.05, softened E, dt 5e-5 s; 38.1 mm = 5.44 d), 3,000 beads in a 0.14 m pyramid:
    # is the half sector the lab runs use unbiased at the lab's outlet chord? (--geometries pyramid_lab --n 2)
    "pyramid_lab": {
        "geometry": {"kind": "pyramid", "half_angle_deg": 18.0, "outlet_m": 0.0381, "top_width_m": 0.14,
                     "bin_height_m": 0.05},
        "particles": {"count": 3000, "diameter_m": 0.007, "density_kg_m3": 2500.0, "youngs_modulus_pa": 1.1e6,
                      "poisson_ratio": 0.25, "restitution": 0.9, "mu": 0.122, "mu_roll": 0.05},
        "walls": {"youngs_modulus_pa": 2.16e6, "poisson_ratio": 0.3, "restitution": 0.5, "mu": 0.364,
                  "mu_roll": 0.05},
        "time": {"dt_s": 5e-5},
    },
    "bin_flat": {
        "geometry": {"kind": "bin_cylinder", "half_angle_deg": 90.0, "outlet_m": 0.04, "top_width_m": 0.1,
                     "bin_height_m": 0.12, "segments": 48},
        "particles": {"count": 3000, "diameter_m": 0.005, "mu": 0.3, "mu_roll": 0.05},
        "walls": {"mu": 0.3, "mu_roll": 0.05},
    },
}
COMMON = {"contact": {"model": "hertz", "rolling": "cdt"},
          "settle": {"max_time_s": 0.5, "min_time_s": 0.15, "ke_per_particle_j": 1e-8},
          "drain": {"max_time_s": 8.0}, "output": {"mass_interval_s": 0.01}, "engine": {"threads": 1}}


def make_case(name, seed, n, count=None):
    from workbench.case import case_from_dict

    d = {"name": f"sector_{name}_n{n}_s{seed}", "seed": seed, **{k: dict(v) for k, v in COMMON.items()},
         **{k: dict(v) for k, v in BASE[name].items()}}
    if count is not None:
        d["particles"]["count"] = count
    if n > 1:
        d["geometry"]["sector_deg"] = 360.0 / n
    return case_from_dict(d)


def _mean_se(xs):
    xs = [x for x in xs if x is not None]
    if not xs:
        return None, None
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return m, None
    var = sum((x - m) ** 2 for x in xs) / (len(xs) - 1)
    return m, math.sqrt(var / len(xs))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="/tmp/sector_accuracy_runs", help="folder for the run folders")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--n", default="4,6,8", help="sector counts, comma separated (sector_deg = 360/n)")
    ap.add_argument("--geometries", default="cone30,bin_flat")
    ap.add_argument("--quick", action="store_true", help="600 beads, 1 seed, n = 4 (a smoke run)")
    args = ap.parse_args()
    from workbench.build.runner import run_case
    from workbench.store.runfolder import load_run
    from workbench.store.staging import RunFolderDone

    meta = metadata("sector-accuracy", args.quick)
    t_start = time.perf_counter()
    meta["compile_s"] = timed_warmup()
    seeds = [1] if args.quick else list(range(1, args.seeds + 1))
    ns = [4] if args.quick else [int(x) for x in args.n.split(",")]
    count = 600 if args.quick else None
    out = Path(args.out)
    rows, runs = [], []
    for geo in args.geometries.split(","):
        for seed in seeds:
            for n in [1] + ns:
                case = make_case(geo, seed, n, count)
                la = load_average()
                try:   # a complete run folder of this very case (an earlier invocation) is reused
                    res = run_case(case, out / case.name, threads=1, progress=False, overwrite=False)
                except RunFolderDone:
                    res = load_run(out / case.name).result
                    print(f"{case.name}: reused the complete run folder", flush=True)
                split = res["wall_time_split_s"]
                r = {"geometry": geo, "seed": seed, "n": n, "particles": res["n_particles"],
                     "rate_kg_s": res["mass_flow_rate_kg_s"], "full_rate_kg_s": res["full_hopper_mass_flow_rate_kg_s"],
                     "stderr_kg_s": res["full_hopper_mass_flow_rate_stderr_kg_s"],
                     "verdict": (res.get("regime") or {}).get("verdict"), "stop": res["stop_reason"],
                     "run_s": split["settle_s"] + split["drain_s"], "steps": res["steps"],
                     "particle_steps_per_s": res["particle_steps_per_s"],
                     "seam_crossings": (res.get("sector") or {}).get("seam_crossings"), "load_1min": la[0] if la else None}
                runs.append(r)
                print(f"{geo} seed {seed} n {n}: {r['full_rate_kg_s']} kg/s ({r['verdict']}), {r['run_s']:.1f} s",
                      flush=True)
    for geo in args.geometries.split(","):
        full = [r for r in runs if r["geometry"] == geo and r["n"] == 1]
        mf, sf = _mean_se([r["full_rate_kg_s"] for r in full])
        for n in ns:
            sec = [r for r in runs if r["geometry"] == geo and r["n"] == n]
            ms, ss = _mean_se([r["full_rate_kg_s"] for r in sec])
            cost = [s["run_s"] / f["run_s"] for s, f in zip(sec, full) if f["run_s"] > 0]
            diff = None if ms is None or mf is None else (ms - mf) / mf
            se_diff = (None if ss is None or sf is None or mf is None else math.sqrt(ss ** 2 + sf ** 2) / mf)
            rows.append({"geometry": geo, "n": n, "full_kg_s": mf, "sector_x_n_kg_s": ms,
                         "diff_pct": None if diff is None else 100 * diff,
                         "se_diff_pct": None if se_diff is None else 100 * se_diff,
                         "within_3pct": None if diff is None else abs(diff) <= 0.03,
                         "verdicts_full": ",".join(str(r["verdict"]) for r in full),
                         "verdicts_sector": ",".join(str(r["verdict"]) for r in sec),
                         "same_verdict": [r["verdict"] for r in full] == [r["verdict"] for r in sec],
                         "cost_ratio": sum(cost) / len(cost) if cost else None,
                         "cost_target": 1.2 / n, "seeds": len(sec)})
    meta["load_average_after"] = load_average()
    meta["wall_time_s"] = time.perf_counter() - t_start
    md = header(meta, "Sector accuracy and cost (issue 16 item 6)",
                ["- targets: full-hopper rate from the sector within 3% of the full run (mean over seeds), the same "
                 "regime verdict, cost (settle + drain wall time, one thread) <= 1.2/n of the full run",
                 "- diff = (mean sector x n - mean full) / mean full; se = standard error of that difference from the "
                 "seed scatter"])
    md += ["## Summary", ""] + table(rows, [("geometry", "hopper", ""), ("n", "n", "d"),
                                            ("full_kg_s", "full [kg/s]", ".4f"),
                                            ("sector_x_n_kg_s", "sector x n [kg/s]", ".4f"),
                                            ("diff_pct", "diff [%]", "+.2f"), ("se_diff_pct", "se [%]", ".2f"),
                                            ("within_3pct", "<= 3%", ""), ("verdicts_full", "verdicts full", ""),
                                            ("verdicts_sector", "verdicts sector", ""),
                                            ("cost_ratio", "cost ratio", ".3f"), ("cost_target", "target", ".3f")])
    md += ["## Runs", ""] + table(runs, [("geometry", "hopper", ""), ("seed", "seed", "d"), ("n", "n", "d"),
                                         ("particles", "particles", "d"), ("full_rate_kg_s", "full rate [kg/s]", ".4f"),
                                         ("stderr_kg_s", "stderr", ".4f"), ("verdict", "verdict", ""),
                                         ("run_s", "settle+drain [s]", ".1f"), ("steps", "steps", "d"),
                                         ("seam_crossings", "seam crossings", ""), ("load_1min", "load", ".2f"),
                                         ("stop", "stop", "")])
    write_results(out_paths("sector-accuracy", args.quick), meta, md,
                  jsonable({"summary": rows, "runs": runs, "cases": BASE, "common": COMMON}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
