"""The parts of a composite dataset, each loaded from its ``data`` config."""
import pytest
import torch
from omegaconf import OmegaConf

from torchrl_bies.config import CONFIG_DIR
from torchrl_bies.data import OfflineDataError, composite_parts, make_offline_data


def test_composite_parts_labels_a_generated_composite_and_refuses_data_that_is_not_its_parts():
    """medium-expert is medium's rows then expert's: the parts' lengths are each part's own (loaded with the
    same options) and sum to the composite's; a plain level is one part; rows of another dataset are refused,
    by their count or, at the same count, by the parts' first states."""
    composite = OmegaConf.load(CONFIG_DIR / "data" / "medium-expert.yaml")
    composite.num_steps = 600
    data = make_offline_data("hopper", composite, progress=False)
    parts = composite_parts("hopper", composite, data, progress=False)
    alone = {level: len(make_offline_data("hopper", OmegaConf.merge(composite, {"level": level}), progress=False))
             for level in ("medium", "expert")}
    assert parts == alone and sum(parts.values()) == len(data)
    medium = OmegaConf.merge(composite, {"level": "medium"})
    medium_data = make_offline_data("hopper", medium, progress=False)
    assert composite_parts("hopper", medium, medium_data, progress=False) == {"medium": len(medium_data)}
    with pytest.raises(OfflineDataError, match=r"is not the concatenation of its parts \{'medium': \d+, 'expert'"):
        composite_parts("hopper", composite, medium_data, progress=False)  # too few rows
    rows, dataset_id = data.data[torch.arange(len(data)).roll(1)], data.dataset_id

    class Shifted:  # the composite's rows shifted by one: the same length, other rows
        def __init__(self):
            self.data, self.dataset_id = rows, dataset_id

        def __len__(self):
            return rows.shape[0]

    other = Shifted()
    assert len(other) == len(data)  # refused by the parts' first states
    with pytest.raises(OfflineDataError, match="is not the concatenation of its parts"):
        composite_parts("hopper", composite, other, progress=False)
