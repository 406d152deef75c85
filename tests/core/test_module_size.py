"""No module of ``src/blindkit`` over 450 lines (issue 12): one concept per module."""

from __future__ import annotations

from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src" / "blindkit"
LIMIT = 450


def test_no_module_over_the_limit() -> None:
    long = {
        str(f.relative_to(SRC)): n
        for f in sorted(SRC.rglob("*.py"))
        if (n := len(f.read_text().splitlines())) > LIMIT
    }
    assert not long, f"modules over {LIMIT} lines (split them by concept): {long}"
