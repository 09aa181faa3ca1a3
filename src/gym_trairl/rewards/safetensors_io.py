"""Strict, atomic reading and writing of the package's safetensors files.

Reward files and expert policies are both safetensors files: a JSON header that lists the
tensors, then raw little-endian data. Nothing in them is executed on load. This module is
the one place that checks such a file before anything reads it, so every malformed file
gets one clear error instead of a traceback from deep inside a library.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
from safetensors.numpy import load as _load_bytes
from safetensors.numpy import save as _save_bytes

from gym_trairl.atomic_files import write_bytes_atomic

#: Upper bound on a header's size; a larger length field means the file is not safetensors.
_MAX_HEADER_BYTES = 100_000_000


def read_safetensors(path: str | os.PathLike, what: str) -> tuple[dict[str, np.ndarray], dict]:
    """Read every tensor and the ``__metadata__`` of a safetensors file, checking it first.

    Args:
        path: the file.
        what: what the file should be (e.g. ``"a TraIRL reward file"``), used in errors.

    Returns:
        ``(tensors, metadata)``; metadata values are strings as stored.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not a complete safetensors file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} was expected at {str(path)!r}, but no such file exists")
    data = path.read_bytes()
    if len(data) < 8:
        raise ValueError(
            f"{path} is not {what}: expected a safetensors file (an 8-byte header length then "
            f"a JSON header), found only {len(data)} bytes"
        )
    (header_len,) = struct.unpack("<Q", data[:8])
    if header_len > _MAX_HEADER_BYTES or header_len > len(data) - 8:
        raise ValueError(
            f"{path} is not {what}: its header claims {header_len} bytes but the file holds "
            f"{len(data) - 8} after the length field (truncated, or not a safetensors file)"
        )
    try:
        header = json.loads(data[8 : 8 + header_len])
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not {what}: its header is not valid JSON ({exc})") from None
    if not isinstance(header, dict):
        raise ValueError(f"{path} is not {what}: its header is not a JSON object")
    payload = len(data) - 8 - header_len
    end = max(
        (int(v["data_offsets"][1]) for k, v in header.items() if k != "__metadata__"), default=0
    )
    if end > payload:
        raise ValueError(
            f"{path} is not {what}: its tensors need {end} bytes of data but the file holds "
            f"{payload} (truncated)"
        )
    try:
        tensors = _load_bytes(data)
    except Exception as exc:  # safetensors raises its own error type for malformed files
        raise ValueError(f"{path} is not {what}: {exc}") from None
    metadata = header.get("__metadata__") or {}
    return tensors, metadata


def write_safetensors(
    path: str | os.PathLike, tensors: dict[str, np.ndarray], metadata: dict[str, str]
) -> Path:
    """Write a safetensors file atomically: a temporary file in the same folder, then rename.

    A reader never sees a half-written file, even if the writer is killed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = _save_bytes({k: np.ascontiguousarray(v) for k, v in tensors.items()}, metadata)
    write_bytes_atomic(path, blob)
    return path
