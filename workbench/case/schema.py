"""The case schema: every key of a hopper case (one table, :data:`SCHEMA`) and its validation.

The package :mod:`workbench.case` holds the rest: override and grid syntax (``overrides``), the validated
:class:`Case` with its hash and loading (``model``), the generated documentation (``docs``).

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
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

__all__ = ["CaseError", "Field", "SCHEMA", "FIELDS", "SECTIONS", "GEOMETRY_KINDS", "resolve_geometry",
           "INSERT_SCHEMA", "INSERT_FIELDS", "INSERT_KINDS"]


class CaseError(ValueError):
    """A case file problem. ``errors`` lists ``(dotted_key, message)``; ``key``/``value``/``allowed`` are
    those of the first problem (``value`` is ``None`` for a missing key)."""

    def __init__(self, errors: list[tuple[str, str]] | str, *, source: str | None = None,
                 key: str | None = None, value: Any = None, allowed: str | None = None, head: str | None = None):
        if isinstance(errors, str):
            errors = [(key or "", errors, value)]
        # entries are (key, message) or (key, message, value)
        self.errors = [(e[0], e[1]) for e in errors]
        self.values = [e[2] if len(e) > 2 else None for e in errors]
        self.source = source
        self.key = key if key is not None else (self.errors[0][0] if self.errors else None)
        self.value = value if value is not None else (self.values[0] if self.values else None)
        self.allowed = allowed
        if head is None:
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
#: square cross-section kinds: geometry.sector_deg may only be 180 or 90 (their 4-fold rotational symmetry)
SQUARE_SECTOR_KINDS = ("pyramid", "bin_square")
MESH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}

SECTIONS = ("geometry", "particles", "walls", "contact", "time", "fill", "settle", "drain", "output", "engine")
SECTION_DOCS = {
    "": "one hopper run: geometry, one particle material, one wall material, time step, protocol, output",
    "geometry": "the hopper; outlet plane z = 0, axis vertical (z up), see workbench.build.geometry",
    "particles": "one particle material (thesis Table 3 glass beads with the softened E of its LIGGGHTS runs)",
    "walls": "one wall material (thesis Table 3 steel, softened E); friction of particle-wall contacts",
    "contact": "contact laws (thesis Ch. 4: Hertz-Mindlin or Hooke, rolling resistance)",
    "time": "time step: give dt_s OR rayleigh_fraction (default), not both",
    "fill": "how particles are placed before settling (workbench.build.fill)",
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
    ``cases/example.toml`` for a required key. ``hash_omit_default``: a key added after case hashes were
    published (run folders, catalogs, stored references): left out of the case hash while it holds its default,
    so every earlier case keeps its hash; any other value is hashed.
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
    hash_omit_default: bool = False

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
        if self.kind == "float3":
            return "a list of 3 numbers [x, y, z]"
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
    Field("name", "str", "case name: letters, digits, '_', '.', '-', at most 100 characters (it names the run "
          "folder)", REQUIRED, pattern=r"[A-Za-z0-9_.-]{1,100}", example="example_wedge16"),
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
    Field(_G + "depth_walls", "enum", "wedge only: what closes the slab's depth: 'periodic' (absent: the thesis' "
          "periodic slab) or 'plates' (the lab's slab: flat front and back plates at x = 0 and x = depth_m, issue 18)",
          OPTIONAL, choices=("periodic", "plates"), kinds=("wedge",), example="plates"),
    Field(_G + "plate_material", "enum", "depth_walls = 'plates' only: the plates' material, which sets their "
          "elastic constants and restitution: 'glass' (the particles' own: Table 3 glass, e glass-glass) or "
          "'acrylic' (PMMA: the [walls] E and nu, e = walls.restitution; assumed, see docs/VALIDATION.md)",
          OPTIONAL, choices=("glass", "acrylic"), kinds=("wedge",), example="glass"),
    Field(_G + "plate_mu", "float", "depth_walls = 'plates' only: particle-plate sliding friction (glass plate: "
          "Table 2 'Glass', a pyrex plate: 0.122 / 0.320)", OPTIONAL, lo=0.0, kinds=("wedge",), example=0.122),
    Field(_G + "plate_mu_roll", "float", "depth_walls = 'plates' only: particle-plate rolling friction", OPTIONAL,
          lo=0.0, kinds=("wedge",), example=0.05),
    Field(_G + "segments", "int", "cone and bin_cylinder only: segments of the tessellated circle", 96,
          lo=16, hi=1024, kinds=("cone", "bin_cylinder")),
    Field(_G + "sector_deg", "float",
          "cone, bin_cylinder, pyramid and bin_square only: simulate one sector of this angle (360/n deg) with "
          "rotational periodic images across its two cut planes; round hoppers: n = 2, 3, 4, ... an integer dividing "
          "geometry.segments; square hoppers: 180 or 90 (a square maps onto itself only under 90/180/270 deg; below "
          "an outlet of 7.1 particle diameters a quarter's outlet chord b sin(45 deg) is under 5 d, which biases "
          "the rate or arches: use 180 there); "
          "the hopper's walls must map onto themselves under the rotation; particles.count "
          "stays the full hopper's (the sector holds count/n) and rates are reported per sector and for the full "
          "hopper (x n); [[inserts]] must repeat every sector_deg about the axis (coaxial cone inserts, solid or "
          "symmetric-lattice baffles; others are refused); absent or 360 = the full hopper", OPTIONAL, lo=0.0, hi=360.0, lo_open=True, unit="deg",
          kinds=("cone", "bin_cylinder", "pyramid", "bin_square"), example=45.0),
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
    Field("particles.size_distribution", "enum",
          "particle size distribution (workbench.build.size_distribution): 'uniform' (d (1 + spread U(-1, 1)) with "
          "diameter_spread), 'lognormal' (ln d normal: diameter_m is the count median d_50, with size_sigma_ln and "
          "size_z_max) or 'table' (a sieve table of diameters and mass fractions, size_table; diameter_m is then only "
          "the nominal size of labels and the Verlet skin)", "uniform", choices=("uniform", "lognormal", "table"),
          hash_omit_default=True),
    Field("particles.size_sigma_ln", "float", "size_distribution = 'lognormal' only: standard deviation of ln d "
          "(geometric standard deviation exp(sigma))", OPTIONAL, lo=0.0, hi=1.0, lo_open=True, example=0.2),
    Field("particles.size_z_max", "float", "size_distribution = 'lognormal' only: truncation at d_50 exp(+-z "
          "sigma) (resampled; the DEM needs a largest diameter; absent: 3)", OPTIONAL, lo=1.0, hi=5.0, example=3.0),
    Field("particles.size_table", "path", "size_distribution = 'table' only: CSV file (relative to the case file) "
          "with a header line and the columns diameter_m, mass_fraction (sieve classes, fractions summing to 1); "
          "hashed by its contents", OPTIONAL, example="sizes.csv"),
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
    Field("particles.cohesion_energy_density_j_m3", "float",
          "particle-particle SJKR cohesion energy density k_c (LIGGGHTS 3.8 'cohesion sjkr': attractive force "
          "k_c x contact area while particles overlap; 0 = cohesionless, the thesis' beads)", 0.0, lo=0.0,
          hi=1e9, unit="J/m^3", hash_omit_default=True),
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
    Field("walls.cohesion_energy_density_j_m3", "float",
          "particle-wall SJKR cohesion energy density k_c (as particles.cohesion_energy_density_j_m3)", 0.0,
          lo=0.0, hi=1e9, unit="J/m^3", hash_omit_default=True),
    # --- contact
    Field("contact.model", "enum", "normal/tangential law: Hertz-Mindlin or Hooke (linear spring-dashpot)",
          "hertz", choices=("hertz", "hooke")),
    Field("contact.rolling", "enum", "rolling resistance: off, cdt (constant directional torque), epsd",
          "cdt", choices=("off", "cdt", "epsd")),
    Field("contact.cdt_limiter", "bool",
          "cap the CDT rolling torque so it never reverses a relative rotation within a step (true); false = "
          "LIGGGHTS 3.8's plain CDT, which chatters around zero relative rotation (for side-by-side runs)", True,
          hash_omit_default=True),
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
    Field("drain.stall_time_s", "float",
          "stop when no particle has left the hopper for this long after the first second (flow stopped: an arch "
          "or a stagnant rest)", 0.5, lo=0.0, lo_open=True, hi=60.0, unit="s", hash_omit_default=True),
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
    Field("output.uniformity_levels_m", "float_list", "heights of the flow-uniformity sections "
          "(workbench.analysis.uniformity; absent: 5 levels over the bed plus the level of every insert and tube "
          "row)", OPTIONAL, lo=0.0, unit="m", example=[0.05, 0.1]),
    Field("output.velocity_sample_interval_s", "float", "interval of the in-memory velocity samples of the "
          "uniformity measures (absent: 0.02 s)", OPTIONAL, lo=0.0, lo_open=True, unit="s", example=0.02),
    # --- engine
    Field("engine.threads", "int", "worker threads (0 = all cores)", 0, lo=0),
    Field("engine.skin_fraction", "float", "Verlet skin as a fraction of the mean diameter (0.3: fewest rebuilds "
          "for the least extra list work in drains, BENCHMARKS.md)", 0.3, lo=0.0,
          hi=1.0, lo_open=True),
    Field("engine.loop", "enum", "run loop: auto (the compiled loop, a sector's steps included), compiled (the "
          "steps between writer events in one compiled call) or python (one Python iteration per step, the "
          "reference); the trajectories are the same (tests/test_dem_loop.py), only the speed differs", "auto",
          choices=("auto", "compiled", "python"), hash_omit_default=True),
    Field("engine.max_overlap_fraction", "float", "blow-up bound: largest contact overlap as a fraction of the "
          "smaller radius before the run stops (soft Hooke springs settle deeper)", 0.5, lo=0.0, hi=1.0,
          lo_open=True),
)

FIELDS: dict[str, Field] = {f.key: f for f in SCHEMA}
EXCLUSIVE = (("time.dt_s", "time.rayleigh_fraction"),)

# ------------------------------------------------------------------------------------- [[inserts]] (issue 17)
#: internals placed inside the hopper (workbench.build.internals); an array of tables, each with a ``kind``
INSERT_KINDS = ("cone_insert", "baffle", "tube_bank", "mesh")
INSERTS_DOC = ("internals inside the hopper, any number, each an [[inserts]] table with a kind "
               "(workbench.build.internals): they keep one particle diameter from the walls and from each other "
               "(a baffle and the ends of a 3-D tube bank reach the walls with a gap of 0.2 diameters)")
_I = "inserts."
INSERT_SCHEMA: tuple[Field, ...] = (
    Field(_I + "kind", "enum", "insert type: cone_insert (BINSERT-type inner cone, open at both ends), baffle "
          "(perforated plate), tube_bank (horizontal tubes), mesh (a user STL/OBJ/PLY)", REQUIRED,
          choices=INSERT_KINDS, example="cone_insert"),
    Field(_I + "name", "str", "label in messages, plots and meshes (default: <kind>_<index>)", OPTIONAL,
          pattern=r"[A-Za-z0-9_.-]{1,40}", example="binsert"),
    # cone_insert
    Field(_I + "z_bottom_m", "float", "cone_insert: height of the insert's outlet (its lower rim) above the hopper "
          "outlet", REQUIRED, lo=0.0, lo_open=True, unit="m", kinds=("cone_insert",), example=0.05),
    Field(_I + "bottom_diameter_m", "float", "cone_insert: diameter of its outlet (slot hopper: gap width of the "
          "inner V; square hopper: side)", REQUIRED, lo=0.0, lo_open=True, unit="m", kinds=("cone_insert",),
          example=0.03),
    Field(_I + "top_diameter_m", "float", "cone_insert: diameter of its upper rim (> bottom_diameter_m)",
          REQUIRED, lo=0.0, lo_open=True, unit="m", kinds=("cone_insert",), example=0.09),
    Field(_I + "half_angle_deg", "float", "cone_insert: wall half angle from the vertical (its height is "
          "(top - bottom) / (2 tan half_angle))", REQUIRED, lo=0.0, hi=90.0, lo_open=True, hi_open=True,
          unit="deg", kinds=("cone_insert",), example=20.0),
    # baffle
    Field(_I + "z_m", "float", "baffle: height of the plate where it crosses the hopper axis", REQUIRED, lo=0.0,
          lo_open=True, unit="m", kinds=("baffle",), example=0.1),
    Field(_I + "tilt_deg", "float", "baffle: inclination of the plate from the horizontal (tilted about the x axis)",
          0.0, lo=0.0, hi=60.0, unit="deg", kinds=("baffle",)),
    Field(_I + "hole_diameter_m", "float", "baffle: diameter of the holes (absent: a solid plate)", OPTIONAL,
          lo=0.0, lo_open=True, unit="m", kinds=("baffle",), example=0.02),
    Field(_I + "pitch_m", "float", "baffle: centre distance of neighbouring holes (excludes open_area_fraction)",
          OPTIONAL, lo=0.0, lo_open=True, unit="m", kinds=("baffle",), example=0.03),
    Field(_I + "open_area_fraction", "float", "baffle: open area of the hole pattern instead of pitch_m "
          "(square: pi D^2 / (4 p^2), hexagonal: pi D^2 / (2 sqrt(3) p^2)); 0 = solid plate", OPTIONAL, lo=0.0,
          hi=0.9, hi_open=True, kinds=("baffle",), example=0.35),
    Field(_I + "pattern", "enum", "baffle: hole lattice", "hexagonal", choices=("square", "hexagonal"),
          kinds=("baffle",)),
    Field(_I + "hole_segments", "int", "baffle: vertices of each hole polygon (on the true circle)", 12, lo=6,
          hi=64, kinds=("baffle",)),
    # tube_bank
    Field(_I + "tube_diameter_m", "float", "tube_bank: outer diameter of the tubes", REQUIRED, lo=0.0,
          lo_open=True, unit="m", kinds=("tube_bank",), example=0.02),
    Field(_I + "horizontal_pitch_m", "float", "tube_bank: centre distance of the tubes in a row (along y)",
          REQUIRED, lo=0.0, lo_open=True, unit="m", kinds=("tube_bank",), example=0.05),
    Field(_I + "vertical_pitch_m", "float", "tube_bank: centre distance of the rows", REQUIRED, lo=0.0,
          lo_open=True, unit="m", kinds=("tube_bank",), example=0.05),
    Field(_I + "rows", "int", "tube_bank: number of rows", 1, lo=1, hi=100, kinds=("tube_bank",)),
    Field(_I + "layout", "enum", "tube_bank: inline (a tube on the axis in every row) or staggered (every other "
          "row shifted by half a pitch)", "inline", choices=("inline", "staggered"), kinds=("tube_bank",)),
    Field(_I + "first_row_z_m", "float", "tube_bank: height of the lowest row's tube axes", REQUIRED, lo=0.0,
          lo_open=True, unit="m", kinds=("tube_bank",), example=0.2),
    Field(_I + "segments", "int", "tube_bank: facets around each tube", 24, lo=8, hi=256, kinds=("tube_bank",)),
    # mesh
    Field(_I + "mesh_file", "path", "mesh: STL/OBJ/PLY file of the insert, relative to the case file", REQUIRED,
          kinds=("mesh",), example="insert.stl"),
    Field(_I + "mesh_units", "units", "mesh: units of the mesh file ('m', 'cm', 'mm' or a scale factor)", "m",
          kinds=("mesh",)),
    Field(_I + "offset_m", "float3", "mesh: translation added to the (scaled) mesh, in the hopper's frame (outlet "
          "plane z = 0)", [0.0, 0.0, 0.0], unit="m", kinds=("mesh",)),
    Field(_I + "closed", "bool", "mesh: the mesh is a closed solid (its inside is kept free of particles)",
          False, kinds=("mesh",)),
)
INSERT_FIELDS: dict[str, Field] = {f.key: f for f in INSERT_SCHEMA}


def _validate_inserts(value: Any, base_dir: Path, errors: list) -> list:
    """Validate the ``inserts`` array (each table against :data:`INSERT_SCHEMA`, keys of its kind only);
    return the canonical list. Problems are named ``inserts[i].key``."""
    if not isinstance(value, list) or not all(isinstance(t, Mapping) for t in value):
        errors.append(("inserts", f"inserts = {value!r}: expected an array of tables ([[inserts]] sections)", value))
        return []
    out = []
    names = {f.name: f for f in INSERT_SCHEMA}
    for i, tab in enumerate(value):
        where = f"inserts[{i}]"
        kind = tab.get("kind")
        n0 = len(errors)
        if kind not in INSERT_KINDS:
            if kind is None:
                errors.append((f"{where}.kind", f"{where}.kind is required; allowed: one of "
                               + ", ".join(repr(k) for k in INSERT_KINDS)))
            else:
                errors.append((f"{where}.kind", f"{where}.kind = {kind!r} is not allowed; allowed: one of "
                               + ", ".join(repr(k) for k in INSERT_KINDS)
                               + ((_did_you_mean(kind, INSERT_KINDS) or next(
                                   (f"; did you mean {k!r}?" for k in INSERT_KINDS if k.startswith(kind[:4])), ""))
                                  if isinstance(kind, str) and kind else ""), kind))
            continue
        own = [f for f in INSERT_SCHEMA if f.applies_to(kind)]
        own_names = [f.name for f in own]
        for k in tab:
            if k not in names:
                m = difflib.get_close_matches(k, own_names, n=1, cutoff=0.6)
                errors.append((f"{where}.{k}", f"unknown key {where}.{k} = {tab[k]!r}"
                               + (f"; did you mean {where}.{m[0]}?" if m else "")
                               + f"; keys of a {kind}: {', '.join(own_names)}", tab[k]))
            elif not names[k].applies_to(kind):
                errors.append((f"{where}.{k}", f"{where}.{k} = {tab[k]!r}: applies only to inserts of kind "
                               + " | ".join(repr(x) for x in names[k].kinds) + f", not {kind!r}", tab[k]))
        dst: dict[str, Any] = {}
        for f in own:
            sub: list = []
            if f.name in tab:
                v = _check_value(f, tab[f.name], base_dir, sub)
            elif f.default is REQUIRED:
                sub.append((f.key, f"{f.key} is required for an insert of kind {kind!r}; allowed: {f.allowed()} "
                                   f"({f.doc})"))
                v = None
            elif f.default is OPTIONAL:
                continue
            else:
                v = _check_value(f, copy.deepcopy(f.default), base_dir, sub)
            # name the insert: inserts[i].key instead of inserts.key
            errors.extend((e[0].replace("inserts.", where + ".", 1), e[1].replace(f.key, f"{where}.{f.name}"),
                           *e[2:]) for e in sub)
            if v is not None:
                dst[f.name] = v
        if len(errors) > n0:
            continue
        # cross-field rules
        if kind == "cone_insert" and dst["top_diameter_m"] <= dst["bottom_diameter_m"]:
            errors.append((f"{where}.top_diameter_m", f"{where}.top_diameter_m = {dst['top_diameter_m']!r} is not "
                           f"larger than bottom_diameter_m = {dst['bottom_diameter_m']!r}; allowed: top_diameter_m > "
                           "bottom_diameter_m (an inverted cone, open at the bottom)", dst["top_diameter_m"]))
        if kind == "baffle":
            if "pitch_m" in dst and "open_area_fraction" in dst:
                errors.append((f"{where}.pitch_m", f"{where}.pitch_m = {dst['pitch_m']!r} and open_area_fraction = "
                               f"{dst['open_area_fraction']!r} are both given; allowed: exactly one of them"))
            elif "hole_diameter_m" in dst:
                if "pitch_m" not in dst and "open_area_fraction" not in dst:
                    errors.append((f"{where}.pitch_m", f"{where}.hole_diameter_m = {dst['hole_diameter_m']!r} needs "
                                   "pitch_m or open_area_fraction; allowed: one of them"))
                elif dst.get("open_area_fraction") == 0.0:
                    errors.append((f"{where}.open_area_fraction", f"{where}.open_area_fraction = 0 with "
                                   f"hole_diameter_m = {dst['hole_diameter_m']!r}; allowed: > 0 with holes "
                                   "(leave hole_diameter_m out for a solid plate)", 0.0))
                else:
                    lim = math.pi / 4 if dst["pattern"] == "square" else math.pi / (2 * math.sqrt(3))
                    f = dst.get("open_area_fraction")
                    if f is not None and f >= lim:
                        errors.append((f"{where}.open_area_fraction", f"{where}.open_area_fraction = {f!r}: the "
                                       f"holes of a {dst['pattern']} pattern touch at {lim:.4f}; allowed: 0 < "
                                       f"open_area_fraction < {lim:.4f}", f))
                    p = dst.get("pitch_m")
                    if p is not None and p <= dst["hole_diameter_m"]:
                        errors.append((f"{where}.pitch_m", f"{where}.pitch_m = {p!r} is not larger than "
                                       f"hole_diameter_m = {dst['hole_diameter_m']!r}; allowed: pitch_m > "
                                       "hole_diameter_m (holes must not touch)", p))
            elif "pitch_m" in dst or dst.get("open_area_fraction", 0.0) > 0.0:
                errors.append((f"{where}.hole_diameter_m", f"{where}.hole_diameter_m is required with pitch_m or "
                               "a non-zero open_area_fraction; allowed: a hole diameter > 0 m"))
        if kind == "tube_bank":
            D = dst["tube_diameter_m"]
            for k in ("horizontal_pitch_m", "vertical_pitch_m"):
                if dst[k] <= D and not (k == "vertical_pitch_m" and dst["rows"] == 1):
                    errors.append((f"{where}.{k}", f"{where}.{k} = {dst[k]!r} is not larger than tube_diameter_m "
                                   f"= {D!r}; allowed: {k} > tube_diameter_m (tubes must not touch)", dst[k]))
        out.append(dst)
    names_seen: dict[str, int] = {}
    for i, d in enumerate(out):
        nm = d.get("name")
        if nm is not None:
            if nm in names_seen:
                errors.append((f"inserts[{i}].name", f"inserts[{i}].name = {nm!r} is used by inserts"
                               f"[{names_seen[nm]}] too; allowed: a unique name", nm))
            names_seen[nm] = i
    return out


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
    if f.kind == "float3":
        if (not isinstance(value, list) or len(value) != 3
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in value)):
            return bad("expected 3 finite numbers")
        return [_norm_float(v) for v in value]
    if f.kind == "bool":
        if not isinstance(value, bool):
            return bad(f"expected true or false, got {type(value).__name__}")
        return value
    if f.kind == "str":
        if not isinstance(value, str):
            return bad(f"expected a string, got {type(value).__name__}")
        if f.pattern and not re.fullmatch(f.pattern, value):
            m = re.fullmatch(r"(\[.*\])\{1,(\d+)\}", f.pattern)
            if m and re.fullmatch(m.group(1) + "+", value):
                return bad(f"too long ({len(value)} characters)")
            return bad("invalid characters" if value else "empty")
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
        if p.is_dir():
            return bad(f"is a folder, not a file: {p}")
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
        if k in top_keys or k == "inserts":
            continue
        errors.append((k, f"unknown key {k!r}{_did_you_mean(k, list(SECTIONS) + top_keys + ['inserts'])}"))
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
    # internals: absent from the canonical dict when there are none (the hash of a case without them is unchanged)
    if "inserts" in raw and sections is None:
        ins = _validate_inserts(raw["inserts"], base_dir, errors)
        if ins:
            out["inserts"] = ins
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
    g = out.get("geometry", {})
    if "sector_deg" in g:
        n_sec = 360.0 / g["sector_deg"]
        n_int = abs(n_sec - round(n_sec)) <= 1e-9 * n_sec and round(n_sec) >= 1
        if g.get("kind") in SQUARE_SECTOR_KINDS and not (n_int and int(round(n_sec)) in (1, 2, 4)):
            errors.append(("geometry.sector_deg", f"geometry.sector_deg = {g['sector_deg']!r} with geometry.kind = "
                                                  f"{g['kind']!r}: a square hopper maps onto itself only under "
                                                  f"rotations by 90, 180 and 270 deg, so a sector of it must be "
                                                  f"180 or 90 deg; allowed: sector_deg in [180, 90] (or 360: the "
                                                  f"full hopper)", g["sector_deg"]))
        elif not n_int:
            errors.append(("geometry.sector_deg", f"geometry.sector_deg = {g['sector_deg']!r}: 360/sector_deg = "
                                                  f"{n_sec:.6g} is not an integer; allowed: 360/n for an integer "
                                                  f"n >= 2 (180, 120, 90, 72, 60, 45, ...) or 360 (the full hopper)",
                           g["sector_deg"]))
        elif "segments" in g and g["segments"] % int(round(n_sec)) != 0:
            n_i = int(round(n_sec))
            ok = [360 // k for k in range(2, 65) if g["segments"] % k == 0 and 360 % k == 0]
            errors.append(("geometry.sector_deg", f"geometry.sector_deg = {g['sector_deg']!r} (n = {n_i}) does not "
                                                  f"divide geometry.segments = {g['segments']} (the tessellated "
                                                  f"circle must repeat in every sector); allowed: n dividing "
                                                  f"segments: sector_deg in {ok} (or change geometry.segments)",
                           g["sector_deg"]))
        elif "particles" in out and "count" in out["particles"] and out["particles"]["count"] < round(n_sec):
            errors.append(("particles.count", f"particles.count = {out['particles']['count']!r} is smaller than the "
                                              f"{int(round(n_sec))} sectors of geometry.sector_deg = "
                                              f"{g['sector_deg']!r}; allowed: particles.count >= {int(round(n_sec))}",
                           out["particles"]["count"]))
    geo = out.get("geometry", {})
    plate_keys = ("plate_material", "plate_mu", "plate_mu_roll")
    if geo.get("depth_walls") == "plates":
        for k in plate_keys:
            if k not in geo:
                errors.append((_G + k, f"{_G}{k} is required with geometry.depth_walls = 'plates'; allowed: "
                                       f"{FIELDS[_G + k].allowed()} ({FIELDS[_G + k].doc})"))
    else:
        for k in plate_keys:
            if k in geo:
                errors.append((_G + k, f"{_G}{k} = {geo[k]!r}: applies only with geometry.depth_walls = 'plates', "
                                       f"not {geo.get('depth_walls', 'periodic')!r}"))
    _check_size_distribution(out.get("particles", {}), errors)
    st = out.get("settle", {})
    if "min_time_s" in st and "max_time_s" in st and st["min_time_s"] > st["max_time_s"]:
        errors.append(("settle.min_time_s", f"settle.min_time_s = {st['min_time_s']!r} exceeds settle.max_time_s "
                                            f"= {st['max_time_s']!r}; allowed: 0 <= min_time_s <= max_time_s"))
    if errors:
        raise CaseError(errors, source=source)
    return out


_SIZE_KEYS = {"lognormal": ("size_sigma_ln", "size_z_max"), "table": ("size_table",)}


def _check_size_distribution(p: Mapping[str, Any], errors: list) -> None:
    """particles.size_distribution and its parameters: the kind's keys present (sigma_ln, table), the other
    kinds' keys absent, a non-uniform kind without diameter_spread, and the table file readable."""
    kind = p.get("size_distribution", "uniform")
    for k_kind, keys in _SIZE_KEYS.items():
        for k in keys:
            if k in p and kind != k_kind:
                errors.append((f"particles.{k}", f"particles.{k} = {p[k]!r}: applies only with "
                                                 f"particles.size_distribution = {k_kind!r}, not {kind!r}", p[k]))
    need = {"lognormal": "size_sigma_ln", "table": "size_table"}.get(kind)
    if need and need not in p:
        f = FIELDS["particles." + need]
        errors.append((f.key, f"{f.key} is required with particles.size_distribution = {kind!r}; allowed: "
                              f"{f.allowed()} ({f.doc})"))
    if kind != "uniform" and p.get("diameter_spread", 0.0) != 0.0:
        errors.append(("particles.diameter_spread", f"particles.diameter_spread = {p['diameter_spread']!r}: applies "
                       f"only with particles.size_distribution = 'uniform', not {kind!r}; allowed: 0 (absent)",
                       p["diameter_spread"]))
    if kind == "table" and "size_table" in p:
        from workbench.build.size_distribution import SizeTableError, read_size_table

        try:
            read_size_table(p["size_table"])
        except SizeTableError as exc:
            errors.append(("particles.size_table", f"particles.size_table = {p['size_table']!r}: {exc}",
                           p["size_table"]))


def resolve_geometry(geometry: Mapping[str, Any], base_dir: str | os.PathLike = ".") -> dict:
    """Validate a ``[geometry]`` table alone and return its canonical form (defaults filled)."""
    return _validate({"geometry": dict(geometry)}, Path(base_dir).resolve(), None, sections=("geometry",))["geometry"]
