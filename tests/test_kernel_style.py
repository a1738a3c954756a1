"""A small AST lint of kernels/: the conventions the env and the profiler rely on.

* a kernels module imports only warp;
* every ``@wp.kernel`` is private and launched by exactly one public host function of its module;
* kernel arguments read inputs first, then outputs (``*_in`` / ``*_inout`` before ``*_out``);
* every public launcher documents each of its arguments (shape, dtype, units) under ``Args:``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

KERNELS = sorted((Path(__file__).resolve().parent.parent / "kernels").glob("*.py"))
ALLOWED_IMPORTS = {"warp", "__future__"}


def _is_kernel(fn: ast.FunctionDef) -> bool:
    return any(ast.unparse(d) == "wp.kernel" for d in fn.decorator_list)


def _launched(fn: ast.FunctionDef) -> set[str]:
    names = set()
    for node in ast.walk(fn):
        if isinstance(node, ast.Call) and ast.unparse(node.func) == "wp.launch" and node.args:
            names.add(ast.unparse(node.args[0]))
    return names


@pytest.mark.parametrize("path", KERNELS, ids=lambda p: p.name)
def test_kernel_module_conventions(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                assert alias.name.split(".")[0] in ALLOWED_IMPORTS, f"{path.name} imports {alias.name}"
        elif isinstance(node, ast.ImportFrom):
            assert (node.module or "").split(".")[0] in ALLOWED_IMPORTS, f"{path.name} imports from {node.module}"

    functions = [n for n in tree.body if isinstance(n, ast.FunctionDef)]
    kernels = [f for f in functions if _is_kernel(f)]
    public = [f for f in functions if not f.name.startswith("_") and not _is_kernel(f)]
    for k in kernels:
        assert k.name.startswith("_"), f"{path.name}: kernel {k.name} must be private (launch it from a host function)"
        launchers = [f.name for f in public if k.name in _launched(f)]
        assert len(launchers) == 1, f"{path.name}: kernel {k.name} is launched by {launchers or 'no public function'}"
        args = [a.arg for a in k.args.args]
        outs = [i for i, a in enumerate(args) if a.endswith("_out")]
        ins = [i for i, a in enumerate(args) if a.endswith(("_in", "_inout"))]
        if outs and ins:
            assert max(ins) < min(outs), f"{path.name}: {k.name} takes an output before an input: {args}"

    for f in public:
        if not _launched(f):
            continue
        doc = ast.get_docstring(f) or ""
        assert "Args:" in doc, f"{path.name}: launcher {f.name} has no Args section"
        section = doc.split("Args:", 1)[1]
        for a in f.args.args:
            assert f"{a.arg}:" in section, f"{path.name}: launcher {f.name} does not document {a.arg!r}"


def test_the_lint_sees_every_kernel_module():
    assert {p.stem for p in KERNELS} >= {"pd", "observations", "rewards", "terminations", "reset"}
