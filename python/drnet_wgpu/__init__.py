"""drnet_wgpu: StereoDRNet stereo depth and TSDF fusion on any GPU, numpy in and out."""

from ._native import __version__

__all__ = ["__version__"]
