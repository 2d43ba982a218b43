"""The tables of results/REPORT.md are generated from the committed results (issue 28)."""

from __future__ import annotations

from pathlib import Path

import pytest

from sb3_kwta.paper.report_blocks import regenerate, render

REPORT = Path(__file__).resolve().parents[1] / "results" / "REPORT.md"


def test_every_generated_table_of_the_report_equals_what_its_results_give():
    differ = regenerate(REPORT, check=True)
    assert not differ, f"regenerate them: python -m sb3_kwta.paper.report_blocks results/REPORT.md ({differ})"
    assert REPORT.read_text().count("<!-- generated: ") >= 4


def test_a_changed_number_in_a_generated_table_is_caught(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    report = results / "REPORT.md"
    text = REPORT.read_text()
    start = text.index("<!-- generated: study-table results/main puddle_world -->")
    block = text[start : text.index("<!-- end generated -->", start) + len("<!-- end generated -->")]
    (tmp_path / "results" / "main").symlink_to(REPORT.parent / "main")
    report.write_text(block.replace("| sarsa-kwta | 20 |", "| sarsa-kwta | 19 |") + "\n")
    assert regenerate(report, check=True) == ["study-table results/main puddle_world"]
    regenerate(report)
    assert report.read_text() == block + "\n"


def test_an_unknown_block_kind_names_the_kinds():
    with pytest.raises(ValueError, match="study-table"):
        render("sums results/main", REPORT.parent.parent)


def test_a_control_table_of_a_task_without_runs_is_an_error_not_an_empty_table():
    with pytest.raises(ValueError, match="dqn_metrics: no runs for puddle_world"):
        render("control-dqn results/control/study puddle_world", REPORT.parent.parent)
