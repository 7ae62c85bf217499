"""Predicting the lab (issue 18): the lab cases' drains against the thesis' lab rows (Tables 4 and 9) and its
LIGGGHTS/EDEM runs, with 95% intervals, and the one-at-a-time sensitivities. Reads finished run folders; runs
nothing itself (each drain is one ``hopper run``, commands below). Writes benchmarks/results/lab-prediction-<date>.md
/.json and prints the markdown.

Run folders in RUNS (default results/lab): ``<walls>_<depth>_s<seed>`` for the base cases
(cases/lab/lab_slab_<walls>_<depth>.toml with ``--set seed=N``) and ``<walls>_<depth>_<label>`` for a sensitivity
(the same case with the overrides stored in its case.toml). Made with, for example:

    NUMBA_NUM_THREADS=1 nice -n 10 hopper run cases/lab/lab_slab_smooth_plates.toml --out results/lab/smooth_plates_s1 \\
        --threads 1 --no-calibrate --no-catalog
    ... --set seed=2 --out results/lab/smooth_plates_s2
    ... --set geometry.plate_mu=0.32 --set drain.stop_mass_fraction=0.15 --out results/lab/smooth_plates_platemu032

    # the 3-D pyramid as built: one 180 deg sector (exact: the square's 4-fold symmetry; 26,700 of the 53,400
    # beads simulated; geometry.sector_deg = 180 in the case files), its rate reported for the whole pyramid
    NUMBA_NUM_THREADS=1 nice -n 10 hopper run cases/lab/lab_pyramid_asbuilt_smooth.toml \\
        --out results/lab/pyramid_smooth_s1 --threads 1 --no-calibrate --no-catalog      (and _rough)

    python3 benchmarks/lab_prediction.py [--runs results/lab]

95% intervals: with n >= 2 seeds Student's t over the seeds; with one seed the load-cell slope's interval combined
with the seed scatter of a slab drain measured by the Beverloo study (relative standard deviation 2.2 %,
docs/VALIDATION.md), i.e. +-4.3 %: a one-seed slope interval alone is 20 times too narrow.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

from _common import ROOT, metadata, out_paths  # noqa: E402

from workbench.analysis.stats import seed_stats  # noqa: E402
from workbench.case.schema import FIELDS  # noqa: E402
from workbench.store import runfolder  # noqa: E402

SEED_RSD = 0.022  # seed-to-seed relative standard deviation of a slab drain rate (Beverloo study, VALIDATION.md)
RATES = ROOT / "workbench" / "data" / "thesis_rates.csv"
# the thesis' simulations nearest to each lab row (thesis_rates.csv: table, source, walls, model, rolling, mu_pp,
# mu_pw, mur_pp, mur_pw): the low-rolling-friction and the mu_r = mu rows of the 101 g friction set
PEERS = {
    ("quasi3d", "smooth"): [("7", "LIGGGHTS", "hertz", "on", "0.122", "0.364", "0.122", "0.364"),
                            ("7", "LIGGGHTS", "hertz", "on", "0.122", "0.364", "0", "0"),
                            ("8", "LIGGGHTS", "hertz", "on", "0.122", "0.364", "0.01", "0.01"),
                            ("5", "EDEM", "hertz", "on", "0.12", "0.36", "0.01", "0.01")],
    ("quasi3d", "rough"): [("7", "LIGGGHTS", "hertz", "on", "0.122", "0.799", "0.122", "0.799"),
                           ("7", "LIGGGHTS", "hertz", "on", "0.122", "0.799", "0", "0"),
                           ("6", "EDEM", "hertz", "on", "0.12", "0.8", "0.01", "0.01")],
    ("pyramid3d", "smooth"): [("10", "LIGGGHTS", "hooke", "on", "0.122", "0.236", "0.122", "0.236"),
                              ("10", "LIGGGHTS", "hertz", "on", "0.122", "0.364", "0.122", "0.364")],
    ("pyramid3d", "rough"): [("10", "LIGGGHTS", "hertz", "on", "0.122", "0.799", "0.122", "0.799"),
                             ("10", "LIGGGHTS", "hooke", "on", "0.32", "0.669", "0.01", "0.05")],
}


def thesis_rows():
    with open(RATES) as fh:
        rows = [r for r in csv.DictReader(line for line in fh if not line.startswith("#"))]
    lab = {}
    for r in rows:
        if r["source"] == "lab":
            lab.setdefault((r["geometry"], r["walls"]), []).append(r)
    return rows, lab


def lab_stats(runs_):
    vals = [float(r["rate_kg_s"]) for r in runs_ if r["note"].startswith("run")]
    s = seed_stats(vals)
    return s.mean, s.ci95, len(vals)


def peer_row(rows, key):
    """The thesis_rates.csv row of a PEERS key, or None."""
    t, src, model, rolling, mpp, mpw, rpp, rpw = key
    for r in rows:
        if (r["table"], r["source"], r["contact_model"], r["rolling_model"], r["mu_pp"], r["mu_pw"], r["mur_pp"],
                r["mur_pw"]) == (t, src, model, rolling, mpp, mpw, rpp, rpw):
            return r
    return None


def peer_rate(rows, key):
    r = peer_row(rows, key)
    return None if r is None else float(r["rate_kg_s"])


def peer_text(rows, key) -> str:
    """'LIGGGHTS T10 hooke 0.122/0.236, μr 0.122/0.236: 0.500' (+ ' (as built)' / ' (20.2°, 31.8 mm)' for the
    pyramid: Table 10's rows are the thesis' simulated geometry except the one marked as built)."""
    r = peer_row(rows, key)
    txt = f"{key[1]} T{key[0]} {key[2]} {key[4]}/{key[5]}, μr {key[6]}/{key[7]}: {float(r['rate_kg_s']):.3f}"
    if r["geometry"] == "pyramid3d":
        txt += " (as built)" if "as-built" in r["note"] else " (20.2°, 31.8 mm)"
    return txt


def load_runs(folder: Path):
    out = {}
    for p in sorted(folder.glob("*/result.json")):
        r = runfolder.load_json(p)
        out[p.parent.name] = r
    return out


SLAB_DEPTH_M = 0.01598  # the thesis' rates are per 15.98 mm of slab depth (Table 4 normalised to it)


def full_rate(r) -> tuple[float | None, list | None]:
    """A run's rate [kg/s] and its slope's 95% interval for the whole hopper: a sector run's
    ``full_hopper_mass_flow_rate_kg_s`` (the sector's x n), else ``mass_flow_rate_kg_s`` (older runs lack the
    full-hopper keys; for a full run they are equal)."""
    if r.get("full_hopper_mass_flow_rate_kg_s") is not None:
        return r["full_hopper_mass_flow_rate_kg_s"], r.get("full_hopper_mass_flow_rate_ci95_kg_s")
    return r.get("mass_flow_rate_kg_s"), r.get("mass_flow_rate_ci95_kg_s")


def per_slab(r) -> float | None:
    """A run's rate [kg/s] per 15.98 mm of depth (slab runs of another depth scaled; 3-D runs as they are, for the
    whole hopper when the run was a sector)."""
    w = full_rate(r)[0]
    d = r["case"]["geometry"].get("depth_m")
    return None if w is None else (w * SLAB_DEPTH_M / d if d else w)


def seed_runs(runs, prefix):
    """The runs ``prefix_s<k>`` (k an integer) in seed order."""
    names = sorted((int(n[len(prefix) + 2:]), n) for n in runs
                   if n.startswith(prefix + "_s") and n[len(prefix) + 2:].isdigit())
    return [runs[n] for _, n in names]


def ours(runs, prefix):
    """Mean and 95% half-width over the seeds ``prefix_s<k>`` (the whole hopper's rate); (mean, ci95, n, how)."""
    seeds = [r for r in seed_runs(runs, prefix) if full_rate(r)[0] is not None]
    if not seeds:
        return None
    vals = [full_rate(r)[0] for r in seeds]
    if len(vals) >= 2:
        s = seed_stats(vals)
        return s.mean, s.ci95, len(vals), f"t over {len(vals)} seeds"
    lo, hi = full_rate(seeds[0])[1]
    w = vals[0]
    half = math.hypot(0.5 * (hi - lo), 1.96 * SEED_RSD * w)
    return w, half, 1, "1 seed: slope interval + 2.2 % seed scatter"


def pyramid_runs_markdown(runs, lab_means) -> tuple[str, list]:
    """The 3-D as-built runs (``pyramid_<walls>_s<k>``): beads, sector, whole-hopper rate with its slope interval,
    regime verdict, stop reason, wall time and speed; then rough / smooth against the lab's. ``lab_means``:
    {walls: (mean, 95% half-width)} of Table 9."""
    out = ["| run | beads (full hopper / simulated) | sector | rate, whole hopper (kg/s, slope 95%) | regime | "
           "stop | wall time (h) | M particle-steps/s |", "|---|---|---|---|---|---|---|---|"]
    rows = []
    for walls in ("smooth", "rough"):
        for i, r in enumerate(seed_runs(runs, f"pyramid_{walls}"), 1):
            w, ci = full_rate(r)
            sec = r.get("sector") or {}
            n_full = r.get("full_hopper_n_particles") or r.get("n_particles")
            reg = (r.get("regime") or {}).get("verdict")
            ps = r.get("particle_steps_per_s")
            out.append(f"| pyramid_{walls}_s{i} | {n_full:,} / {r.get('n_particles'):,} | "
                       f"{'%g deg (x %d)' % (sec['sector_deg'], sec['sectors']) if sec else 'full'} | "
                       f"{fmt(w)} [{fmt(ci[0])}, {fmt(ci[1])}] | {reg} | {r.get('stop_reason')} | "
                       f"{r['wall_time_s'] / 3600:.2f} | {'n/a' if ps is None else f'{ps / 1e6:.2f}'} |")
            rows.append({"run": f"pyramid_{walls}_s{i}", "rate": w, "ci95": ci, "regime": reg,
                         "wall_time_s": r["wall_time_s"], "n_full": n_full, "sector": sec or None})
    sm, ro = ours(runs, "pyramid_smooth"), ours(runs, "pyramid_rough")
    if sm and ro:
        ratio = ro[0] / sm[0]
        half = ratio * math.hypot(sm[1] / sm[0], ro[1] / ro[0])
        (ls, lsh), (lr, lrh) = lab_means["smooth"], lab_means["rough"]
        lab_ratio = lr / ls
        out += ["", f"rough / smooth (3-D as built): ours **{ratio:.3f} ± {half:.3f}** (95%, the two intervals "
                    f"combined); lab (Table 9) {lab_ratio:.3f} ± {lab_ratio * math.hypot(lsh / ls, lrh / lr):.3f}: in ours "
                    + ("rough is faster than smooth" if ratio - half > 1 else
                       ("rough is slower than smooth" if ratio + half < 1 else
                        "rough and smooth are not distinguishable"))
                    + ("; the lab's ratio is outside our interval" if abs(lab_ratio - ratio) > half else "")]
    return "\n".join(out) + "\n", rows


def fmt(x, half=None, d=3):
    if x is None:
        return "n/a"
    return f"{x:.{d}f}" + (f" ± {half:.{d}f}" if half is not None else "")


def provenance_markdown(path: Path = ROOT / "cases" / "lab" / "provenance.toml") -> str:
    """The provenance table of the lab cases (cases/lab/provenance.toml) as markdown, with each parameter's value
    in the slab cases (smooth / rough where they differ)."""
    from workbench.case._toml import tomllib

    from workbench.case import load_case

    prov = tomllib.loads(path.read_text())["parameter"]
    vals = {}
    for w in ("smooth", "rough"):
        c = load_case(ROOT / "cases" / "lab" / f"lab_slab_{w}_plates.toml")
        for key in prov:
            sec, k = key.split(".")
            vals.setdefault(key, []).append(c.data[sec].get(k))
    out = ["| parameter | lab slab value (smooth / rough) | kind | source | range | sensitivity |",
           "|---|---|---|---|---|---|"]
    for key, p in prov.items():
        v = vals[key]
        vt = "–" if v[0] is None else (f"{v[0]}" if v[0] == v[1] else f"{v[0]} / {v[1]}")
        rng = f"{p['range'][0]:g} – {p['range'][1]:g}" if "range" in p else ""
        out.append(f"| `{key}` | {vt} | {p['kind']} | {p['source']} | {rng} | {p.get('sensitivity', '')} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default=str(ROOT / "results" / "lab"))
    ap.add_argument("--provenance", action="store_true", help="print the provenance table only")
    a = ap.parse_args(argv)
    if a.provenance:
        print(provenance_markdown())
        return 0
    runs = load_runs(Path(a.runs))
    rows, lab = thesis_rows()
    meta = metadata("lab-prediction", False)
    lines = ["| lab row | ours: slab model | ours (kg/s, 95%) | lab (kg/s, 95%) | ours/lab | thesis LIGGGHTS / EDEM "
             "(friction set pp/pw, rolling pp/pw: kg/s) |", "|---|---|---|---|---|---|"]
    table = []
    lab_means = {}
    for (geom, walls), lab_runs in sorted(lab.items()):
        lm, lci, ln = lab_stats(lab_runs)
        if geom == "pyramid3d":
            lab_means[walls] = (lm, lci)
        peers = "; ".join(peer_text(rows, k) for k in PEERS[(geom, walls)] if peer_row(rows, k) is not None)
        models = [(f"{walls}_plates", "plates (15.98 mm, glass)"), (f"{walls}_periodic", "periodic depth")] \
            if geom == "quasi3d" else [(f"pyramid_{walls}", "3-D as built (180° sector x 2)")]
        for prefix, label in models:
            o = ours(runs, prefix)
            ratio = None if o is None else o[0] / lm
            row_name = f"{'slab' if geom == 'quasi3d' else 'pyramid'} {walls} (Table {'4' if geom == 'quasi3d' else '9'})"
            if o is None:
                txt = "**not run**" + (" (53,400 beads)" if geom != "quasi3d" else "")
                lines.append(f"| {row_name} | {label} | {txt} | {fmt(lm, lci)} (n = {ln}) | – | {peers} |")
            else:
                flag = "" if abs(ratio - 1) <= 0.10 else " (**miss**)"
                lines.append(f"| {row_name} | {label} | {fmt(o[0], o[1])} ({o[3]}) | {fmt(lm, lci)} (n = {ln}) | "
                             f"{ratio:.2f}{flag} | {peers} |")
            table.append({"row": row_name, "model": label, "ours": o, "lab": [lm, lci, ln], "ratio": ratio,
                          "peers": peers})
    # sensitivities: every run folder that is not a seed folder, against its base seed 1
    sens = ["", "| sensitivity (one at a time) | overrides | ours (kg/s per 15.98 mm) | base seed 1 | change |",
            "|---|---|---|---|---|"]
    srows = []
    for name, r in sorted(runs.items()):
        base, _, tail = name.rpartition("_")
        if tail.startswith("s") and tail[1:].isdigit():
            continue
        b = runs.get(f"{base}_s1")
        case = r["case"]
        ref = b["case"] if b else None
        diffs = []
        if ref:
            for sec in ("geometry", "particles", "walls", "contact", "drain"):
                for k, v in case[sec].items():
                    if k not in ref[sec] and v == FIELDS[f"{sec}.{k}"].default:
                        continue  # a key added to the schema since the base ran, at its default: no change
                    if ref[sec].get(k) != v:
                        diffs.append(f"{sec}.{k} = {v}")
        w = per_slab(r)
        wb = per_slab(b) if b else None
        ch = None if (w is None or wb is None) else w / wb - 1
        sens.append(f"| {name} | {', '.join(diffs) or '-'} | {fmt(w)} | {fmt(wb)} | "
                    f"{'n/a' if ch is None else f'{100 * ch:+.1f} %'} |")
        srows.append({"run": name, "overrides": diffs, "rate": w, "base": wb, "change": ch})
    lines += sens
    pyr_md, pyr_rows = pyramid_runs_markdown(runs, lab_means)
    lines += ["", "3-D as built (`pyramid_<walls>_s<k>`: the lab pyramid cases, one 180 deg sector, x 2):",
              "", pyr_md]
    text = "\n".join(lines) + "\n"
    paths = out_paths("lab-prediction", False)
    runfolder.write_json_atomic(paths["json"], {"meta": meta, "runs_folder": str(a.runs), "table": table,
                                                "sensitivities": srows, "pyramid_runs": pyr_rows})
    runfolder.write_text_atomic(paths["md"], f"# Predicting the lab (issue 18)\n\nRuns: `{a.runs}`\n\n" + text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
