"""Longest functions and classes in a package (lines, via ast)."""

import ast
import pathlib
import sys

root = pathlib.Path(sys.argv[1])
n = int(sys.argv[2]) if len(sys.argv) > 2 else 12
funcs, classes = [], []
for p in root.rglob("*.py"):
    tree = ast.parse(p.read_text())
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            length = node.end_lineno - node.lineno + 1
            name = f"{p.relative_to(root.parent)}:{node.name}"
            (classes if isinstance(node, ast.ClassDef) else funcs).append((length, name))
for title, items in (("functions", funcs), ("classes", classes)):
    print(f"longest {title}:")
    for length, name in sorted(items, reverse=True)[:n]:
        print(f"  {length:4d}  {name}")
