"""The results catalog: an embedded SQLite database ``catalog.sqlite`` in a results folder, one row per run.

A row holds the run's identity (``case_hash`` - the primary key - case name, run folder relative to the
catalog, creation time, engine), its resolved parameters as JSON text plus promoted columns for queries,
its metrics, the regime verdict with its metrics as JSON, and the paths of its files.

Concurrency and crash safety:

- ``PRAGMA journal_mode=WAL`` and a busy timeout (30 s by default): readers never block the writer, and
  several writers (e.g. a sweep's workers, each adding its own run) queue on the database lock instead
  of failing. Each insert is one ``BEGIN IMMEDIATE ... COMMIT`` transaction (the write lock is taken
  up front, so two writers cannot deadlock upgrading a read lock).
- A writer killed at any point (even ``kill -9`` inside a transaction) leaves a valid database: the
  uncommitted transaction is rolled back by the next connection; a row is either complete or absent.
- WAL needs a local file system (not NFS/SMB shares). The ``-wal`` and ``-shm`` files beside the
  database are part of it while connections are open.

Queries: ``runs(where=...)`` takes terms ``key<op>value`` (ops ``= != < <= > >=``; ``==`` means ``=``),
keys restricted to :data:`QUERY_KEYS` and values always bound as SQL parameters (user text is never
interpolated into SQL). Several terms are ANDed. ``value`` ``null`` / ``none`` with ``=`` / ``!=`` tests
for NULL. Numeric columns compare numerically (a non-number value is an error).

Example::

    from workbench.store.catalog import Catalog, load_runs
    with Catalog("runs/") as cat:
        cat.add_run("runs/wedge_20deg_ab12cd")
        rows = cat.runs(where=["half_angle_deg<=25", "verdict=mass"])
        cat.export_csv("runs/catalog.csv")
    load_runs("runs/", where="engine=dem")
"""
from __future__ import annotations

import csv
import difflib
import io
import json
import os
import re
import sqlite3
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping, Sequence

from workbench.store.jsonsafe import finite_or_none

CATALOG_FILE = "catalog.sqlite"
SCHEMA_VERSION = 1
ENGINES = ("dem", "liggghts")

#: (column, SQL type, NOT NULL) in table order; types: TEXT, REAL, INTEGER
COLUMNS: tuple[tuple[str, str, bool], ...] = (
    ("case_hash", "TEXT", True),
    ("case_name", "TEXT", True),
    ("run_dir", "TEXT", True),
    ("created_utc", "TEXT", True),
    ("added_utc", "TEXT", True),
    ("engine", "TEXT", True),
    ("geometry_kind", "TEXT", False),
    ("half_angle_deg", "REAL", False),
    ("outlet_m", "REAL", False),
    ("mu_pp", "REAL", False),
    ("mu_pw", "REAL", False),
    ("mu_roll_pp", "REAL", False),
    ("mu_roll_pw", "REAL", False),
    ("contact_model", "TEXT", False),
    ("rolling_model", "TEXT", False),
    ("youngs_modulus_pa", "REAL", False),
    ("n_particles", "INTEGER", False),
    ("mass_flow_rate_kg_s", "REAL", False),
    ("mass_flow_rate_stderr_kg_s", "REAL", False),
    ("beverloo_kg_s", "REAL", False),
    ("wall_time_s", "REAL", False),
    ("particle_steps_per_s", "REAL", False),
    ("verdict", "TEXT", False),
    ("regime_json", "TEXT", False),
    ("inserts", "TEXT", False),                 # issue 17: the kinds of the case's [[inserts]], comma-separated
    ("velocity_cv", "REAL", False),             # mean CV of the section descent speeds (workbench.analysis.uniformity)
    ("slow_fraction", "REAL", False),
    ("never_exited_fraction", "REAL", False),
    ("residence_spread", "REAL", False),
    ("fifo_score", "REAL", False),
    ("uniformity_json", "TEXT", False),
    ("params_json", "TEXT", True),
    ("result_path", "TEXT", True),
    ("arrays_path", "TEXT", False),
    ("snapshots_path", "TEXT", False),
)
COLUMN_NAMES = tuple(c[0] for c in COLUMNS)
COLUMN_TYPES = {c[0]: c[1] for c in COLUMNS}
#: keys accepted by ``--where`` / ``runs(where=...)`` and ``order_by`` (the JSON blobs are not queryable)
QUERY_KEYS = tuple(c for c in COLUMN_NAMES if not c.endswith("_json"))
#: aliases accepted in --where (the stderr column's short name)
KEY_ALIASES = {"stderr": "mass_flow_rate_stderr_kg_s", "mass_flow_rate": "mass_flow_rate_kg_s",
               "beverloo": "beverloo_kg_s", "kind": "geometry_kind", "name": "case_name"}
OPS = ("!=", "<=", ">=", "==", "=", "<", ">")

_TERM = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(!=|<=|>=|==|=|<|>)\s*(.*?)\s*$")


def _utc_now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _get(d: Any, *path: str) -> Any:
    for key in path:
        if not isinstance(d, Mapping) or key not in d:
            return None
        d = d[key]
    return d


_num = finite_or_none  # the one reader of optional numbers (workbench.store.jsonsafe)


def _int(v: Any) -> int | None:
    x = _num(v)
    return None if x is None or x != int(x) else int(x)


def _text(v: Any) -> str | None:
    return None if v is None else str(v)


def _first(*values):
    for v in values:
        if v is not None:
            return v
    return None


def _json_text(obj: Any) -> str:
    """JSON text with NaN/inf replaced by null (:func:`workbench.store.jsonsafe.to_jsonable`; SQLite keeps the
    text as is)."""
    from workbench.store.jsonsafe import to_jsonable

    return json.dumps(to_jsonable(obj), sort_keys=True, allow_nan=False, default=str)


def row_from_result(result: Mapping, run_dir: str | os.PathLike, catalog_dir: str | os.PathLike) -> dict:
    """The catalog row for a run folder's ``result.json`` (``result``); missing keys become NULL.

    Promoted parameters are read from ``result["case"]`` (the resolved case): ``geometry.kind``,
    ``geometry.half_angle_deg``, ``geometry.outlet_m`` (falling back to ``result["geometry"]``),
    ``particles.mu`` -> mu_pp, ``walls.mu`` -> mu_pw, ``particles.mu_roll`` -> mu_roll_pp,
    ``walls.mu_roll`` -> mu_roll_pw, ``contact.model``, ``contact.rolling``,
    ``particles.youngs_modulus_pa``; ``n_particles`` from the result (else ``particles.count``).
    ``particle_steps_per_s`` is the result's value, else ``n_particles * steps / wall_time_s``. Issue 17:
    ``inserts`` (the kinds of the case's ``[[inserts]]``, comma-separated), ``velocity_cv``, ``slow_fraction``,
    ``never_exited_fraction``, ``residence_spread``, ``fifo_score`` from ``result["uniformity"]``
    (:mod:`workbench.analysis.uniformity`; its summary without the per-level bins in ``uniformity_json``).
    """
    if not isinstance(result, Mapping):
        raise ValueError(f"result: expected a JSON object, got {type(result).__name__}")
    case_hash = result.get("case_hash")
    if not isinstance(case_hash, str) or not case_hash:
        raise ValueError(f"case_hash={case_hash!r}: result.json must hold a non-empty case_hash string")
    run_dir = Path(run_dir)
    catalog_dir = Path(catalog_dir)
    case = result.get("case") if isinstance(result.get("case"), Mapping) else {}
    geo = result.get("geometry") if isinstance(result.get("geometry"), Mapping) else {}
    engine = _first(result.get("engine"), case.get("engine"), "dem")
    if engine not in ENGINES:
        raise ValueError(f"engine={engine!r}: expected one of {', '.join(ENGINES)}")

    def rel(p: Path) -> str:
        return Path(os.path.relpath(p.resolve(), catalog_dir.resolve())).as_posix()

    n_particles = _int(_first(result.get("n_particles"), _get(case, "particles", "count")))
    wall = _num(result.get("wall_time_s"))
    steps = _num(result.get("steps"))
    psps = _num(result.get("particle_steps_per_s"))
    if psps is None and n_particles and steps and wall and wall > 0:
        psps = n_particles * steps / wall
    regime = result.get("regime") if isinstance(result.get("regime"), Mapping) else None
    result_file = run_dir / "result.json"
    if "created_utc" in result and result["created_utc"]:
        created = str(result["created_utc"])
    elif result_file.exists():
        created = datetime.fromtimestamp(result_file.stat().st_mtime, timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    else:
        created = _utc_now()
    arrays = run_dir / "arrays.npz"
    snaps = run_dir / "snapshots" / "index.json"
    return {
        "case_hash": case_hash,
        "case_name": str(_first(case.get("name"), result.get("case_name"), _get(case, "meta", "name"),
                                run_dir.name)),
        "run_dir": rel(run_dir),
        "created_utc": created,
        "added_utc": _utc_now(),
        "engine": engine,
        "geometry_kind": _text(_first(_get(case, "geometry", "kind"), geo.get("kind"))),
        "half_angle_deg": _num(_first(_get(case, "geometry", "half_angle_deg"), geo.get("half_angle_deg"))),
        "outlet_m": _num(_first(_get(case, "geometry", "outlet_m"), geo.get("outlet_m"))),
        "mu_pp": _num(_get(case, "particles", "mu")),
        "mu_pw": _num(_get(case, "walls", "mu")),
        "mu_roll_pp": _num(_get(case, "particles", "mu_roll")),
        "mu_roll_pw": _num(_get(case, "walls", "mu_roll")),
        "contact_model": _text(_get(case, "contact", "model")),
        "rolling_model": _text(_get(case, "contact", "rolling")),
        "youngs_modulus_pa": _num(_get(case, "particles", "youngs_modulus_pa")),
        "n_particles": n_particles,
        "mass_flow_rate_kg_s": _num(result.get("mass_flow_rate_kg_s")),
        "mass_flow_rate_stderr_kg_s": _num(result.get("mass_flow_rate_stderr_kg_s")),
        "beverloo_kg_s": _num(_first(result.get("beverloo_kg_s"), _get(result, "beverloo", "mass_flow_rate_kg_s"))),
        "wall_time_s": wall,
        "particle_steps_per_s": psps,
        "verdict": _text(regime.get("verdict")) if regime else None,
        "regime_json": _json_text(regime) if regime else None,
        "inserts": (",".join(str(t.get("kind")) for t in case["inserts"] if isinstance(t, Mapping))
                    if isinstance(case.get("inserts"), list) and case["inserts"] else None),
        "velocity_cv": _num(_get(result, "uniformity", "cv_mean")),
        "slow_fraction": _num(_get(result, "uniformity", "slow_fraction")),
        "never_exited_fraction": _num(_get(result, "uniformity", "never_exited_fraction")),
        "residence_spread": _num(_get(result, "uniformity", "residence_spread")),
        "fifo_score": _num(_get(result, "uniformity", "fifo_score")),
        "uniformity_json": (_json_text({k: v for k, v in result["uniformity"].items() if k != "levels"})
                            if isinstance(result.get("uniformity"), Mapping) else None),
        "params_json": _json_text(case),
        "result_path": rel(result_file),
        "arrays_path": rel(arrays) if arrays.exists() else None,
        "snapshots_path": rel(snaps) if snaps.exists() else None,
    }


# --------------------------------------------------------------------------------------------- --where
def _resolve_key(key: str) -> str:
    k = key.strip().lower()
    k = KEY_ALIASES.get(k, k)
    if k in QUERY_KEYS:
        return k
    close = difflib.get_close_matches(k, list(QUERY_KEYS) + list(KEY_ALIASES), n=3, cutoff=0.5)
    hint = f"; did you mean {' or '.join(close)}?" if close else ""
    raise ValueError(f"--where key {key!r} is not a catalog column{hint} (known: {', '.join(QUERY_KEYS)})")


def parse_where(where: str | Sequence | None) -> tuple[str, list]:
    """SQL ``WHERE`` clause (without the keyword; "" if no terms) and its bound parameters.

    ``where``: a term ``"key<op>value"``, a list of terms, or ``(key, op, value)`` tuples. Keys are
    checked against :data:`QUERY_KEYS` (ValueError naming the key, with a did-you-mean); values are
    always bound parameters.
    """
    if where is None:
        return "", []
    if isinstance(where, (str, tuple)):
        where = [where]
    clauses, params = [], []
    for term in where:
        if isinstance(term, tuple):
            if len(term) != 3:
                raise ValueError(f"--where term {term!r}: expected (key, op, value)")
            key, op, value = term
        else:
            m = _TERM.match(str(term))
            if not m:
                raise ValueError(f"--where {term!r}: expected key<op>value with op one of {' '.join(OPS)} "
                                 "(e.g. half_angle_deg<=25)")
            key, op, value = m.groups()
            if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
                value = value[1:-1]
        col = _resolve_key(str(key))
        if op not in OPS:
            raise ValueError(f"--where {term!r}: operator {op!r} not one of {' '.join(OPS)}")
        op = "=" if op == "==" else op
        is_null = value is None or (isinstance(value, str) and value.strip().lower() in ("null", "none"))
        if is_null:
            if op not in ("=", "!="):
                raise ValueError(f"--where {term!r}: NULL can only be compared with = or !=")
            clauses.append(f'"{col}" IS {"NOT " if op == "!=" else ""}NULL')
            continue
        if COLUMN_TYPES[col] in ("REAL", "INTEGER"):
            x = _num(value)
            if x is None:
                raise ValueError(f"--where {term!r}: {col} is numeric, value {value!r} is not a finite number")
            value = x
        else:
            value = str(value)
        clauses.append(f'"{col}" {op} ?')   # col comes from the whitelist, never from the user text
        params.append(value)
    return " AND ".join(clauses), params


# --------------------------------------------------------------------------------------------- catalog

class CatalogBusyError(TimeoutError):
    """Another process held the results catalog's lock for longer than the caller's ``timeout_s``."""

    @classmethod
    def after(cls, path, timeout_s: float) -> "CatalogBusyError":
        return cls(f"{path}: the results catalog stayed locked by another writer for {timeout_s:g} s (timeout_s); "
                   "retry later or raise timeout_s")


def _is_lock_error(exc: BaseException) -> bool:
    return isinstance(exc, sqlite3.OperationalError) and any(
        word in str(exc).lower() for word in ("database is locked", "database table is locked", "busy"))


def _retry_locked(call, path, timeout_s: float):
    """``call()``, retried while SQLite reports the database locked, for up to ``timeout_s`` seconds.

    SQLite honours ``busy_timeout`` for ordinary reads and writes but not for every lock it takes (the
    journal-mode switch on a fresh file, a schema read racing another connection's first transaction), so a
    catalog opened by two sweeps at once would otherwise fail at random. Raises CatalogBusyError (naming the
    file and the wait) once the time is up; any other error passes through unchanged.
    """
    deadline = time.monotonic() + timeout_s
    pause_s = 0.002
    while True:
        try:
            return call()
        except sqlite3.OperationalError as exc:
            if not _is_lock_error(exc):
                raise
            if time.monotonic() >= deadline:
                raise CatalogBusyError.after(path, timeout_s) from None
            time.sleep(pause_s)
            pause_s = min(2 * pause_s, 0.1)

class Catalog:
    """The SQLite catalog of a results folder (``<dir>/catalog.sqlite``). Use as a context manager.

    Args:
        directory: the results folder (created if ``create`` and missing).
        create: create the database if it does not exist (else FileNotFoundError).
        timeout_s: how long a writer waits for the lock held by another writer.
    """

    def __init__(self, directory: str | os.PathLike, *, create: bool = True, timeout_s: float = 30.0,
                 readonly: bool = False):
        self.directory = Path(directory)
        self.path = self.directory / CATALOG_FILE
        self.readonly = readonly
        self._conn = None
        self._timeout_s = float(timeout_s)
        if self.directory.exists() and not self.directory.is_dir():
            raise ValueError(f"{self.directory}: is a file, not a results folder")
        if self.path.is_dir():
            raise ValueError(f"{self.path}: is a folder, not a results catalog")
        if not self.path.exists():
            if not create or readonly:
                raise FileNotFoundError(f"{self.path}: no catalog here (build one with `hopper results "
                                        f"{self.directory} --scan`, or add runs with Catalog.add_run)")
            self.directory.mkdir(parents=True, exist_ok=True)
        elif not readonly and not os.access(self.path, os.W_OK):
            raise ValueError(f"{self.path}: the results catalog is not writable")
        try:
            if readonly:   # a read command never writes: no table creation, no WAL switch
                uri = "file:" + str(self.path.resolve()).replace("?", "%3f").replace("#", "%23") + "?mode=ro"
                self._conn = sqlite3.connect(uri, uri=True, timeout=timeout_s, isolation_level=None)
            else:
                self._conn = sqlite3.connect(self.path, timeout=timeout_s, isolation_level=None)
            self._conn.row_factory = sqlite3.Row
            self._conn.execute(f"PRAGMA busy_timeout = {int(timeout_s * 1000)}")
            if readonly:
                self.journal_mode = str(self._conn.execute("PRAGMA journal_mode").fetchone()[0]).lower()
                if not self._is_catalog():
                    raise ValueError(f"{self.path}: not a results catalog (no runs table of schema "
                                     f"{SCHEMA_VERSION}; build one with `hopper results {self.directory} --scan`)")
                return
            if self.path.stat().st_size > 0 and _retry_locked(
                    lambda: not self._schema_ok() and self._has_other_tables(), self.path, timeout_s):
                raise ValueError(f"{self.path}: not a results catalog (an SQLite database with other tables); "
                                 "it is left untouched")
            # WAL; where the file system cannot do it, SQLite keeps its rollback journal (still atomic). The
            # switch takes an exclusive lock and SQLite does not call its busy handler for it, hence the retry.
            self.journal_mode = _retry_locked(
                lambda: str(self._conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]).lower(),
                self.path, timeout_s)
            self._conn.execute("PRAGMA synchronous = FULL")
            _retry_locked(self._ensure_schema, self.path, timeout_s)
        except CatalogBusyError:
            self.close()
            raise
        except sqlite3.DatabaseError as exc:
            self.close()
            raise ValueError(f"{self.path}: not a results catalog ({exc})") from None
        except BaseException:
            self.close()
            raise

    def _is_catalog(self) -> bool:
        """A results catalog, possibly of an older schema 1 (columns added later may be missing): a meta table
        with a schema version and a runs table keyed by case_hash."""
        try:
            row = self._conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
            cols = {r[1] for r in self._conn.execute("PRAGMA table_info(runs)")}
        except sqlite3.OperationalError:
            return False
        return row is not None and "case_hash" in cols

    def _has_other_tables(self) -> bool:
        names = {r[0] for r in self._conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        return bool(names - {"meta", "runs"})

    # context manager
    def __enter__(self) -> "Catalog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def _ensure_schema(self) -> None:
        if self._schema_ok():
            return
        cols = ",\n  ".join(f'"{n}" {t}{" NOT NULL" if nn else ""}{" PRIMARY KEY" if n == "case_hash" else ""}'
                            for n, t, nn in COLUMNS)
        self._begin_write()
        try:
            self._conn.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            self._conn.execute(f"CREATE TABLE IF NOT EXISTS runs (\n  {cols}\n)")
            row = self._conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
            if row is None:
                self._conn.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
            elif int(row[0]) > SCHEMA_VERSION:
                raise ValueError(f"{self.path}: schema_version {row[0]} is newer than this workbench "
                                 f"understands ({SCHEMA_VERSION})")
            have = {r[1] for r in self._conn.execute("PRAGMA table_info(runs)")}
            for n, t, _nn in COLUMNS:      # columns added by later versions of schema 1 (nullable)
                if n not in have:
                    self._conn.execute(f'ALTER TABLE runs ADD COLUMN "{n}" {t}')
            self._conn.execute("COMMIT")
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise

    def _begin_write(self) -> None:
        """``BEGIN IMMEDIATE`` (SQLite waits ``busy_timeout`` for the write lock); a lock still held after that
        is a CatalogBusyError naming the file and the wait, not a bare "database is locked"."""
        try:
            self._conn.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as exc:
            if not _is_lock_error(exc):
                raise
            raise CatalogBusyError.after(self.path, self._timeout_s) from None

    def _schema_ok(self) -> bool:
        """True if the tables exist with every column (no write lock needed then)."""
        try:
            row = self._conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        except sqlite3.OperationalError:
            return False
        if row is None or int(row[0]) != SCHEMA_VERSION:
            return False
        have = {r[1] for r in self._conn.execute("PRAGMA table_info(runs)")}
        return set(COLUMN_NAMES) <= have

    # writing
    def add_run(self, run_dir: str | os.PathLike, *, on_conflict: str = "replace") -> dict:
        """Add the run folder ``run_dir`` (reads its ``result.json``) in one transaction; returns the row.

        ``on_conflict`` for a case_hash already present: "replace" (default: the newer run wins),
        "ignore" (keep the old row; the old row is returned) or "error" (ValueError).
        """
        from workbench.store.runfolder import RESULT_JSON, load_json
        run_dir = Path(run_dir)
        rpath = run_dir / RESULT_JSON
        if not rpath.is_file():
            raise FileNotFoundError(f"{rpath}: run folder has no {RESULT_JSON}")
        result = load_json(rpath)
        row = row_from_result(result, run_dir, self.directory)
        return self.add_row(row, on_conflict=on_conflict)

    def add_row(self, row: Mapping, *, on_conflict: str = "replace") -> dict:
        """Insert a complete row (see :func:`row_from_result`) in one ``BEGIN IMMEDIATE`` transaction."""
        if on_conflict not in ("replace", "ignore", "error"):
            raise ValueError(f"on_conflict={on_conflict!r}: expected 'replace', 'ignore' or 'error'")
        unknown = set(row) - set(COLUMN_NAMES)
        if unknown:
            raise ValueError(f"row: unknown columns {sorted(unknown)}")
        for name, _t, nn in COLUMNS:
            if nn and row.get(name) is None:
                raise ValueError(f"row.{name}: required (NOT NULL)")
        values = [row.get(n) for n in COLUMN_NAMES]
        verb = {"replace": "INSERT OR REPLACE", "ignore": "INSERT OR IGNORE", "error": "INSERT"}[on_conflict]
        sql = f'{verb} INTO runs ({", ".join(chr(34) + n + chr(34) for n in COLUMN_NAMES)}) ' \
              f'VALUES ({", ".join("?" * len(COLUMN_NAMES))})'
        self._begin_write()
        try:
            self._conn.execute(sql, values)
            self._conn.execute("COMMIT")
        except sqlite3.IntegrityError:
            self._conn.execute("ROLLBACK")
            raise ValueError(f"case_hash={row['case_hash']!r}: already in the catalog (on_conflict='error')") from None
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        return self.get(row["case_hash"])

    def scan(self, directory: str | os.PathLike | None = None, *, on_conflict: str = "ignore",
             problems: list | None = None) -> int:
        """Add every complete run folder under ``directory`` (default: the catalog's folder); returns how many
        rows were added or replaced. Folders that are not complete (failed, interrupted, running, a partial or
        unreadable result.json, staging folders) are not added: each is appended to ``problems`` (if given) as
        a :class:`workbench.store.staging.FolderState` with its state and why."""
        from workbench.store.staging import scan_states

        root = Path(directory) if directory is not None else self.directory
        added = 0
        for st in scan_states(root):
            if not st.complete:
                if problems is not None:
                    problems.append(st)
                continue
            if on_conflict == "ignore" and self.has(st.case_hash):
                continue
            try:
                self.add_run(st.path, on_conflict=on_conflict)
                added += 1
            except (OSError, ValueError) as exc:
                if problems is not None:
                    from workbench.store.staging import FolderState

                    problems.append(FolderState(st.path, "corrupt", st.case_hash, f"not catalogued: {exc}"))
        return added

    def remove_runs_at(self, run_dir: str | os.PathLike, *, keep_hash: str | None = None) -> int:
        """Delete the rows whose run folder is ``run_dir`` (except ``keep_hash``); returns how many. Used when a
        run folder is replaced (``hopper run --overwrite``) so no row points at a run that is gone."""
        rel = Path(os.path.relpath(Path(run_dir).resolve(), self.directory.resolve())).as_posix()
        self._begin_write()
        try:
            cur = self._conn.execute("DELETE FROM runs WHERE run_dir = ? AND case_hash IS NOT ?", (rel, keep_hash))
            self._conn.execute("COMMIT")
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        return int(cur.rowcount)

    # reading
    def has(self, case_hash: str) -> bool:
        return self._conn.execute("SELECT 1 FROM runs WHERE case_hash = ?", (case_hash,)).fetchone() is not None

    def get(self, case_hash: str) -> dict | None:
        r = self._conn.execute("SELECT * FROM runs WHERE case_hash = ?", (case_hash,)).fetchone()
        return dict(r) if r is not None else None

    def __len__(self) -> int:
        return int(self._conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0])

    def runs(self, where: str | Sequence | None = None, *, order_by: str = "created_utc",
             descending: bool = False) -> list[dict]:
        """Rows (dicts of the :data:`COLUMNS`) matching ``where`` (see :func:`parse_where`), sorted by
        ``order_by`` (a query key) then case_hash. JSON columns are returned as text."""
        clause, params = parse_where(where)
        col = _resolve_key(order_by)
        sql = "SELECT * FROM runs"
        if clause:
            sql += f" WHERE {clause}"
        sql += f' ORDER BY "{col}" {"DESC" if descending else "ASC"}, case_hash ASC'
        return [dict(r) for r in self._conn.execute(sql, params)]

    def run_path(self, row: Mapping) -> Path:
        """Absolute run folder of a row."""
        return (self.directory / row["run_dir"]).resolve()

    # export
    def export_csv(self, path_or_file, where=None) -> int:
        """Write the matching rows as CSV (header = column names; JSON columns as text). ``path_or_file``
        is a path (written atomically) or an open text file. Returns the number of rows."""
        rows = self.runs(where)
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(COLUMN_NAMES), lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})
        _emit(path_or_file, buf.getvalue())
        return len(rows)

    def export_json(self, path_or_file, where=None) -> int:
        """Write the matching rows as a JSON list; ``params_json`` / ``regime_json`` are decoded into
        ``params`` / ``regime`` objects. Returns the number of rows."""
        out = []
        for r in self.runs(where):
            r = dict(r)
            r["params"] = json.loads(r.pop("params_json")) if r.get("params_json") else None
            rj = r.pop("regime_json")
            r["regime"] = json.loads(rj) if rj else None
            out.append(r)
        _emit(path_or_file, json.dumps(out, indent=2, allow_nan=False) + "\n")
        return len(out)

    def integrity_check(self) -> str:
        """``PRAGMA integrity_check`` ("ok" for a sound database)."""
        return str(self._conn.execute("PRAGMA integrity_check").fetchone()[0])


def _emit(path_or_file, text: str) -> None:
    if hasattr(path_or_file, "write"):
        path_or_file.write(text)
        return
    from workbench.store.runfolder import write_text_atomic
    write_text_atomic(path_or_file, text)


def load_runs(directory: str | os.PathLike, where: str | Sequence | None = None) -> list[dict]:
    """Rows of ``<directory>/catalog.sqlite`` matching ``where`` (FileNotFoundError if there is none)."""
    with Catalog(directory, create=False) as cat:
        return cat.runs(where)
