"""Print the import graph between idol_core's packages (read from the source, nothing imported).

    python scripts/import_graph.py [--private]

One line per package: `pkg -> dep1, dep2, ...` (top-level modules such as conventions.py count
as packages of their own). --private also lists the imports of a `_name` from another package
(the hand-offs a package does not publish), one per line: `file: from pkg.mod import _name`.
"""
from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "idol_core"


def _package(parts: tuple[str, ...]) -> str:
    """The idol_core package a dotted module path (inside idol_core) belongs to."""
    return parts[0].removesuffix(".py") if parts else "__init__"


def _imports(path: Path):
    """(target module parts inside idol_core, imported names) for every idol_core import in a file."""
    rel = path.relative_to(ROOT).with_suffix("").parts
    here = rel[:-1]  # the module's package inside idol_core
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - (node.level - 1)] if node.level > 1 else here
                mod = base + tuple(node.module.split(".") if node.module else ())
            elif node.module and node.module.split(".")[0] == "idol_core":
                mod = tuple(node.module.split(".")[1:])
            else:
                continue
            if node.module is None:  # from . import x, y: each name is a module
                for a in node.names:
                    yield mod + (a.name,), []
            else:
                yield mod, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "idol_core":
                    yield tuple(a.name.split(".")[1:]), []


def graph() -> tuple[dict[str, set[str]], list[str]]:
    edges: dict[str, set[str]] = defaultdict(set)
    private: list[str] = []
    for path in sorted(ROOT.rglob("*.py")):
        src = _package(path.relative_to(ROOT).parts)
        edges.setdefault(src, set())
        for mod, names in _imports(path):
            dst = _package(mod)
            if dst != src and dst != "__init__":
                edges[src].add(dst)
                for n in names:
                    if n.startswith("_") and not n.startswith("__"):
                        private.append(f"{path.relative_to(ROOT.parent)}: from {'.'.join(mod)} import {n}")
    return edges, private


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--private", action="store_true", help="also list private cross-package imports")
    args = ap.parse_args(argv)
    edges, private = graph()
    for src in sorted(edges):
        print(f"{src} -> {', '.join(sorted(edges[src])) or '(none)'}")
    if args.private:
        print(f"\nprivate cross-package imports: {len(private)}")
        for line in private:
            print(f"  {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
