import ast
import collections
import pathlib
import sys

root = pathlib.Path(sys.argv[1])
per = collections.Counter()
total = 0
for p in root.rglob("*.py"):
    tree = ast.parse(p.read_text())
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(fn):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    per[str(p.relative_to(root.parent))] += 1
                    total += 1
print("function-local import statements:", total)
for f, n in per.most_common(8):
    print(f"  {n:3d} {f}")
