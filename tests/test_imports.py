"""The import rules of docs/ARCHITECTURE.md, held over every module of the project's packages, and no import
circle among the project's modules.

Every ``import`` and ``from ... import`` statement counts, at module level or inside a function;
relative imports are resolved against the importing module's package. The standard library is open to
every package.
"""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
ANY = None
"""Any third-party package may be imported."""

RULES: dict[str, tuple[frozenset[str], frozenset[str] | None]] = {
    # package: (the project's packages it may import besides itself, the third-party packages it may import)
    "robots": (frozenset(), frozenset()),
    "kernels": (frozenset(), frozenset({"warp"})),
    "csd": (frozenset({"kernels", "robots"}), ANY),
    "tools": (frozenset({"csd", "kernels", "robots"}), ANY),
    "train": (frozenset({"csd", "kernels", "robots", "tools"}), ANY),
}


ROOMS: dict[str, frozenset[str]] = {
    # a part of csd/: the parts of csd/ it may not import
    "csd.env": frozenset({"csd.learn"}),
    "csd.learn": frozenset(),
    "csd": frozenset({"csd.env", "csd.learn"}),  # csd's own modules outside the two rooms: config, checks, ...
}
"""csd/ in two rooms: the env side (``csd.env``) never imports the learning side (``csd.learn``), and the modules
both share (configs, checks, timing, goal tracking, metrics, export) import neither."""


def _room(module: str) -> str | None:
    """The part of csd/ (a key of :data:`ROOMS`) that ``module`` belongs to, ``None`` outside csd/."""
    parts = module.split(".")
    if parts[0] != "csd":
        return None
    return ".".join(parts[:2]) if len(parts) > 1 and ".".join(parts[:2]) in ROOMS else "csd"


def room_violations(root: Path) -> list[str]:
    """``"<file>:<line> imports <module>"`` for every import under ``root/csd`` that :data:`ROOMS` forbids."""
    found = []
    for path in sorted((root / "csd").rglob("*.py")):
        module, is_package = _module(path, root)
        barred = ROOMS[_room(module)]
        for line, name in _imports(ast.parse(path.read_text(), str(path)), module, is_package):
            if any(name == b or name.startswith(b + ".") for b in barred):
                found.append(f"{path.relative_to(root).as_posix()}:{line} imports {name}")
    return found


def _module(path: Path, root: Path) -> tuple[str, bool]:
    """The dotted name of the module at ``path`` and whether it is a package (``__init__.py``)."""
    parts = path.relative_to(root).with_suffix("").parts
    is_package = parts[-1] == "__init__"
    return ".".join(parts[:-1] if is_package else parts), is_package


def _imports(tree: ast.AST, module: str, is_package: bool) -> Iterator[tuple[int, str]]:
    """(line, absolute module name) of every import in ``tree``; ``""`` for a relative import that climbs
    above the top-level package."""
    package = module.split(".") if is_package else module.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                yield node.lineno, node.module or ""
            elif node.level > len(package):
                yield node.lineno, ""
            else:
                base = package[: len(package) - node.level + 1]
                yield node.lineno, ".".join(base + ([node.module] if node.module else []))


def violations(root: Path) -> list[str]:
    """``"<file>:<line> imports <module>"`` for every import under ``root`` that :data:`RULES` forbids."""
    found = []
    for package, (project, third_party) in RULES.items():
        for path in sorted((root / package).rglob("*.py")):
            module, is_package = _module(path, root)
            where = path.relative_to(root).as_posix()
            for line, name in _imports(ast.parse(path.read_text(), str(path)), module, is_package):
                top = name.split(".")[0]
                if not top:
                    allowed = False
                elif top in RULES:
                    allowed = top == package or top in project
                elif top in sys.stdlib_module_names:
                    allowed = True
                else:
                    allowed = third_party is ANY or top in third_party
                if not allowed:
                    found.append(f"{where}:{line} imports {name or 'above the top-level package'}")
    return found


def _project_modules(root: Path) -> dict[str, Path]:
    return {_module(path, root)[0]: path for package in RULES for path in sorted((root / package).rglob("*.py"))}


def import_graph(root: Path) -> dict[str, set[str]]:
    """The project's modules under ``root`` and the project modules each imports (a ``from package import name``
    counts as an import of the submodule ``name`` where there is one)."""
    modules = _project_modules(root)
    graph: dict[str, set[str]] = {}
    for module, path in modules.items():
        is_package = path.name == "__init__.py"
        package = module.split(".") if is_package else module.split(".")[:-1]
        found = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                candidates = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level > len(package):
                    continue
                base = node.module or "" if node.level == 0 else ".".join(
                    package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
                candidates = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]
            else:
                continue
            for name in candidates:
                while name and name not in modules:
                    name = name.rpartition(".")[0]
                if name and name != module:
                    found.add(name)
        graph[module] = found
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One import circle through each group of modules that import one another, as ``[a, b, ..., a]``."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    groups: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    found = []
    for group in groups:
        members, path = set(group), [group[0]]
        while path.count(path[-1]) < 2:  # walk inside the group until a module comes round again
            path.append(min(w for w in graph[path[-1]] if w in members))
        found.append(path[path.index(path[-1]):])
    return found


def test_no_module_imports_itself_through_others():
    found = cycles(import_graph(REPO))
    assert not found, "import circles:\n" + "\n".join(" → ".join(c) for c in found)


def test_a_planted_circle_is_reported(tmp_path):
    (tmp_path / "train" / "evaluation").mkdir(parents=True)
    (tmp_path / "train" / "evaluation" / "__init__.py").write_text("")
    (tmp_path / "train" / "evaluation" / "loading.py").write_text("from train.evaluation.rollouts import write\n")
    (tmp_path / "train" / "evaluation" / "rollouts.py").write_text(
        "def load():\n    from train.evaluation import loading\n")
    (tmp_path / "train" / "runner.py").write_text("from .evaluation import loading\n")
    assert cycles(import_graph(tmp_path)) == [
        ["train.evaluation.loading", "train.evaluation.rollouts", "train.evaluation.loading"]]


def test_every_package_keeps_its_import_rules():
    found = violations(REPO)
    assert not found, "imports that docs/ARCHITECTURE.md forbids:\n" + "\n".join(found)


def test_the_env_side_imports_nothing_of_the_learning_side():
    found = room_violations(REPO)
    assert not found, "imports across csd's rooms:\n" + "\n".join(found)


def test_every_part_of_csd_is_in_a_room():
    packages = {path.parent.relative_to(REPO).as_posix().replace("/", ".") for path in (REPO / "csd").glob("*/__init__.py")}
    assert {"csd.env", "csd.learn"} <= packages
    # The config package is shared, so csd's own rule holds it.
    assert {_room(p) for p in packages} <= set(ROOMS) and _room("csd.config.schema") == "csd"


@pytest.mark.parametrize("path, source, expected", [
    ("csd/env/probe.py", "from csd.learn.objectives import skill_prior\n", "csd/env/probe.py:1 imports csd.learn.objectives"),
    ("csd/env/probe.py", "def f():\n    import csd.learn\n", "csd/env/probe.py:2 imports csd.learn"),
    ("csd/env/sub/probe.py", "from ...learn import encoder\n", "csd/env/sub/probe.py:1 imports csd.learn"),
    ("csd/probe.py", "from csd.env.skills import SkillPrior\n", "csd/probe.py:1 imports csd.env.skills"),
    ("csd/config/probe.py", "from csd.learn import objectives\n", "csd/config/probe.py:1 imports csd.learn"),
])
def test_a_planted_import_across_the_rooms_is_reported(tmp_path, path, source, expected):
    (tmp_path / path).parent.mkdir(parents=True)
    (tmp_path / path).write_text(source)
    assert room_violations(tmp_path) == [expected]
    # The learning side may import the env side.
    (tmp_path / path).write_text("")
    (tmp_path / "csd" / "learn").mkdir(parents=True, exist_ok=True)
    (tmp_path / "csd" / "learn" / "probe.py").write_text("from csd.env.skills import SkillPrior\n")
    assert room_violations(tmp_path) == []


def test_every_installed_package_has_a_rule():
    find = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]
    assert {pattern.rstrip("*") for pattern in find["include"]} == set(RULES)


def _documented() -> dict[str, tuple[frozenset[str], frozenset[str] | None]]:
    """The rules as the package table of docs/ARCHITECTURE.md states them."""
    rules = {}
    for row in re.findall(r"^\| `(\w+)/` \| ([^|]*) \|", (REPO / "docs" / "ARCHITECTURE.md").read_text(), re.M):
        package, cell = row
        names = re.findall(r"`([^`]+)`", cell)
        project = frozenset(n.rstrip("/") for n in names if n.endswith("/"))
        third_party = ANY if "any third-party package" in cell else frozenset(n for n in names if not n.endswith("/"))
        rules[package] = (project, third_party)
    return rules


def test_the_architecture_table_states_these_rules():
    assert _documented() == RULES


@pytest.mark.parametrize("path, source, expected", [
    ("tools/probe.py", "def build():\n    from train.runner import SkillRunner\n",
     "tools/probe.py:2 imports train.runner"),
    ("csd/probe.py", "import torch\nimport tools.plots as plots\n", "csd/probe.py:2 imports tools.plots"),
    ("kernels/probe.py", "import math\nimport warp as wp\nimport torch\n", "kernels/probe.py:3 imports torch"),
    ("robots/probe.py", "from dataclasses import dataclass\nimport numpy as np\n", "robots/probe.py:2 imports numpy"),
    ("robots/probe.py", "from kernels import layout\n", "robots/probe.py:1 imports kernels"),
    ("train/eval/probe.py", "from ...csd import config\n", "train/eval/probe.py:1 imports above the top-level package"),
])
def test_a_planted_import_is_reported_by_file_line_and_module(tmp_path, path, source, expected):
    (tmp_path / path).parent.mkdir(parents=True)
    (tmp_path / path).write_text(source)
    assert violations(tmp_path) == [expected]


def test_relative_imports_resolve_to_their_package(tmp_path):
    (tmp_path / "kernels" / "sub").mkdir(parents=True)
    (tmp_path / "kernels" / "sub" / "__init__.py").write_text("from . import deep\nfrom .. import layout\n")
    (tmp_path / "kernels" / "sub" / "deep.py").write_text("from ..layout import NUM_JOINTS\nfrom . import other\n")
    (tmp_path / "train" / "eval").mkdir(parents=True)
    (tmp_path / "train" / "eval" / "speed.py").write_text("from ..runner import train\nfrom .rollout import run\n")
    assert violations(tmp_path) == []
    # In tools/ the same relative import names tools' own runner, which is allowed, not train's.
    (tmp_path / "tools" / "eval").mkdir(parents=True)
    (tmp_path / "tools" / "eval" / "speed.py").write_text("from ..runner import train\n")
    (tmp_path / "tools" / "runner.py").write_text("from train import runner\n")
    assert violations(tmp_path) == ["tools/runner.py:1 imports train"]


def field_names() -> set[str]:
    """The names of every field of the envs' observation groups (the ANYmal's kernels' layouts, the point mass's
    state, with its velocity)."""
    from csd.env.pointmass import PointMassEnv, PointMassSettings
    from kernels.observations import CRITIC_FIELDS, POLICY_FIELDS, STATE_FIELDS

    names = {name for fields in (POLICY_FIELDS, CRITIC_FIELDS, STATE_FIELDS) for name, _ in fields}
    # "actions" is also what every policy outputs (an exported file's output name), not only the field of the last ones.
    names -= {"actions"}
    return names | set(PointMassEnv(1, settings=PointMassSettings(state_velocity=True)).state_slices)


def field_mentions(root: Path, names: set[str]) -> list[str]:
    """``"<file>:<line> names <field>"`` for every string literal of a module outside csd/env and kernels/ (the env
    side and the kernels that pack its observations) that is one of ``names``."""
    found = []
    for package in ("csd", "tools", "train"):
        for path in sorted((root / package).rglob("*.py")):
            if path.is_relative_to(root / "csd" / "env"):
                continue
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Constant) and node.value in names:
                    found.append(f"{path.relative_to(root).as_posix()}:{node.lineno} names {node.value}")
    return found


def test_no_module_outside_the_env_side_names_an_observation_field():
    """The learning side, evaluation, play and the tools read what the env contract says the columns mean
    (``SkillEnv.base_position`` …), never a field by its name."""
    found = field_mentions(REPO, field_names())
    assert not found, "\n".join(found)


def test_a_planted_field_name_is_reported(tmp_path):
    (tmp_path / "train" / "evaluation").mkdir(parents=True)
    (tmp_path / "train" / "evaluation" / "speed.py").write_text('def v(env):\n    return env.state_slices["base_lin_vel"]\n')
    (tmp_path / "csd" / "env").mkdir(parents=True)
    (tmp_path / "csd" / "env" / "anymal.py").write_text('FIELD = "base_lin_vel"\n')
    assert field_mentions(tmp_path, field_names()) == ["train/evaluation/speed.py:2 names base_lin_vel"]
