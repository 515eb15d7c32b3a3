"""The packages form layers: each imports only the layers below it (lazy imports included), so there is no
cycle between packages and a reader can learn them bottom up (``docs/architecture.md``, "Module map")."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "torchrl_bies"

#: bottom to top; a package may import its own layer's ground modules and anything below
LAYERS = [
    {"tasks", "runtime", "checkpoint", "digests", "seeding", "validation", "deploy", "sweep"},
    {"policies"},  # the MLP policy, BC, the SAC actor
    {"agents"},  # SAC (TorchRL losses) on that actor
    {"behavior"},  # behaviour policies, their training and snapshots, the real-env collector
    {"data"},  # datasets generated from behaviours, readers, replay buffers
    {"models"},  # the ensemble trained on data
    {"envs"},  # the S-MDP env on a model
    {"es"},  # searchers and the population problem on the env
    {"trainers"},  # the driver
    {"evaluation"},  # real-env scores, plots, tables (ground floor only)
    {"builders", "refusals", "__init__"},  # config -> objects; what the scripts refuse
]
RANK = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def _imports(tree, parts):
    """The ``torchrl_bies`` modules a file imports anywhere (``import torchrl_bies.x``, ``from torchrl_bies import x``,
    relative imports), as top-level names, except under ``if TYPE_CHECKING:``."""
    skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and getattr(node.test, "id", "") ==
            "TYPE_CHECKING" for n in ast.walk(node)}
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the file's package
                base = ["torchrl_bies", *parts[:-1]][: len(parts) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names = [module] if module != "torchrl_bies" else [f"torchrl_bies.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            if name == "torchrl_bies":
                yield "__init__"
            elif name.startswith("torchrl_bies."):
                yield name.split(".")[1]


def test_every_package_imports_only_the_layers_below():
    wrong = []
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        here = parts[0]
        assert here in RANK, f"{here} is in no layer: add it to LAYERS"
        for there in _imports(ast.parse(path.read_text()), parts):
            if there == here:
                continue
            if RANK[here] in (0, RANK["evaluation"]) and RANK[there] > 0:  # these import the ground floor only
                wrong.append(f"{path.relative_to(PACKAGE)} imports torchrl_bies.{there} (ground floor only)")
            elif RANK[there] >= RANK[here]:
                wrong.append(f"{path.relative_to(PACKAGE)} imports torchrl_bies.{there}")
    assert not wrong, "\n".join(wrong)


def test_the_layer_check_sees_every_import_form():
    """A check that cannot fail is no check: each import form is recognised."""
    code = "import torchrl_bies.envs\nfrom torchrl_bies import es\nfrom ..trainers import loop\nfrom . import mlp\n" \
           "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from torchrl_bies.data import OfflineData\n"
    found = list(_imports(ast.parse(code), ("policies", "bc")))
    assert found == ["envs", "es", "trainers", "policies"], found
