"""Deterministic .safetensors writer.

The safetensors library stores the metadata through a hash map, so the header's key order
(and hence the file's bytes) can change from one run to the next.  This writer produces the
same standard safetensors layout with a canonical header (keys sorted, no spaces, padded
with spaces to a multiple of 8 bytes) and the tensor data in sorted-name order, so equal
tensors and metadata always give identical bytes.  Any safetensors reader loads it.
"""
from __future__ import annotations

import json
import struct
from typing import Dict, Optional

import torch

_DTYPES = {torch.float32: "F32", torch.float16: "F16", torch.float64: "F64",
           torch.bfloat16: "BF16", torch.int64: "I64", torch.int32: "I32",
           torch.uint8: "U8", torch.int8: "I8", torch.bool: "BOOL"}


def _bytes(t: torch.Tensor) -> bytes:
    t = t.detach().cpu().contiguous()
    if t.dtype == torch.bfloat16:
        return t.view(torch.int16).numpy().astype("<i2").tobytes()
    a = t.numpy()
    return a.astype(a.dtype.newbyteorder("<")).tobytes()


def save_file(tensors: Dict[str, torch.Tensor], path: str,
              metadata: Optional[Dict[str, str]] = None) -> None:
    header = {}
    blobs = []
    off = 0
    for name in sorted(tensors):
        t = tensors[name]
        b = _bytes(t)
        header[name] = {"dtype": _DTYPES[t.dtype], "shape": list(t.shape),
                        "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    h = json.dumps(header, sort_keys=True, separators=(",", ":")).encode("utf-8")
    h += b" " * ((-len(h)) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)
