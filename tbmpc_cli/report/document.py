"""The report's document model and its two renderings: Markdown, and a self-contained HTML page
(images embedded as ``data:`` URIs)."""

from __future__ import annotations

import base64
import html
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np


@dataclass
class Heading:
    level: int
    text: str


@dataclass
class Para:
    text: str


@dataclass
class Table:
    header: list[str]
    rows: list[list[str]]


@dataclass
class Image:
    path: Path
    caption: str


Block = Heading | Para | Table | Image


# --------------------------------------------------------------------------- formatting


def fnum(v: Any, digits: int = 4) -> str:
    """A number (or None) for a table cell."""
    if v is None:
        return "—"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.{digits}g}"


def fmat(M: Any, digits: int = 4) -> str:
    """A matrix as ``[a b; c d]`` (rows separated by ``;``)."""
    A = np.atleast_2d(np.asarray(M, dtype=float))
    return "[" + "; ".join(" ".join(fnum(v, digits) for v in row) for row in A) + "]"


def fbox(lo: Sequence[float], hi: Sequence[float], digits: int = 4) -> str:
    """A box of (position, speed, angle) as ``lo ≤ x ≤ hi, ...``."""
    names = ("x", "v", "φ")
    return ", ".join(f"{fnum(a, digits)} ≤ {n} ≤ {fnum(b, digits)}" for n, a, b in zip(names, lo, hi))


# --------------------------------------------------------------------------- rendering


def _md_cell(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def render_markdown(blocks: Sequence[Block], base: Path) -> str:
    """Markdown; images are linked relative to ``base`` (the folder of report.md)."""
    lines: list[str] = []
    for blk in blocks:
        if isinstance(blk, Heading):
            lines += ["#" * blk.level + " " + blk.text, ""]
        elif isinstance(blk, Para):
            lines += [blk.text, ""]
        elif isinstance(blk, Table):
            lines.append("| " + " | ".join(_md_cell(h) for h in blk.header) + " |")
            lines.append("|" + "|".join("---" for _ in blk.header) + "|")
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in blk.rows]
            lines.append("")
        elif isinstance(blk, Image):
            rel = Path(os.path.relpath(blk.path.resolve(), base.resolve())).as_posix()
            lines += [f"![{blk.caption}]({rel})", "", f"*{blk.caption}*", ""]
    return "\n".join(lines)


_CSS = (
    "body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4;color:#222}"
    "table{border-collapse:collapse;margin:0.5em 0 1em}td,th{border:1px solid #bbb;padding:0.25em 0.6em;text-align:left}"
    "th{background:#eee}figure{margin:1em 0}img{max-width:100%}figcaption{font-style:italic;font-size:0.9em}"
)


def mime(path: Path) -> str:
    """The media type of an image of the report, by suffix (PNG or SVG)."""
    return "image/svg+xml" if path.suffix == ".svg" else "image/png"


def render_html(blocks: Sequence[Block], images: Mapping[Path, bytes]) -> str:
    """A self-contained HTML page: the images embedded as base64 ``data:`` URIs (PNG or SVG), their
    bytes in ``images`` by the blocks' paths (read by the report stage, which located and checked them)."""
    e = html.escape
    title = next((b.text for b in blocks if isinstance(b, Heading)), "TBMPC report")
    parts = [f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{e(title)}</title>"
             f"<style>{_CSS}</style></head><body>"]
    for blk in blocks:
        if isinstance(blk, Heading):
            parts.append(f"<h{blk.level}>{e(blk.text)}</h{blk.level}>")
        elif isinstance(blk, Para):
            parts.append(f"<p>{e(blk.text)}</p>")
        elif isinstance(blk, Table):
            head = "".join(f"<th>{e(h)}</th>" for h in blk.header)
            body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in blk.rows)
            parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif isinstance(blk, Image):
            data = base64.b64encode(images[blk.path]).decode("ascii")
            parts.append(f"<figure><img alt=\"{e(blk.caption)}\" src=\"data:{mime(blk.path)};base64,{data}\">"
                         f"<figcaption>{e(blk.caption)}</figcaption></figure>")
    parts.append("</body></html>\n")
    return "\n".join(parts)
