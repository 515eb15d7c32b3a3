"""Content digests (SHA-256) written when a file is built and checked when it is read back.

Three things are checked this way: the memory-mapped replay buffer of a dataset (one digest per array
file, :mod:`torchrl_bies.data.offline`), a saved S-MDP ensemble (a digest over its tensors, configs and
report, inside the file: :mod:`torchrl_bies.models.cache`), and a read-only model store such as the
checkout's ``artifacts/smdp``, whose ``MANIFEST.sha256`` lists every file it ships (``sha256sum``'s
format, so ``cd artifacts/smdp && sha256sum -c MANIFEST.sha256`` checks it too).

A digest kept beside the data tells a damaged or edited file from the one that was written; it is no
signature (whoever can rewrite the file can rewrite its digest). What keeps a crafted file from running
code is that nothing the project reads back is unpickled beyond ``torch.load(weights_only=True)``.

Hashing costs about a second per GB (SHA-256 with the CPU's SHA extensions): 0.15 s for a 1M-row hopper
buffer (117 MB), a few milliseconds for an ensemble.

Example:
    >>> import tempfile, pathlib
    >>> store = pathlib.Path(tempfile.mkdtemp())
    >>> (store / "m").mkdir(); _ = (store / "m" / "ensemble.pt").write_bytes(b"weights")
    >>> write_manifest(store)
    1
    >>> manifest_problem(store, store / "m" / "ensemble.pt") is None
    True
    >>> _ = (store / "m" / "ensemble.pt").write_bytes(b"weighs")
    >>> manifest_problem(store, store / "m" / "ensemble.pt")
    'its SHA-256 differs from the one in MANIFEST.sha256'
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import torch

__all__ = ["file_sha256", "bytes_sha256", "tensors_sha256", "MANIFEST", "read_manifest", "write_manifest",
           "add_to_manifest", "manifest_problem"]

#: the store's manifest: ``<sha256>  <path relative to the store>`` per line
MANIFEST = "MANIFEST.sha256"
#: files of a store the manifest leaves out: itself and the index that every stored S-MDP adds a row to
UNLISTED = (MANIFEST, "README.md")
_BLOCK = 1 << 22


def bytes_sha256(data: bytes) -> str:
    """SHA-256 of ``data``, in hex."""
    return hashlib.sha256(data).hexdigest()


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes, in hex, read in 4 MB blocks (no copy of the file in memory)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(_BLOCK), b""):
            h.update(block)
    return h.hexdigest()


def tensors_sha256(state: dict, extra=None) -> str:
    """SHA-256 over the tensors of ``state`` (names, dtypes, shapes and bytes, in name order) and ``extra``
    (plain Python, as sorted JSON): the same weights give the same digest whatever file they come from.

    >>> a = {"w": torch.ones(2, 3), "b": torch.zeros(3)}
    >>> tensors_sha256(a) == tensors_sha256({"b": torch.zeros(3), "w": torch.ones(2, 3)})
    True
    >>> tensors_sha256(a) == tensors_sha256({**a, "w": torch.ones(2, 3) * 50})
    False
    """
    h = hashlib.sha256()
    for name in sorted(state):
        value = state[name].detach().cpu().contiguous()
        h.update(f"{name}:{value.dtype}:{tuple(value.shape)}:".encode())
        h.update(value.reshape(-1).view(torch.uint8).numpy().tobytes() if value.numel() else b"")
    if extra is not None:
        h.update(json.dumps(extra, sort_keys=True, default=repr).encode())
    return h.hexdigest()


def read_manifest(store: str | os.PathLike) -> dict[str, str] | None:
    """``{relative path: sha256}`` of ``<store>/MANIFEST.sha256``, or ``None`` when the store has none."""
    path = Path(store) / MANIFEST
    if not path.is_file():
        return None
    entries = {}
    for line in path.read_text().splitlines():
        if line.strip():
            digest, _, name = line.partition("  ")
            entries[name.strip()] = digest.strip()
    return entries


def _write(store: Path, entries: dict[str, str]) -> None:
    tmp = store / f"{MANIFEST}.tmp-{os.getpid()}"  # written whole, then renamed: a reader never sees half
    tmp.write_text("".join(f"{entries[name]}  {name}\n" for name in sorted(entries)))
    os.replace(tmp, store / MANIFEST)


def write_manifest(store: str | os.PathLike) -> int:
    """(Re)writes ``<store>/MANIFEST.sha256`` with the SHA-256 of every file under ``store`` (its index
    ``README.md`` and the manifest itself excepted); returns the number of files listed. Run it only over
    files you trust: it is what the loader will accept."""
    store = Path(store)
    entries = {str(f.relative_to(store)): file_sha256(f) for f in sorted(store.rglob("*"))
               if f.is_file() and str(f.relative_to(store)) not in UNLISTED and ".tmp-" not in f.name}
    _write(store, entries)
    return len(entries)


def add_to_manifest(store: str | os.PathLike, *files: str | os.PathLike) -> None:
    """Adds (or updates) the entries of ``files``, which lie under ``store``, in its manifest."""
    store = Path(store)
    entries = read_manifest(store) or {}
    for f in files:
        entries[str(Path(f).resolve().relative_to(store.resolve()))] = file_sha256(f)
    _write(store, entries)


def manifest_problem(store: str | os.PathLike, path: str | os.PathLike, digest: str | None = None) -> str | None:
    """Why ``path`` (a file under ``store``) does not match the store's manifest, or ``None`` when it does
    or the store has no manifest. ``digest``: the file's SHA-256 when the caller has hashed it already."""
    entries = read_manifest(store)
    if entries is None:
        return None
    name = str(Path(path).resolve().relative_to(Path(store).resolve()))
    if name not in entries:
        return f"it is not listed in {MANIFEST}"
    if (digest or file_sha256(path)) != entries[name]:
        return f"its SHA-256 differs from the one in {MANIFEST}"
    return None


if __name__ == "__main__":  # python -m torchrl_bies.digests artifacts/smdp: list a store's files as trusted
    import sys

    for folder in sys.argv[1:] or ["artifacts/smdp"]:
        print(f"{folder}/{MANIFEST}: {write_manifest(folder)} files")
