"""``reports/index.html``: the leaderboard as one static page (no server, no network, works from the file
system).

Every table of the report (each suite and budget: its tables, its claims with their verdicts) as an HTML
table whose columns sort when their header is clicked (numbers by value, text by text), every figure inline,
each cell's 95% bootstrap interval (over seeds and, where the env keeps them, rollouts) under its mean +- SE,
each row's MLflow runs linked to the page's list of runs (their job ids and the configs they recorded), and
under each table the run ids it was built from.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from pathlib import Path

from harness.report.context import Item
from harness.report.table import Table
from harness.tracking import RunRecord

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #ddd; }
h3 { font-size: 1.05em; margin-top: 1.5em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.88em; }
th, td { border: 1px solid #ccc; padding: 3px 8px; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
th { background: #f3f3f3; cursor: pointer; user-select: none; } th.sorted-asc::after { content: " \\25B2"; }
th.sorted-desc::after { content: " \\25BC"; } td.best { font-weight: bold; } tr.reference td { color: #666; }
ul.notes { font-size: 0.82em; color: #444; } details { font-size: 0.8em; color: #555; }
img { max-width: 100%; border: 1px solid #eee; } .refused { color: #a00; } .notice { color: #8a5300; }
small.ci { color: #666; white-space: nowrap; } td.runs a { margin-right: 0.3em; font-size: 0.9em; }
li.run { font-size: 0.8em; margin: 0.3em 0; } li.run:target { background: #ffd; }
"""  # noqa: E501 - the page's CSS, written out as it is

SCRIPT = """
document.querySelectorAll('table.sortable').forEach(function (table) {
  table.querySelectorAll('th').forEach(function (th, col) {
    th.addEventListener('click', function () {
      var body = table.tBodies[0], rows = Array.from(body.rows);
      var asc = !th.classList.contains('sorted-asc');
      table.querySelectorAll('th').forEach(function (h) { h.classList.remove('sorted-asc', 'sorted-desc'); });
      th.classList.add(asc ? 'sorted-asc' : 'sorted-desc');
      rows.sort(function (a, b) {
        var x = a.cells[col].dataset.v, y = b.cells[col].dataset.v;
        var nx = parseFloat(x), ny = parseFloat(y);
        var r = (isNaN(nx) || isNaN(ny)) ? String(x).localeCompare(String(y)) : nx - ny;
        if (isNaN(nx) && !isNaN(ny)) r = 1; if (!isNaN(nx) && isNaN(ny)) r = -1;
        return asc ? r : -r;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def _table_html(t: Table, linked: set[str]) -> str:
    """The table; a row's runs (those of its cells) link to their entries in the page's list of runs."""
    esc = html.escape
    heads = [*t.label_columns,
             *(c.title + {"higher": " ↑", "lower": " ↓"}.get(c.better or "", "") for c in t.columns)]
    row_runs = [sorted({r for cell in row.cells.values() for r in cell.runs}) for row in t.rows]
    with_runs = any(row_runs)
    best = {c.key: t.best(c.key) for c in t.columns}
    out = [f'<table class="sortable" id="{esc(t.name)}"><thead><tr>'
           + "".join(f"<th>{esc(h)}</th>" for h in heads) + ("<th>MLflow runs</th>" if with_runs else "")
           + "</tr></thead><tbody>"]
    for i, row in enumerate(t.rows):
        cells = [f'<td data-v="{esc(v)}">{esc(v)}</td>' for v in row.label]
        for c in t.columns:
            text = t.formatted(i, c)
            cell = row.cells.get(c.key)
            value = ("" if cell is None or cell.empty else cell.text if cell.text is not None
                     else repr(float(cell.mean)))
            cls = "num best" if i in best[c.key] and text else "num"
            ci = ""
            if cell is not None and cell.ci is not None and text and cell.text is None:
                ci = f'<br><small class="ci">[{cell.ci[0]:.{c.digits}f}, {cell.ci[1]:.{c.digits}f}]</small>'
            cells.append(f'<td class="{cls}" data-v="{esc(value)}">{esc(text)}{ci}</td>')
        if with_runs:
            linked.update(row_runs[i])
            links = "".join(f'<a href="#run-{esc(r)}" title="MLflow run {esc(r)}">{esc(r[:8])}</a>'
                            for r in row_runs[i])
            cells.append(f'<td class="runs" data-v="{len(row_runs[i])}">{links}</td>')
        out.append(f'<tr class="{"" if row.ranked else "reference"}">' + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    if t.notes:
        out.append('<ul class="notes">' + "".join(f"<li>{esc(n)}</li>" for n in t.notes) + "</ul>")
    return "\n".join(out)


def _run_html(r: RunRecord) -> str:
    esc = html.escape
    config = "; ".join(f"{k}={v}" for k, v in sorted(r.params.items()))
    return (f'<li class="run" id="run-{esc(r.origin)}"><code>{esc(r.origin)}</code>: job <code>'
            f'{esc(r.tags.get("job_id", "?"))}</code> (experiment {esc(r.experiment)}, commit '
            f'{esc(r.tags.get("git_sha", "?")[:12])}, dataset {esc(r.tags.get("dataset_fingerprint", "?"))})'
            f"<details><summary>config</summary><code>{esc(config)}</code></details></li>")


def write_html(out: Path, items: Sequence[Item], source: str, n_runs: int, refused: Sequence[str] = (),
               runs: Sequence[RunRecord] = (), notices: Sequence[str] = ()) -> Path:
    """Write ``out/index.html``; figures are linked by relative path (their PNGs sit under ``out``);
    ``notices`` (the reports' lines for the top of the page) under the refusals."""
    esc = html.escape
    linked: set[str] = set()
    body = [(f"<h1>harness leaderboard</h1><p>Built from {n_runs} finished runs in "
            f"{esc(source.replace('`', ''))}. Every number comes from the runs listed under its table; the "
            "paper's values appear only in the columns marked Paper. Click a column's header to sort "
            "by it.</p>")]
    body += [f'<p class="refused">Refused: {esc(r.replace("`", ""))}.</p>' for r in refused]
    body += [f'<p class="notice">{esc(n.replace("`", ""))}</p>' for n in notices]
    if not items:
        body.append("<p>No finished runs yet: run a suite first (<code>harness run --suite NAME</code>).</p>")
    section = None
    for it in items:
        if (it.suite, it.budget) != section:
            section = (it.suite, it.budget)
            body.append(f'<h2 id="{esc(it.suite)}-{esc(it.budget)}">Suite {esc(it.suite)}, budget '
                        f'{esc(it.budget)}</h2>')
        body.append(f"<h3>{esc(it.title)}</h3>")
        if it.table is not None:
            body.append(_table_html(it.table, linked))
        png = next((p for p in it.files if p.suffix == ".png"), None)
        if png is not None:
            body.append(f'<img src="{esc(png.relative_to(out).as_posix())}" alt="{esc(it.title)}">')
        files = ", ".join(f'<a href="{esc(p.relative_to(out).as_posix())}">{esc(p.suffix[1:])}</a>'
                          for p in it.files)
        body.append(f"<details><summary>{len(it.run_ids)} MLflow runs; files: {files}; dataset "
                    f"{esc('; '.join(it.datasets))}</summary><p>Run ids (their params and tags are the "
                    f'rows of <a href="runs.csv">runs.csv</a>): ' + ", ".join(
                        f"<code>{esc(r)}</code>" for r in it.run_ids) + "</p></details>")
    listed = [r for r in runs if r.origin in linked]
    if listed:
        body.append(f'<h2 id="runs">MLflow runs</h2><p>The {len(listed)} runs the tables link to, with the '
                    'config each recorded (all runs: <a href="runs.csv">runs.csv</a>, beside this '
                    'page).</p><ul>'
                    + "".join(_run_html(r) for r in sorted(listed, key=lambda r: r.tags.get("job_id", "")))
                    + "</ul>")
    page = (f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>harness leaderboard</title><style>{STYLE}</style></head><body>{''.join(body)}"
            f"<script>{SCRIPT}</script></body></html>\n")
    path = out / "index.html"
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(page)
    return path
