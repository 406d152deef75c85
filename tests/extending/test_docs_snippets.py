"""The code in docs/*.md runs: every fenced ```python block, in order, one namespace per page.

A block right after ``<!-- file: PATH -->`` is not executed but written to ``PATH`` (relative
to the page's working folder, a fresh ``tmp_path``): that is how a page lays out a plugin
package that later blocks import or train. A block right after ``<!-- skip-snippet -->`` is
skipped (only for data that cannot be generated); the test prints each skipped block's page
and line, and the list is kept short by review.

Components a page registers are removed from the registry afterwards.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from extending_helpers import REPO

import blindkit.registry as reg

DOCS = sorted((REPO / "docs").glob("*.md"))
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```[ \t]*$", re.S | re.M)
MARKER = re.compile(r"<!--\s*(skip-snippet|file:\s*(\S+))\s*-->\s*$")


@dataclass
class Block:
    """One fenced block of a page."""

    lang: str
    code: str
    line: int
    file: str | None
    skip: bool


def blocks(page: Path) -> list[Block]:
    """The fenced blocks of a page with the marker on the line before each, if any."""
    text = page.read_text()
    out = []
    for m in FENCE.finditer(text):
        before = text[: m.start()].rstrip("\n").rsplit("\n", 1)[-1]
        mark = MARKER.search(before)
        out.append(
            Block(
                lang=m.group(1),
                code=m.group(2),
                line=text[: m.start()].count("\n") + 1,
                file=mark.group(2) if mark and mark.group(2) else None,
                skip=bool(mark and mark.group(1) == "skip-snippet"),
            )
        )
    return out


PAGES = [p for p in DOCS if any(b.lang == "python" or b.file for b in blocks(p))]


def test_pages_with_code_are_found() -> None:
    assert REPO / "docs" / "extending.md" in PAGES
    skipped = [f"{p.name}:{b.line}" for p in DOCS for b in blocks(p) if b.skip]
    print("skipped snippets:", skipped or "none")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_page_snippets_run(page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [sys.argv[0]])
    entries, loaded = dict(reg.REGISTRY._entries), set(reg._loaded_sources)
    modules = set(sys.modules)
    namespace: dict[str, object] = {"__name__": f"docs_{page.stem}"}
    try:
        for b in blocks(page):
            if b.skip:
                continue
            if b.file is not None:
                target = tmp_path / b.file
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_text(b.code)
                continue
            if b.lang != "python":
                continue
            try:
                exec(compile(b.code, f"{page.name}:{b.line}", "exec"), namespace)
            except SystemExit as exc:  # a CLI call inside a snippet
                assert not exc.code, f"{page.name}:{b.line}: exited {exc.code}"
    finally:
        reg.REGISTRY._entries.clear()
        reg.REGISTRY._entries.update(entries)
        reg._loaded_sources.clear()
        reg._loaded_sources.update(loaded)
        for name in set(sys.modules) - modules:
            if not name.startswith(
                ("torch", "lightning", "jsonargparse", "blindkit.", "numpy", "cv2")
            ):
                del sys.modules[name]
