"""``blindkit recipe list | show | validate``: the shipped recipes and checking your own.

* ``list`` prints every shipped recipe's name and the first line of its comment;
* ``show NAME`` prints the file as shipped (``blindkit recipe show quickstart > mine.yaml``),
  or with ``--resolved`` the config after ``compose`` and short names are resolved;
* ``validate FILE [FILE...]`` checks each recipe without training (keys, types through the
  LightningCLI parser, paths that must exist, class names against COCO categories); with
  ``--combine`` the files are merged in order first, as ``--config A --config B``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import yaml

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``blindkit recipe``."""
    p = argparse.ArgumentParser(
        prog="blindkit recipe", description="List, show and validate blindkit recipes."
    )
    sub = p.add_subparsers(dest="action", required=True)
    ls = sub.add_parser("list", help="list the shipped recipes")
    ls.add_argument("--filter", help="only names containing this text")
    show = sub.add_parser("show", help="print a recipe (redirect it to start your own)")
    show.add_argument("name", help="shipped recipe name or file")
    show.add_argument(
        "--resolved", action="store_true", help="print the config after compose and short names"
    )
    val = sub.add_parser("validate", help="check recipes without training")
    val.add_argument("files", nargs="+", metavar="FILE", help="recipe files or shipped names")
    val.add_argument(
        "--combine", action="store_true", help="merge the files in order, as repeated --config"
    )
    return p


def _summary(name: str) -> str:
    from blindkit.recipe import find_recipe

    for line in find_recipe(name).read_text().splitlines():
        text = line.strip()
        if text.startswith("#"):
            return text.lstrip("# ").strip()
    return ""


def _list(filter_: str | None) -> int:
    from blindkit.recipe import list_recipes

    names = [n for n in list_recipes() if filter_ is None or filter_ in n]
    if not names:
        print("no shipped recipe matches")
        return 0
    width = max(len(n) for n in names)
    for n in names:
        print(f"{n:<{width}}  {_summary(n)}".rstrip())
    return 0


def _show(name: str, resolved: bool) -> int:
    from blindkit.recipe import RECIPE_VERSION, VERSION_KEY, find_recipe, load_recipe

    if resolved:
        config = {VERSION_KEY: RECIPE_VERSION, **load_recipe(name)}
        sys.stdout.write(yaml.safe_dump(config, sort_keys=False))
    else:
        sys.stdout.write(find_recipe(name).read_text())
    return 0


def _validate(files: Sequence[str], combine: bool) -> int:
    from blindkit.files import shown, shown_text
    from blindkit.recipe import RecipeError
    from blindkit.recipe_check import check_recipe

    groups = [list(files)] if combine else [[f] for f in files]
    failed = 0
    for group in groups:
        try:
            notes = check_recipe(group)
        except RecipeError as exc:
            failed += 1
            print(f"blindkit: error: {shown_text(str(exc))}", file=sys.stderr)
            continue
        for note in notes:
            print(f"blindkit: note: {shown_text(note)}", file=sys.stderr)
        print(f"ok: {' + '.join(shown(f) for f in group)}")
    return 2 if failed else 0


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit recipe``; returns the exit status."""
    from blindkit.files import shown_text
    from blindkit.recipe import RecipeError

    args = build_parser().parse_args(list(argv))
    try:
        if args.action == "list":
            return _list(args.filter)
        if args.action == "show":
            return _show(args.name, args.resolved)
        return _validate(args.files, args.combine)
    except RecipeError as exc:
        print(f"blindkit: error: {shown_text(str(exc))}", file=sys.stderr)
        return 2
