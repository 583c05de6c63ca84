"""Table writers: Markdown and LaTeX (booktabs). The best cell of a ranked column is bold."""

from __future__ import annotations

import re

from harness.report.table import Table

ARROW = {"higher": " ↑", "lower": " ↓", None: ""}
LATEX_ARROW = {"higher": r" $\uparrow$", "lower": r" $\downarrow$", None: ""}


def markdown(t: Table) -> str:
    heads = list(t.label_columns) + [c.title + ARROW[c.better] for c in t.columns]
    lines = [f"### {t.title}", "", "| " + " | ".join(heads) + " |",
             "|" + "|".join([":--"] * len(t.label_columns) + ["--:"] * len(t.columns)) + "|"]
    best = {c.key: t.best(c.key) for c in t.columns}
    for i, row in enumerate(t.rows):
        cells = [t.with_interval(i, c) for c in t.columns]
        cells = [f"**{s}**" if i in best[c.key] and s else s for s, c in zip(cells, t.columns)]
        lines.append("| " + " | ".join(list(row.label) + cells) + " |")
    if t.notes:
        lines.append("")
        lines.extend(f"- {n}" for n in t.notes)
    return "\n".join(lines) + "\n"


#: LaTeX for the characters and signs that table text may hold; everything else passes through
_TEX = {"\\": r"\textbackslash{}", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
        "^": r"\textasciicircum{}", "$": r"\$", "&": r"\&", "%": r"\%", "#": r"\#", "_": r"\_", "±": r"$\pm$",
        "≥": r"$\geq$", ">=": r"$\geq$", "≤": r"$\leq$", "<=": r"$\leq$", "<": r"\textless{}",
        ">": r"\textgreater{}", "|": r"\textbar{}"}
_TEX_RE = re.compile("|".join(re.escape(k) for k in sorted(_TEX, key=len, reverse=True)))


def _tex(s: str) -> str:
    """``s`` as LaTeX text: one pass, so an escape is never escaped again."""
    return _TEX_RE.sub(lambda m: _TEX[m.group(0)], s)


def latex(t: Table) -> str:
    spec = "l" * len(t.label_columns) + "r" * len(t.columns)
    heads = [_tex(h) for h in t.label_columns] + [_tex(c.title) + LATEX_ARROW[c.better] for c in t.columns]
    best = {c.key: t.best(c.key) for c in t.columns}
    body = []
    for i, row in enumerate(t.rows):
        cells = []
        for c in t.columns:
            s = _tex(t.with_interval(i, c))
            cells.append(rf"\textbf{{{s}}}" if i in best[c.key] and s else s)
        body.append(" & ".join([_tex(x) for x in row.label] + cells) + r" \\")
    caption = _tex(t.title + (". " + " ".join(t.notes) if t.notes else ""))
    return "\n".join([
        r"\begin{table}[t]", r"\centering", rf"\caption{{{caption}}}", rf"\label{{tbl:{t.name}}}",
        rf"\begin{{tabular}}{{{spec}}}", r"\toprule", " & ".join(heads) + r" \\", r"\midrule",
        *body, r"\bottomrule", r"\end{tabular}", r"\end{table}", "",
    ])
