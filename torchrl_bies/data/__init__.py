"""Offline data: generated (D4RL protocol), Minari and D4RL datasets as TorchRL replay buffers."""
from torchrl_bies.data.d4rl import OfflineDataError, read_d4rl_hdf5
from torchrl_bies.data.generate import generate_dataset, generated_dataset_path
from torchrl_bies.data.offline import SOURCES, DatasetStats, OfflineData, load_offline_data
from torchrl_bies.data.from_config import composite_parts, make_offline_data
from torchrl_bies.tasks import ENVS, LEVELS, D4RL_REF_SCORES, normalized_score
from torchrl_bies.data.root import data_root

__all__ = ["load_offline_data", "make_offline_data", "composite_parts", "OfflineData", "DatasetStats", "OfflineDataError", "SOURCES",
           "generate_dataset", "generated_dataset_path", "read_d4rl_hdf5", "ENVS", "LEVELS",
           "D4RL_REF_SCORES", "normalized_score", "data_root"]
