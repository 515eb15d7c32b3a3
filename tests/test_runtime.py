"""flush_denormals: denormal floats become zero on CPU after it."""
import torch

from torchrl_bies.runtime import flush_denormals


def test_flush_denormals():
    tiny = torch.tensor([1e-39], dtype=torch.float32)  # below float32's smallest normal (1.18e-38)
    try:
        supported = flush_denormals()
        assert supported  # x86 (SSE3) and ARM CPUs support it
        assert (tiny * 1.0).item() == 0.0
    finally:
        torch.set_flush_denormal(False)
    assert (tiny * 1.0).item() > 0.0
