"""Plugin discovery with the real example packages: entry points, local paths, failures.

The registry is put back as it was after each test (entries, loaded sources and the plugin
modules), so the rest of the session keeps the same classes.
"""

from __future__ import annotations

import sys
import textwrap
from collections.abc import Iterator
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest
from extending_helpers import PLUGINS_DIR, plugin_entry_points

import blindkit.registry as reg
from blindkit.cli import main
from blindkit.registry import REGISTRY, RegistryError

OCCLUDERS = PLUGINS_DIR / "occluders"
SEGMASKS = PLUGINS_DIR / "segmasks"


@pytest.fixture
def fresh(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """The registry without the example plugins, restored afterwards."""
    entries, loaded = dict(REGISTRY._entries), set(reg._loaded_sources)
    modules = {
        k: v
        for k, v in sys.modules.items()
        if k.startswith(("blindkit_occluders", "blindkit_segmasks"))
    }
    for key, entry in entries.items():
        if entry.origin.startswith(("plugin:occluders", "plugin:segmasks")):
            del REGISTRY._entries[key]
    reg._loaded_sources.difference_update(
        {s for s in loaded if "occluders" in s or "segmasks" in s}
    )
    for k in modules:
        del sys.modules[k]
    monkeypatch.syspath_prepend(str(OCCLUDERS / "src"))
    yield
    REGISTRY._entries.clear()
    REGISTRY._entries.update(entries)
    reg._loaded_sources.clear()
    reg._loaded_sources.update(loaded)
    for k in [k for k in sys.modules if k.startswith(("blindkit_occluders", "blindkit_segmasks"))]:
        del sys.modules[k]
    sys.modules.update(modules)


def test_entry_point_loads_and_a_broken_plugin_is_reported(
    fresh: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    broken = EntryPoint("broken", "bk_missing_plugin_xyz", reg.ENTRY_POINT_GROUP)
    eps = [broken, *plugin_entry_points(OCCLUDERS)]
    monkeypatch.setattr(reg, "_iter_entry_points", lambda group: eps)
    with pytest.raises(RegistryError):
        REGISTRY.get("overlay_source", "procedural-occluders")
    with pytest.warns(
        UserWarning, match=r"broken from plugin:broken .*ModuleNotFoundError.*bk_missing_plugin_xyz"
    ):
        results = reg.load_plugins(use_env=False)
    by_name = {r.name: r for r in results}
    assert by_name["occluders"].error is None and "bk_missing_plugin_xyz" in str(
        by_name["broken"].error
    )
    entry = {e.name: e for e in REGISTRY.list("overlay_source")}["procedural-occluders"]
    assert entry.origin == "plugin:occluders (blindkit_occluders)"  # the broken one hid nothing
    assert REGISTRY.get("class_set", "occluders").__module__ == "blindkit_occluders"


def test_local_plugin_path_from_the_command_line(
    fresh: None, capsys: pytest.CaptureFixture[str]
) -> None:
    path = SEGMASKS / "src" / "blindkit_segmasks"
    assert main(["--plugins", str(path), "plugins", "list", "--kind", "mask_provider"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("segmenter-masks"))
    assert f"path:{path.resolve()}" in line and "SegmenterMasks" in line


def test_duplicate_name_is_an_error_naming_both(
    fresh: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(reg, "_iter_entry_points", lambda group: plugin_entry_points(OCCLUDERS))
    clash = tmp_path / "bk_clash_plugin.py"
    clash.write_text(
        textwrap.dedent("""
        from blindkit.registry import register

        @register("overlay_source", "procedural-occluders")
        class MyOccluders: ...
    """)
    )
    with pytest.warns(
        UserWarning,
        match=r"duplicate overlay_source name 'procedural-occluders': already registered by plugin:occluders",
    ):
        results = reg.load_plugins([clash], use_env=False)
    assert [r.name for r in results if r.error] == ["bk_clash_plugin"]
    assert REGISTRY.get("overlay_source", "procedural-occluders").__name__ == "ProceduralOccluders"
    sys.modules.pop("bk_clash_plugin", None)
