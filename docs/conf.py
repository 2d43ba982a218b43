"""Sphinx configuration of the sb3-kwta documentation.

Build (warnings are errors, as CI does)::

    pip install -e '.[docs]'
    python -m sphinx -W -b html docs /tmp/docs_html
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import sb3_kwta  # noqa: E402

project = "sb3-kwta"
author = "sb3-kwta contributors"
copyright = "sb3-kwta contributors"
release = version = sb3_kwta.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.viewcode",
    "sphinxarg.ext",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
myst_enable_extensions = ["colon_fence"]
myst_heading_anchors = 3

html_theme = "furo"
html_title = f"sb3-kwta {release}"

# The docstrings use reST field lists (``:param x:``), SB3's style, so no napoleon.
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_format = "short"
autodoc_default_options = {"show-inheritance": True}
# Base classes and annotations from SB3, torch, gymnasium and numpy have no inventory here;
# without intersphinx their names stay plain text (nitpicky is off, so that is not a warning).
nitpicky = False


# ---------------------------------------------------------------------------------------------
# The env classes' docstrings are Gymnasium-style manuals written in Markdown (``## Heading``,
# pipe tables, `code`). autodoc parses docstrings as reST, so they are translated here, for
# those docstrings only (a docstring whose first line is a ``## `` heading).

_LIST_ITEM = re.compile(r"^\s*(?:[-*]|\d+\.)\s")
_INLINE_CODE = re.compile(r"(?<![`:\w])`([^`\n]+?)`(?![`_\w])")


def _table_to_rst(rows: list[str], indent: str) -> list[str]:
    cells = [[c.strip() for c in row.strip().strip("|").split("|")] for row in rows]
    cells = [row for row in cells if not all(re.fullmatch(r":?-+:?", c) for c in row)]  # the |---| rule
    out = [f"{indent}.. list-table::", f"{indent}   :header-rows: 1", ""]
    for row in cells:
        for j, cell in enumerate(row):
            out.append(f"{indent}   {'* -' if j == 0 else '  -'} {_inline(cell) or '..'}")
    return [*out, ""]


def _inline(text: str) -> str:
    return _INLINE_CODE.sub(r"``\1``", text)


def markdown_docstring_to_rst(lines: list[str]) -> list[str]:
    """Translate a Markdown manual (as the env docstrings are written) into reST lines."""
    out: list[str] = []
    i, n = 0, len(lines)
    in_literal = False
    while i < n:
        line = lines[i]
        stripped = line.strip()
        indent = line[: len(line) - len(line.lstrip())]
        if in_literal:
            if stripped and not line.startswith("    "):
                in_literal = False
            else:
                out.append(line)
                i += 1
                continue
        if stripped.startswith("## "):
            out += [f".. rubric:: {stripped[3:]}", ""]
        elif stripped.startswith("|"):
            rows = []
            while i < n and lines[i].strip().startswith("|"):
                rows.append(lines[i])
                i += 1
            if out and out[-1].strip():
                out.append("")
            out += _table_to_rst(rows, indent)
            continue
        elif (
            stripped.endswith(":")
            and not line.startswith("    ")
            and i + 2 < n
            and not lines[i + 1].strip()
            and lines[i + 2].startswith("    ")
        ):
            out.append(_inline(line) + ":")  # "text::" makes the indented equations a literal block
            in_literal = True
        else:
            if _LIST_ITEM.match(line) and out and out[-1].strip():
                out.append("")  # reST wants a blank line around (nested) lists
            out.append(_inline(line))
        i += 1
    return out


def _env_manuals(app, what, name, obj, options, lines):  # noqa: ANN001
    first = next((line for line in lines if line.strip()), "")
    if what == "class" and first.startswith("## "):
        lines[:] = markdown_docstring_to_rst(lines)


# ---------------------------------------------------------------------------------------------
# results/REPORT.md's claims tables are included into reproduction.md. Its links are relative
# to results/ and point at files outside this site: shown as the file's path instead.

_RELATIVE_LINK = re.compile(r"\[([^\]]+)\]\((?!https?:)([^)]+)\)")


def _report_links(app, relative_path, parent_docname, content):  # noqa: ANN001
    if Path(relative_path).name == "REPORT.md":
        content[0] = _RELATIVE_LINK.sub(lambda m: f"{m.group(1)} (`results/{m.group(2)}`)", content[0])


def setup(app):  # noqa: ANN001
    app.connect("autodoc-process-docstring", _env_manuals)
    app.connect("include-read", _report_links)
