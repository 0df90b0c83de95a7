"""The pieces of the entries' markdown tables (``Benchmark.tables``): a cell for a number that may be missing, and a
table from its header, alignment and rows."""

from __future__ import annotations

__all__ = ["cell", "table"]


def cell(x, fmt: str = "{:.1f}") -> str:
    """``x`` formatted by ``fmt`` (a ``,`` in it groups thousands with a space), or ``–`` when it is ``None``."""
    return "–" if x is None else fmt.format(x).replace(",", " ")


def table(header: list[str], align: str, rows: list[list[str]]) -> str:
    """A markdown table: ``align`` has one letter per column, ``l`` (left) or ``r`` (right)."""
    if len(align) != len(header):
        raise ValueError(f"{len(header)} columns but {len(align)} alignments")
    sep = "|" + "".join("---:|" if a == "r" else "---|" for a in align)
    return "\n".join(["| " + " | ".join(header) + " |", sep, *("| " + " | ".join(r) + " |" for r in rows)])
