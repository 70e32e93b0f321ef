"""The folders are the layers (docs/architecture.md): the imports of every module obey them.

core → no ROS, nothing above it; recording, runtime → no ROS; ros → core, recording, runtime,
tmd_plant_sim's pure modules; tools → everything; nothing imports tools.
"""
import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
ROS_MODULES = {"rclpy", "rcl_interfaces", "builtin_interfaces", "lifecycle_msgs", "ament_index_python",
               "rosidl_runtime_py", "rpyutils", "rosgraph_msgs", "rmw"}
PLANT_PURE = ("tmd_plant_sim.plant", "tmd_plant_sim.rig", "tmd_plant_sim.disturbances", "tmd_plant_sim.batch")

# layer of a module → prefixes it must not import
FORBIDDEN = {
    "tmd_control.core": ("ROS", "tmd_control.recording", "tmd_control.runtime", "tmd_control.ros",
                         "tmd_control.tools", "tmd_plant_sim"),
    "tmd_control.recording": ("ROS", "tmd_control.runtime", "tmd_control.ros", "tmd_control.tools", "tmd_plant_sim"),
    "tmd_control.runtime": ("ROS", "tmd_control.recording", "tmd_control.ros", "tmd_control.tools", "tmd_plant_sim"),
    "tmd_control.ros": ("tmd_control.tools", "tmd_plant_sim.node"),
    "tmd_plant_sim.node": ("tmd_control.tools",),
    "tmd_plant_sim": ("ROS", "tmd_control.recording", "tmd_control.ros", "tmd_control.tools", "tmd_plant_sim.node"),
}


def is_ros(name: str) -> bool:
    """A ROS package: rclpy and friends, or any message/service/interface package."""
    top = name.split(".")[0]
    return top in ROS_MODULES or top.endswith(("_msgs", "_srvs", "_interfaces"))


def module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(source: str, module: str, is_package: bool = False) -> list[str]:
    """Every module that ``source`` (the text of ``module``) imports, relative imports resolved."""
    out = []
    package = module.split(".") if is_package else module.split(".")[:-1]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out.append(mod)
            out += [f"{mod}.{a.name}" for a in node.names]  # `from pkg import module`
    return out


def layer_of(module: str) -> str | None:
    """The most specific layer key of FORBIDDEN that ``module`` belongs to."""
    best = None
    for key in FORBIDDEN:
        if module == key or module.startswith(key + "."):
            if best is None or len(key) > len(best):
                best = key
    return best


def violations(module: str, imported: list[str]) -> list[str]:
    layer = layer_of(module)
    if layer is None:
        return []
    found = []
    for name in imported:
        for bad in FORBIDDEN[layer]:
            hit = is_ros(name) if bad == "ROS" else (name == bad or name.startswith(bad + "."))
            if hit and not (name == module or name.startswith(module + ".")):
                found.append(f"{module} imports {name} (layer {layer} must not import {bad})")
    return found


def all_modules():
    for pkg in ("tmd_control", "tmd_plant_sim"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            yield path


def test_every_module_obeys_the_layers():
    problems = []
    for path in all_modules():
        name = module_name(path)
        problems += violations(name, imports_of(path.read_text(), name, path.name == "__init__.py"))
    assert problems == []


def test_nothing_outside_tools_imports_tools():
    problems = []
    for path in all_modules():
        name = module_name(path)
        if name.startswith("tmd_control.tools"):
            continue
        problems += [f"{name} imports {i}" for i in imports_of(path.read_text(), name, path.name == "__init__.py")
                     if i.startswith("tmd_control.tools")]
    assert problems == []


@pytest.mark.parametrize("module, source, expected", [
    # the violation issue 7 found: a node importing a CLI module
    ("tmd_control.ros.controller_node", "from tmd_control.tools.design import design_json",
     "tmd_control.tools.design"),
    ("tmd_control.core.design", "import rclpy", "rclpy"),
    ("tmd_control.core.law", "from ..ros import params", "tmd_control.ros"),
    ("tmd_control.core.law", "from tmd_plant_sim.plant import simulate", "tmd_plant_sim.plant"),
    ("tmd_control.recording.bag", "from sensor_msgs.msg import JointState", "sensor_msgs.msg"),
    ("tmd_control.runtime.rate_loop", "from tmd_control.ros import polling", "tmd_control.ros"),
    ("tmd_plant_sim.rig", "from geometry_msgs.msg import WrenchStamped", "geometry_msgs.msg"),
])
def test_the_checker_finds_a_violation(module, source, expected):
    found = violations(module, imports_of(source, module))
    assert any(f"imports {expected}" in v for v in found), found


def test_the_checker_allows_the_permitted_directions():
    assert violations("tmd_control.ros.controller_node",
                      imports_of("from tmd_control.core import design\nimport rclpy\n"
                                 "from tmd_plant_sim.rig import Rig", "tmd_control.ros.controller_node")) == []
    assert violations("tmd_control.tools.run", imports_of("from tmd_plant_sim.node import main",
                                                          "tmd_control.tools.run")) == []


def project_graph(root: pathlib.Path, packages=("tmd_control", "tmd_plant_sim")) -> dict[str, set[str]]:
    """module → the project modules it imports, every import counted (module level or inside a function,
    under TYPE_CHECKING or not); ``from pkg import name`` counts as pkg.name when that is a module."""
    paths = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            rel = path.relative_to(root).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts.pop()
            paths[".".join(parts)] = path
    graph = {}
    for name, path in paths.items():
        targets = set()
        for imported in imports_of(path.read_text(), name, path.name == "__init__.py"):
            while imported and imported not in paths:  # pkg.module.symbol → pkg.module
                imported = imported.rpartition(".")[0]
            # a package's own __init__ is imported by every submodule: not an edge of the cycle check
            if imported and imported != name and not name.startswith(imported + "."):
                targets.add(imported)
        graph[name] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles of ``graph``: one list of modules per strongly connected component of more than one
    module (Tarjan's algorithm), each sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycle_in_the_tree():
    """No module imports (directly or through others) a module that imports it: the layers' modules form a
    hierarchy, function-level imports included."""
    assert cycles(project_graph(ROOT)) == []


def test_the_cycle_checker_finds_a_deliberate_cycle(tmp_path):
    """A small package whose a → b → c → a cycle hides in a function-level import and a TYPE_CHECKING block."""
    pkg = tmp_path / "tmd_control" / "core"
    pkg.mkdir(parents=True)
    (tmp_path / "tmd_control" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from tmd_control.core.b import g\n")
    (pkg / "b.py").write_text("def g():\n    from tmd_control.core import c\n    return c\n")
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import g\n")
    (pkg / "leaf.py").write_text("import math\n")
    graph = project_graph(tmp_path, ("tmd_control",))
    assert cycles(graph) == [["tmd_control.core.a", "tmd_control.core.b", "tmd_control.core.c"]]
    (pkg / "b.py").write_text("def g():\n    from tmd_control.core import leaf\n    return leaf\n")
    assert cycles(project_graph(tmp_path, ("tmd_control",))) == []
