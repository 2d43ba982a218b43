"""The code blocks of README.md and docs/*.md run as written (on small budgets).

Every fenced block of those files is one test case, named ``<file>:<line>``:

- a ```` ```python ```` block is executed (``exec``, in a fresh namespace, with a temporary
  directory as the working directory, so ``model.save(...)`` writes there);
- any other block (``bash``, ``text``, ...) is skipped with its language as the reason: those
  are commands or output, not Python; a Python block preceded by the line
  ``<!-- no-test: <reason> -->`` is skipped with that reason.

Budgets: the one text replacement made before running a block caps the first argument of
every ``.learn(<integer literal>`` call at :data:`MAX_STEPS` steps (the README trains for
``200_000``; ``model.learn(200_000, callback=...)`` runs as ``model.learn(2_000, callback=...)``).
Nothing else in a block is changed, so an example that stops working fails here.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: the most environment steps one ``.learn(...)`` call of an example gets here
MAX_STEPS = 2_000

_FENCE = re.compile(r"^```(\S*)\s*$")
_NO_TEST = re.compile(r"<!--\s*no-test:\s*(.*?)\s*-->")
_LEARN = re.compile(r"\.learn\(\s*(\d[\d_]*)")


def code_blocks(path: Path) -> list[tuple[int, str, str, str | None]]:
    """The fenced blocks of a Markdown file: ``(line of the fence, language, code, no-test reason)``."""
    blocks = []
    lines = path.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        opening = _FENCE.match(lines[i])
        if opening is None or not opening.group(1) or opening.group(1).startswith("{"):
            i += 1  # not a block opening (MyST directives such as ```{toctree} are not code)
            continue
        previous = next((line for line in reversed(lines[:i]) if line.strip()), "")
        marker = _NO_TEST.search(previous)
        end = next(j for j in range(i + 1, len(lines)) if lines[j].startswith("```"))
        blocks.append((i + 1, opening.group(1), "\n".join(lines[i + 1 : end]) + "\n", marker and marker.group(1)))
        i = end + 1
    return blocks


def small_budget(code: str) -> str:
    """``code`` with every ``.learn(<n>`` capped at :data:`MAX_STEPS` (the only change made)."""
    return _LEARN.sub(lambda m: f".learn({min(int(m.group(1).replace('_', '')), MAX_STEPS)}", code)


CASES = [
    pytest.param(lang, code, reason, id=f"{path.relative_to(ROOT)}:{line}")
    for path in SOURCES
    for line, lang, code, reason in code_blocks(path)
]


def test_the_docs_have_python_examples() -> None:
    assert sum(lang == "python" for lang, *_ in (case.values for case in CASES)) >= 8


def test_small_budget_caps_learn_only() -> None:
    code = "model.learn(200_000, callback=cb)\nmodel.learn(500)\nn = 200_000\n"
    assert small_budget(code) == f"model.learn({MAX_STEPS}, callback=cb)\nmodel.learn(500)\nn = 200_000\n"


@pytest.mark.parametrize(("lang", "code", "reason"), CASES)
def test_code_block_runs(lang: str, code: str, reason: str | None, tmp_path: Path, monkeypatch) -> None:
    if lang != "python":
        pytest.skip(f"a {lang} block: commands or output, not Python")
    if reason is not None:
        pytest.skip(reason)
    monkeypatch.chdir(tmp_path)
    exec(compile(small_budget(code), "<example>", "exec"), {"__name__": "__example__"})


def test_every_public_name_has_an_autodoc_entry() -> None:
    """Each name of ``sb3_kwta.__all__`` is rendered by an autodoc directive of docs/*.md
    (``.. autoclass:: sb3_kwta.<name>`` and the like); the build (-W) then fails if it cannot."""
    import sb3_kwta

    documented = {
        m.group(1)
        for path in sorted((ROOT / "docs").glob("*.md"))
        for m in re.finditer(
            r"^\.\. auto(?:class|function|exception|data):: sb3_kwta\.(\w+)\s*$", path.read_text(), re.M
        )
    }
    assert set(sb3_kwta.__all__) - documented == set()
