"""Export a StereoDRNet state_dict / training checkpoint to one .safetensors weight file.

File format (format "drnet-wgpu", format_version "1"):
  * one tensor per state_dict entry under its module name (see weight_names.txt), batch
    norm kept raw (weight, bias, running_mean, running_var); num_batches_tracked dropped;
  * dtype f32 (default) or f16 (--half);
  * metadata: format = "drnet-wgpu", format_version = "1", config = the model config as
    JSON (StereoDRNetConfig.to_json(); bn_eps is in it), dtype = "f32" | "f16".

Command line: ``python3 weights-tools/export.py checkpoint.pt out.safetensors [--half] [--config JSON]``.
The checkpoint may be a raw state_dict or a dict with a 'model' or 'state_dict' entry; a
'config' entry (dict or JSON string) is used unless --config is given.  A 'module.'
prefix (nn.DataParallel / DistributedDataParallel) is stripped.
"""
from __future__ import annotations

from typing import Dict, Optional, Tuple

import torch
from safetensors import safe_open

from .stereodrnet import StereoDRNet, StereoDRNetConfig
from .stio import save_file  # deterministic bytes

FORMAT = "drnet-wgpu"
FORMAT_VERSION = "1"


def split_checkpoint(ckpt) -> Tuple[Dict[str, torch.Tensor], Optional[StereoDRNetConfig]]:
    """(state_dict, config or None) from a raw state_dict or a training checkpoint."""
    cfg = None
    sd = ckpt
    if isinstance(ckpt, dict):
        for key in ("model", "state_dict", "model_state_dict"):
            if key in ckpt and isinstance(ckpt[key], dict):
                sd = ckpt[key]
                break
        c = ckpt.get("config", None) if sd is not ckpt else None
        if isinstance(c, str):
            cfg = StereoDRNetConfig.from_json(c)
        elif isinstance(c, dict):
            cfg = StereoDRNetConfig.from_dict(c)
        elif isinstance(c, StereoDRNetConfig):
            cfg = c
    if not isinstance(sd, dict):
        raise ValueError("checkpoint holds no state_dict")
    return sd, cfg


def clean_state_dict(sd: Dict[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
    out = {}
    for k, v in sd.items():
        if k.startswith("module."):
            k = k[len("module."):]
        if k.endswith("num_batches_tracked"):
            continue
        out[k] = v
    return out


def export_state_dict(sd: Dict[str, torch.Tensor], cfg: StereoDRNetConfig, path: str,
                      half: bool = False, extra_metadata: Optional[Dict[str, str]] = None):
    """Check `sd` against the model built from `cfg` (same names and shapes) and save."""
    sd = clean_state_dict(sd)
    ref = clean_state_dict(StereoDRNet(cfg).state_dict())
    missing = sorted(set(ref) - set(sd))
    unexpected = sorted(set(sd) - set(ref))
    if missing or unexpected:
        raise ValueError(f"state_dict does not match the config: missing {missing[:8]}, "
                         f"unexpected {unexpected[:8]}")
    dtype = torch.float16 if half else torch.float32
    tensors = {}
    for k in ref:  # state_dict order
        v = sd[k]
        if tuple(v.shape) != tuple(ref[k].shape):
            raise ValueError(f"{k}: shape {tuple(v.shape)}, expected {tuple(ref[k].shape)}")
        tensors[k] = v.detach().to("cpu", dtype).contiguous()
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "config": cfg.to_json(),
            "dtype": "f16" if half else "f32"}
    if extra_metadata:
        meta.update(extra_metadata)
    save_file(tensors, path, metadata=meta)


def export_model(model: StereoDRNet, path: str, half: bool = False, **kw):
    export_state_dict(model.state_dict(), model.cfg, path, half, **kw)


def load_safetensors(path: str, dtype=torch.float32) -> Tuple[StereoDRNetConfig, StereoDRNet]:
    """Read a weight file back: (config, model in eval mode, tensors cast to `dtype`)."""
    with safe_open(path, framework="pt") as f:
        meta = f.metadata() or {}
        if meta.get("format") != FORMAT:
            raise ValueError(f"{path}: not a {FORMAT} file (format={meta.get('format')!r})")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{path}: unsupported format_version {meta.get('format_version')}")
        cfg = StereoDRNetConfig.from_json(meta["config"])
        sd = {k: f.get_tensor(k) for k in f.keys()}
    model = StereoDRNet(cfg).to(dtype)
    model.load_state_dict({k: v.to(dtype) for k, v in sd.items()}, strict=False)
    missing = set(clean_state_dict(model.state_dict())) - set(sd)
    if missing:
        raise ValueError(f"{path}: missing tensors {sorted(missing)[:8]}")
    return cfg, model.eval()


