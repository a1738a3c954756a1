"""A small AST lint of kernels/: the conventions the env and the profiler rely on.

* a kernels module imports only warp, dataclasses and the kernels package;
* every ``@wp.kernel`` is private and launched by exactly one public host function of its module;
* a kernel takes buffers named ``<field>_in``, ``<field>_inout``, ``<field>_out``, inputs before outputs;
  one that ``kernels.constants.launch`` binds by name takes the run's constants ``m: RunConstants`` first, and each of
  its buffers is a field of ``kernels/data.py``'s ``Data`` or ``Observations``;
* every field there states its shape and SI units (``(world_count, ...)``, ``[...]``) in its docstring, once;
* every public launcher documents each of its arguments under ``Args:``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

KERNELS = sorted((Path(__file__).resolve().parent.parent / "kernels").glob("*.py"))
DATA = Path(__file__).resolve().parent.parent / "kernels" / "data.py"
BUFFER_CLASSES = ("Data", "Observations")
ALLOWED_IMPORTS = {"warp", "__future__", "dataclasses", "kernels"}
SUFFIXES = ("_inout", "_in", "_out")


def _is_kernel(fn: ast.FunctionDef) -> bool:
    return any(ast.unparse(d) == "wp.kernel" for d in fn.decorator_list)


def _launched(fn: ast.FunctionDef, how: tuple[str, ...] = ("wp.launch", "launch")) -> set[str]:
    names = set()
    for node in ast.walk(fn):
        if isinstance(node, ast.Call) and ast.unparse(node.func) in how and node.args:
            names.add(ast.unparse(node.args[0]))
    return names


def buffer_fields(source: str) -> dict[str, str]:
    """The docstring of each field of the buffer classes in ``source`` (kernels/data.py)."""
    fields = {}
    for cls in ast.parse(source).body:
        if isinstance(cls, ast.ClassDef) and cls.name in BUFFER_CLASSES:
            for field, doc in zip(cls.body, cls.body[1:] + [None]):
                if isinstance(field, ast.AnnAssign):
                    documented = isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant)
                    fields[field.target.id] = doc.value.value if documented else ""
    return fields


def check_fields(fields: dict[str, str]) -> None:
    """Assert that every buffer field states its shape and units."""
    for name, doc in fields.items():
        assert doc.startswith("(") and "[" in doc, f"data.py: field {name} does not state its shape and units first"


def _field(arg: str) -> str | None:
    suffix = next((s for s in SUFFIXES if arg.endswith(s)), None)
    return arg[: -len(suffix)] if suffix else None


def check(source: str, name: str, fields: dict[str, str]) -> None:
    """Assert the conventions above of one kernels module's source; ``fields``: :func:`buffer_fields`."""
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
        by_name = any(k.name in _launched(f, ("launch",)) for f in public)
        args = [a.arg for a in k.args.args]
        if by_name:
            assert args[:1] == ["m"] and ast.unparse(k.args.args[0].annotation) == "RunConstants", (
                f"{name}: {k.name} must take m: RunConstants first")
        buffers = args[1:] if args[:1] == ["m"] else args
        unnamed = [a for a in buffers if _field(a) is None]
        assert not unnamed, f"{name}: {k.name} has buffers not named <field>_in/_inout/_out: {unnamed}"
        outs = [i for i, a in enumerate(buffers) if a.endswith("_out")]
        ins = [i for i, a in enumerate(buffers) if not a.endswith("_out")]
        if outs and ins:
            assert max(ins) < min(outs), f"{name}: {k.name} takes an output before an input: {args}"
        if by_name:
            unknown = [a for a in buffers if _field(a) not in fields]
            assert not unknown, f"{name}: {k.name} binds buffers that kernels/data.py does not hold: {unknown}"

    for f in public:
        if not any(k in kernels for k in _launched(f)):
            continue
        doc = ast.get_docstring(f) or ""
        assert "Args:" in doc, f"{name}: launcher {f.name} has no Args section"
        args = doc.split("Args:", 1)[1]
        for a in f.args.args:
            assert f"{a.arg}:" in args, f"{name}: launcher {f.name} does not document {a.arg!r}"


@pytest.mark.parametrize("path", KERNELS, ids=lambda p: p.name)
def test_kernel_module_conventions(path: Path):
    check(path.read_text(), path.name, buffer_fields(DATA.read_text()))


def test_every_buffer_field_states_its_shape_and_units():
    fields = buffer_fields(DATA.read_text())
    assert {"joint_q", "next_state", "policy", "skill"} <= set(fields)
    check_fields(fields)
    with pytest.raises(AssertionError, match="field tau does not state"):
        check_fields(fields | {"tau": "The torques."})


_GOOD = '''
import warp as wp
from kernels.constants import RunConstants, launch

@wp.kernel
def _k(m: RunConstants, x_in: wp.array(dtype=float), y_out: wp.array(dtype=float)):
    pass

def k(m, d):
    """Doubles.

    Args:
        m: constants.
        d: buffers.
    """
    launch(_k, 1, m, d)
'''
_FIELDS = {"x": "(n,) float32 [m].", "y": "(n,) float32 [m]."}


@pytest.mark.parametrize("change, message", [
    (("import warp as wp", "import torch"), "imports torch"),
    (("def _k(m: RunConstants, x_in", "def _k(x_in"), "m: RunConstants first"),
    (("x_in: wp.array(dtype=float), y_out: wp.array(dtype=float)",
      "y_out: wp.array(dtype=float), x_in: wp.array(dtype=float)"), "output before an input"),
    (("x_in:", "x:"), "not named"),
    (("y_out: wp.array(dtype=float)):", "w_out: wp.array(dtype=float)):"), "kernels/data.py does not hold: \\['w_out'\\]"),
    (("        d: buffers.", ""), "does not document 'd'"),
    (("launch(_k, 1, m, d)", "pass"), "launched by no public function"),
])
def test_the_lint_fails_on_a_broken_convention(change, message):
    check(_GOOD, "probe.py", _FIELDS)
    with pytest.raises(AssertionError, match=message):
        check(_GOOD.replace(*change), "probe.py", _FIELDS)


def test_a_kernel_launched_with_its_own_arrays_needs_no_model():
    direct = _GOOD.replace("launch(_k, 1, m, d)", "wp.launch(_k, 1, inputs=[m, d])")
    check(direct.replace("def _k(m: RunConstants, x_in", "def _k(x_in"), "probe.py", {})


def test_the_lint_sees_every_kernel_module():
    assert {p.stem for p in KERNELS} >= {"pd", "observations", "rewards", "terminations", "reset", "contacts"}
