"""``noisesel report``: one self-contained HTML page for a results folder or a sweep folder.

A run's page: its summary, the headline table (RMS and max tracking error of the focus agents per variant and
noise phase), the harm line, the figures, and the 3D view (:mod:`noisesel.study.view`) embedded in a frame.
A sweep's page: what was swept, the endpoint comparisons (paired ratios with their 95 % intervals and Holm
p) and the cells of the endpoint metrics, both sortable, a forest plot of the network endpoints' ratios
(matplotlib, as SVG) and the sweep's own plots.

Tables sort when their header is clicked; ``#sort=<table>:<column>:<asc|desc>`` in the address sorts one on
load.  The element ``#state`` lists, after load, every table's row count and first row, and how many figures
decoded, for tests.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
from pathlib import Path
from typing import Optional

from noisesel.study.view import ViewError, html_out, view_html, write_atomically

__all__ = ["write_report", "run_report", "sweep_report", "is_sweep_folder"]

#: rows of one table the page holds at most (the CSVs beside it have them all)
MAX_ROWS = 3000

STYLE = """body{font:14px system-ui,sans-serif;margin:24px;max-width:1400px;color:#222}
h1{font-size:22px}h2{font-size:18px;margin-top:28px}table{border-collapse:collapse;font-size:12px}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#eee;cursor:pointer;position:sticky;top:0}
td:first-child,th:first-child{text-align:left}.scroll{max-height:480px;overflow:auto;display:inline-block}
img{max-width:100%;border:1px solid #ddd;margin:6px 0}iframe{width:100%;height:720px;border:1px solid #ccc}
.note{color:#555}#state{display:none}"""

SCRIPT = r"""(function(){
"use strict";
function cell(td){const t=td.textContent.trim(), x=parseFloat(t.replace(/^×/, ""));return isNaN(x)?t:x;}
function sortTable(table, col, desc){
  const body=table.tBodies[0], rows=Array.from(body.rows);
  rows.sort((a,b)=>{const x=cell(a.cells[col]), y=cell(b.cells[col]);
    const c=(typeof x==="number"&&typeof y==="number")?x-y:String(x).localeCompare(String(y));return desc?-c:c;});
  rows.forEach(r=>body.appendChild(r)); table.dataset.sorted=col+":"+(desc?"desc":"asc"); report();
}
document.querySelectorAll("table.sortable").forEach(t=>{
  Array.from(t.tHead.rows[0].cells).forEach((th,i)=>th.addEventListener("click",()=>{
    const was=t.dataset.sorted===i+":asc"; sortTable(t,i,was);}));
});
function report(){
  const s={tables:{},figures:0,broken:0};
  document.querySelectorAll("table.sortable").forEach(t=>{
    const first=t.tBodies[0].rows[0];
    s.tables[t.id]={rows:t.tBodies[0].rows.length,sorted:t.dataset.sorted||"",
                    first:first?Array.from(first.cells).map(c=>c.textContent.trim()):[]};});
  document.querySelectorAll("img").forEach(im=>{if(im.complete&&im.naturalWidth>0)s.figures++;else s.broken++;});
  document.getElementById("state").textContent=JSON.stringify(s);
}
const m=/sort=([^:&]+):([^:&]+):(asc|desc)/.exec(decodeURIComponent(location.hash));
window.addEventListener("load",()=>{
  if(m){const t=document.getElementById(m[1]);
    if(t){const i=Array.from(t.tHead.rows[0].cells).findIndex(th=>th.textContent.trim()===m[2]);
      if(i>=0)sortTable(t,i,m[3]==="desc");}}
  report();
});
})();"""


def _page(title: str, body: str) -> str:
    csp = ("default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data: blob:; "
           "frame-src 'self' data: blob: about:; child-src 'self' data: blob: about:")
    return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
            f'<meta http-equiv="Content-Security-Policy" content="{csp}"><title>{html.escape(title)}</title>'
            f"<style>{STYLE}</style></head><body>{body}<pre id=\"state\"></pre><script>{SCRIPT}</script></body></html>")


def _img(data: bytes, mime: str, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:{mime};base64,{base64.b64encode(data).decode()}">'


def _table(tid: str, header: list[str], rows: list[list], note: str = "") -> str:
    shown = rows[:MAX_ROWS]
    more = (f'<p class="note">{len(rows) - MAX_ROWS} more rows are in the CSV file.</p>'
            if len(rows) > MAX_ROWS else "")
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in r) + "</tr>" for r in shown)
    return (f'{note}<div class="scroll"><table class="sortable" id="{tid}"><thead><tr>{head}</tr></thead>'
            f"<tbody>{body}</tbody></table></div>{more}")


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def _num(x: str) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _read(path: Path, parse):
    """``parse`` of the text of ``path``, or a ViewError naming the file."""
    try:
        return parse(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ViewError(f"{path} cannot be read: {exc}") from None


# ---------------------------------------------------------------- a run
def run_report(results_dir: Path) -> str:
    """The page of a results folder of ``noisesel run``."""
    from noisesel.study.report import Summary, harm_line

    results_dir = Path(results_dir)
    summary = _read(results_dir / "summary.json", Summary.model_validate_json)
    parts = [f"<h1>{html.escape(summary.name)}: a noisesel run</h1>",
             f"<p>{len(summary.agents)} followers, joints {', '.join(map(html.escape, summary.joints))}, "
             f"{summary.duration:g} s at h = {summary.sensor_period:g} s, seed {summary.seed}, ξ = {summary.xi}; "
             f"noisesel {html.escape(summary.noisesel_version)}, {html.escape(summary.created)}.</p>"]
    rows = [[name, v.selection_kind, v.engine, v.real_time_factor, v.wall_time_s]
            for name, v in summary.variants.items()]
    parts.append("<h2>Variants</h2>" + _table("variants", ["variant", "selection", "engine", "real-time factor",
                                                           "wall (s)"], rows))
    head, rows = ["variant", "window"], []
    for a in summary.focus_agents:
        for j in summary.focus_joints:
            head += [f"agent {a} {summary.joints[j - 1]} RMS (rad)", f"agent {a} {summary.joints[j - 1]} max (rad)"]
    for name, v in summary.variants.items():
        for w in summary.windows:
            stats = v.tracking_error[w.name]
            row = [name, w.name]
            for a in summary.focus_agents:
                for j in summary.focus_joints:
                    row += [stats.rms[a - 1][j - 1], stats.max[a - 1][j - 1]]
            rows.append(row)
    harm = harm_line(summary)
    parts.append("<h2>Tracking error of the focus agents</h2>" + _table("headline", head, rows) +
                 (f"<p>{html.escape(harm)}</p>" if harm else ""))
    figs = sorted(results_dir.glob("fig*.png"))
    if figs:
        parts.append("<h2>Figures</h2>" + "".join(_img(p.read_bytes(), "image/png", p.stem) for p in figs))
    view = view_html(results_dir)
    parts.append('<h2>In 3D</h2><p class="note">The page of <code>noisesel view</code>, embedded.</p>'
                 f'<iframe title="3D view" srcdoc="{html.escape(view, quote=True)}"></iframe>')
    return _page(f"{summary.name}: noisesel run", "".join(parts))


# ---------------------------------------------------------------- a sweep
def is_sweep_folder(path: Path) -> bool:
    path = Path(path)
    return path.is_dir() and (path / "sweep.json").is_file() and (path / "cells.csv").is_file()


def _csv(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _forest(rows: list[dict], key: str, reference: Optional[str]) -> Optional[bytes]:
    """An SVG forest plot of the network endpoints' paired ratios b/a with their 95 % intervals (against the
    sweep's first variant, ``reference``, when it has comparisons)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pick = [r for r in rows if r["metric"].endswith("_network") and "placebo" not in r["metric"]
            and math.isfinite(_num(r["ratio_b_over_a"]))]
    if reference is not None and any(r["a"] == reference for r in pick):
        pick = [r for r in pick if r["a"] == reference]
    pick = pick[:150]
    if not pick:
        return None
    fig, ax = plt.subplots(figsize=(8, 1.0 + 0.22 * len(pick)))
    y = list(range(len(pick)))[::-1]
    ratio = [_num(r["ratio_b_over_a"]) for r in pick]
    lo = [max(_num(r["ratio_ci95_low"]), 1e-12) for r in pick]
    hi = [_num(r["ratio_ci95_high"]) for r in pick]
    ax.errorbar(ratio, y, xerr=[[max(r - a, 0) for r, a in zip(ratio, lo)], [max(b - r, 0) for r, b in zip(ratio, hi)]],
                fmt="o", ms=3, color="#1f77b4", ecolor="#888")
    ax.axvline(1.0, color="#d62728", lw=1)
    ax.set_xscale("log")
    ax.set_yticks(y)
    ax.set_yticklabels([f"{r.get(key, '')}: {r['b']} / {r['a']}, {r['metric'].replace('rms_', '').replace('_network', '')}"
                        for r in pick], fontsize=7)
    ax.set_xlabel("paired ratio b / a of the network RMS error, with its 95 % interval (log scale)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="svg")
    plt.close(fig)
    return buf.getvalue()


def sweep_report(sweep_dir: Path) -> str:
    """The page of a sweep's output folder."""
    sweep_dir = Path(sweep_dir)
    meta = _read(sweep_dir / "sweep.json", json.loads)
    grid = meta.get("grid", {}) if isinstance(meta, dict) else {}
    runs = meta.get("runs", []) if isinstance(meta, dict) else []
    seeds = meta.get("seeds", []) if isinstance(meta, dict) else []
    parts = [f"<h1>Sweep of {html.escape(str(meta.get('config', '?')))}</h1>",
             f"<p>{len(runs)} runs: grid {html.escape(json.dumps(grid))}, {len(seeds)} seeds, variants "
             f"{html.escape(', '.join(map(str, meta.get('variants', []))))}.</p>"]
    comps = [r for r in _csv(sweep_dir / "comparisons.csv") if r.get("family") in ("endpoint", "primary")]
    key = next((k for k in (comps[0] if comps else {}) if k.startswith("grid:")), "")
    if comps:
        variants = meta.get("variants") or [None]
        forest = _forest(comps, key, variants[0])
        if forest:
            parts.append("<h2>Paired ratios of the network endpoints</h2>" + _img(forest, "image/svg+xml", "forest"))
        cols = [c for c in (key, "a", "b", "metric", "n", "mean_a", "mean_b", "ratio_b_over_a", "ratio_ci95_low",
                            "ratio_ci95_high", "a_lower", "b_lower", "wilcoxon_p_holm", "equivalence_p") if c]
        rows = [[r.get(c, "") if c in (key, "a", "b", "metric") else _num(r.get(c)) for c in cols] for r in comps]
        parts.append("<h2>Comparisons (the endpoints)</h2>" + _table(
            "comparisons", cols, rows, '<p class="note">Each row pairs variant b with variant a seed by seed; '
            "comparisons.csv has every metric.</p>"))
    endpoints = {r["metric"] for r in comps}
    cells = [r for r in _csv(sweep_dir / "cells.csv") if not endpoints or r.get("metric") in endpoints]
    if cells:
        cols = [c for c in cells[0] if c]
        rows = [[r[c] if c.startswith("grid:") or c in ("variant", "metric") else _num(r[c]) for c in cols]
                for r in cells]
        parts.append("<h2>Cells</h2>" + _table("cells", cols, rows, '<p class="note">Mean and 95 % interval per '
                                               "grid cell and variant; cells.csv has every metric.</p>"))
    plots = sorted((sweep_dir / "plots").rglob("*.png")) if (sweep_dir / "plots").is_dir() else []
    if plots:
        parts.append("<h2>The sweep's plots</h2>" + "".join(
            _img(p.read_bytes(), "image/png", str(p.relative_to(sweep_dir))) for p in plots[:200]))
    if not comps and not cells:
        parts.append('<p class="note">The sweep has no tables yet: run it to the end, or rerun it to resume.</p>')
    return _page("noisesel sweep", "".join(parts))


def write_report(path: Path, out: Optional[Path] = None) -> tuple[Path, int, str]:
    """Write the page of a results or sweep folder (``out``: default ``<path>/report.html``).

    Returns the path, its size in bytes and the kind (``run`` or ``sweep``).
    """
    from noisesel.study.report import is_results_folder

    path = Path(path)
    if is_results_folder(path):
        kind, page = "run", None
    elif is_sweep_folder(path):
        kind, page = "sweep", None
    else:
        raise ViewError(f"{path} is neither a results folder of `noisesel run` (README.txt, summary.json) nor a "
                        "sweep folder of `noisesel sweep` (sweep.json, cells.csv)")
    target = html_out(Path(out) if out is not None else path / "report.html")
    page = run_report(path) if kind == "run" else sweep_report(path)
    return target, write_atomically(target, page), kind
