"""The packages form layers: each imports only the layers below it (lazy imports included), so there is no
cycle between packages and a reader can learn them bottom up (``docs/architecture.md``, "Module map"); and no
two modules import each other, directly or round a longer circle, not even inside one package."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "torchrl_bies"

#: bottom to top; a package may import its own layer's ground modules and anything below
LAYERS = [
    {"mkl_dispatch"},  # runs before torch is imported (by the package's first line): imports nothing of ours
    {"tasks", "runtime", "checkpoint", "digests", "seeding", "validation", "deploy", "sweep", "config", "loggers"},
    {"policies"},  # the MLP policy, BC, the SAC actor
    {"agents"},  # SAC (TorchRL losses) on that actor
    {"behavior"},  # behaviour policies, their training and snapshots, the real-env collector
    {"data"},  # datasets generated from behaviours, readers, replay buffers, where data and model stores are
    {"models"},  # the ensemble trained on data, its cache
    {"envs"},  # the S-MDP env on a model
    {"es"},  # searchers and the population problem on the env
    {"trainers"},  # the driver
    {"evaluation"},  # real-env scores, plots, tables, the model store's index (ground floor only)
    {"run_identity"},  # a run's directory tag, resume key, group (from the config; the models' training keys)
    {"builders", "refusals"},  # config -> objects; what the scripts refuse
    {"experiment"},  # an experiment's S-MDP in one call, from names
    {"__init__"},  # the package's names for users
]
RANK = {name: i for i, layer in enumerate(LAYERS) for name in layer}
GROUND = RANK["runtime"]  # the ground floor: its modules import only what lies below it


def _module_name(path: Path, package: Path = PACKAGE) -> str:
    """``torchrl_bies.models.cache`` of ``models/cache.py``; a package's ``__init__.py`` is the package."""
    parts = ("torchrl_bies", *path.relative_to(package).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(tree, module: str, is_package: bool = False, modules=frozenset()):
    """The ``torchrl_bies`` modules a file imports anywhere, function bodies included (``import torchrl_bies.x``,
    ``from torchrl_bies.x import y``, relative imports), except under ``if TYPE_CHECKING:``. ``from p import y``
    is module ``p.y`` when that is one of ``modules``, else ``p``."""
    skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and getattr(node.test, "id", "") ==
            "TYPE_CHECKING" for n in ast.walk(node)}
    here = module.split(".") if is_package else module.split(".")[:-1]  # the package relative imports start in
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(here[: len(here) - node.level + 1] + ([node.module] if node.module else [])) \
                if node.level else node.module or ""
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        yield from (name for name in names if name == "torchrl_bies" or name.startswith("torchrl_bies."))


def _package_of(module: str) -> str:
    """The layer name of a module: ``models`` of ``torchrl_bies.models.cache``, ``__init__`` of the root."""
    return module.split(".")[1] if "." in module else "__init__"


def _graph(sources: dict[str, tuple[str, bool]]) -> dict[str, set[str]]:
    """Module -> the package modules it imports, from ``{module: (source, is_package)}``."""
    modules = frozenset(sources)
    return {m: {t for t in _imports(ast.parse(src), m, is_pkg, modules) if t in modules and t != m}
            for m, (src, is_pkg) in sources.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One circle ``[a, b, ..., a]`` through each strongly connected group of more than one module (Tarjan)."""
    index, low, stack, on_stack, groups = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = set()
            while not group or w != v:
                w = stack.pop()
                on_stack.discard(w)
                group.add(w)
            if len(group) > 1:
                groups.append(group)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(_shortest_circle(graph, group) for group in groups)


def _shortest_circle(graph: dict[str, set[str]], group: set[str]) -> list[str]:
    """The shortest way inside ``group`` from its first module back to it (breadth first)."""
    start = min(group)
    ways, frontier = {start: [start]}, [start]
    while True:
        following = []
        for v in frontier:
            for w in sorted(graph[v] & group):
                if w == start:
                    return ways[v] + [start]
                if w not in ways:
                    ways[w] = ways[v] + [w]
                    following.append(w)
        frontier = following


def _sources() -> dict[str, tuple[str, bool]]:
    return {_module_name(p): (p.read_text(), p.name == "__init__.py") for p in PACKAGE.rglob("*.py")}


def test_every_package_imports_only_the_layers_below():
    wrong = []
    for module, targets in _graph(_sources()).items():
        here = _package_of(module)
        assert here in RANK, f"{here} is in no layer: add it to LAYERS"
        for there in sorted({_package_of(t) for t in targets} - {here}):
            assert there in RANK, f"{there} is in no layer: add it to LAYERS"
            if RANK[here] in (GROUND, RANK["evaluation"]) and RANK[there] >= GROUND + (RANK[here] != GROUND):
                # the ground floor imports only what lies below it; evaluation the ground floor and below
                wrong.append(f"{module} imports torchrl_bies.{there} (ground floor only)")
            elif RANK[there] >= RANK[here]:
                wrong.append(f"{module} imports torchrl_bies.{there}")
    assert not wrong, "\n".join(wrong)


def test_no_modules_import_each_other_in_a_circle():
    """Also inside a package, and through lazy imports: a circle means neither module can be read, tested or
    moved without the other (and an import order that works only by luck)."""
    circles = _cycles(_graph(_sources()))
    assert not circles, "import circles:\n" + "\n".join(" -> ".join(c) for c in circles)


def test_the_layer_check_sees_every_import_form():
    """A check that cannot fail is no check: each import form is recognised."""
    code = "import torchrl_bies.envs\nfrom torchrl_bies import es\nfrom ..trainers import loop\nfrom . import mlp\n" \
           "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from torchrl_bies.data import OfflineData\n"
    modules = {"torchrl_bies.envs", "torchrl_bies.es", "torchrl_bies.trainers.loop", "torchrl_bies.policies.mlp"}
    found = list(_imports(ast.parse(code), "torchrl_bies.policies.bc", modules=modules))
    assert found == ["torchrl_bies.envs", "torchrl_bies.es", "torchrl_bies.trainers.loop",
                     "torchrl_bies.policies.mlp"], found
    assert [_package_of(m) for m in found] == ["envs", "es", "trainers", "policies"]
    assert list(_imports(ast.parse("from . import cache"), "torchrl_bies.models", is_package=True,
                         modules={"torchrl_bies.models.cache"})) == ["torchrl_bies.models.cache"]
    assert list(_imports(ast.parse("from torchrl_bies.models import fit_or_load_ensemble"), "torchrl_bies.envs.x",
                         modules={"torchrl_bies.models", "torchrl_bies.models.cache"})) == ["torchrl_bies.models"]


def test_the_circle_check_finds_a_lazy_circle_inside_a_package():
    """The circle GaussianEnsemble.fit made: a function-level import back into the module that imports it."""
    sources = {
        "torchrl_bies.models": ("from torchrl_bies.models.cache import fit\n", True),
        "torchrl_bies.models.ensemble": ("def fit():\n    from torchrl_bies.models.cache import fit_or_load\n", False),
        "torchrl_bies.models.trainer": ("from .ensemble import GaussianEnsemble\n", False),
        "torchrl_bies.models.cache": ("from .ensemble import GaussianEnsemble\nfrom . import trainer\n", False),
        "torchrl_bies.envs.factory": ("def f():\n    from torchrl_bies.builders import g\n", False),
        "torchrl_bies.builders": ("def g():\n    from torchrl_bies.envs.factory import f\n", False),
    }
    assert _cycles(_graph(sources)) == [
        ["torchrl_bies.builders", "torchrl_bies.envs.factory", "torchrl_bies.builders"],
        ["torchrl_bies.models.cache", "torchrl_bies.models.ensemble", "torchrl_bies.models.cache"]]
    del sources["torchrl_bies.builders"]
    sources["torchrl_bies.models.ensemble"] = ("import math\n", False)
    assert _cycles(_graph(sources)) == []
