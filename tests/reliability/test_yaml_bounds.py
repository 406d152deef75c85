"""Bounded YAML: merge keys work; depth, self-aliases, alias bombs, file and scalar size refused.

Every recipe-reading command refuses a hostile file in one short line naming it (and the line
of the YAML), quickly, without a RecursionError, a traceback or a 20 MB message; long values
in any error line are elided. A recipe file whose name is not UTF-8 is read like any other.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from reliability_helpers import TINY_RECIPE, Untouched, non_utf8, one_line_error, run

from blindkit.recipe import load_recipe
from blindkit.recipe_yaml import MAX_DEPTH, MAX_RECIPE_BYTES, MAX_SCALAR

REPO = Path(__file__).resolve().parents[2]
TINY = (REPO / "recipes" / "experiments" / "tiny_blind.yaml").read_text()
HEAD = "blindkit_recipe: 1\n"

#: The longest error line: a few hundred characters, whatever the input.
MAX_LINE = 300

#: Hostile files: name -> (content, text the error line holds besides the file name).
HOSTILE: dict[str, tuple[str, str]] = {
    "flow-depth-50000": (
        HEAD + "trainer: {callbacks: " + "[" * 50_000 + "]" * 50_000 + "}\n",
        "deep",
    ),
    "block-depth": (
        HEAD
        + "".join("  " * i + f"k{i}:\n" for i in range(MAX_DEPTH + 20))
        + "  " * 200
        + "x: 1\n",
        "line 102",
    ),
    "self-alias-list": (HEAD + "trainer: {callbacks: &cb [*cb]}\n", "*cb"),
    "self-alias-map": (HEAD + "model: &m {class_path: blind, init_args: {net: *m}}\n", "*m"),
    "billion-laughs": (
        HEAD
        + "a: &a [x, x, x, x, x, x, x, x, x, x]\n"
        + "".join(
            f"{b}: &{b} [{', '.join([f'*{a}'] * 10)}]\n"
            for a, b in zip("abcdefg", "bcdefgh", strict=True)
        ),
        "aliases",
    ),
    "scalar-200k": (HEAD + "trainer: {accelerator: " + "a" * 200_000 + "}\n", "200,000 characters"),
    "quoted-key-100k": (HEAD + 'trainer: {"' + "k" * 100_000 + '": 1}\n', "100,000 characters"),
    "block-scalar-100k": (
        HEAD + "trainer:\n  accelerator: |\n" + "    abc\n" * 20_000,
        "characters",
    ),
    "file-20mb": (HEAD + "x: " + "a" * 20_000_000 + "\n", "1 MiB"),
    "comments-2mb": (HEAD + "# padding\n" * 200_000, "1 MiB"),
}

COMMANDS = {
    "recipe-validate": lambda r, tmp: ["recipe", "validate", r],
    "fit": lambda r, tmp: ["fit", "--config", r, "--trainer.default_root_dir", tmp / "out"],
    "preview": lambda r, tmp: ["data", "preview", "--config", r, "--out", tmp / "p.png"],
}


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("name", list(HOSTILE))
def test_hostile_yaml_is_refused_in_one_short_line(name: str, command: str, tmp_path: Path) -> None:
    text, holds = HOSTILE[name]
    path = tmp_path / "r.yaml"
    path.write_text(text)
    keep = Untouched(path)
    res = run(*COMMANDS[command](path, tmp_path))
    line = one_line_error(res, path)
    assert holds in line, line
    assert len(line) <= MAX_LINE + len(str(path)), len(line)
    assert "Recursion" not in res.err
    assert not (tmp_path / "out").exists() and not (tmp_path / "p.png").exists()
    keep.check()


def test_the_limits_are_what_the_docs_say() -> None:
    assert (MAX_RECIPE_BYTES, MAX_SCALAR, MAX_DEPTH) == (1 << 20, 64 * 1024, 100)


MERGED = TINY.replace(
    "  init_args:\n    net:",
    "  init_args:\n    <<: &weights {omega: 0.5, gamma_q: 2.0}\n    gamma_q: 1.5\n    net:",
)


def test_a_merge_key_merges(tmp_path: Path) -> None:
    path = tmp_path / "merge.yaml"
    path.write_text(MERGED)
    init = load_recipe(path)["model"]["init_args"]
    assert (init["omega"], init["gamma_q"]) == (0.5, 1.5)  # the mapping's own key wins
    assert "<<" not in init


def test_recipe_validate_takes_a_merge_key(tmp_path: Path) -> None:
    path = tmp_path / "merge.yaml"
    path.write_text(MERGED)
    keep = Untouched(path)
    res = run("recipe", "validate", path)
    assert res.code == 0 and res.out.startswith("ok:"), res.err
    keep.check()


def test_merge_of_a_list_of_mappings(tmp_path: Path) -> None:
    path = tmp_path / "merge.yaml"
    path.write_text(
        TINY.replace(
            "  init_args:\n    net:", "  init_args:\n    <<: [{omega: 0.3}, {gamma_o: 2}]\n    net:"
        )
    )
    init = load_recipe(path)["model"]["init_args"]
    assert (init["omega"], init["gamma_o"]) == (0.3, 2)


def test_a_merge_key_does_not_hide_a_key_given_twice(tmp_path: Path) -> None:
    path = tmp_path / "dup.yaml"
    path.write_text(
        TINY.replace(
            "  init_args:\n    net:",
            "  init_args:\n    <<: {omega: 0.3}\n    gamma_o: 1\n    gamma_o: 2\n    net:",
        )
    )
    keep = Untouched(path)
    line = one_line_error(run("recipe", "validate", path), path)
    assert "gamma_o" in line and "twice" in line, line
    keep.check()


#: Long values reaching each kind of message: name -> (edit of tiny_blind, key named).
LONG = "a" * 10_000
LONG_VALUES: dict[str, tuple[str, str, str]] = {
    "class-path": ("class_path: synthetic-shapes", f"class_path: {LONG}", "data.class_path"),
    "union-typed": ("size: 32", f"size: {LONG}", "size"),
    "version": ("blindkit_recipe: 1", f"blindkit_recipe: {LONG}", "blindkit_recipe"),
    "path": ("seed_everything: 0", f"seed_everything: 0\nckpt_path: /{LONG}.ckpt", "ckpt_path"),
    "compose": ("seed_everything: 0", f"seed_everything: 0\ncompose: [{LONG}]", "compose"),
    "accelerator": ("accelerator: cpu", f"accelerator: {LONG}", "accelerator"),
}


@pytest.mark.parametrize("name", list(LONG_VALUES))
def test_long_values_are_elided(name: str, tmp_path: Path) -> None:
    old, new, key = LONG_VALUES[name]
    path = tmp_path / "long.yaml"
    path.write_text(TINY.replace(old, new, 1))
    keep = Untouched(path)
    command = ["recipe", "validate", path]
    if name == "accelerator":  # only the Trainer's constructor refuses it
        command = ["fit", "--config", path, "--trainer.default_root_dir", tmp_path / "out"]
    line = one_line_error(run(*command), path)
    assert key in line and ("…" in line or "..." in line), line
    assert len(line) <= MAX_LINE + len(str(path)), len(line)
    keep.check()


def test_a_long_flag_value_is_elided(tmp_path: Path) -> None:
    res = run("fit", "--config", TINY_RECIPE, "--data.init_args.size", LONG)
    line = one_line_error(res, "data.init_args.size")
    assert len(line) <= MAX_LINE, len(line)


def test_a_recipe_named_in_bytes_that_are_not_utf8(tmp_path: Path) -> None:
    path = non_utf8(tmp_path, "r", ".yaml")
    path.write_text(TINY)
    keep = Untouched(path)
    res = run("recipe", "validate", path)
    assert res.code == 0 and "\\xe9" in res.out, (res.out, res.err)
    keep.check()


@pytest.mark.parametrize("command", ["recipe-validate", "fit", "preview"])
def test_a_bad_recipe_named_in_bytes_that_are_not_utf8(command: str, tmp_path: Path) -> None:
    path = non_utf8(tmp_path, "r", ".yaml")
    path.write_text(TINY.replace("batch_size: 8", "batch_size: -8"))
    keep = Untouched(path)
    res = run(*COMMANDS[command](path, tmp_path))
    line = one_line_error(res, path, "batch_size")
    assert "(from " in line, line
    keep.check()
