from harness.report.table import Cell, Column, Row, Table
from harness.report.writers import latex, markdown


def make():
    t = Table("t", "T", ("Method",), (Column("acc", "Acc", "higher"), Column("err", "Err", "lower"),
                                       Column("n", "Runs", None, 0)))
    t.rows.append(Row(("a",), {"acc": Cell.of([0.5, 0.7]), "err": Cell.of([0.1, 0.3]), "n": Cell(text="2")}))
    t.rows.append(Row(("b",), {"acc": Cell.of([0.9, 0.9]), "err": Cell.of([0.4, 0.4]), "n": Cell(text="2")}))
    return t


def test_best_follows_the_direction_of_each_column():
    t = make()
    assert t.best("acc") == {1}
    assert t.best("err") == {0}
    assert t.best("n") == set()


def test_markdown_marks_best_and_shows_mean_and_se():
    md = markdown(make())
    assert "| a | 0.600 ± 0.100 | **0.200 ± 0.100** | 2 |" in md
    assert "| b | **0.900 ± 0.000** | 0.400 ± 0.000 | 2 |" in md
    assert "Acc ↑" in md and "Err ↓" in md


def test_latex_is_booktabs_with_bold_best():
    tex = latex(make())
    assert r"\toprule" in tex and r"\midrule" in tex and r"\bottomrule" in tex
    assert r"\textbf{0.900 $\pm$ 0.000}" in tex
    assert "a & 0.600 $\\pm$ 0.100 &" in tex


def test_empty_cells_stay_blank():
    t = make()
    t.rows.append(Row(("c",), {}))
    assert "| c |  |  |  |" in markdown(t)


def test_latex_escapes_every_special_character_once():
    t = Table("t", "Tasks>=4 {ours} & 50% #1 ~ x^2 $5 p(a|o) <1", ("Method",),
              (Column("acc", "Tasks>=4", "higher"),))
    t.rows.append(Row(("diffusion_x (M=8)",), {"acc": Cell.of([0.5, 0.7])}))
    t.notes.append(r"a\b")
    tex = latex(t)
    assert (r"Tasks$\geq$4 \{ours\} \& 50\% \#1 \textasciitilde{} x\textasciicircum{}2 \$5 "
            r"p(a\textbar{}o) \textless{}1. a\textbackslash{}b") in tex
    assert r"Tasks$\geq$4 $\uparrow$" in tex and r"diffusion\_x (M=8)" in tex
    body = tex.split(r"\midrule")[1].split(r"\bottomrule")[0]
    assert body.count("$") % 2 == 0  # every math span is closed


def test_a_table_of_intervals_gives_them_in_markdown_and_latex_too():
    from harness.report.table import Cell, Column, Row, Table
    from harness.report.writers import latex, markdown

    col = Column("m", "M", "higher", 2)
    cells = {"m": Cell(mean=1.5, se=0.1, n=3, ci=(1.25, 1.75))}
    plain = Table("t", "T", ("a",), (col,), rows=[Row(("x",), cells)])
    with_ci = Table("t", "T", ("a",), (col,), rows=[Row(("x",), cells)], intervals=True)
    assert "**1.50 ± 0.10** |" in markdown(plain) and "[1.25" not in markdown(plain)
    assert "1.50 ± 0.10 [1.25, 1.75]" in markdown(with_ci)
    assert r"1.50 $\pm$ 0.10 [1.25, 1.75]" in latex(with_ci)
