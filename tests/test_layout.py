"""The package's layout, read from its source: imports run down the stages and never in a
circle, the dataset's format is read in one module, and no file outgrows a sitting."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "rgm_jax"

# Each unit of the package and its floor: a module may import its own unit's modules and any
# unit on a lower floor, never one on its own floor or above. The stages of the pipeline
# (data, train, evaluate) stand on the rooms (geometry, models, planner) and the ground floor.
FLOORS = {
    "rgm_jax.io_utils": 0, "rgm_jax.machine": 0, "rgm_jax.timing": 0, "rgm_jax.viz": 0,
    "rgm_jax.geometry": 1, "rgm_jax.models": 1,
    "rgm_jax.encodings": 2, "rgm_jax.planner": 2,
    "rgm_jax.data": 3,
    "rgm_jax.train": 4,
    "rgm_jax.evaluate": 5,
    "rgm_jax.demo": 6, "rgm_jax.cli": 7, "rgm_jax": 8,
}
FRONT_DOOR = {"plan", "plan_batch"}  # the planner's checked entry points, for users


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        parts = p.relative_to(PKG.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


MODULES = _modules()


def _unit(mod: str) -> str:
    """The unit of ``FLOORS`` that ``mod`` belongs to (KeyError: none; a new top-level module
    needs its floor written down, it does not fall to the package's)."""
    m = mod
    while m not in FLOORS or (m == "rgm_jax" and mod != "rgm_jax"):
        if "." not in m:
            raise KeyError(mod)
        m = m.rpartition(".")[0]
    return m


def imports(mod: str, src: str | None = None) -> list[tuple[str, set[str], int]]:
    """The package modules ``mod`` imports anywhere in its source (function bodies included):
    (module, names taken from it, line). ``from P import name`` counts as importing P.name
    where that is a module, else P."""
    tree = ast.parse(MODULES[mod].read_text() if src is None else src)
    out = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            out += [(a.name, set(), n.lineno) for a in n.names if a.name.startswith("rgm_jax")]
        elif isinstance(n, ast.ImportFrom) and n.module and n.module.startswith("rgm_jax"):
            for a in n.names:
                sub = f"{n.module}.{a.name}"
                out.append((sub, set(), n.lineno) if sub in MODULES
                           else (n.module, {a.name}, n.lineno))
    return out


def violations(mod: str, src: str | None = None) -> list[str]:
    """What in ``mod``'s imports runs against the layout (empty: nothing)."""
    unit, bad = _unit(mod), []
    for dep, names, line in imports(mod, src):
        if dep not in MODULES:
            bad.append(f"{mod}:{line} imports {dep}, which is not a module of the package")
            continue
        du = _unit(dep)
        if du == unit:
            # inside a unit, a module stands on its siblings, never on the unit's front door
            if dep == unit and mod != unit and MODULES[unit].name == "__init__.py":
                bad.append(f"{mod}:{line} imports its own unit's __init__ ({dep}: {names})")
        elif FLOORS[du] >= FLOORS[unit]:
            bad.append(f"{mod}:{line} imports {dep} (floor {FLOORS[du]}) from floor "
                       f"{FLOORS[unit]}")
        if unit == "rgm_jax.data" and du == "rgm_jax.planner" and names & FRONT_DOOR:
            bad.append(f"{mod}:{line} takes the planner's front door ({names & FRONT_DOOR})")
    return bad


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _graph() -> dict[str, set[str]]:
    # a package's __init__ re-exports its submodules: that edge is the export, not a use
    return {m: {d for d, _, _ in imports(m) if d in MODULES and not d.startswith(m + ".")}
            for m in MODULES}


def test_no_import_runs_upward():
    assert [v for m in MODULES for v in violations(m)] == []


def test_no_import_runs_in_a_circle():
    assert cycles(_graph()) == []


def test_the_checks_catch_what_they_guard():
    # an upward import, a sideways one, a room's own front door, the planner's front door from
    # the data stage: each is caught; the module's own imports are not
    assert violations("rgm_jax.data.builder") == []
    for mod, line in [("rgm_jax.data.builder", "from rgm_jax.train import infer"),
                      ("rgm_jax.planner.rrt", "from rgm_jax import encodings"),
                      ("rgm_jax.planner.rrt", "from rgm_jax.planner import plan_batch"),
                      ("rgm_jax.data.ground_truth", "from rgm_jax.planner import plan_batch"),
                      ("rgm_jax.geometry.exact", "import rgm_jax.data.maps")]:
        src = MODULES[mod].read_text() + f"\n\ndef _f():\n    {line}\n"
        assert violations(mod, src), (mod, line)
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_every_module_has_a_floor():
    assert all(_unit(m) in FLOORS for m in MODULES)
    assert set(FLOORS) <= set(MODULES)  # no floor for a module that is gone
    for outside in ("elsewhere", "rgm_jax.new_module"):
        with pytest.raises(KeyError):
            _unit(outside)


def _string_constants(path: Path) -> set[str]:
    return {n.value for n in ast.walk(ast.parse(path.read_text()))
            if isinstance(n, ast.Constant) and isinstance(n.value, str)}


def test_the_dataset_format_is_read_in_one_module():
    """Only ``data/dataset.py`` names the manifest: the package's other modules and the
    experiments hold a ``Dataset``."""
    root = PKG.parent
    files = sorted(PKG.rglob("*.py")) + sorted((root / "experiments").rglob("*.py"))
    naming = [str(p.relative_to(root)) for p in files if "manifest.json" in _string_constants(p)]
    assert naming == ["rgm_jax/data/dataset.py"]


def test_no_file_of_the_package_is_over_500_lines():
    long = {str(p.relative_to(PKG)): n for p in PKG.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 500}
    assert long == {}


EXPERIMENTS = PKG.parent / "experiments"


def _experiment_graph() -> tuple[dict[str, set[str]], list[str]]:
    """The experiments' imports of each other (scripts put ``experiments/`` on the path, so a
    script is imported by its path from there), and every private name one takes from another
    (``from x import _y`` or ``x._y``)."""
    mods = {".".join(p.relative_to(EXPERIMENTS).with_suffix("").parts).removesuffix(".__init__"): p
            for p in EXPERIMENTS.rglob("*.py")}
    graph, private = {m: set() for m in mods}, []
    for m, p in mods.items():
        pkg = m if p.name == "__init__.py" else m.rpartition(".")[0]
        tree = ast.parse(p.read_text())
        alias = {}  # local name -> experiments module
        for n in ast.walk(tree):
            if isinstance(n, ast.ImportFrom):
                base = n.module or ""
                if n.level:
                    base = ".".join([*pkg.split(".")[: len(pkg.split(".")) - n.level + 1], base]
                                    ).strip(".")
                for a in n.names:
                    target = f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base
                    if target in mods:
                        graph[m].add(target)
                        alias[a.asname or a.name] = target
                        if target == base and a.name.startswith("_"):
                            private.append(f"{m} takes {base}.{a.name}")
            elif isinstance(n, ast.Import):
                for a in n.names:
                    if a.name in mods:
                        graph[m].add(a.name)
                        alias[a.asname or a.name] = a.name
        for n in ast.walk(tree):
            if (isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
                    and n.value.id in alias and n.attr.startswith("_")
                    and not n.attr.startswith("__")):
                private.append(f"{m} takes {alias[n.value.id]}.{n.attr}")
    return {m: d - {m} for m, d in graph.items()}, private


def test_the_experiments_import_each_other_without_a_circle_or_a_private_name():
    graph, private = _experiment_graph()
    assert graph["model_bench.bench_model"] >= {"model_bench.harness"}  # the graph is read
    assert cycles(graph) == [] and private == []
