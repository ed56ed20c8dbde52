#!/usr/bin/env python3
"""One self-contained HTML page of a merged results folder (no network fetch: the plots are
embedded as data URIs, the script and style are inline).

usage: report_html.py DIR   -- DIR holds summary.json and results.csv (mabdi-bench merge).
Writes DIR/index.html: the cells' table (click a column's head to sort it), the cells that did not
finish with their errors, the Pareto plots (DIR/pareto.png) and each run's plots (DIR/<run>/*.png).
index.html#sort=K sorts the table by its K-th column once loaded. Once loaded, the page sets data-rows and data-images-loaded on <body> (the images that decoded),
which the test reads. Written under a temporary name and renamed into place.
"""
import base64
import csv
import html
import json
import math
import os
import sys

COLUMNS = [
    ("run", "run"), ("label", "method"), ("status", "status"), ("seed", "seed"), ("faces", "faces"),
    ("map_mb", "map MB"), ("index_mb", "index MB"), ("frame_ms_median", "median ms"), ("frame_ms_p95", "p95 ms"),
    ("method_s", "method s"), (None, "F-score"), ("accuracy_median_mm", "accuracy mm"),
    ("completeness_median_mm", "completeness mm"), ("cell_id", "cell"),
]

SCRIPT = """
function sortBy(th) {
  const table = th.closest('table'), body = table.tBodies[0], col = th.cellIndex;
  const asc = th.dataset.order !== 'asc';
  for (const h of table.tHead.rows[0].cells) delete h.dataset.order;
  th.dataset.order = asc ? 'asc' : 'desc';
  const rows = Array.from(body.rows);
  const key = r => { const t = r.cells[col].textContent.trim(); const n = parseFloat(t);
                     return t !== '' && !isNaN(n) && /^[-+0-9.eE]+$/.test(t) ? n : t; };
  rows.sort((a, b) => { const x = key(a), y = key(b);
    const c = (typeof x === 'number' && typeof y === 'number') ? x - y : String(x).localeCompare(String(y));
    return asc ? c : -c; });
  for (const r of rows) body.appendChild(r);
}
window.addEventListener('load', () => {
  // index.html#sort=K sorts by the K-th column (0-based) once loaded, as a click on its head would.
  const m = location.hash.match(/^#sort=(\\d+)$/);
  if (m) { const th = document.querySelectorAll('#cells thead th')[+m[1]]; if (th) sortBy(th); }
  const imgs = Array.from(document.images);
  document.body.dataset.rows = document.querySelectorAll('#cells tbody tr').length;
  document.body.dataset.images = imgs.length;
  document.body.dataset.imagesLoaded = imgs.filter(i => i.complete && i.naturalWidth > 0).length;
});
"""

STYLE = """
body { font-family: sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
th { background: #eee; cursor: pointer; user-select: none; }
th[data-order=asc]::after { content: ' \\25B2'; } th[data-order=desc]::after { content: ' \\25BC'; }
td:nth-child(-n+3) { text-align: left; }
tr.bad td, td.bad { background: #fde; }
td.ok { background: #efe; }
img { max-width: 100%; border: 1px solid #ddd; margin: 4px 0; }
figure { display: inline-block; margin: 6px; max-width: 48%; vertical-align: top; }
figcaption { font-size: 12px; color: #555; }
"""


def data_uri(path):
    with open(path, "rb") as f:
        return "data:image/png;base64," + base64.b64encode(f.read()).decode("ascii")


TEXT_COLUMNS = {"run", "label", "status", "cell_id"}


def fmt(v):
    """A number shortened for the table; anything else (a name, a hash such as 28e243085831 that
    only looks like a number) as it is."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        return v or ""
    if not math.isfinite(x):
        return str(v)
    if x == int(x) and abs(x) >= 1:
        return str(int(x))
    return f"{x:.4g}"


def twin_table(path):
    """The twin's comparison (mabdi-bench twin): one row per figure, one column per run, and each
    twin's ratio to the clip."""
    with open(path) as f:
        t = json.load(f)
    runs = t.get("runs", [])
    twins = runs[1:]
    out = [f"<h2>Twin of {html.escape(str(t.get('dataset', '')))}</h2>",
           "<p>" + html.escape(f"noise {', '.join(t.get('noises', []))}; pose error {t.get('pose_error', '')}; "
                               f"reconstruction {t.get('reconstruction', {}).get('faces', '')} faces") + "</p>",
           "<table id='twin'><thead><tr><th>figure</th>"]
    out += [f"<th>{html.escape(r)}</th>" for r in runs]
    out += [f"<th>{html.escape(r)} / clip</th>" for r in twins]
    out.append("</tr></thead><tbody>")
    for row in t.get("figures", []):
        out.append(f"<tr><td>{html.escape(row.get('figure', ''))}</td>")
        out += [f"<td>{html.escape(fmt(row.get(r, '')))}</td>" for r in runs]
        for r in twins:
            ratio = row.get(r + "_ratio")
            same = row.get(r + "_same")
            cell = fmt(ratio) if ratio is not None else ("same" if same else ("differs" if same is not None else ""))
            ok = row.get(r + "_within_20pct", same)
            out.append(f"<td class='{'ok' if ok else 'bad'}'>{html.escape(cell)}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    return out


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    d = sys.argv[1]
    with open(os.path.join(d, "summary.json")) as f:
        summary = json.load(f)
    with open(os.path.join(d, "results.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    fcol = next((c for c in (rows[0].keys() if rows else []) if c.startswith("fscore_")), None)
    out = ["<!DOCTYPE html><html><head><meta charset='utf-8'>",
           f"<title>mabdi-bench: {html.escape(str(summary.get('suite', '')))}</title>",
           f"<style>{STYLE}</style><script>{SCRIPT}</script></head><body>"]
    ctx = summary.get("context", {})
    cells = summary.get("cells", {})
    out.append(f"<h1>mabdi-bench: {html.escape(str(summary.get('suite', '')))}</h1>")
    out.append("<p>" + html.escape(f"{cells.get('total', len(rows))} cells: " + ", ".join(
        f"{n} {s}" for s, n in sorted(cells.get("by_status", {}).items())) + f"; git {ctx.get('git_sha')}, "
        f"{ctx.get('compiler')}, {ctx.get('cpu')}, {ctx.get('threads')} threads") + "</p>")
    out.append("<h2>Cells</h2><table id='cells'><thead><tr>")
    for key, title in COLUMNS:
        title = fcol.replace("fscore_", "F-score ") if key is None and fcol else title
        out.append(f"<th onclick='sortBy(this)'>{html.escape(title)}</th>")
    out.append("</tr></thead><tbody>")
    for r in rows:
        out.append(f"<tr class='{'ok' if r['status'] == 'ok' else 'bad'}'>")
        for key, _ in COLUMNS:
            v = r.get(fcol, "") if key is None else r.get(key, "")
            out.append(f"<td>{html.escape(v if key in TEXT_COLUMNS else fmt(v))}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    bad = [r for r in rows if r["status"] != "ok"]
    out.append(f"<h2>Cells that did not finish ({len(bad)})</h2>")
    if bad:
        out.append("<ul id='failed'>" + "".join(
            f"<li><b>{html.escape(r['run'])} {html.escape(r['label'])}</b> ({html.escape(r['status'])}): "
            f"{html.escape(r.get('error', ''))}</li>" for r in bad) + "</ul>")
    else:
        out.append("<p>None.</p>")
    twin_path = os.path.join(d, "twin.json")
    if os.path.exists(twin_path):
        out.extend(twin_table(twin_path))
    pareto = os.path.join(d, "pareto.png")
    if os.path.exists(pareto):
        out.append(f"<h2>Pareto</h2><img alt='pareto' src='{data_uri(pareto)}'>")
    out.append("<h2>Runs</h2>")
    for run in summary.get("runs", []):
        name = run.get("name", "")
        rd = os.path.join(d, name)
        pngs = sorted(p for p in os.listdir(rd) if p.endswith(".png")) if os.path.isdir(rd) else []
        out.append(f"<h3>{html.escape(name)} ({html.escape(run.get('status', ''))})</h3>")
        for p in pngs:
            out.append(f"<figure><img alt='{html.escape(name + '/' + p)}' src='{data_uri(os.path.join(rd, p))}'>"
                       f"<figcaption>{html.escape(p)}</figcaption></figure>")
    out.append("</body></html>\n")
    path = os.path.join(d, "index.html")
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as f:
        f.write("".join(out))
    os.replace(tmp, path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
