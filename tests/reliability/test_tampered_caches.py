"""Caches and stores that were edited after they were built: no code runs, no tampered number is used."""
import json
from pathlib import Path

import pytest
import torch

from torchrl_bies.data import OfflineDataError

ROOT = Path(__file__).resolve().parents[2]


def _load(root, **kw):
    from torchrl_bies.data import load_offline_data

    return load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False, **kw)


def _buffer_folder(root):
    folders = [f for f in (root / "buffers" / "generated").iterdir() if f.is_dir()]
    assert len(folders) == 1
    return folders[0]


def _plant_pickle(folder, marker, payload):
    """A ``NonTensorData`` pickle written into the buffer's ``rows/`` the way tensordict writes one, its
    ``meta.json`` pointing at it; returns the files it added."""
    from tensordict import TensorDict

    before = {f for f in (folder / "rows").rglob("*") if f.is_file()}
    rows = TensorDict.load_memmap(folder / "rows").to_tensordict()  # the build's own rows, read before planting
    rows.set_non_tensor("evil", payload(marker))
    rows.memmap_(prefix=folder / "rows", existsok=True)
    return sorted({f for f in (folder / "rows").rglob("*") if f.is_file()} - before)


def _sizes(folder):
    rows = folder / "rows"
    return {str(f.relative_to(rows)): f.stat().st_size for f in sorted(rows.rglob("*")) if f.is_file()}


def test_planted_pickle_in_a_buffer_is_refused_unexecuted(root, payload):
    _load(root)
    folder = _buffer_folder(root)
    marker = root.parent / "executed"
    added = _plant_pickle(folder, marker, payload)
    assert added and not marker.exists()
    manifest = json.loads((folder / "manifest.json").read_text())
    if "files" not in manifest:  # the former manifest (sizes): edited to match, as the attack did
        (folder / "manifest.json").write_text(json.dumps(_sizes(folder)))
    with pytest.raises(OfflineDataError) as err:
        _load(root)
    message = str(err.value)
    assert not marker.exists(), "code from the buffer cache ran"
    assert str(folder) in message and "delete" in message and "\n" not in message


def test_planted_pickle_listed_in_the_manifest_is_never_read(root, payload):
    """An attacker who also lists the file in the manifest: the loader maps the arrays it knows and never
    reads ``meta.json``'s pointers, so the pickle stays unread."""
    from torchrl_bies.digests import file_sha256

    reference = _load(root).data[:]["observation"].clone()
    folder = _buffer_folder(root)
    marker = root.parent / "executed"
    added = _plant_pickle(folder, marker, payload)
    manifest = json.loads((folder / "manifest.json").read_text())
    for f in sorted((folder / "rows").rglob("*")):
        if f.is_file():
            manifest["files"][str(f.relative_to(folder))] = {"size": f.stat().st_size, "sha256": file_sha256(f)}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    again = _load(root)
    assert added and not marker.exists()
    assert torch.equal(again.data[:]["observation"], reference) and "evil" not in again.data.keys()


def test_finite_garbage_over_observations_is_not_used(root, caplog):
    first = _load(root)
    reference = first.data[:]["observation"].clone()
    memmap = _buffer_folder(root) / "rows" / "observation.memmap"
    memmap.write_bytes(torch.full((memmap.stat().st_size // 4,), 0.5).numpy().tobytes())  # finite, same size
    again = _load(root)
    assert "observation.memmap differs from the SHA-256 it was built with" in caplog.text
    assert torch.equal(again.data[:]["observation"], reference)
    assert again.content_sha256 == first.content_sha256 and again.digest == first.digest


def test_tampered_statistics_are_not_used(root, caplog):
    from torchrl_bies.checkpoint import atomic_save

    first = _load(root)
    stats = _buffer_folder(root) / "stats.pt"
    extra = torch.load(stats, weights_only=True)
    extra["obs_mean"] = extra["obs_mean"] + 3.0  # the policy's normalisation, shifted
    atomic_save(extra, stats)
    again = _load(root)
    assert "is damaged" in caplog.text and "rebuilding it from its source" in caplog.text
    assert torch.equal(again.stats.obs_mean, first.stats.obs_mean)


def test_a_buffer_built_before_digests_is_rebuilt_once(root, caplog):
    first = _load(root)
    folder = _buffer_folder(root)
    (folder / "manifest.json").write_text(json.dumps(_sizes(folder)))  # the former format: sizes only
    again = _load(root)
    assert "built before buffers carried content digests" in caplog.text
    assert torch.equal(again.data[:]["action"], first.data[:]["action"])
    assert json.loads((folder / "manifest.json").read_text())["format"] == 2


# -- saved S-MDPs: the cache and the model stores ------------------------------------------------------------

def _tiny():
    from torchrl_bies.models import EnsembleConfig

    return EnsembleConfig(num_members=2, num_elites=1, hidden=(8,), weight_decay=(0.0, 0.0))


def _trained(root):
    from torchrl_bies.models import TrainConfig, fit_or_load_ensemble

    data = _load(root)
    _, info = fit_or_load_ensemble(data, TrainConfig(max_epochs=1), _tiny(), root=root, progress=False)
    return data, Path(info["path"])


def _tamper(path, how):
    """Edits a saved ensemble's weights as a user with torch would (the file stays loadable), or flips one
    byte of a weight in the file itself."""
    if how == "flipped byte":
        raw = bytearray(path.read_bytes())
        blob = torch.load(path, weights_only=True)
        weight = blob["state_dict"]["head.weight"].contiguous().numpy().tobytes()
        at = bytes(raw).find(weight)
        assert at > 0
        raw[at + 4] ^= 0x01  # the lowest mantissa bit of one weight: still a finite float
        path.write_bytes(bytes(raw))
        return
    blob = torch.load(path, weights_only=True)
    for key, value in blob["state_dict"].items():
        if how == "zeroed head" and key.startswith("head."):
            value.zero_()
        if how == "layers x50" and key.startswith("layers."):
            value.mul_(50)
    torch.save(blob, path)


@pytest.mark.parametrize("how", ["flipped byte", "zeroed head", "layers x50"])
def test_tampered_cached_ensemble_is_refused_naming_the_file(root, how):
    from torchrl_bies.models import TrainConfig, fit_or_load_ensemble

    data, path = _trained(root)
    _tamper(path, how)
    with pytest.raises(ValueError) as err:
        fit_or_load_ensemble(data, TrainConfig(max_epochs=1), _tiny(), root=root, progress=False)
    message = str(err.value)
    assert str(path) in message and "delete its folder" in message and "\n" not in message


def _store(tmp_path, path):
    import shutil

    from torchrl_bies.digests import write_manifest

    store = tmp_path / "store"
    (store / path.parent.name).mkdir(parents=True)
    shutil.copy(path, store / path.parent.name / path.name)
    write_manifest(store)
    shutil.rmtree(path.parent)  # only the store has it now
    return store, store / path.parent.name / path.name


def test_a_listed_store_file_loads_and_a_broken_one_falls_back_to_training(root, tmp_path, monkeypatch, caplog):
    from torchrl_bies.models import TrainConfig, fit_or_load_ensemble

    data, path = _trained(root)
    store, stored = _store(tmp_path, path)
    monkeypatch.setenv("TORCHRL_BIES_MODEL_STORE", str(store))
    _, info = fit_or_load_ensemble(data, TrainConfig(max_epochs=1), _tiny(), root=root, progress=False)
    assert info["cache_hit"] and info["path"] == str(stored)
    _tamper(stored, "layers x50")
    _, info = fit_or_load_ensemble(data, TrainConfig(max_epochs=1), _tiny(), root=root, progress=False)
    assert not info["cache_hit"] and info["path"] == str(path)  # trained into the cache; the store left as it is
    assert f"the stored S-MDP {stored} is not usable (its SHA-256 differs from the one in MANIFEST.sha256)" \
        in caplog.text


def test_a_store_file_missing_from_its_manifest_is_not_trusted(root, tmp_path, monkeypatch, caplog):
    from torchrl_bies.models import TrainConfig, fit_or_load_ensemble

    data, path = _trained(root)
    store, stored = _store(tmp_path, path)
    (store / "MANIFEST.sha256").write_text("")
    monkeypatch.setenv("TORCHRL_BIES_MODEL_STORE", str(store))
    _, info = fit_or_load_ensemble(data, TrainConfig(max_epochs=1), _tiny(), root=root, progress=False)
    assert not info["cache_hit"] and "it is not listed in MANIFEST.sha256" in caplog.text


def test_the_shipped_store_lists_every_file_with_its_sha256():
    from torchrl_bies.digests import MANIFEST, UNLISTED, file_sha256, read_manifest

    store = ROOT / "artifacts" / "smdp"
    entries = read_manifest(store)
    files = {str(f.relative_to(store)) for f in store.rglob("*") if f.is_file() and f.name not in UNLISTED}
    assert entries is not None and set(entries) == files, f"run python -m torchrl_bies.digests {store} ({MANIFEST})"
    assert all(file_sha256(store / name) == digest for name, digest in entries.items())



def test_every_shipped_second_edition_ensemble_carries_its_content_digest():
    """A copy of a stored S-MDP outside the store (a cache, a user's folder) is still checked: only the first
    edition's files (``-v0``) predate the embedded digest."""
    import torch

    from torchrl_bies.models.cache import _blob_digest

    files = sorted((ROOT / "artifacts" / "smdp").glob("*-v[1-9]*-seed*/ensemble.pt"))
    assert files
    for path in files:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        assert blob.get("sha256") == _blob_digest(blob), path.parent.name

def test_a_diverged_training_is_refused_and_never_cached(root):
    from torchrl_bies.models import TrainConfig, fit_or_load_ensemble
    from torchrl_bies.models.cache import SMDPTrainingError, ensemble_cache_path

    data = _load(root)
    with pytest.raises(SMDPTrainingError) as err:  # Adam at 1e6: the variance bounds become NaN
        fit_or_load_ensemble(data, TrainConfig(max_epochs=1, lr=1e6), _tiny(), root=root, progress=False)
    assert "is broken (non-finite weights in max_logvar" in str(err.value) and "model.train.lr=1e+06" in str(err.value)
    path = ensemble_cache_path(data, _tiny(), TrainConfig(max_epochs=1, lr=1e6), root)
    assert not path.exists() and not (path.parent / "partial.pt").exists()


def test_an_ensemble_saved_before_digests_loads_with_a_warning(root, caplog):
    from torchrl_bies.models import load_ensemble

    _, path = _trained(root)
    blob = torch.load(path, weights_only=True)
    blob.pop("sha256")
    torch.save(blob, path)
    load_ensemble(path)
    assert "saved without a content digest" in caplog.text
