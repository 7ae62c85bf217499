"""Case files: the TOML schema of one hopper run, its validation, overrides and content hash.

A case is one TOML file (one particle material, one wall material). Everything about the schema lives in
ONE table, :data:`SCHEMA`: it drives validation, defaults, the documented example (``cases/example.toml``,
regenerated with ``python3 -m workbench.case --example``) and the Markdown reference
(``python3 -m workbench.case --markdown``).

Loading::

    case = load_case("cases/thesis/wedge16_demo.toml", overrides=["drain.max_time_s=3"])
    case.hash                      # '3f0c...' (16 hex digits)
    case.get("particles.count")    # 5340
    case.to_toml()                 # the resolved case; load(to_toml(c)) has the same hash

Rules
- Case files are data: read with ``tomllib`` only (never ``eval``).
- Every problem is a :class:`CaseError` (a ``ValueError``) naming the dotted key, the value and the allowed
  range, with a "did you mean" for misspelt keys and enum values. All problems of a file are reported at once.
- Overrides (``--set drain.max_time_s=3``) use TOML value syntax (bare words are strings, so
  ``contact.model=hooke`` works), are applied before validation, and must name a key of the schema.
  Overriding ``time.dt_s`` drops a ``time.rayleigh_fraction`` of the file and vice versa (they are
  mutually exclusive).
- A case resolves to ONE canonical dict: defaults filled, paths absolute, ``geometry.mesh_units`` as a float
  scale, floats normalised to 15 significant digits. Its hash is sha256 of the canonical JSON (sorted keys)
  with the mesh file replaced by the sha256 of its contents and without ``description`` (documentation
  only); the first 16 hex digits are kept. Same hash, same run.
- Paths in a case resolve relative to the case file (``Case.base_dir``).

Units: SI everywhere, angles in degrees (``half_angle_deg``).
"""
from __future__ import annotations

import copy
import difflib
import hashlib
import json
import math
import os
import re
import sys
import tempfile
import textwrap
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

__all__ = [
    "CaseError",
    "Case",
    "Field",
    "SCHEMA",
    "SECTIONS",
    "GEOMETRY_KINDS",
    "load_case",
    "case_from_dict",
    "resolve_geometry",
    "parse_override",
    "parse_grid",
    "apply_overrides",
    "canonical_json",
    "case_hash",
    "schema_markdown",
    "example_toml",
]


class CaseError(ValueError):
    """A case file problem. ``errors`` lists ``(dotted_key, message)``; ``key``/``value``/``allowed`` are
    those of the first problem (``value`` is ``None`` for a missing key)."""

    def __init__(self, errors: list[tuple[str, str]] | str, *, source: str | None = None,
                 key: str | None = None, value: Any = None, allowed: str | None = None):
        if isinstance(errors, str):
            errors = [(key or "", errors, value)]
        # entries are (key, message) or (key, message, value)
        self.errors = [(e[0], e[1]) for e in errors]
        self.values = [e[2] if len(e) > 2 else None for e in errors]
        self.source = source
        self.key = key if key is not None else (self.errors[0][0] if self.errors else None)
        self.value = value if value is not None else (self.values[0] if self.values else None)
        self.allowed = allowed
        head = f"case {source}: " if source else "case: "
        if len(self.errors) == 1:
            msg = head + self.errors[0][1]
        else:
            msg = head + f"{len(self.errors)} problems:\n" + "\n".join(f"  - {m}" for _, m in self.errors)
        super().__init__(msg)


# ----------------------------------------------------------------------------------------------- schema
REQUIRED = "<required>"   # sentinel: the key must be given
OPTIONAL = "<optional>"   # sentinel: the key may be absent (then it is absent from the canonical dict too)

GEOMETRY_KINDS = ("wedge", "pyramid", "cone", "bin_cylinder", "bin_square", "mesh")
ANALYTIC_KINDS = ("wedge", "pyramid", "cone", "bin_cylinder", "bin_square")
MESH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}

SECTIONS = ("geometry", "particles", "walls", "contact", "time", "fill", "settle", "drain", "output", "engine")
SECTION_DOCS = {
    "": "one hopper run: geometry, one particle material, one wall material, time step, protocol, output",
    "geometry": "the hopper; outlet plane z = 0, axis vertical (z up), see workbench.geometry",
    "particles": "one particle material (thesis Table 3 glass beads with the softened E of its LIGGGHTS runs)",
    "walls": "one wall material (thesis Table 3 steel, softened E); friction of particle-wall contacts",
    "contact": "contact laws (thesis Ch. 4: Hertz-Mindlin or Hooke, rolling resistance)",
    "time": "time step: give dt_s OR rayleigh_fraction (default), not both",
    "fill": "how particles are placed before settling (workbench.fill)",
    "settle": "settling with the valve closed",
    "drain": "valve open: discharge until the hopper is empty or a stop criterion holds",
    "output": "what a run writes besides result.json and arrays.npz",
    "engine": "DEM engine options",
}


@dataclass(frozen=True)
class Field:
    """One key of the schema.

    ``kind`` of value: ``int``, ``float``, ``str``, ``bool``, ``enum`` (one of ``choices``), ``float_list``,
    ``path`` (a file path, made absolute relative to the case file), ``units`` (``m``/``cm``/``mm`` or a
    positive float scale). ``default`` is a value, :data:`REQUIRED` or :data:`OPTIONAL`;
    ``default_by_kind`` overrides it per geometry kind. ``kinds``: geometry kinds the key applies to
    (empty = all). Range: ``lo``/``hi`` with ``lo_open``/``hi_open``. ``example`` is the value shown in
    ``cases/example.toml`` for a required key.
    """

    key: str
    kind: str
    doc: str
    default: Any = REQUIRED
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    kinds: tuple = ()
    default_by_kind: Mapping[str, Any] = field(default_factory=dict)
    unit: str = ""
    example: Any = None
    pattern: str | None = None

    @property
    def section(self) -> str:
        return self.key.split(".")[0] if "." in self.key else ""

    @property
    def name(self) -> str:
        return self.key.split(".")[-1]

    def default_for(self, geometry_kind: str | None) -> Any:
        if geometry_kind is not None and geometry_kind in self.default_by_kind:
            return self.default_by_kind[geometry_kind]
        return self.default

    def applies_to(self, geometry_kind: str | None) -> bool:
        return not self.kinds or geometry_kind is None or geometry_kind in self.kinds

    def allowed(self) -> str:
        """Human-readable allowed range/type."""
        if self.kind == "enum":
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "bool":
            return "true or false"
        if self.kind == "str":
            return "a string" + (f" matching {self.pattern}" if self.pattern else "")
        if self.kind == "path":
            return "a file path (relative to the case file)"
        if self.kind == "units":
            return "'m', 'cm', 'mm' or a scale factor > 0 (file units -> metres)"
        what = {"int": "an integer", "float": "a number", "float_list": "a list of numbers"}[self.kind]
        rng = self.range_text()
        return what + (f" with {rng}" if rng else "")

    def range_text(self, var: str = "value") -> str:
        parts = []
        if self.lo is not None and self.hi is not None:
            parts.append(f"{_num(self.lo)} {'<' if self.lo_open else '<='} {var} "
                         f"{'<' if self.hi_open else '<='} {_num(self.hi)}")
        elif self.lo is not None:
            parts.append(f"{var} {'>' if self.lo_open else '>='} {_num(self.lo)}")
        elif self.hi is not None:
            parts.append(f"{var} {'<' if self.hi_open else '<='} {_num(self.hi)}")
        return "".join(parts)

    def in_range(self, v: float) -> bool:
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            return False
        if self.hi is not None and (v > self.hi or (self.hi_open and v == self.hi)):
            return False
        return True


def _num(x: float) -> str:
    return repr(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(x)


_G = "geometry."
SCHEMA: tuple[Field, ...] = (
    # --- top level
    Field("name", "str", "case name: letters, digits, '_', '.', '-'", REQUIRED,
          pattern=r"[A-Za-z0-9_.-]+", example="example_wedge16"),
    Field("description", "str", "free text (documentation only: not part of the hash)", ""),
    Field("seed", "int", "random seed (fill jitter / random placement, anything stochastic)", 1, lo=0),
    # --- geometry
    Field(_G + "kind", "enum", "hopper type", REQUIRED, choices=GEOMETRY_KINDS, example="wedge"),
    Field(_G + "half_angle_deg", "float",
          "wall half angle from the vertical; 90 = flat-bottomed bin (mesh: metadata only)",
          REQUIRED, lo=0.0, hi=90.0, lo_open=True, unit="deg", example=20.2,
          default_by_kind={"bin_cylinder": 90.0, "bin_square": 90.0, "mesh": OPTIONAL}),
    Field(_G + "outlet_m", "float",
          "outlet size: slot width (wedge), side (pyramid, bin_square), diameter (cone, bin_cylinder); "
          "mesh: metadata", REQUIRED, lo=0.0, lo_open=True, unit="m", example=0.0318),
    Field(_G + "top_width_m", "float",
          "wedge width / pyramid and bin_square side / cone and bin_cylinder diameter of the vertical bin "
          "(mesh: metadata, measured from the mesh when absent)", REQUIRED, lo=0.0, lo_open=True, unit="m",
          example=0.201, default_by_kind={"mesh": OPTIONAL}),
    Field(_G + "bin_height_m", "float", "height of the vertical section above the converging part", 0.0,
          lo=0.0, unit="m", kinds=ANALYTIC_KINDS, example=0.9),
    Field(_G + "depth_m", "float", "wedge only: periodic depth of the slab (x axis)", REQUIRED,
          lo=0.0, lo_open=True, unit="m", kinds=("wedge",), example=0.01598),
    Field(_G + "segments", "int", "cone and bin_cylinder only: segments of the tessellated circle", 96,
          lo=16, hi=1024, kinds=("cone", "bin_cylinder")),
    Field(_G + "mesh_file", "path", "mesh only: STL/OBJ/PLY file of the walls, relative to the case file",
          REQUIRED, kinds=("mesh",), example="hopper.stl"),
    Field(_G + "mesh_units", "units", "mesh only: units of the mesh file ('m', 'cm', 'mm' or a scale factor)",
          "m", kinds=("mesh",)),
    Field(_G + "outlet_z_m", "float", "mesh only: z of the outlet plane in the (scaled) mesh; moved to z = 0",
          0.0, kinds=("mesh",), unit="m"),
    Field(_G + "outlet_kind", "enum", "mesh only: shape of the outlet (metadata for Beverloo and charts)",
          REQUIRED, choices=("slot", "square", "circle"), kinds=("mesh",), example="circle"),
    # --- particles
    Field("particles.count", "int", "number of particles", REQUIRED, lo=1, example=5340),
    Field("particles.diameter_m", "float", "mean particle diameter", REQUIRED, lo=0.0, lo_open=True,
          unit="m", example=0.007),
    Field("particles.diameter_spread", "float",
          "relative half-width of a uniform diameter distribution: d in [d(1-s), d(1+s)]", 0.0,
          lo=0.0, hi=0.5, hi_open=True),
    Field("particles.density_kg_m3", "float", "particle density (glass, Table 3)", 2500.0, lo=0.0,
          lo_open=True, unit="kg/m^3"),
    Field("particles.youngs_modulus_pa", "float",
          "Young's modulus (thesis LIGGGHTS runs: 1.1e6; real glass, Table 3: 110e9)", 1.1e6, lo=0.0,
          lo_open=True, unit="Pa"),
    Field("particles.poisson_ratio", "float", "Poisson's ratio (glass, Table 3)", 0.25, lo=0.0, hi=0.5,
          hi_open=True),
    Field("particles.restitution", "float", "particle-particle coefficient of restitution (glass-glass)", 0.9,
          lo=0.0, hi=1.0, lo_open=True),
    Field("particles.mu", "float", "particle-particle sliding friction (Table 2: 0.122 or 0.32)", 0.122,
          lo=0.0),
    Field("particles.mu_roll", "float", "particle-particle rolling friction", 0.122, lo=0.0),
    # --- walls
    Field("walls.youngs_modulus_pa", "float",
          "wall Young's modulus (thesis LIGGGHTS runs: 2.16e6; real steel, Table 3: 206e9)", 2.16e6, lo=0.0,
          lo_open=True, unit="Pa"),
    Field("walls.poisson_ratio", "float", "wall Poisson's ratio (steel, Table 3)", 0.3, lo=0.0, hi=0.5,
          hi_open=True),
    Field("walls.restitution", "float", "particle-wall coefficient of restitution (glass-steel)", 0.5,
          lo=0.0, hi=1.0, lo_open=True),
    Field("walls.mu", "float",
          "particle-wall sliding friction (Table 2: steel 0.364/0.236, sandpaper 0.799/0.669)", 0.364, lo=0.0),
    Field("walls.mu_roll", "float", "particle-wall rolling friction", 0.364, lo=0.0),
    # --- contact
    Field("contact.model", "enum", "normal/tangential law: Hertz-Mindlin or Hooke (linear spring-dashpot)",
          "hertz", choices=("hertz", "hooke")),
    Field("contact.rolling", "enum", "rolling resistance: off, cdt (constant directional torque), epsd",
          "cdt", choices=("off", "cdt", "epsd")),
    Field("contact.characteristic_velocity_m_s", "float", "Hooke only: impact velocity V of k_n (Eq. 55)",
          1.0, lo=0.0, lo_open=True, unit="m/s"),
    # --- time
    Field("time.dt_s", "float", "absolute time step (excludes rayleigh_fraction)", OPTIONAL, lo=0.0,
          lo_open=True, unit="s", example=5e-5),
    Field("time.rayleigh_fraction", "float",
          "time step as a fraction of the Rayleigh time (default when dt_s is absent)", 0.15, lo=0.0,
          hi=1.0, lo_open=True),
    # --- fill
    Field("fill.method", "enum", "particle placement: lattice, random (sequential addition) or pour",
          "lattice", choices=("lattice", "random", "pour")),
    # --- settle
    Field("settle.max_time_s", "float", "longest settling time", 1.5, lo=0.0, lo_open=True, unit="s"),
    Field("settle.min_time_s", "float", "shortest settling time (<= max_time_s)", 0.2, lo=0.0, unit="s"),
    Field("settle.ke_per_particle_j", "float",
          "settled when the mean kinetic energy per particle is below this", 1e-8, lo=0.0, unit="J"),
    # --- drain
    Field("drain.max_time_s", "float", "longest drain time after the valve opens", 10.0, lo=0.0, lo_open=True,
          unit="s"),
    Field("drain.stop_mass_fraction", "float", "stop when the mass left falls to this fraction (0 = empty)",
          0.0, lo=0.0, hi=1.0, hi_open=True),
    Field("drain.stop_rate_rel_stderr", "float",
          "stop once the flow rate's relative standard error is below this (0 = off)", 0.0, lo=0.0, hi=1.0,
          hi_open=True),
    # --- output
    Field("output.mass_interval_s", "float", "interval of the load-cell (mass in hopper) samples", 0.01,
          lo=0.0, lo_open=True, unit="s"),
    Field("output.snapshot_interval_s", "float", "interval of particle snapshots (0 = none)", 0.0, lo=0.0,
          unit="s"),
    Field("output.snapshot_times_s", "float_list", "extra snapshot times after valve opening, ascending", [],
          lo=0.0, unit="s"),
    Field("output.vtk", "bool", "also write VTK files of the snapshots", False),
    # --- engine
    Field("engine.threads", "int", "worker threads (0 = all cores)", 0, lo=0),
    Field("engine.skin_fraction", "float", "Verlet skin as a fraction of the mean diameter (0.3: fewest rebuilds "
          "for the least extra list work in drains, BENCHMARKS.md)", 0.3, lo=0.0,
          hi=1.0, lo_open=True),
    Field("engine.max_overlap_fraction", "float", "blow-up bound: largest contact overlap as a fraction of the "
          "smaller radius before the run stops (soft Hooke springs settle deeper)", 0.5, lo=0.0, hi=1.0,
          lo_open=True),
)

FIELDS: dict[str, Field] = {f.key: f for f in SCHEMA}
EXCLUSIVE = (("time.dt_s", "time.rayleigh_fraction"),)


def _section_fields(section: str) -> list[Field]:
    return [f for f in SCHEMA if f.section == section]


def _did_you_mean(word: str, candidates: Iterable[str]) -> str:
    m = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f"; did you mean {m[0]!r}?" if m else ""


# ------------------------------------------------------------------------------------------- validation
def _norm_float(x: float) -> float:
    y = float(format(float(x), ".15g"))
    return 0.0 if y == 0.0 else y


def _check_value(f: Field, value: Any, base_dir: Path, errors: list) -> Any:
    """Type/range check one value; return its canonical form (or None after appending an error)."""
    key = f.key

    def bad(problem: str):
        errors.append((key, f"{key} = {value!r}: {problem}; allowed: {f.allowed()}", value))
        return None

    if f.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            return bad(f"expected an integer, got {type(value).__name__}")
        if not f.in_range(value):
            return bad("out of range")
        return int(value)
    if f.kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return bad(f"expected a number, got {type(value).__name__}")
        if not math.isfinite(value):
            return bad("not a finite number")
        if not f.in_range(value):
            return bad("out of range")
        return _norm_float(value)
    if f.kind == "float_list":
        if not isinstance(value, list):
            return bad(f"expected a list of numbers, got {type(value).__name__}")
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                return bad(f"element {v!r} is not a finite number")
            if not f.in_range(v):
                return bad(f"element {v!r} out of range")
            out.append(_norm_float(v))
        if any(b <= a for a, b in zip(out, out[1:])):
            return bad("not in strictly ascending order")
        return out
    if f.kind == "bool":
        if not isinstance(value, bool):
            return bad(f"expected true or false, got {type(value).__name__}")
        return value
    if f.kind == "str":
        if not isinstance(value, str):
            return bad(f"expected a string, got {type(value).__name__}")
        if f.pattern and not re.fullmatch(f.pattern, value):
            return bad("invalid characters")
        return value
    if f.kind == "enum":
        if not isinstance(value, str) or value not in f.choices:
            hint = _did_you_mean(value, f.choices) if isinstance(value, str) else ""
            errors.append((key, f"{key} = {value!r} is not allowed; allowed: {f.allowed()}{hint}", value))
            return None
        return value
    if f.kind == "path":
        if not isinstance(value, str) or not value:
            return bad("expected a file path string")
        p = Path(value).expanduser()
        if not p.is_absolute():
            p = base_dir / p
        p = Path(os.path.normpath(p))
        if not p.is_file():
            return bad(f"file not found: {p}")
        return str(p)
    if f.kind == "units":
        if isinstance(value, str):
            if value not in MESH_UNITS:
                errors.append((key, f"{key} = {value!r} is not allowed; allowed: {f.allowed()}"
                                    f"{_did_you_mean(value, MESH_UNITS)}", value))
                return None
            return MESH_UNITS[value]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            return bad("expected a unit name or a positive scale")
        return _norm_float(value)
    raise AssertionError(f.kind)  # pragma: no cover


def _validate(raw: Mapping[str, Any], base_dir: Path, source: str | None,
              sections: Iterable[str] | None = None) -> dict:
    """Validate a raw case dict; return the canonical dict or raise CaseError with every problem."""
    errors: list[tuple[str, str]] = []
    if not isinstance(raw, Mapping):
        raise CaseError([("", f"a case must be a table, got {type(raw).__name__}")], source=source)
    top_keys = [f.name for f in _section_fields("")]
    want_sections = tuple(sections) if sections is not None else ("",) + SECTIONS
    # unknown top-level keys / sections
    for k, v in raw.items():
        if k in SECTIONS:
            if not isinstance(v, Mapping):
                errors.append((k, f"{k} = {v!r}: expected a table [{k}]"))
            continue
        if k in top_keys:
            continue
        errors.append((k, f"unknown key {k!r}{_did_you_mean(k, list(SECTIONS) + top_keys)}"))
    geom_raw = raw.get("geometry") if isinstance(raw.get("geometry"), Mapping) else {}
    gkind = geom_raw.get("kind") if geom_raw.get("kind") in GEOMETRY_KINDS else None
    out: dict[str, Any] = {}
    for section in want_sections:
        if section == "":
            src: Mapping = raw
        else:
            src = raw.get(section, {})
            if not isinstance(src, Mapping):
                continue
        fields = _section_fields(section)
        names = {f.name: f for f in fields}
        if section:
            for k in src:
                if k not in names:
                    m = difflib.get_close_matches(k, list(names), n=1, cutoff=0.6)
                    hint = f"; did you mean {section}.{m[0]}?" if m else ""
                    errors.append((f"{section}.{k}", f"unknown key {section}.{k} = {src[k]!r}{hint}; "
                                                     f"keys of [{section}]: {', '.join(names)}", src[k]))
        dst: dict[str, Any] = {}
        for f in fields:
            present = f.name in src
            if present and not f.applies_to(gkind):
                errors.append((f.key, f"{f.key} = {src[f.name]!r}: applies only to geometry.kind = "
                                      + " | ".join(repr(k) for k in f.kinds) + f", not {gkind!r}"))
                continue
            if not f.applies_to(gkind):
                continue
            if present:
                v = _check_value(f, src[f.name], base_dir, errors)
                if v is not None:
                    dst[f.name] = v
                continue
            d = f.default_for(gkind)
            if d is REQUIRED:
                if f.section == "geometry" and gkind is None and f.name != "kind":
                    continue  # kind missing or invalid: already reported, kind-specific keys unknowable
                where = f" for geometry.kind = {gkind!r}" if f.kinds or f.default_by_kind else ""
                errors.append((f.key, f"{f.key} is required{where}; allowed: {f.allowed()} ({f.doc})"))
            elif d is OPTIONAL:
                pass
            else:  # defaults pass the same checks, which also bring them to canonical form
                dst[f.name] = _check_value(f, copy.deepcopy(d), base_dir, errors)
        if section == "":
            out.update(dst)
        else:
            out[section] = dst
    # mutually exclusive keys
    for a, b in EXCLUSIVE:
        sa, ka = a.split(".")
        sb, kb = b.split(".")
        if sa in out and ka in raw.get(sa, {}) and kb in raw.get(sb, {}):
            errors.append((a, f"{a} = {raw[sa][ka]!r} and {b} = {raw[sb][kb]!r} are both given; "
                              f"allowed: exactly one of them"))
        elif sa in out and ka in out[sa]:
            out[sb].pop(kb, None)  # the default of the other one does not apply
    # cross-field checks
    st = out.get("settle", {})
    if "min_time_s" in st and "max_time_s" in st and st["min_time_s"] > st["max_time_s"]:
        errors.append(("settle.min_time_s", f"settle.min_time_s = {st['min_time_s']!r} exceeds settle.max_time_s "
                                            f"= {st['max_time_s']!r}; allowed: 0 <= min_time_s <= max_time_s"))
    if errors:
        raise CaseError(errors, source=source)
    return out


def resolve_geometry(geometry: Mapping[str, Any], base_dir: str | os.PathLike = ".") -> dict:
    """Validate a ``[geometry]`` table alone and return its canonical form (defaults filled)."""
    return _validate({"geometry": dict(geometry)}, Path(base_dir).resolve(), None, sections=("geometry",))["geometry"]


# -------------------------------------------------------------------------------------------- overrides
_NUMERIC = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def _parse_value(text: str) -> Any:
    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    if _NUMERIC.fullmatch(text):
        return float(text) if any(c in text for c in ".eE") else int(text)
    return text  # bare word: a string (enum values, paths)


def parse_override(text: str) -> tuple[str, Any]:
    """``"drain.max_time_s=3"`` -> ``("drain.max_time_s", 3)``; values in TOML syntax, bare words are strings."""
    if "=" not in text:
        raise CaseError([("", f"override {text!r}: expected KEY=VALUE, e.g. drain.max_time_s=3")])
    key, _, value = text.partition("=")
    key = key.strip()
    if not key:
        raise CaseError([("", f"override {text!r}: empty key")])
    return key, _parse_value(value)


def _split_top_level(text: str) -> list[str]:
    parts, depth, cur, quote = [], 0, [], None
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = None
            continue
        if ch in "\"'":
            quote = ch
        elif ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return parts


def parse_grid(text: str) -> tuple[str, list[Any]]:
    """``"walls.mu=0.1,0.3"`` -> ``("walls.mu", [0.1, 0.3])`` (commas inside [...] do not split)."""
    key, _, value = text.partition("=")
    if not _ or not key.strip():
        raise CaseError([("", f"grid {text!r}: expected KEY=V1,V2,..., e.g. walls.mu=0.1,0.3")])
    return key.strip(), [_parse_value(v) for v in _split_top_level(value) if v.strip()]


def _normalise_overrides(overrides) -> list[tuple[str, Any]]:
    if overrides is None:
        return []
    if isinstance(overrides, Mapping):
        return list(overrides.items())
    out = []
    for o in overrides:
        out.append(parse_override(o) if isinstance(o, str) else tuple(o))
    return out


def apply_overrides(raw: Mapping[str, Any], overrides) -> dict:
    """Return a copy of a raw case dict with dotted-key overrides applied (before validation).

    ``overrides``: a mapping ``{"drain.max_time_s": 3}``, or a list of ``"k=v"`` strings or ``(k, v)`` pairs.
    Unknown keys are a :class:`CaseError` (with a did-you-mean).
    """
    d = copy.deepcopy(dict(raw))
    items = _normalise_overrides(overrides)
    errors = []
    keys_set = {k for k, _ in items}
    for key, value in items:
        if key not in FIELDS:
            if key in SECTIONS:
                errors.append((key, f"override {key}: is a section; give a key inside it, e.g. "
                                    f"{_section_fields(key)[0].key}"))
            else:
                errors.append((key, f"override: unknown key {key}{_did_you_mean(key, FIELDS)}"))
            continue
        f = FIELDS[key]
        if f.section == "":
            d[f.name] = value
            continue
        sec = d.setdefault(f.section, {})
        if not isinstance(sec, dict):
            errors.append((key, f"override {key}: [{f.section}] is not a table in the case"))
            continue
        sec[f.name] = value
        for a, b in EXCLUSIVE:
            other = b if key == a else a if key == b else None
            if other and other not in keys_set:
                d.get(other.split(".")[0], {}).pop(other.split(".")[1], None)
    if errors:
        raise CaseError(errors, source="overrides")
    return d


# ------------------------------------------------------------------------------------------------- Case
def _sha256_file(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def canonical_json(data: Mapping[str, Any]) -> str:
    """The hashed form: sorted keys, no whitespace, the mesh file replaced by ``sha256:<digest of contents>``,
    ``description`` left out."""
    d = copy.deepcopy(dict(data))
    d.pop("description", None)
    g = d.get("geometry", {})
    if "mesh_file" in g:
        g["mesh_file"] = "sha256:" + _sha256_file(g["mesh_file"])
    return json.dumps(d, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def case_hash(data: Mapping[str, Any]) -> str:
    """First 16 hex digits of sha256(:func:`canonical_json`)."""
    return hashlib.sha256(canonical_json(data).encode()).hexdigest()[:16]


@dataclass(frozen=True, eq=False)
class Case:
    """A validated case: ``data`` is the canonical dict (do not mutate it; use :meth:`to_dict`), ``hash`` its
    content hash; two cases are equal when their hashes are."""

    data: dict
    base_dir: Path
    source: Path | None = None
    hash: str = ""

    def __eq__(self, other) -> bool:
        return isinstance(other, Case) and other.hash == self.hash

    def __hash__(self) -> int:
        return hash(self.hash)

    # -- access
    @property
    def name(self) -> str:
        return self.data["name"]

    @property
    def seed(self) -> int:
        return self.data["seed"]

    @property
    def description(self) -> str:
        return self.data["description"]

    def section(self, name: str) -> dict:
        """A copy of one section (``geometry``, ``particles``, ...)."""
        if name not in SECTIONS:
            raise KeyError(f"no section {name!r}; sections: {', '.join(SECTIONS)}")
        return copy.deepcopy(self.data[name])

    geometry = property(lambda self: self.section("geometry"))
    particles = property(lambda self: self.section("particles"))
    walls = property(lambda self: self.section("walls"))
    contact = property(lambda self: self.section("contact"))
    time = property(lambda self: self.section("time"))
    fill = property(lambda self: self.section("fill"))
    settle = property(lambda self: self.section("settle"))
    drain = property(lambda self: self.section("drain"))
    output = property(lambda self: self.section("output"))
    engine = property(lambda self: self.section("engine"))

    def get(self, key: str, default: Any = KeyError) -> Any:
        """Value of a dotted key (``"drain.max_time_s"``); a missing optional key gives ``default``."""
        if key not in FIELDS:
            raise KeyError(f"unknown key {key}{_did_you_mean(key, FIELDS)}")
        node: Any = self.data
        for part in key.split("."):
            if not isinstance(node, Mapping) or part not in node:
                if default is KeyError:
                    raise KeyError(key)
                return default
            node = node[part]
        return copy.deepcopy(node)

    @property
    def max_diameter_m(self) -> float:
        """Largest particle diameter d (1 + spread), m."""
        p = self.data["particles"]
        return p["diameter_m"] * (1.0 + p["diameter_spread"])

    @property
    def mesh_path(self) -> Path | None:
        mf = self.data["geometry"].get("mesh_file")
        return Path(mf) if mf else None

    def to_dict(self) -> dict:
        return copy.deepcopy(self.data)

    def to_json(self) -> str:
        return json.dumps(self.data, indent=2, sort_keys=False)

    def to_toml(self, header: bool = True) -> str:
        """The resolved case as TOML (every key, defaults filled); loading it gives the same hash."""
        import tomli_w

        text = tomli_w.dumps(self.data)
        if header:
            src = f" from {self.source}" if self.source else ""
            text = f"# resolved case{src}\n# hash = {self.hash}\n" + text
        return text

    def write_toml(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_toml` atomically (temp file in the same folder, then ``os.replace``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".toml", dir=path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(self.to_toml())
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return path

    def with_overrides(self, overrides) -> "Case":
        """A new validated case with dotted-key overrides applied."""
        return case_from_dict(apply_overrides(self.data, overrides), self.base_dir, source=self.source)


def case_from_dict(d: Mapping[str, Any], base_dir: str | os.PathLike = ".", overrides=None, *,
                   source: str | os.PathLike | None = None) -> Case:
    """Validate a raw case dict (as read from TOML) and resolve it; paths resolve against ``base_dir``."""
    base = Path(base_dir).resolve()
    raw = apply_overrides(d, overrides) if overrides else copy.deepcopy(dict(d))
    data = _validate(raw, base, str(source) if source else None)
    return Case(data=data, base_dir=base, source=Path(source) if source else None, hash=case_hash(data))


def load_case(path: str | os.PathLike, overrides=None) -> Case:
    """Load, override and validate a TOML case file. Raises :class:`CaseError` (a ``ValueError``) naming
    the key, the value and the allowed range; ``FileNotFoundError`` when the file is missing."""
    path = Path(path)
    with open(path, "rb") as fh:
        try:
            raw = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise CaseError([("", f"not valid TOML: {exc}")], source=str(path)) from None
    return case_from_dict(raw, path.resolve().parent, overrides, source=path)


# ------------------------------------------------------------------------------------------ documentation
def _fmt_default(f: Field) -> str:
    parts = []
    d = f.default
    parts.append("required" if d is REQUIRED else "optional" if d is OPTIONAL else _toml_value(d))
    for k, v in f.default_by_kind.items():
        parts.append(f"{k}: " + ("required" if v is REQUIRED else "optional" if v is OPTIONAL else _toml_value(v)))
    return "; ".join(parts)


def _toml_value(v: Any) -> str:
    import tomli_w

    return tomli_w.dumps({"v": v}).split("=", 1)[1].strip()


def schema_markdown() -> str:
    """The schema as a Markdown table (key, type, default, allowed, applies to, meaning)."""
    rows = ["| key | type | default | allowed | kinds | meaning |", "| --- | --- | --- | --- | --- | --- |"]
    for f in SCHEMA:
        unit = f" [{f.unit}]" if f.unit else ""
        rows.append(f"| `{f.key}` | {f.kind} | {_fmt_default(f)} | {f.allowed()} | "
                    f"{', '.join(f.kinds) or 'all'} | {f.doc}{unit} |")
    return "\n".join(rows) + "\n"


def example_toml() -> str:
    """The documented example case (``cases/example.toml``): every key of the schema with its default (or an
    example value for a required key) and a comment; keys that do not apply to a wedge are commented out."""
    lines = [
        "# Documented example case: every key of the schema (workbench/case.py, SCHEMA) with its default.",
        "# GENERATED by `python3 -m workbench.case --example > cases/example.toml` - do not edit by hand.",
        "# Required keys show an example value. Keys that do not apply to this wedge (other geometry kinds)",
        "# or that exclude another key are commented out. Units: SI, angles in degrees.",
        f"# {SECTION_DOCS['']}",
        "",
    ]
    kind = "wedge"
    for section in ("",) + SECTIONS:
        if section:
            lines += ["", f"[{section}]", f"# {SECTION_DOCS[section]}"]
        for f in _section_fields(section):
            d = f.default_for(kind)
            active = f.applies_to(kind) and f.key != "time.dt_s"
            value = f.example if f.example is not None else d
            status = ("required" if d is REQUIRED else "optional, no default" if d is OPTIONAL
                      else f"default {_toml_value(d)}")
            if f.kinds:
                status += "; " + ", ".join(f.kinds) + " only"
            byk = [k for k, v in f.default_by_kind.items()]
            if byk:
                status += "; " + ", ".join(f"{k}: " + ("optional" if f.default_by_kind[k] is OPTIONAL else
                                                       "required" if f.default_by_kind[k] is REQUIRED else
                                                       _toml_value(f.default_by_kind[k])) for k in byk)
            rng = f.allowed()
            unit = f" [{f.unit}]" if f.unit else ""
            lines += textwrap.wrap(f"{f.doc}{unit}. {status}. Allowed: {rng}.", width=110,
                                   initial_indent="# ", subsequent_indent="#   ", break_on_hyphens=False)
            prefix = "" if active else "# "
            lines.append(f"{prefix}{f.name} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def _main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python3 -m workbench.case", description="case schema documentation")
    p.add_argument("--example", action="store_true", help="print the documented example case (TOML)")
    p.add_argument("--markdown", action="store_true", help="print the schema as a Markdown table")
    a = p.parse_args(argv)
    if a.markdown:
        sys.stdout.write(schema_markdown())
    else:
        sys.stdout.write(example_toml())
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(_main())
