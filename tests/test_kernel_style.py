"""A small AST lint of kernels/: the conventions the env and the profiler rely on.

* a kernels module imports only warp and the kernels package;
* every ``@wp.kernel`` is private and launched by exactly one public host function of its module;
* a kernel takes the run's constants ``m: Model`` first, then buffers named ``<field>_in``,
  ``<field>_inout``, ``<field>_out``, inputs before outputs (``kernels.model.launch`` binds them by name);
* every public launcher documents each of its arguments under ``Args:`` and each buffer its kernel
  binds (shape, dtype, units) under ``Buffers:``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

KERNELS = sorted((Path(__file__).resolve().parent.parent / "kernels").glob("*.py"))
ALLOWED_IMPORTS = {"warp", "__future__", "kernels"}
SUFFIXES = ("_inout", "_in", "_out")


def _is_kernel(fn: ast.FunctionDef) -> bool:
    return any(ast.unparse(d) == "wp.kernel" for d in fn.decorator_list)


def _launched(fn: ast.FunctionDef) -> set[str]:
    names = set()
    for node in ast.walk(fn):
        if isinstance(node, ast.Call) and ast.unparse(node.func) in ("wp.launch", "launch") and node.args:
            names.add(ast.unparse(node.args[0]))
    return names


def _field(arg: str) -> str | None:
    suffix = next((s for s in SUFFIXES if arg.endswith(s)), None)
    return arg[: -len(suffix)] if suffix else None


def check(source: str, name: str = "probe.py") -> None:
    """Assert the conventions above of one kernels module's source."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                assert alias.name.split(".")[0] in ALLOWED_IMPORTS, f"{name} imports {alias.name}"
        elif isinstance(node, ast.ImportFrom):
            assert (node.module or "").split(".")[0] in ALLOWED_IMPORTS, f"{name} imports from {node.module}"

    functions = [n for n in tree.body if isinstance(n, ast.FunctionDef)]
    kernels = {f.name: f for f in functions if _is_kernel(f)}
    public = [f for f in functions if not f.name.startswith("_") and not _is_kernel(f)]
    for k in kernels.values():
        assert k.name.startswith("_"), f"{name}: kernel {k.name} must be private (launch it from a host function)"
        launchers = [f.name for f in public if k.name in _launched(f)]
        assert len(launchers) == 1, f"{name}: kernel {k.name} is launched by {launchers or 'no public function'}"
        args = [a.arg for a in k.args.args]
        assert args[:1] == ["m"] and ast.unparse(k.args.args[0].annotation) == "Model", (
            f"{name}: {k.name} must take m: Model first")
        unnamed = [a for a in args[1:] if _field(a) is None]
        assert not unnamed, f"{name}: {k.name} has buffers not named <field>_in/_inout/_out: {unnamed}"
        outs = [i for i, a in enumerate(args) if a.endswith("_out")]
        ins = [i for i, a in enumerate(args[1:], 1) if not a.endswith("_out")]
        if outs and ins:
            assert max(ins) < min(outs), f"{name}: {k.name} takes an output before an input: {args}"

    for f in public:
        launched = [kernels[k] for k in _launched(f) if k in kernels]
        if not launched:
            continue
        doc = ast.get_docstring(f) or ""
        assert "Args:" in doc and "Buffers:" in doc, f"{name}: launcher {f.name} has no Args or Buffers section"
        args, buffers = doc.split("Args:", 1)[1].split("Buffers:", 1)
        for a in f.args.args:
            assert f"{a.arg}:" in args, f"{name}: launcher {f.name} does not document {a.arg!r}"
        for k in launched:
            for a in k.args.args[1:]:
                assert f"{_field(a.arg)}:" in buffers, f"{name}: launcher {f.name} does not document buffer {a.arg!r}"


@pytest.mark.parametrize("path", KERNELS, ids=lambda p: p.name)
def test_kernel_module_conventions(path: Path):
    check(path.read_text(), path.name)


_GOOD = '''
import warp as wp
from kernels.model import Model, launch

@wp.kernel
def _k(m: Model, x_in: wp.array(dtype=float), y_out: wp.array(dtype=float)):
    pass

def k(m, d):
    """Doubles.

    Args:
        m: constants.
        d: buffers.

    Buffers:
        x: (n,) float32 [m].
        y: out, (n,) float32 [m].
    """
    launch(_k, 1, m, d)
'''


@pytest.mark.parametrize("change, message", [
    (("import warp as wp", "import torch"), "imports torch"),
    (("def _k(m: Model, x_in", "def _k(x_in"), "m: Model first"),
    (("x_in: wp.array(dtype=float), y_out: wp.array(dtype=float)",
      "y_out: wp.array(dtype=float), x_in: wp.array(dtype=float)"), "output before an input"),
    (("x_in:", "x:"), "not named"),
    (("        y: out", "        z: out"), "does not document buffer 'y_out'"),
    (("        d: buffers.", ""), "does not document 'd'"),
    (("launch(_k, 1, m, d)", "pass"), "launched by no public function"),
])
def test_the_lint_fails_on_a_broken_convention(change, message):
    check(_GOOD)
    with pytest.raises(AssertionError, match=message):
        check(_GOOD.replace(*change))


def test_the_lint_sees_every_kernel_module():
    assert {p.stem for p in KERNELS} >= {"pd", "observations", "rewards", "terminations", "reset"}
