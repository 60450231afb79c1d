"""The import boundaries of the layout, checked on the source (parsed with ``ast``, never imported).

* Only modules in a ``ros/`` folder import rclpy, rosidl*, message/service packages (``*_msgs``,
  ``*_srvs``), ament_index_python or another package's ``ros/`` modules, at module level or inside
  functions, by ``import`` or by ``importlib.import_module("...")``.
* The packages are layered icl_common < icl_instruction_node < icl_sim_node < icl_policy_node <
  icl_bringup: none imports a higher one.
* In icl_policy_node, ``core/`` (inference) imports neither ``training/``, ``experiments/`` nor
  ``ros/``; ``training/`` imports neither ``experiments/`` nor ``ros/``; ``experiments/`` does not
  import ``ros/``.
* No module imports itself through others: the import graph of ``src/`` (every import, lazy ones
  included) has no cycle.

The modules are those of the Python packages ``src/<package>/<package>/``; setup.py and the launch
file are not part of them.
"""
from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
#: Lowest first: a package may import only those before it (and itself).
LAYERS: tuple[str, ...] = ("icl_common", "icl_instruction_node", "icl_sim_node", "icl_policy_node", "icl_bringup")
#: Modules that may name ROS modules in strings they import by (the ``icl`` dispatcher).
IMPORTS_BY_NAME = {"icl_bringup/core/cli.py"}
#: Which subpackages each subpackage of icl_policy_node must not import.
POLICY_FORBIDDEN = {"core": {"training", "experiments", "ros"}, "training": {"experiments", "ros"},
                    "experiments": {"ros"}}


@dataclass(frozen=True)
class Import:
    """One import in a module: the module imported, the line, and whether it was by name string."""

    module: str
    line: int
    by_name: bool = False


@dataclass(frozen=True)
class Module:
    """A source module: its package, its path inside the package (``core/world.py``) and its imports."""

    package: str
    inner: Path
    imports: tuple[Import, ...]

    @property
    def name(self) -> str:
        """``<package>/<inner path>``, e.g. ``icl_sim_node/core/world.py``."""
        return f"{self.package}/{self.inner.as_posix()}"

    @property
    def in_ros_folder(self) -> bool:
        """True for a module under a ``ros/`` folder of its package."""
        return "ros" in self.inner.parts[:-1]

    @property
    def subpackage(self) -> str | None:
        """The first folder inside the package (``core``, ``training``, ``ros``); None at its top."""
        return self.inner.parts[0] if len(self.inner.parts) > 1 else None


def _imports_by_name(node: ast.AST) -> str | None:
    """The literal module name of an ``importlib.import_module("...")`` or ``__import__("...")`` call."""
    if not (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)):
        return None
    function = getattr(node.func, "attr", None) or getattr(node.func, "id", None)
    return node.args[0].value if function in ("import_module", "__import__") else None


def _imports(tree: ast.AST, package: str, inner: Path) -> Iterator[Import]:
    """Absolute names of every import in ``tree``, relative ones resolved against ``inner``
    (``from a import b`` gives ``a.b``: ``b`` may be a module)."""
    here = [package, *inner.parts[:-1]]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (Import(alias.name, node.lineno) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = here[: len(here) - node.level + 1] if node.level else []
            base += [node.module] if node.module else []
            yield from (Import(".".join([*base, alias.name]), node.lineno) for alias in node.names)
        elif (name := _imports_by_name(node)) is not None:
            yield Import(name, node.lineno, by_name=True)


def _modules() -> list[Module]:
    """Every module of the Python packages ``src/<package>/<package>/``, parsed."""
    modules = []
    for package_dir in sorted(path for path in SRC.glob("*/*") if path.is_dir() and path.name == path.parent.name):
        for path in sorted(package_dir.rglob("*.py")):
            inner = path.relative_to(package_dir)
            tree = ast.parse(path.read_text(), filename=str(path))
            modules.append(Module(package_dir.name, inner, tuple(_imports(tree, package_dir.name, inner))))
    return modules


MODULES = _modules()


def _is_ros(module: str) -> bool:
    """rclpy, rosidl*, a message or service package, ament_index_python or a ``<package>.ros`` module."""
    parts = module.split(".")
    top = parts[0]
    return (top in ("rclpy", "ament_index_python") or top.startswith("rosidl") or top.endswith(("_msgs", "_srvs"))
            or (top in LAYERS and len(parts) > 1 and parts[1] == "ros"))


def test_every_package_of_src_has_its_place_in_the_layers() -> None:
    assert {module.package for module in MODULES} == set(LAYERS)
    assert len(MODULES) > 50, "the source tree was not found"


@pytest.mark.parametrize("module", MODULES, ids=lambda module: module.name)
def test_only_ros_folders_import_ros(module: Module) -> None:
    if module.in_ros_folder:
        return
    allowed_by_name = module.name in IMPORTS_BY_NAME
    found = [f"line {i.line}: {i.module}" for i in module.imports
             if _is_ros(i.module) and not (i.by_name and allowed_by_name)]
    assert not found, f"{module.name} is outside a ros/ folder but imports ROS modules: {found}"


@pytest.mark.parametrize("module", MODULES, ids=lambda module: module.name)
def test_no_package_imports_a_higher_one(module: Module) -> None:
    rank = LAYERS.index(module.package)
    found = [f"line {i.line}: {i.module}" for i in module.imports
             if i.module.split(".")[0] in LAYERS[rank + 1:]]
    assert not found, f"{module.name} imports packages above {module.package}: {found}"


POLICY_MODULES = [m for m in MODULES if m.package == "icl_policy_node" and m.subpackage in POLICY_FORBIDDEN]


@pytest.mark.parametrize("module", POLICY_MODULES, ids=lambda module: module.name)
def test_policy_inference_and_training_stay_below_their_users(module: Module) -> None:
    forbidden = {f"icl_policy_node.{sub}" for sub in POLICY_FORBIDDEN[module.subpackage]}
    found = [f"line {i.line}: {i.module}" for i in module.imports
             if any(i.module == name or i.module.startswith(name + ".") for name in forbidden)]
    assert not found, f"{module.name} imports {found}"


def _module_name(module: Module) -> str:
    """The dotted import name of a source module (a package's ``__init__`` is the package)."""
    parts = [module.package, *module.inner.with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _import_graph() -> dict[str, set[str]]:
    """Source module -> the source modules it imports (``from a import b`` names module ``a.b`` where
    that is a module, else ``a``)."""
    names = {_module_name(module) for module in MODULES}
    graph: dict[str, set[str]] = {}
    for module in MODULES:
        targets = set()
        for imported in module.imports:
            name = imported.module
            while name and name not in names:
                name = name.rpartition(".")[0]
            if name and name != _module_name(module):
                targets.add(name)
        graph[_module_name(module)] = targets
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    components: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for other in sorted(graph.get(node, ())):
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return components


def test_src_has_no_import_cycles() -> None:
    cycles = _cycles(_import_graph())
    assert not cycles, f"import cycles in src/: {cycles}"


def test_the_cycle_check_finds_a_cycle_through_three_modules() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_the_checks_see_lazy_relative_and_by_name_imports() -> None:
    source = ("def f():\n    import rclpy\n    from . import sibling\n    from .. import ros\n"
              "    from ..ros.node import Node\n    importlib.import_module('std_msgs.msg')\n")
    imports = list(_imports(ast.parse(source), "icl_policy_node", Path("core/x.py")))
    assert [(i.module, i.by_name) for i in imports] == [
        ("rclpy", False), ("icl_policy_node.core.sibling", False), ("icl_policy_node.ros", False),
        ("icl_policy_node.ros.node.Node", False), ("std_msgs.msg", True)]
    assert [_is_ros(i.module) for i in imports] == [True, False, True, True, True]
