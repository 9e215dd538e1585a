"""The package's layers point down only, and no module imports itself through others.

Every ``import`` and ``from ... import`` in ``src/mmftc`` (at module level and inside
functions alike) is read with ``ast`` and resolved to the module it names.  Each module
has a layer (DESIGN.md §2, docs/architecture.md); an import of a higher layer, or a
circle of imports, fails the test with the files named.
"""

from __future__ import annotations

import ast
from pathlib import Path

import mmftc

SRC = Path(mmftc.__file__).resolve().parent

# lowest first; a module may import its own layer and the ones below
LAYERS: tuple[tuple[str, ...], ...] = (
    ("mmftc._version", "mmftc._jit", "mmftc.errors", "mmftc.atomic", "mmftc.userfiles", "mmftc.params"),
    ("mmftc.vehicle",),
    ("mmftc.faults", "mmftc.sensing"),
    ("mmftc.recognizer",),
    ("mmftc.control",),
    ("mmftc.sim",),
    ("mmftc.report",),
    ("mmftc.studies", "mmftc.calibration", "mmftc.paper", "mmftc.campaign", "mmftc.bench", "mmftc.bench_scaling",
     "mmftc.warmup",
     "mmftc.interop", "mmftc.envs"),
    ("mmftc.cli",),
    ("mmftc",),
)


def _modules() -> dict[str, Path]:
    out = {}
    for p in SRC.rglob("*.py"):
        parts = list(p.relative_to(SRC.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def layer(mod: str) -> int:
    best, best_len = None, -1
    for i, prefixes in enumerate(LAYERS):
        for pre in prefixes:
            if (mod == pre or mod.startswith(pre + ".")) and len(pre) > best_len:
                best, best_len = i, len(pre)
    assert best is not None, f"{mod} has no layer: add it to LAYERS (and to docs/architecture.md)"
    return best


def _resolve(name: str) -> str | None:
    """The project module an imported name stands for (a module, else its package)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def imports_of(mod: str, source: str | None = None) -> set[str]:
    """The project modules ``mod`` imports (``source``: its text, default the file's)."""
    path = MODULES.get(mod, SRC / "__virtual__.py")
    tree = ast.parse(path.read_text() if source is None else source, str(path))
    is_pkg = path.name == "__init__.py"
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                root = ".".join(base + ([node.module] if node.module else []))
            else:
                root = node.module or ""
            names = [f"{root}.{a.name}" for a in node.names]
        else:
            continue
        for n in names:
            if n == "mmftc" or n.startswith("mmftc."):
                r = _resolve(n)
                # "from mmftc.x import y": y is a submodule, or a name defined in mmftc.x
                if r is not None and r != mod:
                    out.add(r)
    return out


GRAPH = {m: imports_of(m) for m in MODULES}


def test_every_module_has_a_layer():
    for m in MODULES:
        layer(m)


def test_no_upward_import():
    bad = [f"{m} (layer {layer(m)}) imports {d} (layer {layer(d)})"
           for m, deps in sorted(GRAPH.items()) for d in sorted(deps) if layer(d) > layer(m)]
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_no_import_circle():
    # Tarjan's strongly connected components; a component of more than one module is a circle
    index, low, stack, on, comps = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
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
                comps.append(sorted(comp))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert not comps, "import circles: " + "; ".join(" <-> ".join(c) for c in comps)


def test_the_checker_sees_lazy_and_relative_imports():
    """The checks can fail: an import of the closed loop inside a function of control/ is read,
    and so are relative imports and names imported from a package."""
    src = ("def f():\n    from mmftc.sim.loop import simulate\n"
           "from . import lqr_mpc\nfrom ..faults import MODES\nfrom mmftc.control import make_controller\n")
    deps = imports_of("mmftc.control.virtual", src)
    assert deps == {"mmftc.sim.loop", "mmftc.control.lqr_mpc", "mmftc.faults", "mmftc.control"}
    assert layer("mmftc.sim.loop") > layer("mmftc.control.virtual")


def private_imports(mod: str, source: str | None = None) -> list[str]:
    """``from X import _name`` of another module's private name (the private modules
    ``mmftc._jit`` and ``mmftc._version`` hold public names)."""
    path = MODULES.get(mod, SRC / "__virtual__.py")
    tree = ast.parse(path.read_text() if source is None else source, str(path))
    return [f"{node.module}.{a.name}" for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("mmftc")
            for a in node.names if a.name.startswith("_") and a.name != "__version__"]


def test_no_module_imports_another_modules_private_names():
    bad = [f"{m} imports {n}" for m in sorted(MODULES) for n in private_imports(m)]
    assert not bad, "private names imported across modules:\n" + "\n".join(bad)
    assert private_imports("mmftc.x", "from mmftc.vehicle.model import _zoh\n") == ["mmftc.vehicle.model._zoh"]
