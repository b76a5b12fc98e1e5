"""The layout the code keeps (DESIGN.md): layers that import one way, no import cycle (imports
inside functions and under TYPE_CHECKING count), and no function or module too long to read."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("twin_core", "service", "clients")
MAX_FUNCTION_LINES = 80
MAX_MODULE_LINES = 600
#: the clients that use twin_core as their physics (the simulated vessel and the fleet that sails it)
CLIENTS_ON_THE_CORE = {"clients.simulated_vessel", "clients.fleet"}


def module_files() -> dict[str, Path]:
    """Every module of the packages by its dotted name (a package by its own name)."""
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = module_files()


def _resolve(name: str) -> str | None:
    """The project module an imported name lives in (``twin_core.nmpc.NMPC`` -> ``twin_core.nmpc``)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imported(module: str, path: Path) -> Iterator[str]:
    is_package = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            for alias in node.names:
                yield f"{source}.{alias.name}"


def import_graph() -> dict[str, set[str]]:
    """module -> the project modules it imports, anywhere in its body."""
    graph = {}
    for module, path in MODULES.items():
        deps = {r for name in _imported(module, path) if (r := _resolve(name)) is not None}
        graph[module] = deps - {module}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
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


def test_the_cycle_finder_finds_a_cycle():
    """The checker itself: a -> b -> c -> a is one cycle, d on its own none."""
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle():
    assert cycles(import_graph()) == []


def test_layers_import_one_way():
    """twin_core imports neither service nor clients; service does not import clients; clients
    speak HTTP, and only the simulated vessel (and its fleet) use twin_core as their physics."""
    allowed = {
        "twin_core": lambda module, target: target == "twin_core",
        "service": lambda module, target: target in ("service", "twin_core"),
        "clients": lambda module, target: (
            target == "clients" or (target == "twin_core" and module in CLIENTS_ON_THE_CORE)
        ),
    }
    wrong = [
        (module, dep)
        for module, deps in import_graph().items()
        for dep in deps
        if not allowed[module.split(".")[0]](module, dep.split(".")[0])
    ]
    assert wrong == []


#: the service's parts, lowest first: each may import the parts below it, never one above; the
#: modules at the service's root (app, cli, settings) compose them, and every part may read settings
SERVICE_PARTS = ("service.store", "service.views", "service.compute", "service.api")
SERVICE_ROOT = {"service", "service.app", "service.cli", "service.settings"}


def _service_part(module: str) -> str:
    """``service.store.tables`` -> ``service.store``; a root module is itself."""
    return module if module in SERVICE_ROOT else ".".join(module.split(".")[:2])


def test_every_service_module_is_in_a_part_or_at_the_root():
    """No module of the service outside its four parts but the composition at its root."""
    stray = [m for m in MODULES if m.startswith("service") and _service_part(m) not in (*SERVICE_PARTS, *SERVICE_ROOT)]
    assert stray == []


def upward_imports(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """The imports of the service that run upward: from a part to one above it, from a part to the
    root's app or cli, and any import of the service by settings."""
    rank = {part: i for i, part in enumerate(SERVICE_PARTS)}
    upward = []
    for module, deps in graph.items():
        if not module.startswith("service"):
            continue
        here = _service_part(module)
        for dep in deps:
            if not dep.startswith("service"):
                continue
            there = _service_part(dep)
            above = here in rank and (there in ("service.app", "service.cli") or rank.get(there, -1) > rank[here])
            if above or here == "service.settings":
                upward.append((module, dep))
    return upward


def test_service_parts_import_downward():
    """store <- views <- compute <- api: the store imports no other part, the views only the store,
    the compute the store and the views; only the root (app, cli) imports the API; the parts read
    settings, and settings imports nothing of the service."""
    assert upward_imports(import_graph()) == []


def test_the_part_checker_sees_an_upward_import():
    """The checker itself: the parts are found; a store module importing the API, views importing
    the compute, and settings importing a part run upward; the API importing the store does not."""
    assert {_service_part(m) for m in MODULES if m.startswith("service.")} >= set(SERVICE_PARTS)
    graph = {
        "service.store.tables": {"service.api.deps", "service.settings"},
        "service.views.twin": {"service.compute.jobs", "service.store.records"},
        "service.settings": {"service.compute.faults"},
        "service.api.deps": {"service.store.tables", "service.views.twin", "service.compute.worker"},
    }
    assert upward_imports(graph) == [
        ("service.store.tables", "service.api.deps"),
        ("service.views.twin", "service.compute.jobs"),
        ("service.settings", "service.compute.faults"),
    ]


def test_no_function_or_module_too_long():
    long_functions, long_modules = [], []
    for module, path in MODULES.items():
        text = path.read_text()
        if len(text.splitlines()) > MAX_MODULE_LINES:
            long_modules.append((module, len(text.splitlines())))
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                assert node.end_lineno is not None
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long_functions.append((f"{module}.{node.name}", lines))
    assert long_modules == [] and long_functions == []


@pytest.mark.parametrize("package", PACKAGES)
def test_every_package_is_found(package):
    """The walk above sees the packages (an empty walk would pass every check)."""
    assert sum(m.split(".")[0] == package for m in MODULES) >= 5
