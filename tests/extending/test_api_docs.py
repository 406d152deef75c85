"""docs/api.md is what tools/gen_api_docs.py generates from the current code."""

from __future__ import annotations

import importlib.util

from extending_helpers import REPO


def test_api_reference_is_up_to_date() -> None:
    spec = importlib.util.spec_from_file_location(
        "gen_api_docs", REPO / "tools" / "gen_api_docs.py"
    )
    assert spec is not None and spec.loader is not None
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    text = gen.render()
    assert "## `blindkit.registry`" in text and "| `register` |" in text
    current = (REPO / "docs" / "api.md").read_text()
    assert current == text, "docs/api.md is out of date: run python tools/gen_api_docs.py"
