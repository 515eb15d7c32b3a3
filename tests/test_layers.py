"""The packages form layers: each imports only the layers below it (lazy imports included), so there is no
cycle between packages and a reader can learn them bottom up (``docs/architecture.md``, "Module map")."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "torchrl_bies"

#: bottom to top; a package may import its own layer's ground modules and anything below
LAYERS = [
    {"tasks", "runtime", "checkpoint", "seeding", "validation", "deploy"},
    {"policies"},  # the MLP policy, BC, the SAC actor
    {"agents"},  # SAC (TorchRL losses) on that actor
    {"behavior"},  # behaviour policies, their training and snapshots, the real-env collector
    {"data"},  # datasets generated from behaviours, readers, replay buffers
    {"models"},  # the ensemble trained on data
    {"envs"},  # the S-MDP env on a model
    {"es"},  # searchers and the population problem on the env
    {"trainers"},  # the driver
    {"evaluation"},  # real-env scores, plots, tables (ground floor only)
    {"builders", "__init__"},  # config -> objects
]
RANK = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def _imports(tree):
    """``torchrl_bies.<package>`` names imported anywhere, except under ``if TYPE_CHECKING:``."""
    skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and getattr(node.test, "id", "") ==
            "TYPE_CHECKING" for n in ast.walk(node)}
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        names = [node.module] if isinstance(node, ast.ImportFrom) and node.module else \
            [a.name for a in node.names] if isinstance(node, ast.Import) else []
        yield from (n.split(".")[1] for n in names if n.startswith("torchrl_bies."))


def test_every_package_imports_only_the_layers_below():
    wrong = []
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        here = parts[0]
        assert here in RANK, f"{here} is in no layer: add it to LAYERS"
        for there in _imports(ast.parse(path.read_text())):
            if there != here and RANK[there] >= RANK[here] and RANK[here] > 0:
                wrong.append(f"{path.relative_to(PACKAGE)} imports torchrl_bies.{there}")
            if RANK[here] == 0 and there != here and RANK[there] > 0:
                wrong.append(f"{path.relative_to(PACKAGE)} (ground floor) imports torchrl_bies.{there}")
    assert not wrong, "\n".join(wrong)
