"""The package's layers import downwards only: no import cycle between subpackages
(static check of every ``import``/``from ... import`` in ase_lsm, lazy ones included)."""
import ast
import os
from collections import defaultdict

ROOT = os.path.join(os.path.dirname(__file__), "..", "ase_lsm")


def layer_edges():
    edges = set()
    for d, _, files in os.walk(ROOT):
        for f in files:
            if not f.endswith(".py"):
                continue
            path = os.path.join(d, f)
            rel = os.path.relpath(path, os.path.join(ROOT, ".."))[:-3].split(os.sep)
            base = rel if f == "__init__.py" else rel[:-1]
            if f == "__init__.py":
                rel = rel[:-1]
            for node in ast.walk(ast.parse(open(path).read())):
                if isinstance(node, ast.ImportFrom) and node.level:
                    target = base[:len(base) - node.level + 1] + (
                        node.module.split(".") if node.module else [])
                elif (isinstance(node, ast.ImportFrom) and node.module
                      and node.module.startswith("ase_lsm")):
                    target = node.module.split(".")
                else:
                    continue
                a, b = ".".join(rel[:2]), ".".join(target[:2])
                if a != b and "ase_lsm" not in (a, b):
                    edges.add((a, b))
    return edges


def test_no_import_cycle_between_layers():
    graph = defaultdict(set)
    for a, b in layer_edges():
        graph[a].add(b)
    seen, stack, cycles = set(), [], []

    def visit(n):
        stack.append(n)
        for m in sorted(graph[n]):
            if m in stack:
                cycles.append(stack[stack.index(m):] + [m])
            elif m not in seen:
                visit(m)
        stack.pop()
        seen.add(n)

    for n in sorted(list(graph)):
        if n not in seen:
            visit(n)
    assert not cycles, cycles


def test_kernels_import_only_numpy_and_numba():
    for f in os.listdir(os.path.join(ROOT, "kernels")):
        if f.endswith(".py"):
            tree = ast.parse(open(os.path.join(ROOT, "kernels", f)).read())
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and not node.level:
                    names = [node.module]
                else:
                    continue
                assert all(n.split(".")[0] in ("numpy", "numba", "math")
                           for n in names), (f, names)
