"""``hopper compare CASE|RUN_DIR``: one page comparing the continuum answer (Jenike, Beverloo) with the DEM.

    hopper compare results/demo                       # results/demo/compare.html + compare.png
    hopper compare cases/thesis/wedge16_demo.toml     # reuse a finished run of this case, or run it first
    hopper compare results/demo --out report/ --results results
    hopper compare results/cone_baffle-<hash> --without results/funnel_cone-<hash>   # without -> with insert

``--without RUN_DIR`` (issue 17): the target is a finished run WITH inserts and RUN_DIR the same case without
them (or with only some of them: e.g. a tube bank without and with an insert below it); the page
``insert_compare.html`` (verdict, rate, velocity CV, stagnant fractions, FIFO score side by side,
every number from the two result.json) goes into ``--out`` (default: the with-insert run folder).

RUN_DIR (a folder with result.json): the page goes into ``--out`` (default: the run folder); calibrations,
Beverloo fits and DEM boundary studies are looked up in ``--results`` (default: the run folder's parent,
where ``hopper run`` keeps its catalog).

CASE (a case file): a finished run of the same case hash is reused, from ``--out`` if it holds one or
from the catalog of ``--results`` (default ``results``); otherwise the case is run into ``--out``
(default ``<results>/<case name>-<hash>``) and added to that catalog. The page goes into the run folder
(or ``--out`` when a catalogued run elsewhere was reused).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("target", metavar="CASE|RUN_DIR", help="a case file (TOML) or a finished run folder")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="RUN_DIR: folder for the page (default the run folder); CASE: the run folder "
                        "(default <results>/<case name>-<hash>)")
    p.add_argument("--results", default=None, metavar="DIR",
                   help="results folder with the catalog, calibrations, Beverloo fits and boundaries/ "
                        "(default: RUN_DIR's parent, or 'results' for a CASE)")
    p.add_argument("--no-calibrate", action="store_true",
                   help="do not compute a missing angle calibration (the chart point is then 'uncalibrated')")
    p.add_argument("--no-pictures", action="store_true", help="skip the pyvista render of the hopper")
    p.add_argument("--threads", type=int, default=None, help="numba threads when the case has to be run")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a case value (CASE only), e.g. --set drain.max_time_s=3")
    p.add_argument("--quiet", action="store_true", help="no progress bar when the case has to be run")
    p.add_argument("--without", default=None, metavar="RUN_DIR",
                   help="a finished run of the same case WITHOUT inserts (or with only some of the target's): write the "
                        "without -> with insert page (insert_compare.html) for the target run folder, which has them")


def _finished(run_dir: Path, case_hash: str) -> bool:
    """True when ``run_dir`` holds the finished run (result.json with a stop reason) of ``case_hash``."""
    from workbench.store.runfolder import RESULT_JSON, load_json

    path = run_dir / RESULT_JSON
    if not path.is_file():
        return False
    try:
        result = load_json(path)
    except (OSError, ValueError):
        return False
    return isinstance(result, dict) and result.get("case_hash") == case_hash and "stop_reason" in result


def find_finished_run(case, out: Path | None, results: Path) -> Path | None:
    """A finished run folder of ``case`` (same hash): ``out`` first, then the catalog of ``results``."""
    if out is not None and _finished(out, case.hash):
        return out
    from workbench.store.catalog import Catalog

    try:
        cat = Catalog(results, create=False, readonly=True)   # finding a run never writes
    except FileNotFoundError:
        return None
    with cat:
        row = cat.get(case.hash)
        if row is None:
            return None
        path = cat.run_path(row)
    return path if _finished(path, case.hash) else None


def run(args) -> int:
    from workbench.viz.report import build_compare_page

    target = Path(args.target)
    if args.without is not None:
        from workbench.viz.report import build_insert_pair_page

        for label, d in (("target", target), ("--without", Path(args.without))):
            if not (d / "result.json").is_file():
                raise FileNotFoundError(f"{label} {d}: not a finished run folder (no result.json); --without "
                                        "compares two run folders")
        if args.overrides:
            raise ValueError("--set: overrides apply to a CASE file, not to the run folders of --without")
        page = build_insert_pair_page(args.without, target, args.out)
        print(page["pair"]["summary"])
        print(f"page:    {page['html']}")
        sys.stdout.flush()
        return 0
    if target.is_dir():
        if args.overrides:
            raise ValueError("--set: overrides apply to a CASE file, not to the finished run folder "
                             f"{target}")
        if not (target / "result.json").is_file():
            raise FileNotFoundError(f"{target}: not a run folder (no result.json)")
        run_dir = target
        page_dir = Path(args.out) if args.out else run_dir
        results = Path(args.results) if args.results else run_dir.resolve().parent
    elif target.is_file():
        from workbench.case import load_case

        case = load_case(target, overrides=args.overrides)
        results = Path(args.results) if args.results else Path("results")
        out = Path(args.out) if args.out else results / f"{case.name}-{case.hash}"
        found = find_finished_run(case, out, results)
        if found is not None:
            print(f"reusing the finished run of case {case.hash}: {found}")
            run_dir = found
            page_dir = out if args.out else found
        else:
            from workbench.build.runner import run_case, summary_table
            from workbench.store.catalog import Catalog

            from workbench.analysis.placement import place_run

            print(f"no finished run of case {case.hash} in {out} or the catalog of {results}: running it")
            result = run_case(case, out, threads=args.threads, progress=not args.quiet)
            print(summary_table(result))
            place_run(out, results, calibrate=not args.no_calibrate,   # result.json gets its chart_placement
                      progress=lambda m: print(m, file=sys.stderr))
            with Catalog(results) as cat:
                cat.add_run(out)
            run_dir = page_dir = out
    else:
        raise FileNotFoundError(f"{target}: neither a case file nor a run folder")
    page = build_compare_page(run_dir, page_dir, results, calibrate=not args.no_calibrate,
                              pictures=not args.no_pictures)
    print(page["verdict"])
    print(f"page:    {page['html']}")
    print(f"summary: {page['png']}")
    sys.stdout.flush()
    return 0
