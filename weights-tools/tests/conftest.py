"""Shared fixtures of the weights-tools tests (the package itself is found through
weights-tools/pyproject.toml's pythonpath)."""
import pytest
import torch

from drnet_tools.stereodrnet import StereoDRNet, StereoDRNetConfig

torch.set_num_threads(1)

SMALL = StereoDRNetConfig(maxdisp=16, feature_blocks=[1, 1, 1])


def trained_like(cfg=SMALL):
    """A model of `cfg` in eval mode whose every tensor is seeded noise (running variances
    positive), unlike a fresh model's ones and zeros."""
    torch.manual_seed(0)
    m = StereoDRNet(cfg)
    with torch.no_grad():
        for k, v in m.state_dict().items():
            if v.is_floating_point():
                v.copy_(torch.randn_like(v) * 0.1 + (1.0 if "running_var" in k else 0.0))
                if "running_var" in k:
                    v.abs_()
    return m.eval()


@pytest.fixture
def trained_like_model():
    """trained_like(cfg=SMALL) as a fixture."""
    return trained_like
