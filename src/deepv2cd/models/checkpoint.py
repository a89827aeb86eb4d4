"""Checkpoints: ``<path>.safetensors`` (weights) plus ``<path>.json`` (config and training record).

The JSON file holds ``{"format": "deepv2cd", "version": 1, "config": {...}, "training": {...}}``;
the safetensors header repeats the config in its metadata, so weights and config that do not
belong together are caught. Both files are written atomically (temporary name, then rename).
Nothing is ever unpickled.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors

from ..utils.atomic import atomic_write_bytes, atomic_write_text
from .config import ModelConfig

FORMAT = "deepv2cd"
VERSION = 1
SUFFIXES = (".safetensors", ".json")


def checkpoint_paths(path: str | os.PathLike) -> tuple[Path, Path]:
    """``(weights, json)`` paths for ``path`` given with or without either suffix.

    Example:
        >>> [p.name for p in checkpoint_paths("runs/model.json")]
        ['model.safetensors', 'model.json']
    """
    p = Path(path)
    if p.suffix in SUFFIXES:
        p = p.with_suffix("")
    return p.with_name(p.name + ".safetensors"), p.with_name(p.name + ".json")


def save_checkpoint(path: str | os.PathLike, config: ModelConfig, state: dict[str, torch.Tensor],
                    record: dict[str, Any] | None = None) -> tuple[Path, Path]:
    """Write the weights and the JSON file; returns their paths."""
    weights_path, json_path = checkpoint_paths(path)
    config_json = json.dumps(config.to_dict(), sort_keys=True)
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in state.items()}
    blob = save_safetensors(tensors, metadata={"format": FORMAT, "version": str(VERSION), "config": config_json})
    try:
        text = json.dumps({"format": FORMAT, "version": VERSION, "config": config.to_dict(),
                           "training": dict(record or {})}, indent=2, sort_keys=True)
    except TypeError as err:
        raise ValueError(f"record: the training record must be JSON-serialisable ({err})") from None
    atomic_write_bytes(weights_path, blob)
    atomic_write_text(json_path, text + "\n")
    return weights_path, json_path


def _read_metadata(blob: bytes, where: Path) -> dict[str, str]:
    """The ``__metadata__`` of a safetensors header (8-byte little-endian length, then JSON)."""
    if len(blob) < 8:
        raise ValueError(f"{where}: not a safetensors file (only {len(blob)} bytes)")
    (n,) = struct.unpack("<Q", blob[:8])
    if n > len(blob) - 8:
        raise ValueError(f"{where}: truncated safetensors file (header of {n} bytes, file of {len(blob)})")
    try:
        header = json.loads(blob[8:8 + n])
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise ValueError(f"{where}: not a safetensors file (unreadable header)") from None
    meta = header.get("__metadata__") if isinstance(header, dict) else None
    return meta if isinstance(meta, dict) else {}


def load_checkpoint(path: str | os.PathLike) -> tuple[ModelConfig, dict[str, torch.Tensor], dict[str, Any]]:
    """Read a checkpoint: ``(config, state_dict, training_record)``.

    Raises:
        FileNotFoundError: a file is missing.
        ValueError: a file is truncated, foreign, or its config disagrees with the other file.
    """
    weights_path, json_path = checkpoint_paths(path)
    for p in (json_path, weights_path):
        if not p.is_file():
            raise FileNotFoundError(f"{p}: checkpoint file not found")
    try:
        doc = json.loads(json_path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{json_path}: not a deepv2cd checkpoint (invalid JSON: {err.msg})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("config"), dict):
        raise ValueError(f"{json_path}: not a deepv2cd checkpoint (no 'format': 'deepv2cd' and 'config')")
    if doc.get("version") != VERSION:
        raise ValueError(f"{json_path}: checkpoint version {doc.get('version')!r}, this code reads {VERSION}")
    try:
        config = ModelConfig.from_dict(doc["config"])
    except (TypeError, ValueError) as err:
        raise ValueError(f"{json_path}: invalid model config: {err}") from None

    blob = weights_path.read_bytes()
    meta = _read_metadata(blob, weights_path)
    if meta.get("format") != FORMAT:
        raise ValueError(f"{weights_path}: not deepv2cd weights (safetensors metadata has no 'format': 'deepv2cd')")
    try:
        state = load_safetensors(blob)
    except Exception as err:  # the Rust reader raises its own error type
        raise ValueError(f"{weights_path}: truncated or corrupt safetensors file ({err})") from None
    try:
        weights_config = ModelConfig.from_dict(json.loads(meta.get("config", "")))
    except (TypeError, ValueError):
        raise ValueError(f"{weights_path}: the weights carry no readable model config") from None
    if weights_config != config:
        diff = sorted(k for k, v in config.to_dict().items() if weights_config.to_dict().get(k) != v)
        raise ValueError(f"{json_path}: config does not match the weights in {weights_path.name} (differs in {diff})")
    record = doc.get("training") if isinstance(doc.get("training"), dict) else {}
    return config, state, record


def check_state(expected: dict[str, torch.Tensor], state: dict[str, torch.Tensor], where: str) -> None:
    """Raise one ``ValueError`` listing missing, unexpected and mis-shaped tensors."""
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    shapes = sorted(k for k in set(expected) & set(state) if tuple(expected[k].shape) != tuple(state[k].shape))
    if missing or extra or shapes:
        parts = []
        for label, keys in (("missing", missing), ("unexpected", extra), ("wrong shape", shapes)):
            if keys:
                parts.append(f"{len(keys)} {label} (e.g. {keys[0]})")
        raise ValueError(f"{where}: the weights do not match the model config: " + ", ".join(parts))
