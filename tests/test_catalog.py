"""Results catalog: rows from run folders, safe --where filters, exports, crash safety and concurrency."""
from __future__ import annotations

import csv
import io
import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

try:
    import synthetic as S
except ImportError:  # tests/ imported as a package
    from tests import synthetic as S
from workbench.store import catalog as C
from workbench.store.catalog import Catalog, load_runs, parse_where

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent


def _run(root: Path, name: str, case_hash: str, *, regime=None, **case_kw) -> Path:
    case = S.make_case(name, **case_kw)
    extra = {"regime": regime} if regime else {}
    result = S.make_result(case_hash, case, **extra)
    return S.write_run_folder(root / name, arrays={"residence_time_s": [1.0, 2.0]}, result=result)


@pytest.fixture
def three(tmp_path):
    root = tmp_path / "results"
    _run(root, "steep", "h-steep", mu_pw=0.2, regime={"verdict": "mass", "spearman": 0.99})
    _run(root, "mid", "h-mid", mu_pw=0.4, regime={"verdict": "transitional", "spearman": 0.7})
    _run(root, "flat", "h-flat", mu_pw=0.6, contact_model="hooke", regime={"verdict": "funnel", "spearman": -0.3})
    with Catalog(root) as cat:
        for name in ("steep", "mid", "flat"):
            cat.add_run(root / name)
    return root


def test_add_run_promotes_columns(tmp_path):
    root = tmp_path / "results"
    run_dir = _run(root, "wedge20", "abc123", mu_pp=0.55, mu_pw=0.45, mu_roll_pp=0.01, mu_roll_pw=0.02,
                   youngs_modulus_pa=7e6, regime={"verdict": "mass", "spearman": 0.98})
    with Catalog(root) as cat:
        assert not cat.has("abc123")
        row = cat.add_run(run_dir)
        assert cat.has("abc123") and len(cat) == 1
        assert cat.journal_mode == "wal"
    assert row["case_name"] == "wedge20" and row["run_dir"] == "wedge20" and row["engine"] == "dem"
    assert row["geometry_kind"] == "wedge" and row["half_angle_deg"] == 20.2 and row["outlet_m"] == 0.0318
    assert (row["mu_pp"], row["mu_pw"], row["mu_roll_pp"], row["mu_roll_pw"]) == (0.55, 0.45, 0.01, 0.02)
    assert row["contact_model"] == "hertz" and row["rolling_model"] == "epsd"
    assert row["youngs_modulus_pa"] == 7e6 and row["n_particles"] == 4000
    assert row["mass_flow_rate_kg_s"] == 0.21 and row["mass_flow_rate_stderr_kg_s"] == 0.004
    assert row["beverloo_kg_s"] == 0.25 and row["wall_time_s"] == 120.0
    assert row["particle_steps_per_s"] == pytest.approx(4000 * 500000 / 120.0)
    assert row["verdict"] == "mass" and json.loads(row["regime_json"])["spearman"] == 0.98
    assert json.loads(row["params_json"])["walls"]["mu"] == 0.45
    assert row["result_path"] == "wedge20/result.json" and row["arrays_path"] == "wedge20/arrays.npz"
    assert row["snapshots_path"] is None and row["created_utc"] == "2024-01-01T00:00:00Z"


def test_missing_keys_become_null(tmp_path):
    root = tmp_path / "results"
    d = root / "bare"
    from workbench.store.runfolder import write_json_atomic
    write_json_atomic(d / "result.json", {"case_hash": "bare1", "case": {"particles": {"mu": "0.3"}},
                                          "mass_flow_rate_kg_s": None, "wall_time_s": "n/a"})
    with Catalog(root) as cat:
        row = cat.add_run(d)
    assert row["mu_pp"] == 0.3 and row["case_name"] == "bare" and row["engine"] == "dem"
    for col in ("mu_pw", "half_angle_deg", "outlet_m", "contact_model", "verdict", "regime_json",
                "mass_flow_rate_kg_s", "wall_time_s", "particle_steps_per_s", "arrays_path", "n_particles"):
        assert row[col] is None, col


def test_bad_results_are_refused(tmp_path):
    from workbench.store.runfolder import write_json_atomic
    root = tmp_path / "results"
    write_json_atomic(root / "a" / "result.json", {"case": {}})
    write_json_atomic(root / "b" / "result.json", {"case_hash": "b", "engine": "edem"})
    with Catalog(root) as cat:
        with pytest.raises(ValueError, match="case_hash"):
            cat.add_run(root / "a")
        with pytest.raises(ValueError, match="engine='edem'"):
            cat.add_run(root / "b")
        with pytest.raises(FileNotFoundError, match="result.json"):
            cat.add_run(root / "c")
        assert len(cat) == 0
    with pytest.raises(FileNotFoundError, match="no catalog"):
        Catalog(tmp_path / "elsewhere", create=False)
    assert not (tmp_path / "elsewhere").exists()


def test_on_conflict(three):
    with Catalog(three) as cat:
        cat.add_run(three / "mid", on_conflict="ignore")
        with pytest.raises(ValueError, match="h-mid"):
            cat.add_run(three / "mid", on_conflict="error")
        assert len(cat) == 3
        cat.add_run(three / "mid")       # replace
        assert len(cat) == 3


@pytest.mark.parametrize("where, names", [
    (None, ["flat", "mid", "steep"]),
    ("mu_pw<0.5", ["mid", "steep"]),
    (["mu_pw>=0.4", "contact_model=hertz"], ["mid"]),
    ("verdict!=mass", ["flat", "mid"]),
    ("verdict==funnel", ["flat"]),
    ("kind=wedge", ["flat", "mid", "steep"]),            # alias
    ("mu_pw <= 0.2", ["steep"]),
    ("snapshots_path=null", ["flat", "mid", "steep"]),
    ("verdict != null", ["flat", "mid", "steep"]),
    ("case_name='mid'", ["mid"]),
    ([("mu_pw", ">", 0.5)], ["flat"]),
    ("case_name=x' OR '1'='1", []),                       # text is a bound value, never SQL
])
def test_where_filters(three, where, names):
    rows = load_runs(three, where)
    assert sorted(r["case_name"] for r in rows) == names


@pytest.mark.parametrize("where, message", [
    ("mu_wall<0.5", "did you mean mu_pw"),
    ("half_angle<30", "did you mean half_angle_deg"),
    ("params_json=x", "not a catalog column"),
    ("case_name;DROP TABLE runs=1", "expected key<op>value"),
    ("mu_pw~0.5", "expected key<op>value"),
    ("mu_pw<abc", "not a finite number"),
    ("mu_pw<null", "NULL can only be compared"),
])
def test_where_errors(three, where, message):
    with pytest.raises(ValueError, match=message):
        load_runs(three, where)
    assert len(load_runs(three)) == 3      # the table survived


def test_parse_where_binds_values():
    sql, params = parse_where(["mu_pw<0.5", "verdict=mass"])
    assert sql == '"mu_pw" < ? AND "verdict" = ?' and params == [0.5, "mass"]


def test_exports(three, tmp_path):
    with Catalog(three) as cat:
        assert cat.export_csv(tmp_path / "all.csv") == 3
        n = cat.export_json(tmp_path / "funnel.json", where="verdict=funnel")
        buf = io.StringIO()
        cat.export_csv(buf, where="mu_pw<0.3")
    assert n == 1
    rows = list(csv.DictReader(open(tmp_path / "all.csv")))
    assert len(rows) == 3 and list(rows[0]) == list(C.COLUMN_NAMES)
    assert {r["case_name"]: float(r["mu_pw"]) for r in rows} == {"steep": 0.2, "mid": 0.4, "flat": 0.6}
    data = json.load(open(tmp_path / "funnel.json"))
    assert data[0]["case_name"] == "flat" and data[0]["params"]["contact"]["model"] == "hooke"
    assert data[0]["regime"]["verdict"] == "funnel" and "params_json" not in data[0]
    assert [r["case_name"] for r in csv.DictReader(io.StringIO(buf.getvalue()))] == ["steep"]


def test_scan_and_relative_paths(tmp_path):
    root = tmp_path / "results"
    _run(root / "sweep", "a", "ha")
    _run(root / "sweep", "b", "hb")
    with Catalog(root) as cat:
        assert cat.scan() == 2
        assert cat.scan() == 0
        rows = cat.runs(order_by="case_hash")
        assert [r["run_dir"] for r in rows] == ["sweep/a", "sweep/b"]
        assert cat.run_path(rows[0]) == (root / "sweep" / "a").resolve()


# ------------------------------------------------------------------------------------ crash safety
_WRITER = textwrap.dedent("""
    import sys, time
    sys.path[:0] = [{repo!r}, {tests!r}]
    import synthetic as S
    from pathlib import Path
    from workbench.store.catalog import Catalog, row_from_result
    root, prefix, n, mode = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]), sys.argv[4]

    def row(i):
        case = S.make_case(f"{{prefix}}{{i:05d}}", mu_pp=0.001 * i, mu_pw=0.002 * i)
        result = S.make_result(f"{{prefix}}{{i:05d}}", case, mass_flow_rate_kg_s=0.01 * i,
                               regime={{"verdict": "mass", "i": i}})
        return row_from_result(result, root / result["case"]["name"], root)

    with Catalog(root) as cat:
        for i in range(n):
            cat.add_row(row(i))
            print(i, flush=True)
        if mode == "hang":      # die inside an open transaction
            r = row(99999)
            cat._conn.execute("BEGIN IMMEDIATE")
            cat._conn.execute("INSERT INTO runs (" + ",".join(r) + ") VALUES (" + ",".join("?" * len(r)) + ")",
                              list(r.values()))
            cat._conn.execute("UPDATE runs SET mu_pp = -1")
            print("in-transaction", flush=True)
            time.sleep(60)
""")


def _writer(tmp_path, root, prefix, n, mode="loop"):
    script = tmp_path / "writer.py"
    script.write_text(_WRITER.format(repo=str(REPO), tests=str(TESTS)))
    return subprocess.Popen([sys.executable, str(script), str(root), prefix, str(n), mode],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _check_rows_complete(root, prefix):
    """Every row present is complete and self-consistent; returns the indices present."""
    with Catalog(root, create=False) as cat:
        assert cat.integrity_check() == "ok"
        rows = [r for r in cat.runs() if r["case_hash"].startswith(prefix) and r["case_hash"][len(prefix):].isdigit()]
    seen = []
    for r in rows:
        for name, _t, not_null in C.COLUMNS:
            if not_null:
                assert r[name] is not None, name
        i = int(r["case_hash"][len(prefix):])
        assert r["case_name"] == f"{prefix}{i:05d}"
        params = json.loads(r["params_json"])
        assert params["particles"]["mu"] == r["mu_pp"] == pytest.approx(0.001 * i)
        assert r["mu_pw"] == pytest.approx(0.002 * i)
        assert r["mass_flow_rate_kg_s"] == pytest.approx(0.01 * i)
        assert json.loads(r["regime_json"])["i"] == i
        seen.append(i)
    return sorted(seen)


def test_kill_9_mid_loop_leaves_valid_catalog(tmp_path):
    root = tmp_path / "results"
    proc = _writer(tmp_path, root, "k", 100000)
    try:
        for _ in range(40):                      # let it commit a few dozen rows, then kill it mid-stream
            assert proc.stdout.readline(), proc.stderr.read()
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    seen = _check_rows_complete(root, "k")
    assert len(seen) >= 40 and seen == list(range(len(seen)))   # committed in order, none torn
    with Catalog(root) as cat:                   # a new writer gets the lock
        cat.add_run(_run(tmp_path / "other", "after", "after-kill"))
        assert cat.has("after-kill")


def test_kill_9_inside_transaction_rolls_back(tmp_path):
    root = tmp_path / "results"
    proc = _writer(tmp_path, root, "t", 5, mode="hang")
    try:
        lines = [proc.stdout.readline().strip() for _ in range(6)]
        assert lines[-1] == "in-transaction", proc.stderr.read()
        with sqlite3.connect(root / C.CATALOG_FILE, timeout=0.1) as other:   # the writer holds the lock
            with pytest.raises(sqlite3.OperationalError, match="locked"):
                other.execute("BEGIN IMMEDIATE")
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert _check_rows_complete(root, "t") == [0, 1, 2, 3, 4]   # no row 99999, no mu_pp = -1
    with Catalog(root) as cat:
        assert not cat.has("t99999")
        cat.add_row(C.row_from_result(S.make_result("t-new"), root / "new", root))
        assert len(cat) == 6


def test_concurrent_writers(tmp_path):
    root = tmp_path / "results"
    with Catalog(root):
        pass                                      # create the schema once, as a sweep's parent would
    procs = [_writer(tmp_path, root, p, 150) for p in ("a", "b")]
    t0 = time.time()
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    assert _check_rows_complete(root, "a") == list(range(150))
    assert _check_rows_complete(root, "b") == list(range(150))
    assert time.time() - t0 < 60



def test_a_fresh_catalog_opened_by_four_writers_at_once(tmp_path):
    """Two sweeps started together both create the catalog. SQLite takes the journal-mode switch's exclusive
    lock without its busy handler, so before the retry about 3% of such opens failed with "database is
    locked" (reported as "not a results catalog"); 60 rounds of 4 openers had ~7 failures expected then."""
    import threading
    failures = []
    for trial in range(60):
        folder = tmp_path / f"r{trial}"
        start = threading.Barrier(4)

        def open_it():
            start.wait()
            try:
                with Catalog(folder) as cat:
                    assert cat.journal_mode == "wal"
                    assert len(cat) == 0
            except Exception as exc:          # collected: an assert inside a thread would not fail the test
                failures.append(repr(exc))
        threads = [threading.Thread(target=open_it) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert failures == []


def test_a_catalog_locked_past_the_timeout_names_the_wait(tmp_path):
    root = tmp_path / "results"
    with Catalog(root):
        pass
    holder = sqlite3.connect(root / "catalog.sqlite", isolation_level=None)
    holder.execute("BEGIN EXCLUSIVE")          # as a writer stuck mid-transaction would
    try:
        t0 = time.monotonic()
        with pytest.raises(C.CatalogBusyError) as err:
            with Catalog(root, timeout_s=0.3) as cat:
                cat.add_row(C.row_from_result(S.make_result("t-late"), root / "late", root))
        assert time.monotonic() - t0 < 5
        assert "stayed locked" in str(err.value) and "0.3 s (timeout_s)" in str(err.value)
        assert isinstance(err.value, OSError)     # so the CLI reports it as an error, not a traceback
    finally:
        holder.execute("ROLLBACK")
        holder.close()


# ------------------------------------------------------------------------------------ hopper results
def _cli(argv, capsys):
    from workbench import cli
    rc = cli.main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_table_csv_json(three, tmp_path, capsys):
    rc, out, _ = _cli(["results", str(three), "--where", "mu_pw<0.5", "--sort", "mu_pw"], capsys)
    assert rc == 0
    lines = out.splitlines()
    assert lines[0].split()[:3] == ["case", "engine", "kind"]
    assert [ln.split()[0] for ln in lines[2:4]] == ["steep", "mid"] and lines[-1] == "2 runs"
    assert "31.8" in lines[2] and "0.2100" in lines[2] and "mass" in lines[2]
    rc, out, _ = _cli(["results", str(three), "--csv"], capsys)
    assert rc == 0 and len(list(csv.DictReader(io.StringIO(out)))) == 3
    target = tmp_path / "out.json"
    rc, out, err = _cli(["results", str(three), "--json", "--out", str(target), "--where=verdict=funnel"], capsys)
    assert rc == 0 and out == "" and "wrote 1 run" in err
    assert json.load(open(target))[0]["case_name"] == "flat"


def test_cli_errors_and_scan(tmp_path, capsys):
    rc, _, err = _cli(["results", str(tmp_path / "nothing")], capsys)
    assert rc == 2 and "no catalog" in err
    root = tmp_path / "results"
    _run(root, "one", "h1")
    rc, out, err = _cli(["results", str(root), "--scan"], capsys)
    assert rc == 0 and "1 run(s) added" in err and out.splitlines()[-1] == "1 run"
    rc, _, err = _cli(["results", str(root), "--where", "mu_wal=0.4"], capsys)
    assert rc == 2 and "mu_wal" in err and "did you mean mu_pw" in err
