"""What a sector costs against the full hopper on the thesis' 3-D pyramid (issue 16 item 6: cost <= 1.2/n).

    python3 benchmarks/sector_cost.py [--settle-s 0.3 --drain-s 0.4 --workers 2 --sector-deg 180 --rounds 1]

The fast variant of the thesis pyramid (``cases/thesis/pyramid_smooth_hertz_cdt_fast.toml``, 53,400 beads) and
its 1/n sector (``geometry.sector_deg``, 180 = the half: 26,700 beads) on the same window (settle ``--settle-s``
then drain ``--drain-s``), each run a fresh process (compile or cache load apart), alternated full / sector /
sector / full per round so that a drift of the host's speed falls on both alike. The cost is the sector's settle
+ drain wall time over the full run's, per alternated pair and over all runs; the target is 1.2/n. Run it with
nothing else on the machine (the host's speed still varies ~10-15% between identical runs: quote the ratio,
not the seconds). Writes ``benchmarks/results/sector_cost-<date>.md/.json``.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import liggghts_side_by_side as sbs  # noqa: E402
from _common import ROOT, header, load_average, metadata, out_paths, timed_warmup, write_results  # noqa: E402

CASE = ROOT / "cases" / "thesis" / "pyramid_smooth_hertz_cdt_fast.toml"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--settle-s", type=float, default=0.3)
    ap.add_argument("--drain-s", type=float, default=0.4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sector-deg", type=float, default=180.0)
    ap.add_argument("--rounds", type=int, default=1, help="rounds of full / sector / sector / full")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    n_sec = 360.0 / a.sector_deg
    t_start = time.perf_counter()
    meta = metadata("sector_cost", False)
    meta.update({"compile_s": timed_warmup(), "window": [a.settle_s, a.drain_s], "workers": a.workers,
                 "sector_deg": a.sector_deg, "case": str(CASE.relative_to(ROOT))})
    runs = []
    with tempfile.TemporaryDirectory(prefix="sector_cost_") as tmp:
        for r in range(a.rounds):
            for k, which in enumerate(("full", "sector", "sector", "full")):
                extra = [] if which == "full" else [f"geometry.sector_deg={a.sector_deg:g}"]
                print(f"round {r + 1}: {which} ...", file=sys.stderr, flush=True)
                row = sbs.run_ours_fresh(CASE, a.seed, a.settle_s, a.drain_s, extra, a.workers,
                                         Path(tmp) / f"r{r}_{k}_{which}")
                row.update({"which": which, "round": r + 1, "run_s": row["settle_s"] + row["drain_s"]})
                runs.append(row)
    full = [x["run_s"] for x in runs if x["which"] == "full"]
    sect = [x["run_s"] for x in runs if x["which"] == "sector"]
    # alternated pairs: (full, sector) and (sector, full) of each round
    pairs = []
    for r in range(a.rounds):
        f = [x["run_s"] for x in runs if x["round"] == r + 1 and x["which"] == "full"]
        s = [x["run_s"] for x in runs if x["round"] == r + 1 and x["which"] == "sector"]
        pairs += [s[0] / f[0], s[1] / f[1]]
    cost = sum(sect) / sum(full)
    meta["load_average_after"] = load_average()
    meta["wall_time_s"] = time.perf_counter() - t_start
    lines = header(meta, f"Cost of a {a.sector_deg:g} deg sector of the thesis pyramid against the full hopper "
                         "(issue 16 item 6)", [
        f"- window: settle {a.settle_s} s + drain {a.drain_s} s, {a.workers} workers, each run a fresh process, "
        "alternated full / sector / sector / full",
        f"- **cost = {cost:.3f}** (all sector runs / all full runs), per alternated pair "
        + ", ".join(f"{p:.3f}" for p in pairs) + f"; target 1.2/n = {1.2 / n_sec:.3f}"])
    lines += ["| round | run | particles | settle s | drain s | rebuilds | rate kg/s (this run) |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for x in runs:
        lines.append(f"| {x['round']} | {x['which']} | {x['n_particles']} | {x['settle_s']:.1f} | {x['drain_s']:.1f} | "
                     f"{x['neighbor_rebuilds']} | {x['rate_kg_s']:.5f} |")
    write_results(out_paths("sector_cost", False), meta, lines,
                  {"runs": runs, "cost": cost, "pairs": pairs, "target": 1.2 / n_sec})
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
