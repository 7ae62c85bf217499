"""What the comparison page says about one run, as data and plain sentences (no drawing, no HTML): the chart
placement, the rates table (DEM +- 95 %, textbook and calibrated Beverloo with their constants), the regime
votes with their thresholds, the DEM boundary studies of the run's material, and the verdict paragraph.
:mod:`workbench.viz.report` draws and writes the page from it. Rates in kg/s, angles in degrees."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from workbench.store import runfolder
from workbench.store.jsonsafe import finite_or_none

_num = finite_or_none  # the one reader of optional numbers (workbench.store.jsonsafe)


#: (regime key, plain name, direction): "high" = mass flow above the threshold, "low" = below
CRITERIA = (
    ("mass_flow_index", "Mass-flow index (v_wall / v_centreline)", "high", "mfi_mass", "mfi_funnel"),
    ("spearman", "Spearman rho (initial height vs exit order)", "high", "spearman_mass", "spearman_funnel"),
    ("wall_core_ratio", "Wall/core residence-time ratio", "low", "ratio_mass", "ratio_funnel"),
)


_Z95 = 1.959963984540054   # two-sided 95 % quantile of the normal distribution


def _fmt(value: Any, fmt: str = ".3f", missing: str = "n/a") -> str:
    v = _num(value)
    return missing if v is None else format(v, fmt)


def _interval(value: Any, ci: Any) -> tuple[float, float] | None:
    """The 95 % interval ``(lo, hi)`` of ``value`` from ``ci``: a half width (a number) or a ``[lo, hi]``
    pair (as ``continuum_rates`` gives the DEM rate's t-interval); None when unknown."""
    v = _num(value)
    if v is None or ci is None:
        return None
    if isinstance(ci, (list, tuple)):
        if len(ci) != 2:
            return None
        lo, hi = _num(ci[0]), _num(ci[1])
        return None if lo is None or hi is None or lo > hi else (lo, hi)
    half = _num(ci)
    return None if half is None or half < 0 else (v - half, v + half)


def _pm(value: Any, ci: Any, fmt: str = ".3f", unit: str = "") -> str:
    """``"0.397 ± 0.006 kg/s"``; ``"0.397 (95%: 0.390-0.405) kg/s"`` for an asymmetric interval; the
    interval omitted when unknown. ``ci``: a half width or a ``[lo, hi]`` pair."""
    v = _num(value)
    if v is None:
        return "n/a"
    u = "" if not unit else unit if unit == "°" else f" {unit}"
    iv = _interval(v, ci)
    if iv is None:
        return f"{v:{fmt}}{u}"
    lo, hi = iv
    half = 0.5 * (hi - lo)
    if fmt.endswith("f") and 0 < half:          # enough decimals for one significant digit of the interval
        decimals = int(fmt[1:-1] or 0)
        fmt = f".{min(max(decimals, -math.floor(math.log10(half))), 6)}f"
    if abs((hi - v) - (v - lo)) <= 0.01 * max(hi - lo, 1e-300):
        return f"{v:{fmt}} ± {half:{fmt}}{u}"
    return f"{v:{fmt}} (95%: {lo:{fmt}}-{hi:{fmt}}){u}"


def placement(result: dict, results_dir=None, calibrate: bool = True) -> dict:
    """The run's chart placement (see the module table) with ``source`` saying where it came from.

    ``result["chart_placement"]`` when the run stored one (``hopper run``, ``hopper demo``, sweeps), else
    :func:`workbench.analysis.placement.chart_point` now (``calibrate``: compute a missing calibration)."""
    pt = result.get("chart_placement")
    if isinstance(pt, dict) and "placed" in pt:
        out = dict(pt)
        out["source"] = "result.json (chart_placement)"
    else:
        from workbench.analysis.placement import chart_point

        out = dict(chart_point(result, results_dir=results_dir, calibrate=calibrate))
        out["source"] = "workbench.analysis.placement.chart_point (computed for this page)"
    out.setdefault("verdict", (result.get("regime") or {}).get("verdict"))
    out.setdefault("label", result.get("case_name"))
    return out


def _legacy_constants(result: dict) -> dict:
    """The constants the runner used for ``beverloo_kg_s`` before issue 13 (jenike defaults, no factor)."""
    import jenike.beverloo as bev

    kind = (result.get("geometry") or {}).get("outlet_kind")
    c = bev.C_SLOT if kind == "slot" else bev.C_CIRCLE
    return {"C": c, "k": bev.K_DEFAULT, "hopper_factor": None,
            "source": "the runner's estimate before issue 13 (jenike defaults; no hopper-angle factor)"}


def _own_fit_rate(result: dict) -> dict | None:
    """The run's own load-cell fit as a ``dem_rate`` dict (``mass_flow_rate_kg_s`` +- 1.96 standard errors; a
    sector run's full-hopper rate), or None when the run has no fitted rate."""
    from workbench.analysis.rate_fit import full_hopper_rate

    rate_full, se_full, _ = full_hopper_rate(result)  # a sector run: the full hopper's
    rate, se = _num(rate_full), _num(se_full)
    if rate is None:
        return None
    return {"rate_kg_s": rate, "ci95_kg_s": None if se is None else _Z95 * se,
            "method": "linear fit of the load-cell curve (result.json mass_flow_rate_kg_s), "
                      "95 % interval = 1.96 standard errors of the fit"}


def rates(result: dict, results_dir=None) -> dict:
    """``{"dem_rate", "continuum_rates", "source", "missing"}``: the rates table's content.

    ``dem_rate`` = ``{"rate_kg_s", "ci95_kg_s", "method"}`` or None; ``continuum_rates`` = list of
    ``{"name", "rate_kg_s", "ratio_to_dem", "constants"}``; ``missing`` = sentences for what is absent.
    """
    missing: list[str] = []
    dem = result.get("dem_rate") if isinstance(result.get("dem_rate"), dict) else None
    cont = result.get("continuum_rates") if isinstance(result.get("continuum_rates"), list) else None
    source = "result.json"
    if dem is None or cont is None:
        try:
            from workbench.analysis.rates import continuum_rates
        except ImportError:
            continuum_rates = None
        if continuum_rates is not None:
            try:
                got = continuum_rates(result, results_dir=results_dir)
                dem = dem if dem is not None else got.get("dem_rate")
                cont = cont if cont is not None else list(got.get("continuum_rates") or [])
                source = "workbench.analysis.rates.continuum_rates (computed for this page)"
            except (ValueError, KeyError, OSError) as exc:
                missing.append(f"continuum rates could not be computed: {exc}")
        else:
            missing.append("this run's result.json has no continuum_rates and workbench.analysis.rates is "
                           "not installed")
    if dem is None:
        dem = _own_fit_rate(result)
        if dem is not None:
            source = "result.json (the run's own fit)"
        else:
            missing.append("no DEM discharge rate: the run has no fitted mass-flow rate "
                           f"({result.get('fit_error') or 'mass_flow_rate_kg_s is missing'})")
    if cont is None:
        cont = []
        legacy = _num(result.get("beverloo_kg_s"))
        if legacy is not None:
            cont.append({"name": "Beverloo (textbook)", "rate_kg_s": legacy, "ratio_to_dem": None,
                         "constants": _legacy_constants(result)})
        elif result.get("beverloo_error"):
            missing.append(f"textbook Beverloo: {result['beverloo_error']}")
    cont = [dict(c) for c in cont if isinstance(c, dict)]
    dem_rate = _num((dem or {}).get("rate_kg_s"))
    for c in cont:
        if _num(c.get("ratio_to_dem")) is None and dem_rate and _num(c.get("rate_kg_s")) is not None:
            c["ratio_to_dem"] = _num(c["rate_kg_s"]) / dem_rate
    names = {str(c.get("name", "")).lower() for c in cont}
    if not any("textbook" in n for n in names):
        missing.append("no textbook Beverloo rate")
    if not any("calibrated" in n for n in names):
        missing.append("no calibrated Beverloo rate: no Beverloo fit exists for this material "
                       "(hopper beverloo-fit CASE --outlets ...)")
    return {"dem_rate": dem, "continuum_rates": cont, "source": source, "missing": missing}


_CONSTANT_NAMES = (("C", "C"), ("k", "k"), ("phi_d_deg", "φd"), ("exponent", "exponent"),
                   ("hopper_factor", "hopper factor"))


def constants_text(constants: Any) -> str:
    """``"C = 0.58, k = 1.5, φd = 45°, hopper factor 1.21; source: ..."`` (plain text, not escaped)."""
    if not isinstance(constants, dict) or not constants:
        return "constants not recorded"
    parts = []
    for key, name in _CONSTANT_NAMES:
        if key not in constants:
            continue
        v = constants[key]
        if v is None:
            if key == "hopper_factor":
                parts.append("no hopper-angle factor")
            continue
        n = _num(v)
        txt = f"{n:.4g}" if n is not None else str(v)
        ci_key = "phi_d_ci95_deg" if key == "phi_d_deg" else f"{key}_ci95"
        iv = _interval(n, constants.get(ci_key))
        if iv is not None:
            txt += f" (95%: {iv[0]:.4g}-{iv[1]:.4g})"
        parts.append(f"{name} = {txt}{'°' if key == 'phi_d_deg' else ''}")
    text = ", ".join(parts) if parts else "constants not recorded"
    if constants.get("source"):
        text += f"; source: {constants['source']}"
    return text


def regime_rows(run_dir: Path, result: dict) -> dict:
    """``{"verdict", "rows": [...], "thresholds", "note"}`` for the votes table.

    Each row: ``{"key", "name", "value", "vote", "mass_rule", "funnel_rule", "band", "method"}``.
    """
    reg = result.get("regime") if isinstance(result.get("regime"), dict) else None
    note = ""
    if (reg is None or not isinstance(reg.get("votes"), dict)) and (run_dir / runfolder.ARRAYS_NPZ).is_file():
        try:
            from workbench.analysis.regime import classify_flow

            reg = classify_flow(runfolder.load_run(run_dir)).to_dict()
            note = "votes recomputed for this page with workbench.analysis.regime.classify_flow (not in result.json)"
        except (ValueError, FileNotFoundError) as exc:
            note = f"votes not recorded in result.json and not recomputable: {exc}"
    if reg is None:
        return {"verdict": None, "rows": [], "thresholds": None,
                "note": note or f"no flow-regime verdict ({result.get('regime_error') or 'regime missing'})"}
    th = reg.get("thresholds") if isinstance(reg.get("thresholds"), dict) else None
    th_note = ""
    if th is None:
        from dataclasses import asdict

        from workbench.analysis.regime import RegimeThresholds

        th = asdict(RegimeThresholds())
        th_note = "thresholds not recorded: the defaults of workbench.analysis.regime.RegimeThresholds are shown"
    votes = reg.get("votes") if isinstance(reg.get("votes"), dict) else {}
    rows = []
    for key, name, direction, k_mass, k_funnel in CRITERIA:
        tm, tf = _num(th.get(k_mass)), _num(th.get(k_funnel))
        if direction == "high":
            mass_rule, funnel_rule = f"≥ {_fmt(tm, 'g')}", f"< {_fmt(tf, 'g')}"
            band = f"[{_fmt(tf, 'g')}, {_fmt(tm, 'g')})"
        else:
            mass_rule, funnel_rule = f"≤ {_fmt(tm, 'g')}", f"> {_fmt(tf, 'g')}"
            band = f"({_fmt(tm, 'g')}, {_fmt(tf, 'g')}]"
        method = reg.get("mass_flow_index_method") if key == "mass_flow_index" else None
        rows.append({"key": key, "name": name, "value": _num(reg.get(key)), "vote": votes.get(key),
                     "mass_rule": mass_rule, "funnel_rule": funnel_rule, "band": band, "method": method})
    verdict = reg.get("verdict")
    return {"verdict": verdict, "rows": rows, "thresholds": th, "note": "; ".join(x for x in (note, th_note) if x),
            "fraction_exited": _num(reg.get("fraction_exited"))}


def _particle_material_key(result: dict) -> str | None:
    """The run's particle material key (the boundary study's: wall friction left out), or None."""
    if result.get("particle_material_key"):
        return str(result["particle_material_key"])
    from workbench.studies.boundary import particle_material_key

    try:
        return particle_material_key(result["case"])
    except (KeyError, TypeError, ValueError):
        return None


def boundaries_for(result: dict, pt: dict, results_dir) -> list[dict]:
    """Boundary studies that belong to this run: the same chart shape and the same particle material
    (:func:`workbench.studies.boundary.particle_material_key`) or, where no key is known, the same case name."""
    if results_dir is None:
        return []
    from workbench.studies.boundary import load_boundaries

    recs = load_boundaries(results_dir, shape=pt["shape"])
    name = result.get("case_name")
    key = _particle_material_key(result)
    return [r for r in recs if r.get("shape") == pt["shape"] and
            ((key is not None and r.get("particle_material_key") == key) or
             (name is not None and r.get("case_name") == name))]


def _rate_sentence(r: dict) -> str:
    dem = r.get("dem_rate") or {}
    dem_rate = _num(dem.get("rate_kg_s"))
    if dem_rate is None:
        return "There is no DEM discharge rate to compare the continuum rates with."
    iv = _interval(dem_rate, dem.get("ci95_kg_s"))
    dem_txt = _pm(dem_rate, dem.get("ci95_kg_s"), unit="kg/s")
    cal = next((c for c in r["continuum_rates"] if "calibrated" in str(c.get("name", "")).lower()), None)
    txt = next((c for c in r["continuum_rates"] if "textbook" in str(c.get("name", "")).lower()), None)

    def rel(c):
        ratio = _num(c.get("ratio_to_dem"))
        if ratio is None:
            return "not comparable"
        pct = 100.0 * (ratio - 1.0)
        if abs(pct) < 0.5:
            return "equal to"
        return f"{abs(pct):.0f}% {'above' if pct > 0 else 'below'}"

    parts = []
    if cal is not None and _num(cal.get("rate_kg_s")) is not None:
        s = f"the calibrated Beverloo rate is {rel(cal)} the DEM rate ({_fmt(cal['rate_kg_s'])} against {dem_txt}"
        if iv is not None:
            inside = iv[0] <= _num(cal["rate_kg_s"]) <= iv[1]
            s += ", inside the DEM's 95% interval" if inside else ", outside the DEM's 95% interval"
        parts.append(s + ")")
    elif cal is not None:
        parts.append(f"the calibrated Beverloo rate could not be computed ({cal.get('error') or 'no value'})")
    if txt is not None and _num(txt.get("rate_kg_s")) is None:
        parts.append(f"the textbook Beverloo rate could not be computed ({txt.get('error') or 'no value'})")
    elif txt is not None:
        parts.append(f"the textbook Beverloo rate is {rel(txt)} it ({_fmt(txt['rate_kg_s'])} kg/s)"
                     if parts else
                     f"the textbook Beverloo rate is {rel(txt)} the DEM rate ({_fmt(txt['rate_kg_s'])} kg/s "
                     f"against {dem_txt})")
    if cal is None:
        parts.append("no calibrated Beverloo rate exists for this material yet")
    if not parts:
        return f"The DEM rate is {dem_txt}; no continuum rate is available."
    s = "; ".join(parts)
    return s[0].upper() + s[1:] + "."


def _outside_reason(pt: dict, explanation: str) -> str:
    """Why Jenike's theory has no answer, as a clause: from the chart shape and delta when known (the domains
    of :mod:`workbench.analysis.placement`), else the placement's own explanation."""
    delta = _num(pt.get("delta_deg"))
    if delta is not None and pt.get("shape") == "plane":
        return (f"δ = {delta:.1f}° lies outside the plane-flow chart's 30-70° (Schulze, after Jenike) and "
                "plane-strain radial stress fields give no mass-flow criterion")
    if delta is not None and pt.get("shape") == "conical" and delta < 19.47:
        return (f"δ = {delta:.1f}° is below 19.47°, where Eq. 3a is undefined, and below 30°, where Jenike's "
                "radial stress field exists")
    text = explanation.strip().rstrip(".")
    prefix = "outside jenike's theory:"
    if text.lower().startswith(prefix):
        text = text[len(prefix):].strip()
    return text or "the theory has no mass-flow limit for this material"


def verdict_paragraph(pt: dict, r: dict) -> str:
    """One plain paragraph: does the continuum answer agree with the DEM, and how far apart are the rates.

    ``pt`` is the chart placement (:func:`workbench.analysis.placement.chart_point`: ``placed``, ``why``,
    ``agreement``, ``verdict``, ``jenike_verdict``, ``jenike_limit_deg``, ``x_deg``, ``delta_deg``,
    ``shape``, ``theory``, ``explanation``); ``r`` the :func:`rates` dict. Plain text (not escaped).
    """
    verdict = pt.get("verdict")
    dem = f"{verdict} flow" if verdict in ("mass", "funnel") else (
        "transitional flow (between mass and funnel flow)" if verdict == "transitional" else "no verdict")
    agreement = pt.get("agreement")
    x, lim = _num(pt.get("x_deg")), _num(pt.get("jenike_limit_deg"))
    geom = f" (Jenike's limit {lim:.1f}°, this hopper {x:.1f}°)" if lim is not None and x is not None else ""
    jv = pt.get("jenike_verdict")
    expl = str(pt.get("explanation") or "").strip()
    if not pt.get("placed", True):
        first = (f"Not on Jenike's chart: {pt.get('why') or 'the hopper has no chart position'}; the DEM drain "
                 f"shows {dem}.")
    elif agreement == "agree":
        first = f"Continuum and DEM agree: {dem}{geom}."
    elif agreement == "disagree":
        if jv == "funnel" and lim is None:
            first = (f"Continuum and DEM disagree: Jenike's theory predicts no mass flow at any half angle "
                     f"for these angles, the DEM drain shows {dem}.")
        else:
            first = (f"Continuum and DEM disagree: Jenike's theory predicts {jv or 'the other'} flow{geom}, "
                     f"the DEM drain shows {dem}.")
    elif agreement == "margin":
        first = (f"The hopper lies within Jenike's ±3° margin{geom}, where either regime is consistent with the "
                 f"theory; the DEM drain shows {dem}.")
    elif agreement == "outside theory":
        first = f"Outside Jenike's theory: {_outside_reason(pt, expl)}, so only the DEM answers: {dem}."
    elif agreement == "uncalibrated":
        first = (f"Uncalibrated: the material's angles were not measured, so no agreement or disagreement is "
                 f"claimed; the DEM drain shows {dem}." + (f" {expl}" if expl else ""))
    elif verdict is None:
        first = "The run has no DEM verdict, so the continuum and DEM answers were not compared."
    else:
        first = f"The continuum and DEM answers were not compared; the DEM drain shows {dem}."
    if first and not first.endswith("."):
        first += "."
    delta = _num(pt.get("delta_deg"))
    if (agreement in ("agree", "disagree", "margin") and pt.get("shape") == "conical" and delta is not None
            and delta < 30.0):
        first += (f" With δ = {delta:.1f}° below 30° no radial stress field backs Eq. 3a (Jenike 1964), so "
                  "Jenike's limit is an extrapolation.")
    return f"{first} {_rate_sentence(r)}"


# --------------------------------------------------------------------- without -> with insert (issue 17)
#: the rows of the "without -> with insert" table: (key, plain name, unit, format); values from
#: :func:`pair_values`
PAIR_ROWS = (
    ("verdict", "Flow regime verdict", "", None),
    ("rate_kg_s", "DEM discharge rate", "kg/s", ".4f"),
    ("fraction_exited", "Beads discharged", "", ".1%"),
    ("stop_reason", "Stop reason", "", None),
    ("spearman", "Spearman rho = FIFO score (initial height vs exit order)", "", ".3f"),
    ("wall_core_ratio", "Wall/core residence-time ratio", "", ".2f"),
    ("mass_flow_index", "Mass-flow index", "", ".3f"),
    ("cv_mean", "Velocity CV across the sections (mean over levels)", "", ".3f"),
    ("cv_max", "Velocity CV, worst level", "", ".3f"),
    ("slow_fraction", "Stagnant fraction (beads < 10 % of their band's mean speed)", "", ".3f"),
    ("never_exited_fraction", "Stagnant fraction (beads that never left)", "", ".3f"),
    ("fifo_score", "FIFO score (uniformity block)", "", ".3f"),
    ("residence_spread", "Residence-time spread (t90 - t10) / mean", "", ".3f"),
)

#: case sections that may differ between the two runs of a pair without a warning (names, notes)
_PAIR_IGNORED = ("name", "description", "inserts", "output")


def pair_values(result: dict) -> dict:
    """The numbers of one run for the "without -> with insert" table, each read from its ``result.json`` (None
    when absent): ``verdict``, ``spearman``, ``wall_core_ratio``, ``mass_flow_index`` and ``fraction_exited``
    from ``regime``; ``rate_kg_s`` / ``rate_ci95_kg_s`` from ``dem_rate`` (else the run's own fit, a sector
    run's full-hopper rate); ``cv_mean``, ``cv_max``, ``slow_fraction``, ``never_exited_fraction``,
    ``fifo_score``, ``residence_spread`` from ``uniformity`` (:mod:`workbench.analysis.uniformity`);
    ``levels`` = [(z_m, cv)] of the uniformity sections; ``stop_reason``."""
    reg = result.get("regime") if isinstance(result.get("regime"), dict) else {}
    uni = result.get("uniformity") if isinstance(result.get("uniformity"), dict) else {}
    dem = result.get("dem_rate") if isinstance(result.get("dem_rate"), dict) else _own_fit_rate(result)
    n, n_ex = _num(result.get("n_particles")), _num(result.get("n_exited"))
    frac = _num(reg.get("fraction_exited"))
    if frac is None and n:
        frac = None if n_ex is None else n_ex / n
    out = {"verdict": reg.get("verdict"), "rate_kg_s": _num((dem or {}).get("rate_kg_s")),
           "rate_ci95_kg_s": (dem or {}).get("ci95_kg_s"), "fraction_exited": frac,
           "stop_reason": result.get("stop_reason")}
    for key in ("spearman", "wall_core_ratio", "mass_flow_index"):
        out[key] = _num(reg.get(key))
    for key in ("cv_mean", "cv_max", "slow_fraction", "never_exited_fraction", "fifo_score", "residence_spread"):
        out[key] = _num(uni.get(key))
    out["levels"] = [(_num(lv.get("z_m")), _num(lv.get("cv"))) for lv in (uni.get("levels") or [])
                     if isinstance(lv, dict)]
    return out


def _flat(d: Any, prefix: str = "") -> dict:
    if not isinstance(d, dict):
        return {prefix: d}
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def case_differences(without: dict, with_: dict) -> list[str]:
    """The case keys (dotted) whose values differ between two runs' ``result["case"]``, leaving out
    :data:`_PAIR_IGNORED` (names, notes, the inserts themselves, output settings)."""
    a = {k: v for k, v in (without.get("case") or {}).items() if k not in _PAIR_IGNORED}
    b = {k: v for k, v in (with_.get("case") or {}).items() if k not in _PAIR_IGNORED}
    fa, fb = _flat(a), _flat(b)
    return sorted(k for k in set(fa) | set(fb) if fa.get(k) != fb.get(k))


def _inserts_of(result: dict) -> list:
    ins = result.get("inserts")
    if not ins:
        ins = (result.get("case") or {}).get("inserts") if isinstance(result.get("case"), dict) else None
    return list(ins or [])


def _change(key: str, a: Any, b: Any) -> str:
    """The change from ``a`` (without) to ``b`` (with): relative for the rate, a difference for the other
    numbers, ``"a -> b"`` for texts; plain text."""
    if key in ("verdict", "stop_reason"):
        return "same" if a == b else f"{a or 'none'} -> {b or 'none'}"
    va, vb = _num(a), _num(b)
    if va is None or vb is None:
        return "n/a"
    if key == "rate_kg_s":
        return f"{(vb - va) / va:+.1%}" if va else "n/a"
    if key == "fraction_exited":
        return f"{100.0 * (vb - va):+.1f} points"
    return f"{vb - va:+.3f}"


def insert_pair(without: dict, with_: dict, *, strict: bool = True) -> dict:
    """The "without -> with insert" comparison of two runs of the same case (two ``result.json`` dicts).

    The "without" run may carry internals of its own when the "with" run has all of them and more (e.g. a tube
    bank without and with an insert below it): the comparison is then about the added inserts.

    Returns ``{"rows": [{"key", "name", "unit", "fmt", "without", "with", "change"}], "without": values,
    "with": values, "inserts": [the inserts the with-run adds], "common_inserts": [inserts in both runs],
    "differences": [case keys that differ], "summary": sentence}`` (values: :func:`pair_values`). ``strict``:
    ValueError when the "without" run has an insert the "with" run lacks, or the "with" run adds none (each
    named by its case name)."""
    base, full = _inserts_of(without), _inserts_of(with_)
    common = [i for i in full if i in base]
    added = [i for i in full if i not in base]
    if strict:
        if base and (len(common) != len(base) or not added):
            raise ValueError(f"without-insert run {without.get('case_name')!r}: it has inserts "
                             f"({', '.join(str(i.get('name') or i.get('kind')) for i in base)}); "
                             "allowed: a run whose case has no [[inserts]], or only some of the with-insert "
                             f"run {with_.get('case_name')!r}'s (the same tables)")
        if not full:
            raise ValueError(f"with-insert run {with_.get('case_name')!r}: its case has no [[inserts]]; "
                             "allowed: a run with at least one insert")
    va, vb = pair_values(without), pair_values(with_)
    rows = [{"key": k, "name": name, "unit": unit, "fmt": fmt, "without": va[k], "with": vb[k],
             "change": _change(k, va[k], vb[k])} for k, name, unit, fmt in PAIR_ROWS]
    rows[[r["key"] for r in rows].index("rate_kg_s")]["ci95"] = {"without": va["rate_ci95_kg_s"],
                                                                "with": vb["rate_ci95_kg_s"]}
    names = ", ".join(f"{i.get('kind', 'insert')}" + (f" '{i['name']}'" if i.get("name") else "")
                      for i in added)
    if common:
        names += " (added to " + ", ".join(f"{i.get('kind', 'insert')}" + (f" '{i['name']}'" if i.get("name")
                                                                           else "") for i in common) + ")"
    ra, rb = va["rate_kg_s"], vb["rate_kg_s"]
    rate = (f"the rate goes from {ra:.4f} to {rb:.4f} kg/s ({(rb - ra) / ra:+.1%})"
            if ra and rb is not None else "the rate change is not known (a run has no fitted rate)")
    summary = (f"With {names or 'the insert'}: verdict {va['verdict'] or 'none'} -> {vb['verdict'] or 'none'}; "
               f"{rate}; velocity CV {_fmt(va['cv_mean'])} -> {_fmt(vb['cv_mean'])}; FIFO score "
               f"{_fmt(va['fifo_score'])} -> {_fmt(vb['fifo_score'])}. One seed each: a difference smaller "
               "than the seed-to-seed scatter is not a finding.")
    return {"rows": rows, "without": va, "with": vb, "inserts": added, "common_inserts": common,
            "differences": case_differences(without, with_), "summary": summary}


def pair_cell(row: dict, side: str) -> str:
    """One cell (``side`` = "without" or "with") of the pair table as plain text: the value in the row's format
    (the rate with its 95 % interval)."""
    v = row[side]
    if row["fmt"] is None:
        return "none" if v is None else str(v)
    if row["key"] == "rate_kg_s":
        return _pm(v, (row.get("ci95") or {}).get(side), row["fmt"], row["unit"])
    return _fmt(v, row["fmt"])
