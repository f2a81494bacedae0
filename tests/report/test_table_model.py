"""The one table model and its renderers: what each format does with intervals, bold-best, escapes and rules."""

from __future__ import annotations

import io

from rich.console import Console
from rich.text import Text

from mapgpt_cli.report.table_model import (
    Cell,
    Column,
    TableModel,
    cell_text,
    data_model,
    markdown_lines,
    tex,
    to_csv,
    to_latex,
    to_rich,
)

MODEL = TableModel(
    (Column("run", align="left"), Column("SR↑", tex=r"SR$\uparrow$"), Column("n", in_latex=False)),
    (
        (Cell("a|b_c"), Cell("47.7", "[41.2, 54.2]", bold=True), Cell("6")),
        (Cell("d"), Cell("-", tex="---"), Cell("0")),
        (Cell("e"), Cell("12.0", "[1.0, 20.0]"), Cell("3")),
    ),
    title="r2r 50 % of it",
    sections=frozenset({0, 2}),
)


def test_markdown_bolds_the_value_not_its_interval_and_escapes_pipes() -> None:
    assert markdown_lines(MODEL) == [
        "| run | SR↑ | n |",
        "| --- | ---: | ---: |",
        r"| a\|b_c | **47.7** [41.2, 54.2] | 6 |",
        "| d | - | 0 |",
        "| e | 12.0 [1.0, 20.0] | 3 |",
    ]


def test_latex_escapes_text_keeps_overrides_drops_hidden_columns_and_rules_inner_sections_only() -> None:
    assert to_latex([MODEL]) == (
        "% r2r 50 \\% of it\n"
        "\\begin{tabular}{lr}\n\\toprule\nrun & SR$\\uparrow$ \\\\\n\\midrule\n"
        "a|b\\_c & \\textbf{47.7} {\\scriptsize [41.2, 54.2]} \\\\\n\\midrule\n"
        "d & --- \\\\\n"
        "e & 12.0 {\\scriptsize [1.0, 20.0]} \\\\\n"  # the last row's section ends at the bottom rule
        "\\bottomrule\n\\end{tabular}\n"
    )
    assert tex("~^\\&") == r"\textasciitilde{}\^{}\textbackslash{}\&"


def test_several_latex_tables_are_one_blank_line_apart() -> None:
    one = TableModel((Column("x"),), ((Cell("1"),),))
    assert to_latex([one, one]).count("\\end{tabular}\n\n\\begin{tabular}") == 1


def test_csv_writes_full_precision_and_none_as_empty() -> None:
    assert to_csv(data_model(["a", "b", "c"], [[0.1 + 0.2, None, "x,y"]])) == 'a,b,c\n0.30000000000000004,,"x,y"\n'


def test_rich_gets_text_for_names_and_str_where_asked() -> None:
    model = TableModel(
        (Column("run", align="left"), Column("SR", highlight=True, str_header=True)),
        ((Cell("[bold]x[/bold]"), Cell("1.0", "[0.5, 2.0]")),),
    )
    table = to_rich(model)
    assert isinstance(table.columns[0].header, Text) and table.columns[1].header == "SR"
    assert table.columns[0].justify == "left" and table.columns[1].justify == "right"
    buffer = io.StringIO()
    Console(file=buffer, width=60, no_color=True).print(table)
    assert "[bold]x[/bold]" in buffer.getvalue()  # a name is never read as markup
    assert "1.0 [0.5, 2.0]" in buffer.getvalue() and cell_text(model.rows[0][1]) == "1.0 [0.5, 2.0]"
