"""docs/parameters.md lists exactly the declared run-time parameters, with their types, units, ranges and defaults."""

from __future__ import annotations

from tests.params.param_doc import DOC, generated, rewrite


def test_the_page_matches_the_declarations():
    text = DOC.read_text()
    assert rewrite(text) == text, "docs/parameters.md is out of date: run python -m tests.params.param_doc"


def test_the_check_sees_a_drift():
    text = DOC.read_text()
    drifted = text.replace("| `tau` | float | s | 0.01 … 5 |", "| `tau` | float | s | 0.01 … 6 |", 1)
    assert drifted != text and rewrite(drifted) != drifted
    assert generated().count("### `") == 5
