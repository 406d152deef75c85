"""Malformed recipes against every command that reads one: one line naming the file and key.

Two groups: recipes that are broken as files (encodings, key types, version, empty, YAML
aliases, compose) go through every recipe-reading command (``recipe validate``, ``fit``,
``validate``, ``data preview``, ``data overlay-set``, ``evaluate --config``); recipes that are
well-formed files with wrong content (keys, types, union-typed keys, sizes, class paths) go
through ``recipe validate`` and ``fit`` -- and what ``recipe validate`` passes, ``fit`` must
not reject with a traceback.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from reliability_helpers import Result, Untouched, one_line_error, run

REPO = Path(__file__).resolve().parents[2]
TINY = (REPO / "recipes" / "experiments" / "tiny_blind.yaml").read_text()

BOMB = "blindkit_recipe: 1\na: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{b}: &{b} [{', '.join([f'*{a}'] * 10)}]\n" for a, b in zip("abcdefg", "bcdefgh", strict=True)
)


def _dup_nested() -> bytes:
    return TINY.replace(
        "  init_args:\n    net:", "  init_args: {omega: 1}\n  init_args:\n    net:"
    ).encode()


#: Broken files: name -> (bytes, text the error line must hold besides the file name).
FILES: dict[str, tuple[bytes, str]] = {
    "latin-1": (TINY.encode() + "# caf\xe9\n".encode("latin-1"), "UTF-8"),
    "utf-16": (TINY.encode("utf-16"), "UTF-8"),
    "int-key": (TINY.replace("seed_everything: 0", "1: 0").encode(), "key 1"),
    "null-key": (TINY.replace("seed_everything: 0", "null: 0").encode(), "key None"),
    "bool-key": (
        TINY.replace("devices: 1", "devices: 1\n  yes: 1").encode(),
        "key True",
    ),
    "list-key": (b"blindkit_recipe: 1\n? [a, b]\n: 1\n", "not a string"),
    "duplicate-nested-key": (_dup_nested(), "twice"),
    "version-true": (TINY.replace("blindkit_recipe: 1", "blindkit_recipe: true").encode(), "True"),
    "version-string": (TINY.replace("blindkit_recipe: 1", "blindkit_recipe: '1'").encode(), "'1'"),
    "version-2": (TINY.replace("blindkit_recipe: 1", "blindkit_recipe: 2").encode(), "2"),
    "version-float": (TINY.replace("blindkit_recipe: 1", "blindkit_recipe: 1.0").encode(), "1.0"),
    "empty": (b"", "empty"),
    "comment-only": (b"# nothing here\n", "empty"),
    "a-list": (b"- fit\n- model\n", "mapping"),
    "a-scalar": (b"quickstart\n", "mapping"),
    "alias-bomb": (BOMB.encode(), "aliases"),
    "recursive-alias": (b"blindkit_recipe: 1\nmodel: &m {init_args: {net: *m}}\n", ""),
    "tab-indent": (b"blindkit_recipe: 1\nmodel:\n\tclass_path: blind\n", "YAML"),
    "unclosed": (b"blindkit_recipe: 1\nmodel: {class_path: blind\n", "YAML"),
    "compose-missing": (b"blindkit_recipe: 1\ncompose: [no/such/recipe]\n", "compose"),
    "compose-int": (b"blindkit_recipe: 1\ncompose: 3\n", "compose"),
    "compose-self": (b"blindkit_recipe: 1\ncompose: [r.yaml]\n", "include each other"),
    "nul-bytes": (b"blindkit_recipe: 1\x00\x00\n", ""),
    "duplicate-key": (
        TINY.replace("seed_everything: 0", "seed_everything: 0\nseed_everything: 1").encode(),
        "seed_everything",
    ),
}


def _write(tmp_path: Path, data: bytes) -> Path:
    path = tmp_path / "r.yaml"
    path.write_bytes(data)
    return path


COMMANDS: dict[str, Callable[[Path, Path, Path], list[str | Path]]] = {
    "recipe-validate": lambda r, ckpt, tmp: ["recipe", "validate", r],
    "fit": lambda r, ckpt, tmp: ["fit", "--config", r, "--trainer.default_root_dir", tmp / "out"],
    "validate": lambda r, ckpt, tmp: ["validate", "--config", r, "--ckpt_path", ckpt],
    "preview": lambda r, ckpt, tmp: ["data", "preview", "--config", r, "--out", tmp / "p.png"],
    "overlay-set": lambda r, ckpt, tmp: [
        *("data", "overlay-set", "--config", r, "--out", tmp / "set"),
        "--no-progress",
    ],
    "evaluate": lambda r, ckpt, tmp: [
        *("evaluate", "--ckpt", ckpt, "--config", r, "--out", tmp / "out"),
        "--no-progress",
    ],
}


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("name", list(FILES))
def test_broken_recipe_files(name: str, command: str, ckpt: Path, tmp_path: Path) -> None:
    data, text = FILES[name]
    path = _write(tmp_path, data)
    keep = Untouched(path, ckpt)
    res = run(*COMMANDS[command](path, ckpt, tmp_path))
    line = one_line_error(res, path)
    assert text in line, line
    assert not (tmp_path / "out").exists() and not (tmp_path / "set").exists()
    keep.check()


def test_a_utf8_bom_is_read(tmp_path: Path) -> None:
    path = _write(tmp_path, "\ufeff".encode() + TINY.encode())
    res = run("recipe", "validate", path)
    assert res.code == 0 and res.out.startswith("ok:"), res.err


def _edited(old: str, new: str) -> bytes:
    assert old in TINY
    return TINY.replace(old, new, 1).encode()


#: Well-formed files with wrong content: name -> (bytes, texts the error line must hold).
CONTENT: dict[str, tuple[bytes, tuple[str, ...]]] = {
    "unknown-top-key": (_edited("trainer:", "trainr:"), ("trainr", "trainer")),
    "unknown-trainer-key": (_edited("max_steps: 4", "max_step: 4"), ("trainer.max_step",)),
    "unknown-init-arg": (_edited("batch_size: 8", "batchsize: 8"), ("batchsize", "batch_size")),
    "unknown-net-arg": (_edited("channels: 32", "chanels: 32"), ("chanels",)),
    "unknown-short-name": (
        _edited("class_path: synthetic-shapes", "class_path: synth"),
        ("synth",),
    ),
    "unknown-module": (
        _edited("class_path: synthetic-shapes", "class_path: nosuchpkg.Data"),
        ("nosuchpkg.Data",),
    ),
    "wrong-type-int": (_edited("max_steps: 4", "max_steps: many"), ("max_steps",)),
    "wrong-type-net": (_edited("channels: 32", "channels: wide"), ("channels",)),
    "union-size-string": (_edited("size: 32", "size: big"), ("size", "int")),
    "union-devices": (_edited("devices: 1", "devices: {a: 1}"), ("devices",)),
    "union-accelerator": (_edited("accelerator: cpu", "accelerator: [cpu]"), ("accelerator",)),
    "init-args-list": (
        _edited(
            "init_args: {size: 32, train_length: 32, val_length: 8, batch_size: 8}",
            "init_args: [1, 2]",
        ),
        ("data.init_args",),
    ),
    "model-without-class-path": (_edited("class_path: blind\n", "\n"), ("model",)),
    "negative-channels": (_edited("channels: 32", "channels: -4"), ("channels",)),
    "zero-codes": (_edited("num_codes: 32", "num_codes: 0"), ("num_codes",)),
    "zero-batch": (_edited("batch_size: 8", "batch_size: 0"), ("batch_size",)),
    "size-not-multiple-of-8": (_edited("size: 32", "size: 30"), ("size",)),
    "negative-omega": (
        _edited("  init_args:\n    net:", "  init_args:\n    omega: -1\n    net:"),
        ("omega",),
    ),
    "seed-string": (_edited("seed_everything: 0", "seed_everything: abc"), ("seed_everything",)),
    "ckpt-path-missing": (TINY.encode() + b"ckpt_path: /no/such.ckpt\n", ("ckpt_path",)),
}

#: Content errors named only when the model or the data is built (after parsing).
BUILD_TIME = {
    "negative-channels",
    "zero-codes",
    "zero-batch",
    "size-not-multiple-of-8",
    "negative-omega",
}


@pytest.mark.parametrize("command", ["recipe-validate", "fit"])
@pytest.mark.parametrize("name", list(CONTENT))
def test_wrong_recipe_content(name: str, command: str, ckpt: Path, tmp_path: Path) -> None:
    data, texts = CONTENT[name]
    path = _write(tmp_path, data)
    keep = Untouched(path)
    res = run(*COMMANDS[command](path, ckpt, tmp_path))
    line = one_line_error(res, *([] if command == "fit" and name in BUILD_TIME else [path]))
    for text in texts:
        assert text in line, (text, line)
    keep.check()


def _validate_then_fit(path: Path, tmp_path: Path) -> tuple[Result, Result]:
    checked = run("recipe", "validate", path)
    fitted = run(
        "fit",
        *("--config", path, "--trainer.max_steps", "1", "--trainer.limit_val_batches", "0"),
        *("--trainer.default_root_dir", tmp_path / "out"),
    )
    return checked, fitted


@pytest.mark.parametrize(
    "edit",
    [
        ("channels: 32", "channels: 8"),
        ("embed_dim: 16", "embed_dim: 4"),
        ("size: 32", "size: 40"),
        ("batch_size: 8", "batch_size: 3"),
    ],
)
def test_what_validate_passes_fit_runs(edit: tuple[str, str], tmp_path: Path) -> None:
    path = _write(tmp_path, _edited(*edit))
    checked, fitted = _validate_then_fit(path, tmp_path)
    assert checked.code == 0, checked.err
    assert fitted.code == 0 and "Traceback" not in fitted.err, fitted.err[-2000:]
