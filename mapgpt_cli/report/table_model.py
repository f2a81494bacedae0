"""One table model for every table mapgpt prints, and its renderers: rich, markdown, LaTeX and CSV.

A `TableModel` is columns (header, alignment, how rich lays them out, the LaTeX header) and rows of
`Cell`s (a value, its interval, whether it is the best of its column, a LaTeX form where the text
one does not fit). Score, compare, sweep and analyze build models and hand them to these renderers;
the JSON outputs keep their own documented objects (other tools read them), built beside the models.
A display model holds text; a data model (CSV) holds full-precision numbers, None for an empty cell.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass, field

from rich.table import Table
from rich.text import Text

Value = str | int | float | None


@dataclass(frozen=True)
class Column:
    """A column: its header, alignment, rich layout, and its LaTeX header (None: the header, escaped)."""

    header: str
    align: str = "right"  # "left" or "right"
    # rich only: str cells (rich highlights their numbers) instead of Text (what a user's name needs),
    # and a str header (one the code writes, never a name) instead of a Text one
    highlight: bool = False
    str_header: bool = False
    no_wrap: bool = False
    fold: bool = False  # rich folds a long value onto further lines instead of cutting it
    min_width: int | None = None
    max_width: int | None = None
    tex: str | None = None
    in_latex: bool = True


@dataclass(frozen=True)
class Cell:
    """A value (text, or a number in a data model), its interval's text, bold-best, and a LaTeX override."""

    value: Value
    interval: str = ""
    bold: bool = False
    tex: str | None = None  # the LaTeX text, verbatim, when it is not the escaped value


@dataclass(frozen=True)
class TableModel:
    """Columns and rows of cells; `sections` are the indices of rows a rule follows."""

    columns: tuple[Column, ...]
    rows: tuple[tuple[Cell, ...], ...]
    title: str | None = None
    sections: frozenset[int] = field(default_factory=frozenset)


def cells(*values: Value) -> tuple[Cell, ...]:
    """Plain cells from values."""
    return tuple(Cell(v) for v in values)


def cell_text(cell: Cell) -> str:
    """The cell as plain text: its value, then its interval."""
    value = "" if cell.value is None else str(cell.value)
    return f"{value} {cell.interval}" if cell.interval else value


# -- rich ---------------------------------------------------------------------------------------


def to_rich(model: TableModel) -> Table:
    """A rich table (names as Text: a run's name is never read as markup)."""
    table = Table(title=model.title, title_justify="left")
    for column in model.columns:
        table.add_column(
            column.header if column.str_header else Text(column.header),
            justify="left" if column.align == "left" else "right",
            no_wrap=column.no_wrap,
            overflow="fold" if column.fold else "ellipsis",
            min_width=column.min_width,
            max_width=column.max_width,
        )
    for k, row in enumerate(model.rows):
        table.add_row(
            *(cell_text(c) if col.highlight else Text(cell_text(c)) for col, c in zip(model.columns, row, strict=True)),
            end_section=k in model.sections,
        )
    return table


# -- markdown -----------------------------------------------------------------------------------


def _md(text: str) -> str:
    return text.replace("|", "\\|")


def _md_cell(cell: Cell) -> str:
    value = "" if cell.value is None else str(cell.value)
    if cell.bold:
        value = f"**{value}**"
    return _md(f"{value} {cell.interval}" if cell.interval else value)


def markdown_lines(model: TableModel) -> list[str]:
    """The GitHub-flavoured table's lines: header, alignment, one line a row; the best values in bold."""
    align = [" --- " if c.align == "left" else " ---: " for c in model.columns]
    lines = ["| " + " | ".join(_md(c.header) for c in model.columns) + " |", "|" + "|".join(align) + "|"]
    lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in model.rows]
    return lines


# -- LaTeX --------------------------------------------------------------------------------------

_LATEX_SPECIAL = {c: "\\" + c for c in "&%$#_{}"} | {"~": r"\textasciitilde{}", "^": r"\^{}", "\\": r"\textbackslash{}"}


def tex(text: str) -> str:
    """Text with LaTeX's special characters escaped."""
    return "".join(_LATEX_SPECIAL.get(c, c) for c in text)


def _tex_cell(cell: Cell) -> str:
    if cell.tex is not None:
        return cell.tex
    value = tex("" if cell.value is None else str(cell.value))
    if cell.bold:
        value = f"\\textbf{{{value}}}"
    return value + (f" {{\\scriptsize {tex(cell.interval)}}}" if cell.interval else "")


def latex_lines(model: TableModel) -> list[str]:
    """A booktabs tabular's lines (the title as a comment above it); intervals in small type, best in bold."""
    shown = [k for k, c in enumerate(model.columns) if c.in_latex]
    heads = [tex(c.header) if c.tex is None else c.tex for c in (model.columns[k] for k in shown)]
    spec = "".join("l" if model.columns[k].align == "left" else "r" for k in shown)
    lines = ([] if model.title is None else ["% " + tex(model.title)]) + [f"\\begin{{tabular}}{{{spec}}}", "\\toprule"]
    lines += [" & ".join(heads) + " \\\\", "\\midrule"]
    for k, row in enumerate(model.rows):
        lines.append(" & ".join(_tex_cell(row[j]) for j in shown) + " \\\\")
        if k in model.sections and k < len(model.rows) - 1:
            lines.append("\\midrule")
    return lines + ["\\bottomrule", "\\end{tabular}"]


def to_latex(models: Sequence[TableModel]) -> str:
    """One or more tabulars, a blank line between them."""
    return "\n\n".join("\n".join(latex_lines(m)) for m in models) + "\n"


# -- CSV ----------------------------------------------------------------------------------------


def to_csv(model: TableModel) -> str:
    """A data model as CSV: the headers, then each row's values at full precision (None: empty)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([c.header for c in model.columns])
    for row in model.rows:
        writer.writerow(["" if c.value is None else c.value for c in row])
    return buffer.getvalue()


def data_model(headers: Sequence[str], rows: Sequence[Sequence[Value]]) -> TableModel:
    """A data model (for CSV) from headers and rows of values."""
    return TableModel(tuple(Column(h) for h in headers), tuple(cells(*row) for row in rows))
