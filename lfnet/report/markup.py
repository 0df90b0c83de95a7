"""The report's blocks as Markdown (``report.md``) and as one self-contained HTML page (``report.html``).

A block is a tuple whose first item names its kind: ``("h1"|"h2"|"h3", text)``, ``("p", text)``, ``("pre", text)``,
``("details", summary, text)``, ``("table", header, rows)``, ``("img", relative path, caption)`` or
``("raw_md", a Markdown table)``. Paragraphs and table cells may use ``**bold**``, ``*italic*`` and code in
single backticks; the HTML renders those three and escapes everything else.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

__all__ = ["render_html", "render_markdown"]

_STYLE = (
    "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;font-size:0.85em;margin:0.5em 0}td,th{border:1px solid #ccc;"
    "padding:2px 6px;text-align:right}th{background:#f0f0f0}td:first-child{text-align:left}"
    "img{max-width:100%}figure{margin:1em 0}figcaption{font-size:0.85em;color:#555}"
    "pre{background:#f6f6f6;padding:0.5em;overflow-x:auto;font-size:0.8em}"
)


def _md_table(header, rows) -> str:
    esc = [str(h).replace("|", "\\|") for h in header]
    out = ["| " + " | ".join(esc) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(out)


def render_markdown(blocks) -> str:
    """Markdown of the report's blocks (images referenced by relative path)."""
    parts = []
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2", "h3"):
            parts.append("#" * int(kind[1]) + " " + b[1])
        elif kind == "p":
            parts.append(b[1])
        elif kind in ("pre", "details"):
            parts.append(
                (f"<details><summary>{b[1]}</summary>\n\n" if kind == "details" else "")
                + "```\n"
                + b[-1]
                + "\n```"
                + ("\n</details>" if kind == "details" else "")
            )
        elif kind == "table":
            parts.append(_md_table(b[1], b[2]))
        elif kind == "img":
            parts.append(f"![{b[2]}]({b[1]})\n\n*{b[2]}*")
        elif kind == "raw_md":
            parts.append(b[1])
    return "\n\n".join(parts) + "\n"


def _inline_md(text: str) -> str:
    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", t)
    t = re.sub(r"`(.+?)`", r"<code>\1</code>", t)
    return re.sub(r"\*(.+?)\*", r"<i>\1</i>", t)


def _html_table(head: str, rows: str) -> str:
    return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"


def _raw_md_table(text: str) -> str:
    """A Markdown table (e.g. the sweep's) as an HTML table: the separator row dropped, cells stripped."""
    lines = [ln for ln in text.splitlines() if ln.strip() and not set(ln) <= set("|-:")]
    cells = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cells[0])
    rows = "".join("<tr>" + "".join(f"<td>{_inline_md(c)}</td>" for c in r) + "</tr>" for r in cells[1:])
    return _html_table(head, rows)


def render_html(blocks, root: Path, title: str) -> str:
    """A self-contained HTML page of the report's blocks: images inlined as base64 PNGs.

    Args:
        blocks: the report's blocks.
        root: the folder the ``img`` blocks' paths are relative to.
        title: the page title.
    """
    body = []
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2", "h3"):
            body.append(f"<{kind}>{html.escape(b[1])}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline_md(b[1])}</p>")
        elif kind == "pre":
            body.append(f"<pre>{html.escape(b[1])}</pre>")
        elif kind == "details":
            body.append(f"<details><summary>{html.escape(b[1])}</summary><pre>{html.escape(b[2])}</pre></details>")
        elif kind == "table":
            head = "".join(f"<th>{html.escape(str(h))}</th>" for h in b[1])
            rows = "".join("<tr>" + "".join(f"<td>{_inline_md(str(c))}</td>" for c in r) + "</tr>" for r in b[2])
            body.append(_html_table(head, rows))
        elif kind == "img":
            data = base64.b64encode((Path(root) / b[1]).read_bytes()).decode()
            body.append(
                f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(b[2])}">'
                f"<figcaption>{html.escape(b[2])}</figcaption></figure>"
            )
        elif kind == "raw_md":
            body.append(_raw_md_table(b[1]))
    return (
        f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{_STYLE}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
