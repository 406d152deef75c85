import sys
import textwrap
from importlib.metadata import EntryPoint

import pytest

import blindkit.registry as reg
from blindkit.data import ClassSet
from blindkit.registry import REGISTRY, RegistryError, load_plugins


@pytest.fixture
def clean_registry():
    before = dict(REGISTRY._entries)
    loaded = set(reg._loaded_sources)
    yield REGISTRY
    REGISTRY._entries.clear()
    REGISTRY._entries.update(before)
    reg._loaded_sources.clear()
    reg._loaded_sources.update(loaded)


def test_builtins_are_registered():
    load_plugins(use_env=False)
    names = {(e.kind, e.name) for e in REGISTRY.list()}
    assert {("task", "blind"), ("task", "vqvae"), ("model", "vqvae2")} <= names
    assert all(e.origin == "blindkit" for e in REGISTRY.list() if e.kind == "task")


def test_duplicate_names_raise(clean_registry):
    @clean_registry.register("class_set", "dup-test")
    class A(ClassSet): ...

    with pytest.raises(RegistryError, match="duplicate class_set name 'dup-test'"):

        @clean_registry.register("class_set", "dup-test")
        class B(ClassSet): ...


def test_unknown_name_lists_valid_ones(clean_registry):
    with pytest.raises(RegistryError, match=r"registered tasks: .*blind.*vqvae"):
        clean_registry.get("task", "blnd")
    with pytest.raises(RegistryError, match="unknown component kind 'widget'"):
        clean_registry.get("widget", "x")


def test_list_filter():
    assert [e.name for e in REGISTRY.list("task", "v*")] == ["vqvae"]


def _write_plugin(tmp_path, name, body):
    path = tmp_path / f"{name}.py"
    path.write_text(textwrap.dedent(body))
    return path


def test_entry_point_and_path_plugins_and_failures(tmp_path, monkeypatch, clean_registry):
    good = _write_plugin(tmp_path, "bk_good_plugin", """
        from blindkit.data import ClassSet
        from blindkit.registry import register
        @register("class_set", "ep-cars")
        class EpCars(ClassSet): ...
    """)
    _write_plugin(tmp_path, "bk_bad_plugin", "raise RuntimeError('boom at import')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    eps = [
        EntryPoint("good", "bk_good_plugin", "blindkit.plugins"),
        EntryPoint("bad", "bk_bad_plugin", "blindkit.plugins"),
    ]
    monkeypatch.setattr(reg, "_iter_entry_points", lambda group: eps)
    local = _write_plugin(tmp_path, "bk_local_plugin", """
        from blindkit.downstream import DownstreamTask
        from blindkit.registry import register
        @register("downstream_task", "local-task")
        class LocalTask(DownstreamTask): ...
    """)
    with pytest.warns(UserWarning, match=r"bad from plugin:bad .*RuntimeError: boom at import"):
        results = load_plugins([local], use_env=False)
    by_name = {r.name: r for r in results}
    assert by_name["good"].error is None and by_name["bk_local_plugin"].error is None
    assert "boom" in by_name["bad"].error
    # The failing plugin did not hide the others; origins say where each came from.
    assert clean_registry.get("class_set", "ep-cars").__name__ == "EpCars"
    origins = {e.name: e.origin for e in clean_registry.list()}
    assert origins["ep-cars"].startswith("plugin:good")
    assert origins["local-task"] == f"path:{local.resolve()}"
    sys.modules.pop("bk_good_plugin", None)
    del good


def test_strict_mode_names_the_plugin(tmp_path, clean_registry):
    bad = _write_plugin(tmp_path, "bk_strict_bad", "import not_a_module_xyz\n")
    with pytest.raises(reg.PluginError, match=r"plugin .bk_strict_bad. .*not_a_module_xyz"):
        load_plugins([bad], use_env=False, strict=True)


def test_missing_plugin_path_is_reported(tmp_path, clean_registry):
    with pytest.warns(UserWarning, match="does not exist"):
        load_plugins([tmp_path / "nope.py"], use_env=False)


def test_a_plugin_calling_sys_exit_is_reported_not_obeyed(tmp_path, clean_registry):
    bad = _write_plugin(tmp_path, "bk_exits", "import sys\nsys.exit(3)\n")
    with pytest.warns(UserWarning, match=r"bk_exits.*called sys.exit\(3\)"):
        results = load_plugins([bad], use_env=False)
    assert results[-1].error and "sys.exit(3)" in results[-1].error


def test_cli_refuses_a_plugins_path_that_does_not_exist(tmp_path, capsys):
    from blindkit.cli import main

    assert main(["--plugins", str(tmp_path / "nope.py"), "plugins", "list"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope.py: no such file or folder" in err


def test_a_class_of_the_wrong_base_is_refused_at_registration() -> None:
    from blindkit.registry import REGISTRY, RegistryError

    class NotASource:
        pass

    with pytest.raises(RegistryError, match=r"overlay_source 'bad-src' .* must subclass .*Source"):
        REGISTRY.register("overlay_source", "bad-src")(NotASource)
    assert not REGISTRY.find("bad-src")
    with pytest.raises(RegistryError, match=r"must subclass lightning.*LightningDataModule"):
        REGISTRY.register("datamodule", "bad-dm")(NotASource)


def test_an_ambiguous_short_name_names_both_candidates() -> None:
    from blindkit.data import ClassSet
    from blindkit.data.source import Source
    from blindkit.registry import REGISTRY, RegistryError

    class Twin(ClassSet):
        pass

    class TwinSource(Source):
        def scan(self, class_set, bad):  # pragma: no cover
            raise NotImplementedError

    REGISTRY.register("class_set", "twin")(Twin)
    REGISTRY.register("overlay_source", "twin")(TwinSource)
    try:
        ambiguous = r"'twin' is ambiguous: class_set .*Twin.*; overlay_source .*TwinSource"
        with pytest.raises(RegistryError, match=ambiguous):
            REGISTRY.resolve_class_path("twin")
    finally:
        REGISTRY.unregister("class_set", "twin")
        REGISTRY.unregister("overlay_source", "twin")
