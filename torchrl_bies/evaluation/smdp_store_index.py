"""The model store's index, ``<store>/README.md``: one table row per stored S-MDP (folder, dataset, seed,
holdout MSE with its training budget, machine), written from the S-MDP's training report when
``examples/sweep.py --smdp-store DIR`` stores it, and read to tell whether a stored S-MDP is listed.

Example:
    >>> import pathlib, tempfile
    >>> store = pathlib.Path(tempfile.mkdtemp())
    >>> listed_in_store(store, "torchrl_bies__hopper__random-v0-seed0-0123456789abcdef")
    False
    >>> list_in_store(store, {"model": "torchrl_bies__hopper__random-v0-seed0-0123456789abcdef"}, "hopper-random", 0)
    True
    >>> listed_in_store(store, "torchrl_bies__hopper__random-v0-seed0-0123456789abcdef")
    True
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["list_in_store", "listed_in_store", "STORE_INDEX_HEADER"]

#: the index's table head
STORE_INDEX_HEADER = ("| folder | dataset | seed | holdout MSE (per member) | machine |\n"
                      "|---|---|---:|---|---|\n")


def listed_in_store(store: str | Path, name: str) -> bool:
    """Whether the store's index, ``<store>/README.md``, has a row naming the S-MDP folder ``name``."""
    index = Path(store) / "README.md"
    return index.is_file() and f"`{name}`" in index.read_text()


def list_in_store(store: str | Path, report: dict, task: str, seed: int, report_path: str | None = None) -> bool:
    """Adds the row of the S-MDP that training ``report`` (``examples/train_smdp.py``'s) describes to the
    store's index, ``<store>/README.md`` (its table of folder, dataset, seed, holdout MSE, machine; the
    table is started if the file has none). Returns False, writing nothing, when a row already names it.

    Example:
        >>> import pathlib, tempfile
        >>> store = pathlib.Path(tempfile.mkdtemp())
        >>> report = {"model": "torchrl_bies__hopper__random-v0-seed0-0123456789abcdef", "holdout_mse": [0.0021, 0.0017],
        ...           "epochs": 40, "train_wall_s": 812.4, "threads": 1, "machine": "AMD EPYC, torch AVX2"}
        >>> list_in_store(store, report, "hopper-random", 0, "docs/smdp/hopper-random-seed0.json")
        True
        >>> print((store / "README.md").read_text().splitlines()[-1])
        | `torchrl_bies__hopper__random-v0-seed0-0123456789abcdef` | hopper-random | 0 | 0.0017–0.0021 (`docs/smdp/hopper-random-seed0.json`; 40 epochs, 812 s, 1 thread) | AMD EPYC, torch AVX2 |
        >>> list_in_store(store, report, "hopper-random", 0)  # listed already
        False
        >>> resumed = {**report, "model": "torchrl_bies__hopper__random-v0-seed1-0123456789abcdef", "train_wall_s": 900.5,
        ...            "train_pieces": [{"epochs": [1, 10], "threads": 1, "seconds": 300.0},
        ...                             {"epochs": [11, 40], "threads": 2, "seconds": 600.0}]}
        >>> list_in_store(store, resumed, "hopper-random", 1)  # killed after epoch 10, resumed at 2 threads
        True
        >>> print((store / "README.md").read_text().splitlines()[-1])
        | `torchrl_bies__hopper__random-v0-seed1-0123456789abcdef` | hopper-random | 1 | 0.0017–0.0021 (40 epochs, 900 s: epochs 1–10 at 1 thread (300 s), epochs 11–40 at 2 threads (600 s)) | AMD EPYC, torch AVX2 |
    """
    index, name = Path(store) / "README.md", report["model"]
    if listed_in_store(store, name):
        return False
    text = index.read_text() if index.is_file() else ""
    mse = [float(x) for x in report.get("holdout_mse") or []]
    trained = not report.get("cache_hit")  # seconds only of a training this report ran
    epochs, pieces = report.get("epochs"), report.get("train_pieces") or []
    seconds = report.get("train_wall_s", report.get("smdp_s")) if trained else None  # summed over resumes
    if pieces:  # the training's own counts, stored with the ensemble (so a cache hit's too)
        threads = pieces[0]["threads"] if len(pieces) == 1 else None
    else:  # an older report: its process's count, which on a cache hit is the loader's
        threads = report.get("threads") if trained else None
    training = ", ".join(fact for fact in (epochs is not None and f"{epochs} epochs", seconds is not None and
                                           f"{seconds:.0f} s", threads is not None and _threads(threads)) if fact)
    if len(pieces) > 1:  # resumed at another thread count: how each piece ran, not only the last process
        training = (training + ": " if training else "") + ", ".join(_piece(p, trained) for p in pieces)
    notes = "; ".join(part for part in (report_path and f"`{report_path}`", training) if part)
    quality = (f"{min(mse):.3g}–{max(mse):.3g}" if mse else "–") + (f" ({notes})" if notes else "")
    row = f"| `{name}` | {task} | {seed} | {quality} | {report.get('machine', 'not recorded')} |\n"
    if STORE_INDEX_HEADER.splitlines()[0] not in text:
        text = (text.rstrip("\n") + "\n\n" if text.strip() else "") + STORE_INDEX_HEADER
    index.parent.mkdir(parents=True, exist_ok=True)
    index.write_text(text + ("" if text.endswith("\n") else "\n") + row)
    return True


def _threads(n: int) -> str:
    return f"{n} thread{'s' if n != 1 else ''}"


def _piece(piece: dict, trained: bool) -> str:
    (first, last), threads, seconds = piece["epochs"], piece["threads"], piece["seconds"]
    return (f"epoch {first}" if first == last else f"epochs {first}–{last}") + " at " + \
        (_threads(threads) if threads is not None else "a thread count not recorded") + \
        (f" ({seconds:.0f} s)" if trained and seconds is not None else "")
