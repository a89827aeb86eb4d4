"""Resumable training state without pickle: tensors in safetensors, everything else in JSON.

A training checkpoint is a pair of files in the run's ``checkpoints/`` folder,
``state-<step>.safetensors`` (model weights, optimiser tensors, the torch random state) and
``state-<step>.json`` (step, stage, optimiser scalars, numpy and Python random states, the
prediction cache index, the run's configuration, and the SHA-256 of its tensor file). Both are
written atomically, then the one-line file ``latest`` is atomically switched to the new pair and
older pairs are deleted. A kill at any moment therefore leaves ``latest`` naming a complete pair.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from ..utils.atomic import atomic_path, atomic_write_text
from .average import WeightAverage


def _flatten_optimizer(opt_state: dict, prefix: str, tensors: dict[str, torch.Tensor]) -> dict:
    """Move every tensor of an optimiser ``state_dict`` into ``tensors``; return the JSON rest."""
    state_json: dict[str, Any] = {}
    for pid, entries in opt_state["state"].items():
        state_json[str(pid)] = {}
        for name, value in entries.items():
            if isinstance(value, torch.Tensor):
                key = f"{prefix}.{pid}.{name}"
                tensors[key] = value.detach().cpu().contiguous()
                state_json[str(pid)][name] = {"tensor": key}
            else:
                state_json[str(pid)][name] = {"value": value}
    return {"state": state_json, "param_groups": opt_state["param_groups"]}


def _unflatten_optimizer(data: dict, tensors: dict[str, torch.Tensor]) -> dict:
    state = {}
    for pid, entries in data["state"].items():
        state[int(pid)] = {
            name: tensors[v["tensor"]] if "tensor" in v else v["value"] for name, v in entries.items()
        }
    return {"state": state, "param_groups": data["param_groups"]}


def random_states() -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The torch, numpy and Python random states (tensor part, JSON part)."""
    np_state = np.random.get_state()
    py_state = random.getstate()
    return {"rng.torch": torch.get_rng_state()}, {
        "numpy": [np_state[0], np_state[1].tolist(), int(np_state[2]), int(np_state[3]), float(np_state[4])],
        "python": [py_state[0], list(py_state[1]), py_state[2]],
    }


def set_random_states(tensors: dict[str, torch.Tensor], data: dict[str, Any]) -> None:
    torch.set_rng_state(tensors["rng.torch"])
    n = data["numpy"]
    np.random.set_state((n[0], np.asarray(n[1], dtype=np.uint32), n[2], n[3], n[4]))
    p = data["python"]
    random.setstate((p[0], tuple(p[1]), p[2]))


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save_training_state(
    folder: str | os.PathLike,
    step: int,
    model: torch.nn.Module,
    optimizers: dict[str, torch.optim.Optimizer],
    info: dict[str, Any],
    average: WeightAverage | None = None,
) -> Path:
    """Write the pair for ``step`` into ``folder``, point ``latest`` at it, delete older pairs.

    Args:
        folder: the run's checkpoint folder.
        step: the global step the state belongs to (names the files).
        model: the (unwrapped) model.
        optimizers: name -> optimiser.
        info: JSON-serialisable run information (step, stage, cache index, config, ...).
        average: the stage's :class:`~deepv2cd.train.average.WeightAverage`, if it keeps one.

    Returns:
        The path of the pair without suffix.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    stem = folder / f"state-{step:08d}"
    tensors = {f"model.{k}": v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    opt_json = {name: _flatten_optimizer(opt.state_dict(), f"opt.{name}", tensors) for name, opt in optimizers.items()}
    rng_tensors, rng_json = random_states()
    tensors.update(rng_tensors)
    if average is not None:
        tensors.update(average.state_tensors())
    weights = stem.with_suffix(".safetensors")
    with atomic_path(weights) as tmp:
        save_file(tensors, str(tmp))
    meta = {"info": info, "optimizers": opt_json, "random": rng_json, "tensors_sha256": _digest(weights)}
    atomic_write_text(stem.with_suffix(".json"), json.dumps(meta, indent=1))
    atomic_write_text(folder / "latest", stem.name + "\n")
    for old in folder.glob("state-*"):
        if old.name.split(".")[0] != stem.name:
            old.unlink(missing_ok=True)
    return stem


def latest_state(folder: str | os.PathLike) -> Path | None:
    """The newest complete pair in ``folder`` (path without suffix), or None when there is none."""
    pointer = Path(folder) / "latest"
    if not pointer.is_file():
        return None
    return Path(folder) / pointer.read_text().strip()


def load_training_state(
    stem: str | os.PathLike,
    model: torch.nn.Module,
    optimizers: dict[str, torch.optim.Optimizer],
    restore_random: bool = True,
    average: WeightAverage | None = None,
) -> dict[str, Any]:
    """Restore what :func:`save_training_state` wrote (``stem`` = pair path without suffix).

    Optimisers absent from the checkpoint (a stage that had just finished) keep their fresh state,
    and so does ``average`` (a :class:`~deepv2cd.train.average.WeightAverage`) when the checkpoint
    holds none.

    Returns:
        The ``info`` dict.

    Raises:
        FileNotFoundError, ValueError: missing, truncated or mismatched files (one line naming the file).
    """
    stem = Path(stem)
    weights, meta_path = stem.with_suffix(".safetensors"), stem.with_suffix(".json")
    for p in (weights, meta_path):
        if not p.is_file():
            raise FileNotFoundError(f"{p}: training checkpoint not found")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{meta_path}: not a training checkpoint ({exc})") from None
    if meta.get("tensors_sha256") != _digest(weights):
        raise ValueError(f"{weights}: does not match {meta_path.name} (interrupted write or foreign file)")
    try:
        tensors = load_file(str(weights))
    except Exception as exc:  # safetensors raises its own error types
        raise ValueError(f"{weights}: unreadable training checkpoint ({exc})") from None
    model_state = {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
    missing, unexpected = model.load_state_dict(model_state, strict=False)
    if missing or unexpected:
        raise ValueError(f"{weights}: weights do not match the model "
                         f"(missing {missing[:3]}, unexpected {unexpected[:3]})")
    for name, opt in optimizers.items():
        if name in meta["optimizers"]:
            opt.load_state_dict(_unflatten_optimizer(meta["optimizers"][name], tensors))
    if average is not None:
        average.load_state_tensors(tensors)
    if restore_random:
        set_random_states(tensors, meta["random"])
    return meta["info"]


def export_latest(run_dir: str | os.PathLike, path: str | os.PathLike, record: dict[str, Any] | None = None) -> Path:
    """Write the model of a run's latest checkpoint as a checkpoint ``model.save`` would write.

    For a run stopped before its end (Ctrl-C, a time budget): the weights are those of the last
    checkpoint (its weight average where the stage keeps one: the weights the stage would have
    ended with), and the training record says how far the run got.

    Args:
        run_dir: the run folder (holds ``run.json`` and ``checkpoints/``).
        path: the model checkpoint to write (without suffix).
        record: extra entries for the training record.

    Returns:
        ``path``.
    """
    from ..models import DeepV2cD
    from .config import load_config_dict

    run_dir = Path(run_dir)
    stem = latest_state(run_dir / "checkpoints")
    run_file = run_dir / "run.json"
    if stem is None or not run_file.is_file():
        raise FileNotFoundError(f"{run_dir}: no run with a checkpoint to export")
    run = json.loads(run_file.read_text())
    config = load_config_dict(run["config"])
    model = DeepV2cD(config.model_config())
    average = WeightAverage(model, 0.5)  # the decay does not matter: only its tensors are read
    info = load_training_state(stem, model, {}, restore_random=False, average=average)
    averaged = average.updates > 0
    average.copy_to(model)
    full = {
        "config": run["config"],
        "command": run.get("command", ""),
        "steps": info["global_step"],
        "stopped_early": True,
        "weights": "average" if averaged else "last",
        "wall_time_s": round(info.get("elapsed_s", 0.0), 1),
        "skipped_steps": info.get("skipped_steps", 0),
        "validation": info.get("history", []),
        "final_validation": info["history"][-1] if info.get("history") else None,
        "torch": torch.__version__,
        **(record or {}),
    }
    model.save(path, record=full)
    return Path(path)


def training_lineage(record: dict | None) -> list[dict]:
    """Every run that made a checkpoint, oldest first, from its training record.

    A run started from ``init`` keeps the record of the checkpoint it started from under
    ``"init"``; a record assembled from several runs keeps them under ``"runs"``. This flattens
    both into one list of run records (each without its ``"init"``), so that the shipped weights'
    JSON can list every command, configuration, step count, wall time and validation history.

    Example:
        >>> first = {"command": "a", "steps": 10}
        >>> second = {"command": "b", "steps": 5, "init": {"path": "x", "training": first}}
        >>> [r["command"] for r in training_lineage(second)]
        ['a', 'b']
    """
    if not record:
        return []
    if "runs" in record:
        return [dict(r) for r in record["runs"]]
    previous = training_lineage((record.get("init") or {}).get("training"))
    this = {k: v for k, v in record.items() if k != "init"}
    if record.get("init"):
        this["init_path"] = record["init"].get("path")
    return [*previous, this]


def release_record(record: dict, description: str, **extra) -> dict:
    """The training record of a checkpoint to ship: every run of its lineage, with totals.

    ``{"description", "runs": [...], "steps", "wall_time_s", "final_validation", **extra}``, where
    ``runs`` is :func:`training_lineage` (each run's command, configuration, steps, wall time and
    validation history) and the totals add them up.

    Example:
        >>> r = release_record({"steps": 5, "wall_time_s": 2.0, "init": {"training": {"steps": 10}}}, "a model")
        >>> r["steps"], len(r["runs"]), r["wall_time_s"]
        (15, 2, 2.0)
    """
    runs = training_lineage(record)
    return {
        "description": description,
        "runs": runs,
        "steps": int(sum(int(r.get("steps", 0)) for r in runs)),
        "wall_time_s": round(float(sum(float(r.get("wall_time_s", 0.0)) for r in runs)), 1),
        "final_validation": runs[-1].get("final_validation") if runs else None,
        **extra,
    }
