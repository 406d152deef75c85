"""Every sub-command's code lives under ``blindkit.cli`` (issue 12), behind one dispatcher.

Library modules hold functions and dataclasses with typed arguments; parsing options
(``argparse``) and ``main(argv)`` entry points belong to ``src/blindkit/cli/`` alone.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

from blindkit.cli.commands import COMMANDS
from blindkit.cli.dispatch import CommandGroup, SubCommand

SRC = Path(__file__).resolve().parents[2] / "src"


def command_line_code(file: Path) -> list[str]:
    """``line: what`` for each argparse import and each ``main`` function in ``file``."""
    found = []
    for node in ast.walk(ast.parse(file.read_text(), str(file))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module or ""]
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.name == "main":
            found.append(f"{node.lineno}: def main(")
            continue
        else:
            continue
        if any(n == "argparse" or n.startswith("argparse.") for n in names):
            found.append(f"{node.lineno}: imports argparse")
    return found


def test_the_check_finds_argparse_and_main(tmp_path: Path) -> None:
    f = tmp_path / "m.py"
    f.write_text("def f():\n    import argparse\n\n\nclass A:\n    def main(self): ...\n")
    assert command_line_code(f) == ["2: imports argparse", "6: def main("]
    f.write_text("from argparse import Namespace\nmain = 1\n")
    assert command_line_code(f) == ["1: imports argparse"]


def test_no_command_line_code_outside_cli() -> None:
    cli = SRC / "blindkit" / "cli"
    outside = {
        str(f.relative_to(SRC)): hits
        for f in sorted((SRC / "blindkit").rglob("*.py"))
        if cli not in f.parents and (hits := command_line_code(f))
    }
    if outside:
        pytest.fail(f"command-line code outside blindkit.cli (move it to cli/): {outside}")


def _imports_cli(file: Path) -> bool:
    for node in ast.walk(ast.parse(file.read_text(), str(file))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            names = [node.module or ""]
        else:
            continue
        if any(n == "blindkit.cli" or n.startswith("blindkit.cli.") for n in names):
            return True
    return False


def test_library_modules_do_not_import_cli() -> None:
    cli = SRC / "blindkit" / "cli"
    found = {
        ".".join(f.relative_to(SRC).with_suffix("").parts)
        for f in sorted((SRC / "blindkit").rglob("*.py"))
        if cli not in f.parents and f.name != "__main__.py" and _imports_cli(f)
    }
    assert not found, f"library modules that import blindkit.cli: {sorted(found)}"


def _leaves(group: CommandGroup, prefix: str) -> dict[str, SubCommand]:
    out: dict[str, SubCommand] = {}
    for name, command in group.commands.items():
        if isinstance(command, CommandGroup):
            out |= _leaves(command, f"{prefix} {name}")
        else:
            out[f"{prefix} {name}"] = command
    return out


def test_every_sub_command_runs_a_function_under_cli() -> None:
    leaves = _leaves(COMMANDS, "blindkit")
    assert {"blindkit data carpark", "blindkit experiment carpark", "blindkit plugins"} <= set(
        leaves
    )
    for words, command in leaves.items():
        module, _, func = command.target.partition(":")
        assert module.startswith("blindkit.cli."), (words, command.target)
        assert command.available, words
        assert callable(getattr(importlib.import_module(module), func)), words


def test_one_dispatch_for_every_level(capsys: pytest.CaptureFixture[str]) -> None:
    group = CommandGroup(
        "demo",
        "ACTION",
        "action",
        {
            "show": SubCommand("blindkit.cli.plugins:main", "list"),
            "gone": SubCommand("blindkit.no_such_module:main", "never listed"),
        },
    )
    assert group.run([]) == 0
    assert capsys.readouterr().out == "usage: demo ACTION [ARGS]\n\nactions:\n  show         list\n"
    assert group.run(["gone"]) == 2  # a module that is not there is not a command
    err = capsys.readouterr().err
    assert err.startswith("demo: error: unknown action 'gone'\nusage: demo ACTION [ARGS]")
    assert "never listed" not in err
