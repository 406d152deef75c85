"""``blindkit plugins list``: every registered component, its kind and its origin."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from blindkit.registry import KINDS, REGISTRY

__all__ = ["main"]


def main(argv: Sequence[str]) -> int:
    """Entry of ``blindkit plugins``."""
    parser = argparse.ArgumentParser(prog="blindkit plugins", description=__doc__)
    sub = parser.add_subparsers(dest="action", required=True)
    ls = sub.add_parser("list", help="list registered components")
    ls.add_argument("--kind", choices=KINDS, help="only this kind")
    ls.add_argument("--filter", help="shell-style wildcard on the name, e.g. 'coco*'")
    args = parser.parse_args(list(argv))
    entries = REGISTRY.list(args.kind, args.filter)
    if not entries:
        print("no registered components match")
        return 0
    w_name = max(len(e.name) for e in entries)
    w_kind = max(len(e.kind) for e in entries)
    print(f"{'NAME':<{w_name}}  {'KIND':<{w_kind}}  ORIGIN  (IMPORT PATH)")
    for e in entries:
        print(f"{e.name:<{w_name}}  {e.kind:<{w_kind}}  {e.origin}  ({e.import_path})")
    return 0
