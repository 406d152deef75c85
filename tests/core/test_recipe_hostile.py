"""Hostile recipes get one-line errors naming the file (issue 13): aliases, encodings, keys."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import pytest

from blindkit.cli import main as blindkit_main
from blindkit.recipe import RecipeError, load_recipe

BOMB = """blindkit_recipe: 1
a: &a [x, x, x, x, x, x, x, x, x, x]
b: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a, *a]
c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b, *b]
d: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c, *c]
e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d, *d]
f: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e, *e]
g: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f, *f]
h: &h [*g, *g, *g, *g, *g, *g, *g, *g, *g, *g]
model: *h
"""


def _write(tmp_path: Path, text: str | bytes, name: str = "r.yaml") -> Path:
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    return p


def test_an_alias_bomb_is_refused_in_little_memory(tmp_path: Path) -> None:
    path = _write(tmp_path, BOMB)  # ~600 bytes, 10^8 values once expanded
    tracemalloc.start()
    with pytest.raises(RecipeError, match="YAML aliases") as info:
        load_recipe(path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert str(path) in str(info.value)
    assert peak < 50 * 2**20


def test_shared_nodes_stay_shared_when_short_names_resolve(tmp_path: Path) -> None:
    text = (
        "blindkit_recipe: 1\n"
        "net: &net {class_path: vqvae2, init_args: {channels: 8}}\n"
        "model: {class_path: blind, init_args: {net: *net}}\n"
        "other: {init_args: {net: *net}}\n"
    )
    cfg = load_recipe(_write(tmp_path, text))
    assert cfg["model"]["init_args"]["net"]["class_path"] == "blindkit.models.vqvae2.VQVAE2"
    assert cfg["model"]["init_args"]["net"] is cfg["other"]["init_args"]["net"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (b"blindkit_recipe: 1\nmodel: {omega: 0.3}  # \xff\xfe latin-1\n", "not UTF-8"),
        ("blindkit_recipe: 1\nmodel:\n  1: 2\n", "key 1 under 'model' is not a string"),
        ("blindkit_recipe: true\n", "blindkit_recipe: True is not supported"),
        ("", "the recipe is empty"),
        ("# only a comment\n", "the recipe is empty"),
    ],
)
def test_bad_recipes_are_one_line(tmp_path: Path, text: str | bytes, message: str, capsys) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(RecipeError, match=message):
        load_recipe(path)
    assert blindkit_main(["recipe", "validate", str(path)]) != 0
    err = capsys.readouterr().err
    assert message.split(" ")[0] in err and "Traceback" not in err and str(path) in err


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_a_non_finite_weight_is_refused_before_training(tmp_path, value) -> None:
    from blindkit.recipe import RecipeError
    from blindkit.recipe_check import check_recipe

    path = tmp_path / "nan.yaml"
    path.write_text(
        "blindkit_recipe: 1\ncompose: [experiments/tiny_blind]\n"
        f"model: {{init_args: {{omega: {value}}}}}\n"
    )
    with pytest.raises(RecipeError, match=r"model.init_args.omega: must be a finite number"):
        check_recipe([path])
