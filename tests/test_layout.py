"""The package's layering, read from the source with `ast`: no import circles between modules, and imports
point down the layers of the paper's Fig. 1 (foundation → control, worlds, sensors → the robot → plants →
faults, the robot's API, figures → experiments → calibration → commands). The imports that still run
against the layering are listed in `KNOWN_UPWARD`: a new one fails, and an entry that is gone must leave
the list (it only shrinks). No function is longer than 80 lines but those in `KNOWN_LONG` (same rule)."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "twin"

LAYERS: dict[str, int] = {
    # foundation: errors, validation, typed values, parameters, logs
    "twin.errors": 0,
    "twin._validate": 0,
    "twin.schema": 0,
    "twin.types": 0,
    "twin.version": 0,
    "twin.serialize": 0,
    "twin.interrupts": 0,
    "twin.progress": 0,
    "twin.live_target": 0,
    "twin.params": 1,
    "twin.kinematics": 1,
    "twin.estimation": 1,
    "twin.estimation.injected": 1,
    "twin.runlog": 1,
    "twin.planning.references": 1,
    "twin.faults.kinds": 1,
    "twin.faults.thresholds": 1,
    "twin.energy": 1,
    "twin.control.pid": 1,
    # the layers of Fig. 1 that need no robot: MPC, worlds, sensor models
    "twin.control": 2,
    "twin.worlds": 2,
    "twin.robot.sensors": 2,
    "twin.estimation.markers": 2,
    # the robot (physics, its instances, its camera and URDF) and what plans or avoids around it
    "twin.robot": 3,
    "twin.robot.sim": 3,
    "twin.robot.fleet": 3,
    "twin.robot.camera": 3,
    "twin.robot.urdf": 3,
    "twin.estimation.follow": 3,
    "twin.estimation.fusion": 3,
    "twin.planning": 3,
    "twin.avoidance": 3,
    "twin.robot.plants": 4,
    # beside the loop: fault diagnosis and tolerance, the robot's REST API, figures and recordings
    "twin.faults": 5,
    "twin.hardware": 5,
    "twin.viz": 5,
    "twin.experiments": 6,
    "twin.calibration": 7,
    "twin.commands": 8,
    "twin.cli": 8,
    "twin": 9,
}
"""Layer of each package or module (the longest matching name decides); an import may only point to the
same layer or a lower one."""

KNOWN_UPWARD = {
    # (importer, imported): to go with the house moves (the item 7)
    ("twin.commands.doctor", "twin"),  # the package's location, twin.__file__, for the render check's child
}


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    name = ".".join(parts)
    return name.removesuffix(".__init__")


MODULES = {_module(p): p for p in PACKAGE.rglob("*.py")}


def _imports(path: Path) -> dict[str, bool]:
    """The package's modules ``path`` imports (``if TYPE_CHECKING:`` blocks left out), each with True
    when every import of it is inside a function (made when called, not when ``path`` loads)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    typing_only = {
        id(n)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
        for n in ast.walk(node)
    }
    in_function = {
        id(n)
        for node in ast.walk(tree)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
        for n in ast.walk(node)
    }
    out: dict[str, bool] = {}
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("twin"):
            subs = {f"{node.module}.{a.name}" for a in node.names} & MODULES.keys()
            names = subs or {node.module}
        elif isinstance(node, ast.Import):
            names = {a.name for a in node.names if a.name.startswith("twin")}
        else:
            continue
        for m in names & MODULES.keys():
            out[m] = out.get(m, True) and id(node) in in_function
    return out


IMPORTS = {m: _imports(p) for m, p in MODULES.items()}
EDGES = {m: set(i) - {m} for m, i in IMPORTS.items()}


def _package(module: str) -> str:
    return (
        module.rsplit(".", 1)[0]
        if module in MODULES and not MODULES[module].name == "__init__.py"
        else module
    )


def _circle_edges() -> dict[str, set[str]]:
    """The edges a circle is made of: every import, except one inside a function between two modules of
    the same package (a package's own dispatch, e.g. `twin.worlds.world.load_world` to its clutter
    generator; it cannot fail at import time and does not cross a layer)."""
    return {
        a: {b for b in bs if not (IMPORTS[a][b] and _package(a) == _package(b))} for a, bs in EDGES.items()
    }


def layer(module: str) -> int:
    parts = module.split(".")
    for k in range(len(parts), 0, -1):
        name = ".".join(parts[:k])
        if name in LAYERS:
            return LAYERS[name]
    raise AssertionError(f"module {module} has no layer in LAYERS")


def _cycles() -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    edges = _circle_edges()

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(MODULES):
        if v not in index:
            visit(v)
    return out


def test_the_import_graph_is_read():
    # the parse sees the imports it must (a test that parsed nothing would pass everything)
    assert "twin.robot.sim" in EDGES["twin.robot.fleet"]
    assert "twin.experiments.loop" in EDGES["twin.experiments.team"]
    assert "twin.worlds.scene" in EDGES["twin.robot.sim"]  # a lazy import inside a function counts
    assert len(MODULES) > 80


def test_no_import_circles():
    assert _cycles() == []


def test_imports_point_down_the_layers():
    upward = {
        (a, b) for a, bs in EDGES.items() for b in bs if layer(b) > layer(a) and not b.startswith(a + ".")
    }
    new = sorted(upward - KNOWN_UPWARD)
    assert not new, f"imports against the layering (importer, imported): {new}"
    gone = sorted(KNOWN_UPWARD - upward)
    assert not gone, f"fixed, remove from KNOWN_UPWARD: {gone}"


def test_every_module_has_a_layer():
    for m in MODULES:
        layer(m)


MAX_FUNCTION_LINES = 80
"""Longest function in twin/ in lines, its docstring included (``end_lineno - lineno + 1``)."""

KNOWN_LONG: set[tuple[str, str]] = set()
"""(file under twin/, qualified name) of functions allowed over the limit: none (the list only shrinks)."""


def _function_lengths(source: str) -> dict[str, int]:
    """Every function and method of ``source`` (nested ones too) by qualified name: its length in lines."""
    out: dict[str, int] = {}

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out[prefix + child.name] = child.end_lineno - child.lineno + 1
                visit(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return out


def test_no_function_is_longer_than_80_lines():
    lengths = {
        (p.relative_to(PACKAGE).as_posix(), name): n
        for p in PACKAGE.rglob("*.py")
        for name, n in _function_lengths(p.read_text(encoding="utf-8")).items()
    }
    # the measure sees what it must: methods, nested functions, a decorated one from its `def`
    sample = "class A:\n    def f(self):\n        def g():\n            pass\n\n        return g\n"
    sample += "\n\n@x\ndef h(): ...\n"
    assert _function_lengths(sample) == {"A.f": 5, "A.f.g": 2, "h": 1}
    assert len(lengths) > 500
    long = {k for k, n in lengths.items() if n > MAX_FUNCTION_LINES}
    new = sorted((f"{f} {name}", lengths[f, name]) for f, name in long - KNOWN_LONG)
    assert not new, f"functions over {MAX_FUNCTION_LINES} lines (file, lines): {new}"
    gone = sorted(KNOWN_LONG - long)
    assert not gone, f"no longer over {MAX_FUNCTION_LINES} lines, remove from KNOWN_LONG: {gone}"
