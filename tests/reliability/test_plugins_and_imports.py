"""Broken plugins and import paths nobody allowed: one line, and nothing imported.

A plugin named with ``--plugins`` that fails to import (any exception, ``SystemExit``, a
``BaseException``, a syntax error) is one ``error:`` line naming it; a Ctrl-C while it imports
stops blindkit with one line. A recipe or a flag naming a module outside the registered
components, ``blindkit``, ``torch``, ``lightning`` and plugins is refused *before* import
(the module below would write a marker file if it were imported).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from reliability_helpers import TINY_RECIPE, Untouched, one_line_error, run

REPO = Path(__file__).resolve().parents[2]
TINY = (REPO / "recipes" / "experiments" / "tiny_blind.yaml").read_text()

PLUGINS = {
    "runtime-error": ("raise RuntimeError('boom')\n", "RuntimeError: boom"),
    "import-error": ("import no_such_module_here\n", "no_such_module_here"),
    "syntax-error": ("def broken(:\n    pass\n", "SyntaxError"),
    "sys-exit": ("import sys\nsys.exit(3)\n", "sys.exit(3)"),
    "sys-exit-text": ("raise SystemExit('bye')\n", "sys.exit('bye')"),
    "base-exception": ("class Odd(BaseException):\n    pass\nraise Odd('x')\n", "Odd"),
    "generator-exit": ("raise GeneratorExit\n", "GeneratorExit"),
    "duplicate-name": (
        "from blindkit.registry import register\n"
        "@register('task', 'blind')\nclass Blind:\n    pass\n",
        "duplicate task name 'blind'",
    ),
    "zero-bytes-package": (None, "__init__.py"),
}

COMMANDS = {
    "plugins-list": ["plugins", "list"],
    "recipe-validate": ["recipe", "validate", TINY_RECIPE],
    "fit-help": ["fit", "--help"],
    "data-help": ["data", "--help"],
}


def _plugin(tmp_path: Path, name: str) -> Path:
    text = PLUGINS[name][0]
    if text is None:  # a folder without __init__.py
        path = tmp_path / f"plug_{name.replace('-', '_')}"
        path.mkdir()
        return path
    path = tmp_path / f"plug_{name.replace('-', '_')}.py"
    path.write_text(text)
    return path


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("name", list(PLUGINS))
def test_a_broken_plugin_is_one_line(name: str, command: str, tmp_path: Path) -> None:
    path = _plugin(tmp_path, name)
    keep = Untouched(path)
    res = run("--plugins", path, *COMMANDS[command])
    line = one_line_error(res, path.stem)
    assert PLUGINS[name][1] in line, line
    assert res.out == ""  # the command did not run
    keep.check()
    sys.modules.pop(path.stem, None)


def test_ctrl_c_while_a_plugin_imports_stops_in_one_line(tmp_path: Path) -> None:
    path = tmp_path / "plug_ctrl_c.py"
    path.write_text("raise KeyboardInterrupt\n")
    res = run("--plugins", path, "plugins", "list")
    assert res.code == 130 and "Traceback" not in res.err
    assert [ln for ln in res.err.splitlines() if ln.strip()] == ["blindkit: interrupted"]


@pytest.fixture
def marker_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An importable module ``reliability_marker_mod`` that writes ``MARKER`` when imported."""
    marker = tmp_path / "MARKER"
    (tmp_path / "reliability_marker_mod.py").write_text(
        f"from pathlib import Path\nPath({str(marker)!r}).write_text('imported')\n"
        "class Data:\n    def __init__(self, size=1):\n        pass\n"
        "def opt(params):\n    raise SystemExit('called')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield marker
    sys.modules.pop("reliability_marker_mod", None)


def _recipe(tmp_path: Path, old: str, new: str) -> Path:
    assert old in TINY
    path = tmp_path / "r.yaml"
    path.write_text(TINY.replace(old, new, 1))
    return path


RECIPES = {
    "data-class-path": ("class_path: synthetic-shapes", "class_path: reliability_marker_mod.Data"),
    "net-class-path": ("class_path: vqvae2", "class_path: reliability_marker_mod.Data"),
    "optimizer-callable": (
        "  init_args:\n    net:",
        "  init_args:\n    optimizer: reliability_marker_mod.opt\n    net:",
    ),
    "os-system": ("  init_args:\n    net:", "  init_args:\n    optimizer: os.system\n    net:"),
    "subprocess": ("class_path: synthetic-shapes", "class_path: subprocess.Popen"),
    "callback-list": (
        "  logger: false",
        "  logger: false\n  callbacks: [{class_path: reliability_marker_mod.Data}]",
    ),
}

READERS = {
    "recipe-validate": lambda r, ckpt, tmp: ["recipe", "validate", r],
    "fit": lambda r, ckpt, tmp: ["fit", "--config", r, "--trainer.default_root_dir", tmp / "o"],
    "preview": lambda r, ckpt, tmp: ["data", "preview", "--config", r, "--out", tmp / "p.png"],
    "evaluate": lambda r, ckpt, tmp: [
        "evaluate",
        "--ckpt",
        ckpt,
        "--config",
        r,
        "--out",
        tmp / "o",
    ],
}


@pytest.mark.parametrize("reader", list(READERS))
@pytest.mark.parametrize("name", list(RECIPES))
def test_a_recipe_imports_nothing_unallowed(
    name: str, reader: str, marker_module: Path, ckpt: Path, tmp_path: Path
) -> None:
    path = _recipe(tmp_path, *RECIPES[name])
    keep = Untouched(path)
    res = run(*READERS[reader](path, ckpt, tmp_path))
    line = one_line_error(res, path, "--allow-import")
    assert not marker_module.exists(), "the module was imported"
    assert "reliability_marker_mod" in line or "os" in line or "subprocess" in line
    keep.check()


@pytest.mark.parametrize(
    "flags",
    [
        ["--model.class_path", "reliability_marker_mod.Data"],
        ["--model=reliability_marker_mod.Data"],
        ["--data", "reliability_marker_mod.Data"],
        ["--model.init_args.optimizer=reliability_marker_mod.opt"],
        ["--trainer.callbacks+=reliability_marker_mod.Data"],
    ],
)
def test_a_flag_imports_nothing_unallowed(flags: list[str], marker_module: Path) -> None:
    res = run("fit", "--config", TINY_RECIPE, *flags)
    one_line_error(res, "reliability_marker_mod", "--allow-import")
    assert not marker_module.exists()


def test_allow_import_lets_the_module_in(marker_module: Path, tmp_path: Path) -> None:
    path = _recipe(tmp_path, *RECIPES["net-class-path"])
    res = run("--allow-import", "reliability_marker_mod", "recipe", "validate", path)
    assert marker_module.exists()  # allowed: imported (and then found to be no network)
    assert "--allow-import" not in res.err


def test_a_plugin_file_lets_its_own_module_in(tmp_path: Path) -> None:
    plugin = tmp_path / "reliability_plug_ok.py"
    plugin.write_text(
        "from blindkit.data.synthetic import SyntheticShapesDataModule\n"
        "class MyData(SyntheticShapesDataModule):\n    pass\n"
    )
    path = _recipe(
        tmp_path, "class_path: synthetic-shapes", "class_path: reliability_plug_ok.MyData"
    )
    assert one_line_error(run("recipe", "validate", path), "--plugins")
    res = run("--plugins", plugin, "recipe", "validate", path)
    assert res.code == 0, res.err
    sys.modules.pop("reliability_plug_ok", None)
