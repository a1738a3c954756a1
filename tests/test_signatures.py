"""No function of the project outside kernels/ takes more than :data:`MAX_PARAMETERS` parameters: a longer list
is a small frozen options dataclass (warp kernels keep their flat, grouped buffer arguments).

Parameters are the named ones, ``self`` and ``cls`` aside; ``*args`` and ``**kwargs`` forward to another
signature, which is that one's to keep short.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("robots", "csd", "tools", "train")
MAX_PARAMETERS = 8


def parameters(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> list[str]:
    names = [a.arg for a in (*fn.args.posonlyargs, *fn.args.args, *fn.args.kwonlyargs)]
    return names[1:] if names[:1] in (["self"], ["cls"]) else names


def long_signatures(source: str, name: str) -> list[str]:
    """``"<name>:<line> <function> takes <n> parameters"`` for every function of ``source`` over the limit."""
    return [f"{name}:{node.lineno} {node.name} takes {len(parameters(node))} parameters"
            for node in ast.walk(ast.parse(source))
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and len(parameters(node)) > MAX_PARAMETERS]


def test_no_function_outside_kernels_takes_more_than_eight_parameters():
    found = [hit for package in PACKAGES for path in sorted((REPO / package).rglob("*.py"))
             for hit in long_signatures(path.read_text(), path.relative_to(REPO).as_posix())]
    assert not found, "take an options dataclass instead:\n" + "\n".join(found)


def test_a_long_signature_is_reported_and_self_and_forwarded_arguments_are_not_counted():
    source = ("class A:\n"
              "    def f(self, a, b, c, d, e, f, g, h, *args, **kwargs): pass\n"
              "def g(a, b, c, d, e, f, g, h, *, i=0): pass\n"
              "def h(a, b, c, d, e, f, g, h): pass\n")
    assert long_signatures(source, "probe.py") == ["probe.py:3 g takes 9 parameters"]
