"""The comparison page of one run: continuum (Jenike, Beverloo) and DEM side by side, for a designer.

:func:`build_compare_page` writes two files into a folder (the numbers and sentences come from
:mod:`workbench.analysis.comparison`; this module draws and writes them):

- ``compare.html`` - one self-contained page: every picture is embedded as a ``data:image/png;base64``
  URI and the only style sheet is inline, so the page opens from disk without a server, without network
  and without JavaScript, and prints on A4/letter (plain black-on-white, tables with rules).
- ``compare.png`` - the same content as one summary figure (an explicit matplotlib ``Figure`` on the Agg
  canvas): the hopper, the design chart, the rates as bars with the DEM's 95 % interval, and the votes,
  angles and verdict as text.

What the page holds, and where each number comes from (the first source that has it wins):

=====================  =====================================================================================
section                source
=====================  =====================================================================================
the hopper             ``render.render_strip`` of the run's snapshots (pyvista, offscreen); without
                       snapshots the hopper mesh alone (``hopper.stl``); else a sentence saying why not
design chart           :class:`workbench.viz.chart.DesignChart` for the run's shape with Jenike's curve for
                       the measured delta (+-3 deg band), this run's point and the DEM boundary brackets
chart placement        ``result.json["chart_placement"]``, else :func:`workbench.analysis.placement.chart_point`
DEM boundary           :func:`workbench.studies.boundary.load_boundaries` (``<results>/boundaries/*.json``)
rates                  ``result.json["dem_rate"]`` / ``["continuum_rates"]``, else
                       :func:`workbench.analysis.rates.continuum_rates`, else the run's own fit
                       (``mass_flow_rate_kg_s`` +- 1.96 standard errors) and its legacy ``beverloo_kg_s``
                       with the constants the runner used; the table says what is missing
regime votes           ``result.json["regime"]`` (votes and thresholds); when the votes are not recorded
                       and ``arrays.npz`` exists, :func:`workbench.analysis.regime.classify_flow` again
=====================  =====================================================================================

Everything read from user files (case names, labels, notes, method texts) is HTML-escaped. Units: rates
in kg/s, angles in degrees.
"""
from __future__ import annotations

import base64
import html
import io
import tempfile
import textwrap
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from workbench.store import runfolder
from workbench.analysis.comparison import (CRITERIA, _fmt, _interval, _pm, boundaries_for, constants_text,  # noqa: F401
                                         insert_pair, pair_cell, placement, rates, regime_rows, verdict_paragraph)
from workbench.store.jsonsafe import finite_or_none

__all__ = ["build_compare_page", "build_insert_pair_page", "insert_pair_html", "PAIR_PAGE_NAME", "gather", "verdict_paragraph", "page_html", "summary_figure",
           "PAGE_NAME", "SUMMARY_NAME", "HEADINGS", "CRITERIA"]

PAGE_NAME = "compare.html"
PAIR_PAGE_NAME = "insert_compare.html"
SUMMARY_NAME = "compare.png"
#: the page's section headings, in order (the tests and the browser check look for them)
HEADINGS = ("Verdict", "The hopper", "Design chart", "Discharge rates", "Flow regime votes",
            "Material angles", "DEM mass/funnel boundary", "Sources")


# ----------------------------------------------------------------------------------------------- helpers
def _e(value: Any) -> str:
    """HTML-escaped text of ``value`` (quotes too: safe inside attributes)."""
    return html.escape("" if value is None else str(value), quote=True)


_num = finite_or_none  # the one reader of optional numbers (workbench.store.jsonsafe)


def _png_bytes(fig) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if fig.canvas is None or not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


# -------------------------------------------------------------------------------------------- boundary
_POINT_KEYS = ("phi_w_deg", "last_mass_deg", "first_funnel_deg")


# ----------------------------------------------------------------------------------------------- chart
def design_chart(pt: dict, boundaries: list[dict]):
    """The run's design chart: ``(DesignChart or None, record of this run's point or None, DEM brackets)``,
    the brackets as ``(phi_w_deg, last_mass_deg, first_funnel_deg, phi_w_ci95_deg)`` (an open end: None).

    Jenike's curve for the measured delta (or, where the theory has no curve for it or delta is not
    measured, the usual family for orientation, with a note saying why), this run's point
    (:func:`workbench.analysis.placement.add_to_chart`: its verdict marker, coloured by the placement's
    agreement, hollow when uncalibrated) and the boundary brackets. None when the run has no chart position
    (``pt["placed"]`` false). Nothing is drawn yet (see :func:`chart_png`)."""
    import jenike
    from workbench.analysis.placement import add_to_chart
    from workbench.viz.chart import DesignChart

    if not pt.get("placed", True) or pt.get("shape") not in ("conical", "plane"):
        return None, None, []
    shape, delta = pt["shape"], _num(pt.get("delta_deg"))
    notes = []
    chart = None
    if delta is not None and pt.get("theory") != "outside":
        try:
            chart = DesignChart(shape, deltas=(round(delta, 1),),
                                title=f"{'Conical' if shape == 'conical' else 'Plane (wedge)'} hopper: "
                                      f"Jenike's mass-flow limit for the measured δ = {delta:.1f}°")
        except (jenike.OutsideValidity, ValueError) as exc:
            notes.append(f"No Jenike curve for δ = {delta:.1f}°: {exc}")
    if chart is None:
        chart = DesignChart(shape)
        if delta is None:
            notes.append("δ not measured (uncalibrated): the curves for δ = 30-70° are for orientation only.")
        else:
            notes.append(f"Jenike's theory has no curve for δ = {delta:.1f}°: the curves for δ = 30-70° are for "
                         "orientation only.")
    record = add_to_chart(chart, {**pt, "label": "this run"})
    if record is None:
        notes.append("This run is not on the chart: it has no DEM verdict.")
    if pt.get("mapping"):
        notes.append(str(pt["mapping"]))
    bars = []
    for b in boundaries:
        for p in b.get("points") or []:
            if not isinstance(p, dict):
                continue
            phi, lm, ff = (_num(p.get(k)) for k in _POINT_KEYS)
            if phi is None or (lm is None and ff is None):
                continue
            bars.append((phi, lm, ff, _num(p.get("phi_w_ci95_deg"))))
    for i, (phi, lm, ff, ci) in enumerate(bars):
        chart.add_dem_bracket(phi, lm, ff, label="DEM boundary" if i == 0 else None, phi_w_ci95_deg=ci)
    for note in notes:
        chart.add_note(note if len(note) <= 150 else note[:note.rfind(" ", 0, 120)] + " ... (in full on the page)")
    return chart, record, bars


def chart_png(chart, bars: list[tuple]) -> bytes:
    """PNG bytes of the design chart (its DEM brackets were added by :func:`design_chart`)."""
    return _png_bytes(chart.figure)


# ---------------------------------------------------------------------------------------------- hopper
def hopper_picture(run_dir: Path, window_size=(260, 480)) -> tuple[bytes | None, str]:
    """PNG bytes of the hopper (a strip of the drain, or the mesh alone) and a caption."""
    snaps = runfolder.list_snapshots(run_dir)
    try:
        import pyvista  # noqa: F401
    except ImportError:
        return None, "No picture: pyvista is not installed."
    if snaps:
        from workbench.viz.render import render_strip

        with tempfile.TemporaryDirectory(prefix="hopper-compare-") as tmp:
            png = render_strip(run_dir, out=Path(tmp) / "strip.png", window_size=window_size).read_bytes()
        return png, (f"The drain seen from the side (the bed coloured in bands of initial height), "
                                   f"{min(4, len(snaps))} of {len(snaps)} snapshots.")
    stl = run_dir / "hopper.stl"
    if stl.is_file():
        return _mesh_picture(stl, window_size), "The hopper (no snapshots were written for this run)."
    return None, "No picture: the run folder has neither snapshots/ nor hopper.stl."


def _mesh_picture(stl: Path, window_size) -> bytes:
    import imageio.v3 as iio
    import pyvista as pv

    mesh = pv.read(stl)
    pl = pv.Plotter(off_screen=True, window_size=[int(window_size[0]) * 2, int(window_size[1])])
    try:
        pl.set_background("white")
        pl.add_mesh(mesh, color="#c8ccd2", show_edges=True, edge_color="#303030")
        pl.view_vector((1.0, -0.55, 0.45), viewup=(0.0, 0.0, 1.0))
        img = pl.screenshot(return_img=True)
    finally:
        pl.close()
    return iio.imwrite("<bytes>", img[..., :3], extension=".png")


# ----------------------------------------------------------------------------------------------- gather
def gather(run_dir, results_dir=None, calibrate: bool = True) -> dict:
    """Everything the page shows, without drawing anything: see the module table.

    Returns a dict with ``placement``, ``rates``, ``regime``, ``boundaries``, ``verdict`` (the paragraph),
    ``chart`` (a :class:`DesignChart`, not yet drawn), ``brackets``, ``case_name``, ``case_hash``,
    ``run_dir`` and ``result``. ``results_dir`` as in :func:`build_compare_page` (None: no boundaries, no
    calibration lookup)."""
    run_dir = Path(run_dir)
    run = runfolder.load_run(run_dir, arrays=False)
    result = run.result
    pt = placement(result, results_dir, calibrate)
    bnds = boundaries_for(result, pt, results_dir)
    r = rates(result, results_dir)
    reg = regime_rows(run_dir, result)
    if pt.get("verdict") is None:
        pt["verdict"] = reg["verdict"]
    chart, _record, bars = design_chart(pt, bnds)
    case = result.get("case")
    name = result.get("case_name") or (case.get("name") if isinstance(case, dict) else case)
    return {"run_dir": run_dir, "result": result, "placement": pt, "boundaries": bnds, "rates": r,
            "regime": reg, "case_name": name, "case_hash": result.get("case_hash"), "chart": chart,
            "brackets": bars, "verdict": verdict_paragraph(pt, r)}


# ----------------------------------------------------------------------------------------------- HTML
_CSS = """
body { font-family: "DejaVu Sans", "Liberation Sans", Arial, sans-serif; color: #111; background: #fff;
       max-width: 1100px; margin: 1.5em auto; padding: 0 1em; line-height: 1.4; font-size: 11pt; }
h1 { font-size: 18pt; margin-bottom: 0.1em; }
h2 { font-size: 13pt; border-bottom: 1px solid #444; padding-bottom: 2px; margin-top: 1.6em; }
p.sub { color: #444; margin-top: 0; }
p.verdict { font-size: 12pt; border-left: 4px solid #444; padding: 0.4em 0.8em; background: #f4f4f4; }
table { border-collapse: collapse; margin: 0.5em 0; }
th, td { border: 1px solid #999; padding: 3px 8px; text-align: left; vertical-align: top; }
th { background: #eee; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
img { max-width: 100%; height: auto; border: 1px solid #ccc; }
p.note, li.note { color: #444; font-size: 10pt; }
@media print { body { max-width: none; margin: 0; } h2 { page-break-after: avoid; }
               img, table { page-break-inside: avoid; } }
"""


def _table(header: list[str], rows: list[list[tuple[str, bool]]]) -> str:
    """An HTML table; every cell is (already-escaped html, numeric?)."""
    out = ["<table>", "<tr>" + "".join(f"<th>{h}</th>" for h in header) + "</tr>"]
    for row in rows:
        out.append("<tr>" + "".join(f'<td class="num">{c}</td>' if num else f"<td>{c}</td>" for c, num in row)
                   + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def rates_table_rows(r: dict) -> list[tuple[str, str, str, str]]:
    """Plain-text rows (name, rate, ratio to DEM, constants/method) of the rates table."""
    rows = []
    dem = r.get("dem_rate")
    if dem:
        rows.append(("DEM (this run)", _pm(dem.get("rate_kg_s"), dem.get("ci95_kg_s")),
                     "1.000" if _num(dem.get("rate_kg_s")) else "n/a", str(dem.get("method") or "method not recorded")))
    for c in r["continuum_rates"]:
        text = constants_text(c.get("constants"))
        if c.get("error"):
            text = f"not computed: {c['error']}" + ("" if c.get("constants") is None else f" ({text})")
        if c.get("note"):
            text += f"; note: {c['note']}"
        rows.append((str(c.get("name") or "unnamed rate"), _fmt(c.get("rate_kg_s")), _fmt(c.get("ratio_to_dem")),
                     text))
    return rows


_THEORY_NAMES = {"eq3a": "thesis Eq. (3a)/(3b) (conical)", "chart": "the plane-flow chart (Schulze, after Jenike)",
                 "radial_stress": "Jenike's radial stress field", "outside": "none: outside Jenike's theory"}


def _limit_text(pt: dict) -> str:
    """Jenike's limit with its range over the angles' 95 % intervals, e.g. ``"41.6° (40.9-42.3°)"``."""
    lim = _num(pt.get("jenike_limit_deg"))
    if lim is None:
        return "none"
    rng = pt.get("jenike_limit_range_deg")
    if isinstance(rng, (list, tuple)) and len(rng) == 2 and _num(rng[0]) is not None and _num(rng[1]) is not None:
        return f"{lim:.1f}° ({_num(rng[0]):.1f}-{_num(rng[1]):.1f}° over the angles' 95% intervals)"
    return f"{lim:.1f}°"


def page_html(data: dict, images: dict) -> str:
    """The page as text. ``images``: name -> (png bytes or None, caption)."""
    pt, r, reg = data["placement"], data["rates"], data["regime"]
    name = data.get("case_name") or "unnamed case"
    h = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
         f"<title>Hopper comparison: {_e(name)}</title>", f"<style>{_CSS}</style>", "</head>", "<body>"]
    h.append(f"<h1>Hopper comparison: {_e(name)}</h1>")
    h.append(f'<p class="sub">case hash {_e(data.get("case_hash"))} · run folder {_e(data["run_dir"])} · '
             f'page written {_e(datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))}</p>')

    h.append(f"<h2>{HEADINGS[0]}</h2>")
    h.append(f'<p class="verdict">{_e(data["verdict"])}</p>')

    def figure(key, alt):
        png, caption = images.get(key, (None, "not drawn"))
        if png is None:
            return f'<p class="note">{_e(caption)}</p>'
        return f'<figure><img src="{_data_uri(png)}" alt="{_e(alt)}"><figcaption class="note">{_e(caption)}' \
               f'</figcaption></figure>'

    h.append(f"<h2>{HEADINGS[1]}</h2>")
    h.append(figure("hopper", "the hopper and its drain"))
    h.append(f"<h2>{HEADINGS[2]}</h2>")
    h.append(figure("chart", "the design chart with this run"))

    h.append(f"<h2>{HEADINGS[3]}</h2>")
    rows = [[(_e(a), False), (_e(b), True), (_e(c), True), (_e(d), False)] for a, b, c, d in rates_table_rows(r)]
    if rows:
        h.append(_table(["rate", "kg/s", "ratio to DEM", "constants / method"], rows))
    h.append(f'<p class="note">DEM ± is the 95% interval. Source: {_e(r["source"])}.</p>')
    if r["missing"]:
        h.append("<ul>" + "".join(f'<li class="note">Missing: {_e(m)}</li>' for m in r["missing"]) + "</ul>")

    h.append(f"<h2>{HEADINGS[4]}</h2>")
    if reg["rows"]:
        rows = []
        for row in reg["rows"]:
            val = _fmt(row["value"])
            if row["method"]:
                val += f" ({row['method']})"
            rows.append([(_e(row["name"]), False), (_e(val), True), (_e(row["mass_rule"]), True),
                         (_e(row["band"]), True), (_e(row["funnel_rule"]), True),
                         (_e(row["vote"] or "not available"), False)])
        h.append(_table(["criterion", "value", "mass flow if", "transitional band", "funnel flow if", "vote"], rows))
        exited = reg.get("fraction_exited")
        h.append(f'<p>DEM verdict: <b>{_e(reg["verdict"] or "none")}</b>'
                 + (f" ({exited:.0%} of the particles exited)" if exited is not None else "") + ". "
                 "Mass flow when every available criterion votes mass; funnel when the snapshot mass-flow index "
                 "is below its funnel limit or more criteria vote funnel than mass; transitional otherwise.</p>")
    if reg.get("note"):
        h.append(f'<p class="note">{_e(reg["note"])}</p>')

    h.append(f"<h2>{HEADINGS[5]}</h2>")
    rows = [
        [(_e("wall friction angle φw"), False), (_e(_pm(pt.get("phi_w_deg"), pt.get("phi_w_ci95_deg"), ".1f", "°")), True)],
        [(_e("effective angle of internal friction δ"), False),
         (_e(_pm(pt.get("delta_deg"), pt.get("delta_ci95_deg"), ".1f", "°")), True)],
        [(_e(f"hopper angle on the {pt.get('shape') or 'design'} chart ({pt.get('x_note') or 'half angle'})"),
          False), (_e(_fmt(pt.get("x_deg"), ".1f") + "°"), True)],
        [(_e("Jenike's mass-flow limit"), False), (_e(_limit_text(pt)), True)],
    ]
    h.append(_table(["quantity", "value (± 95% interval)"], rows))
    calibrated = pt.get("calibrated")
    quality = f" ({pt['calibration_quality']})" if pt.get("calibration_quality") else ""
    h.append(f'<p class="note">Angles {_e("measured by the engine" + quality if calibrated else "NOT measured (uncalibrated)")}'
             f'{" - " + _e(pt["mapping"]) if pt.get("mapping") else ""}. '
             f'{"Calibration: " + _e(pt["calibration_source"]) + ". " if pt.get("calibration_source") else ""}'
             f'Theory used: {_e(_THEORY_NAMES.get(pt.get("theory"), pt.get("theory") or "none"))}. '
             f'Placement source: {_e(pt.get("source"))}.</p>')

    h.append(f"<h2>{HEADINGS[6]}</h2>")
    pts = [(b, p) for b in data["boundaries"] for p in (b.get("points") or []) if isinstance(p, dict)]
    if pts:
        rows = []
        for b, p in pts:
            lm, ff = _num(p.get("last_mass_deg")), _num(p.get("first_funnel_deg"))
            if lm is not None and ff is not None:
                bracket = f"{lm:.1f}° - {ff:.1f}°"
            elif lm is not None:
                bracket = f"mass flow up to the widest probe, {lm:.1f}°"
            elif ff is not None:
                bracket = f"no mass flow down to the narrowest probe, {ff:.1f}°"
            else:
                bracket = "not bracketed"
            rows.append([(_e(_pm(p.get("phi_w_deg"), p.get("phi_w_ci95_deg"), ".1f", "°")), True),
                         (_e(_fmt(p.get("wall_mu"), ".3g")), True), (_e(bracket), True),
                         (_e(_fmt(p.get("jenike_limit_deg"), ".1f", "none")), True),
                         (_e(_fmt(p.get("difference_deg"), "+.1f", "n/a")), True),
                         (_e(b.get("case_name")), False)])
        h.append(_table(["φw", "wall μ", "DEM bracket (last mass - first funnel)", "Jenike limit",
                         "DEM - Jenike", "study"], rows))
    else:
        h.append('<p class="note">No DEM boundary study for this case and chart shape '
                 '(hopper boundary CASE --shape ... --wall-mu ...).</p>')

    h.append(f"<h2>{HEADINGS[7]}</h2>")
    h.append('<ul class="note">'
             "<li>Jenike's mass-flow limits: conical thesis Eq. (3a)/(3b); plane from the digitised Schulze chart "
             "(±1.5°); ±3° uncertainty band after Marinelli &amp; Carson (1992).</li>"
             "<li>Beverloo et al. (1961), Chem. Eng. Sci. 15, 260; Rose &amp; Tanaka (1959) hopper-angle factor.</li>"
             "<li>Mass-flow index ≥ 0.3: Johanson; Ketterhagen et al. (2009), Powder Technology 195, 1-10.</li>"
             "</ul>")
    h += ["</body>", "</html>"]
    return "\n".join(h) + "\n"


# ------------------------------------------------------------------------------------------ summary PNG
def summary_figure(data: dict, images: dict):
    """The one-figure summary (an explicit matplotlib Figure, 13 x 9.5 in): hopper, chart, rates, text."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13.0, 9.5), dpi=110, facecolor="white")
    FigureCanvasAgg(fig)
    name = str(data.get("case_name") or "unnamed case")
    fig.suptitle(f"Hopper comparison: {name}  ({data.get('case_hash') or 'no hash'})", fontsize=13, x=0.02,
                 ha="left")
    gs = fig.add_gridspec(2, 2, width_ratios=[1.0, 1.45], height_ratios=[1.25, 1.0], left=0.03, right=0.98,
                          top=0.93, bottom=0.09, wspace=0.08, hspace=0.14)

    def show(slot, key, title):
        ax = fig.add_subplot(slot)
        ax.set_axis_off()
        png, caption = images.get(key, (None, ""))
        if png is None:
            ax.text(0.5, 0.5, textwrap.fill(caption or "not drawn", 50), ha="center", va="center", fontsize=9)
        else:
            import imageio.v3 as iio

            ax.imshow(iio.imread(png))
        ax.set_title(title, fontsize=10, loc="left")

    show(gs[0, 0], "hopper", "The hopper")
    show(gs[0, 1], "chart", "Design chart")

    # rates as horizontal bars, each labelled with its name, value and ratio to the DEM rate
    r = data["rates"]
    ax = fig.add_subplot(gs[1, 0])
    bars = []          # (label, value, error, colour)
    dem = r.get("dem_rate") or {}
    dem_rate = _num(dem.get("rate_kg_s"))
    if dem_rate is not None:
        iv = _interval(dem_rate, dem.get("ci95_kg_s"))
        err = 0.0 if iv is None else 0.5 * (iv[1] - iv[0])
        bars.append((f"DEM (this run): {_pm(dem_rate, dem.get('ci95_kg_s'), unit='kg/s')}", dem_rate, err,
                     "#ff7f0e"))
    for c in r["continuum_rates"]:
        v = _num(c.get("rate_kg_s"))
        if v is None:
            continue
        ratio = _num(c.get("ratio_to_dem"))
        label = f"{c.get('name')}: {v:.3f} kg/s" + (f" = {ratio:.2f} x DEM" if ratio is not None else "")
        colour = "#2ca02c" if "calibrated" in str(c.get("name", "")).lower() else "#7f7f7f"
        bars.append((label, v, 0.0, colour))
    if bars:
        y = np.arange(len(bars))[::-1]
        values = [b[1] for b in bars]
        ax.barh(y, values, xerr=[b[2] for b in bars], color=[b[3] for b in bars], edgecolor="black",
                capsize=4, height=0.55)
        for yi, (label, *_rest) in zip(y, bars):
            ax.text(0.01 * max(values), yi + 0.36, label, fontsize=8, va="bottom", ha="left")
        ax.set_yticks([])
        ax.set_ylim(-0.5, len(bars) - 0.1)
        ax.set_xlim(0.0, 1.15 * max(v + e for _l, v, e, _c in bars))
        if dem_rate is not None:
            ax.axvline(dem_rate, color="#ff7f0e", linestyle="--", linewidth=1)
        ax.set_xlabel("discharge rate [kg/s]  (DEM: 95% interval)", fontsize=8)
        ax.tick_params(labelsize=8)
    else:
        ax.set_axis_off()
        ax.text(0.5, 0.5, "no rates", ha="center", va="center")
    ax.set_title("Discharge rates", fontsize=10, loc="left")

    # votes, angles, verdict as text
    ax = fig.add_subplot(gs[1, 1])
    ax.set_axis_off()
    reg, pt = data["regime"], data["placement"]
    lines = ["Flow regime votes (value: vote; mass / funnel limits)"]
    for row in reg["rows"]:
        lines.append(f"  {row['name']}: {_fmt(row['value'])}: {row['vote'] or 'n/a'}  "
                     f"(mass {row['mass_rule']}, funnel {row['funnel_rule']})")
    lines.append(f"  DEM verdict: {reg['verdict'] or 'none'}")
    lines.append("")
    lines.append("Material angles" + ("" if pt.get("calibrated") else " (uncalibrated: not measured)"))
    lines.append(f"  φw = {_pm(pt.get('phi_w_deg'), pt.get('phi_w_ci95_deg'), '.1f', '°')},  "
                 f"δ = {_pm(pt.get('delta_deg'), pt.get('delta_ci95_deg'), '.1f', '°')},  "
                 f"hopper {_fmt(pt.get('x_deg'), '.1f')}°,  Jenike limit "
                 f"{_fmt(pt.get('jenike_limit_deg'), '.1f', 'none')}{'°' if _num(pt.get('jenike_limit_deg')) else ''}")
    if r["missing"]:
        lines.append("")
        lines.append("Missing")
        for m in r["missing"]:
            lines += textwrap.wrap(m, 95, initial_indent="  ", subsequent_indent="    ")
    lines.append("")
    lines.append("Verdict")
    lines += ["  " + ln for ln in textwrap.wrap(data["verdict"], 95)]
    ax.text(0.0, 1.0, "\n".join(lines), transform=ax.transAxes, va="top", ha="left", fontsize=8.5,
            family="DejaVu Sans")
    return fig


# ---------------------------------------------------------------------------------------------- entry
def build_compare_page(run_dir, out_dir=None, results_dir=None, *, calibrate: bool = True,
                       pictures: bool = True) -> dict:
    """Write ``compare.html`` and ``compare.png`` for the finished run ``run_dir`` into ``out_dir``.

    Parameters
    ----------
    run_dir : a run folder (``result.json`` required; ``arrays.npz``, ``snapshots/`` and ``hopper.stl``
        used when present).
    out_dir : where the two files go (default: ``run_dir``).
    results_dir : the results folder holding calibrations, Beverloo fits and ``boundaries/`` (default: the
        run folder's parent, where ``hopper run`` keeps its catalog).
    calibrate : passed to the chart placement (compute a missing calibration, or mark "uncalibrated").
    pictures : False skips the pyvista render (the page then says so); the chart is always drawn.

    Returns ``{"html": Path, "png": Path, "verdict": str, "data": dict}``.
    """
    run_dir = Path(run_dir)
    out_dir = Path(out_dir) if out_dir is not None else run_dir
    results_dir = Path(results_dir) if results_dir is not None else run_dir.resolve().parent
    data = gather(run_dir, results_dir, calibrate)
    n_bars = len(data["brackets"])
    images = {}
    if pictures:
        images["hopper"] = hopper_picture(run_dir)
    else:
        images["hopper"] = (None, "No picture: pictures were switched off for this page.")
    delta = _num(data["placement"].get("delta_deg"))
    if data["chart"] is None:
        chart_caption = f"Not on Jenike's chart: {data['placement'].get('why') or 'no chart position'}"
    else:
        if delta is not None and data["chart"].deltas == (round(delta, 1),):
            chart_caption = f"Jenike's mass-flow limit for the run's δ = {delta:.1f}° (solid line, ±3° band)"
        elif delta is None:
            chart_caption = ("The material's δ is not measured (uncalibrated): the curves for δ = 30-70° are "
                             "for orientation only")
        else:
            chart_caption = (f"Jenike's theory has no curve for this run's δ = {delta:.1f}°: the curves for "
                             "δ = 30-70° are for orientation only")
        chart_caption += "; the marker is this run (shape: DEM verdict; colour: agreement with Jenike)"
        if n_bars:
            chart_caption += (f"; {n_bars} DEM boundary bracket(s) (bar from the last mass-flow to the first "
                              "funnel-flow angle)")
    images["chart"] = ((None if data["chart"] is None else chart_png(data["chart"], data["brackets"])),
                       chart_caption + ".")
    out_dir.mkdir(parents=True, exist_ok=True)
    html_path = runfolder.write_text_atomic(out_dir / PAGE_NAME, page_html(data, images))
    png_path = out_dir / SUMMARY_NAME
    with runfolder.atomic_output(png_path) as tmp:
        summary_figure(data, images).savefig(tmp, format="png")
    return {"html": html_path, "png": png_path, "verdict": data["verdict"], "data": data}


# ------------------------------------------------------------------------ without -> with insert page
def insert_pair_html(without_dir: Path, with_dir: Path, pair: dict, images: dict) -> str:
    """The "without -> with insert" page as text (``pair``: :func:`workbench.analysis.comparison.insert_pair`;
    ``images``: "without"/"with" -> (png bytes or None, caption))."""
    wo, wi = pair["without_result"], pair["with_result"]
    title = f"Without -> with insert: {wi.get('case_name') or 'unnamed case'}"
    h = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">', f"<title>{_e(title)}</title>",
         f"<style>{_CSS}</style>", "</head>", "<body>", f"<h1>{_e(title)}</h1>",
         f'<p class="sub">without: {_e(wo.get("case_name"))} ({_e(wo.get("case_hash"))}, {_e(without_dir)}) · '
         f'with: {_e(wi.get("case_name"))} ({_e(wi.get("case_hash"))}, {_e(with_dir)}) · page written '
         f'{_e(datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))}</p>',
         "<h2>Verdict</h2>", f'<p class="verdict">{_e(pair["summary"])}</p>', "<h2>Side by side</h2>"]
    rows = [[(_e(r["name"] + (f" [{r['unit']}]" if r["unit"] else "")), False),
             (_e(pair_cell(r, "without")), True), (_e(pair_cell(r, "with")), True), (_e(r["change"]), True)]
            for r in pair["rows"]]
    h.append(_table(["quantity", "without insert", "with insert", "change"], rows))
    h.append('<p class="note">Every number is read from the two runs\' result.json (regime, dem_rate, '
             'uniformity; workbench.analysis.comparison.pair_values). Rate ± is the 95% interval of one run\'s '
             'fit, not the seed-to-seed scatter.</p>')
    if pair["differences"]:
        h.append('<p class="note">The two cases also differ in: ' + _e(", ".join(pair["differences"]))
                 + " (besides the inserts).</p>")
    h.append("<h2>Inserts</h2><ul>")
    for ins in pair["inserts"]:
        keys = ", ".join(f"{k} = {v}" for k, v in ins.items() if k not in ("kind", "name") and
                         not isinstance(v, (list, dict)))
        label = f"{ins.get('kind')} {ins['name']!r}" if ins.get("name") else str(ins.get("kind"))
        h.append(f"<li>{_e(label)}: {_e(keys)}</li>")
    h.append("</ul>")
    if pair.get("common_inserts"):
        h.append('<p class="note">In both runs: ' + _e(", ".join(
            f"{i.get('kind')} {i['name']!r}" if i.get("name") else str(i.get("kind"))
            for i in pair["common_inserts"])) + ".</p>")
    h.append("<h2>Velocity CV per section</h2>")
    levels = [(_e(side), z, cv) for side in ("without", "with") for z, cv in pair[side]["levels"]]
    if levels:
        h.append(_table(["run", "section height [m]", "velocity CV"],
                        [[(side, False), (_e(_fmt(z, ".4f")), True), (_e(_fmt(cv)), True)] for side, z, cv in levels]))
    else:
        h.append('<p class="note">No uniformity sections in either result.json.</p>')
    h.append("<h2>Residence-time maps</h2>")
    for side in ("without", "with"):
        png, caption = images.get(side, (None, "not drawn"))
        if png is None:
            h.append(f'<p class="note">{_e(side)} insert: {_e(caption)}</p>')
        else:
            h.append(f'<figure><img src="{_data_uri(png)}" alt="{_e(side)} insert"><figcaption class="note">'
                     f'{_e(side)} insert: {_e(caption)}</figcaption></figure>')
    h += ["</body>", "</html>"]
    return "\n".join(h) + "\n"


def build_insert_pair_page(without_dir, with_dir, out_dir=None, *, strict: bool = True) -> dict:
    """Write ``insert_compare.html`` for a run without inserts and the same case with them (issue 17): verdict,
    rate and uniformity (velocity CV, stagnant fractions, FIFO score, residence spread) side by side, the
    per-section CVs and each run's ``residence_map.png`` when its folder has one.

    ``out_dir`` default: the with-insert run folder. ``strict``: as
    :func:`workbench.analysis.comparison.insert_pair`. Returns ``{"html": Path, "pair": dict}``."""
    without_dir, with_dir = Path(without_dir), Path(with_dir)
    wo = runfolder.load_run(without_dir, arrays=False).result
    wi = runfolder.load_run(with_dir, arrays=False).result
    pair = insert_pair(wo, wi, strict=strict)
    pair["without_result"], pair["with_result"] = wo, wi
    images = {}
    for side, d in (("without", without_dir), ("with", with_dir)):
        f = d / "residence_map.png"
        images[side] = ((f.read_bytes(), f"{f.name} of the run folder") if f.is_file()
                        else (None, "no residence_map.png in the run folder (hopper plots RUN_DIR draws it)"))
    out_dir = Path(out_dir) if out_dir is not None else with_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    path = runfolder.write_text_atomic(out_dir / PAIR_PAGE_NAME, insert_pair_html(without_dir, with_dir, pair, images))
    return {"html": path, "pair": pair}
