"""The training loop: stages in order, resumable, distributed, logged.

The order of clips and every random draw (augmentation, pose noise, cache coin flips) is a pure
function of ``(seed, stage, step, rank)``, and the optimiser, step, random states and prediction
cache index are in every checkpoint; a run killed at any moment and resumed with ``--resume``
therefore ends with the same weights as one that was never interrupted (on CPU with
``deterministic: true``).
"""

from __future__ import annotations

import dataclasses
import json
import random
import signal
import sys
import time
import warnings
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import ConcatDataset, DataLoader, Dataset, DistributedSampler

from ..data.clip import collate
from ..data.registry import TRAINING_ONLY_OPTIONS, DataRequest, build_dataset
from ..models.config import INFERENCE_SETTINGS
from ..utils.atomic import atomic_write_text
from . import distributed as D
from .average import WeightAverage
from .batches import StepBatches, StepClips, mix_seed
from .cache import PredictionCache, store_predictions
from .config import StageConfig, TrainConfig
from .optim import TFRMSprop
from .schedule import learning_rate_factor, motion_norm_parameters, set_stage_mode
from .state import latest_state, load_training_state, save_training_state
from .steps import joint_step, motion_step, uncertainty_step
from .validate import validate

RUN_FILE = "run.json"


@dataclass
class RunPaths:
    out: Path

    @property
    def checkpoints(self) -> Path:
        return self.out / "checkpoints"

    @property
    def cache(self) -> Path:
        return self.out / "cache"

    @property
    def logs(self) -> Path:
        return self.out / "tensorboard"

    @property
    def run_file(self) -> Path:
        return self.out / RUN_FILE

    @property
    def model(self) -> Path:
        return self.out / "model"


def prepare_out_dir(out: Path, config: TrainConfig, resume: bool) -> None:
    """Refuse to overwrite: a fresh run needs an empty or new ``--out``; ``--resume`` needs a run there.

    Raises:
        ValueError: ``out`` holds another run (without ``--resume``) or other files, or ``--resume``
            finds no checkpoint, or the resumed run's configuration differs.
    """
    paths = RunPaths(out)
    if resume:
        if not paths.run_file.is_file() or latest_state(paths.checkpoints) is None:
            raise ValueError(f"--resume: {out} holds no run to resume (no {RUN_FILE} or checkpoint)")
        from .config import load_config_dict

        # settings added to the code since the run started take their defaults
        saved = load_config_dict(json.loads(paths.run_file.read_text())["config"]).to_dict()
        if saved != config.to_dict():
            diff = sorted(k for k in set(saved) | set(config.to_dict()) if saved.get(k) != config.to_dict().get(k))
            raise ValueError(f"--resume: the configuration differs from the run in {out} (settings: {', '.join(diff)})")
        return
    if out.exists():
        if paths.run_file.is_file():
            raise ValueError(f"--out {out}: holds another run; use --resume to continue it or choose another --out")
        if any(out.iterdir()):
            raise ValueError(f"--out {out}: folder exists and is not empty; choose another --out")


# model settings a run may change from its ``init`` checkpoint: none of them shapes a weight
INIT_MAY_DIFFER = ("height", "width", "min_depth", "max_depth", "depth_scale", "init_depth", "iterations",
                   *INFERENCE_SETTINGS)


class Trainer:
    """Runs a :class:`TrainConfig` into ``out``.

    Args:
        config: the validated run configuration.
        out: the run folder (checkpoints, cache, TensorBoard logs, final model).
        resume: continue the run in ``out`` from its latest checkpoint.
        command: the command line, recorded with the final model.
        show_progress: a tqdm bar on rank 0.
    """

    def __init__(self, config: TrainConfig, out: str | Path, resume: bool = False, command: str = "",
                 show_progress: bool = True, stop_after: int | None = None):
        from ..models import DeepV2cD

        self.config = config
        self.paths = RunPaths(Path(out))
        self.resume = resume
        self.command = command
        self.show_progress = show_progress
        self.stop_after = stop_after  # checkpoint and stop after this global step (--stop-after)
        self.info = D.setup(config.device)
        if config.threads > 0 and self.info.device.type == "cpu":
            torch.set_num_threads(config.threads)
        if config.deterministic:
            torch.use_deterministic_algorithms(True, warn_only=True)
        # every generator a library might draw from starts from the run's seed (a resumed run then
        # restores them from its checkpoint)
        torch.manual_seed(config.seed)
        np.random.seed(config.seed % 2**32)
        random.seed(config.seed)
        if self.info.is_main:
            prepare_out_dir(self.paths.out, config, resume)
        D.barrier(self.info)
        self.model_config = config.model_config()
        self.model = DeepV2cD(self.model_config)
        self._init_record = None
        if config.init:
            start = DeepV2cD.from_pretrained(config.init)
            # the networks are fully convolutional (the pose regressor pools to a fixed grid) and
            # the depth hypotheses are not weights, so a model trained at one input size and depth
            # range starts a run at another (driving weights start an indoor model): only these differ
            same = start.config.replace(**{k: getattr(self.model_config, k) for k in INIT_MAY_DIFFER})
            if same != self.model_config:
                other = [f.name for f in dataclasses.fields(same)
                         if getattr(same, f.name) != getattr(self.model_config, f.name)]
                raise ValueError(f"init: {config.init} has another model configuration than this run's model "
                                 f"(differs in {', '.join(other)}; only {', '.join(INIT_MAY_DIFFER)} may differ)")
            self.model.load_state_dict(start.state_dict())
            # the weights' history travels with them: the new record holds the one it started from
            self._init_record = {"path": str(config.init), "training": start.training_record}
        self.model = self.model.to(self.info.device)
        from ..models.precision import resolve_precision

        self.precision = resolve_precision(config.precision, self.info.device)
        if config.compile:
            self.model.compile_networks()
        self.net = D.wrap(EntryPoints(self.model), self.info)
        self.cache = PredictionCache(self.paths.cache)
        self.writer = None
        self._interrupted = False
        self.skipped_steps = 0
        self.history: list[dict[str, Any]] = []

    # ----------------------------------------------------------------------------------------------
    def _optimizers(self, stage: StageConfig) -> dict[str, torch.optim.Optimizer]:
        make = {
            "rmsprop-tf": lambda params, lr: TFRMSprop(params, lr=lr),
            # foreach: one multi-tensor kernel per update instead of one per parameter (same math)
            "rmsprop": lambda params, lr: torch.optim.RMSprop(params, lr=lr, foreach=True),
            "adam": lambda params, lr: torch.optim.Adam(params, lr=lr, foreach=True),
        }[self.config.optimizer]
        if stage.kind == "uncertainty":  # the head alone, at the depth network's rate
            return {"uncertainty": make(self.model.depth.uncertainty.parameters(), stage.lr_depth)}
        motion_params = list(self.model.motion.parameters())
        if stage.motion_bn_frozen:  # DeepV2D: the motion batch norm is not trained after stage 1
            frozen = {id(p) for p in motion_norm_parameters(self.model.motion)}
            motion_params = [p for p in motion_params if id(p) not in frozen]
        opts = {"motion": make(motion_params, stage.lr_motion)}
        if stage.kind == "joint":
            opts["depth"] = make(self.model.depth.parameters(), stage.lr_depth)
        return opts

    def _set_lr(self, opts, stage: StageConfig, step_in_stage: int) -> None:
        factor = learning_rate_factor(stage, step_in_stage)
        for name, opt in opts.items():
            base = stage.lr_motion if name == "motion" else stage.lr_depth
            for group in opt.param_groups:
                group["lr"] = base * factor

    def _dataset(self, stage: StageConfig, split: str, limit: int | None) -> Dataset:
        cfg = self.model_config
        options = {k: v for k, v in stage.data_options.items() if split == "train" or k not in TRAINING_ONLY_OPTIONS}
        split_file = stage.val_split_file if split != "train" and stage.val_split_file else stage.split_file
        req = DataRequest(name=stage.data, root=stage.root, split=split, split_file=split_file,
                          frames=cfg.frames, size=(cfg.height, cfg.width), limit=limit, options=options)
        if split != "train" or not stage.mix:
            return build_dataset(req)
        extra = []
        for m in stage.mix:
            data = build_dataset(DataRequest(name=m["data"], root=m.get("root"), split="train",
                                             split_file=m.get("split_file"), frames=cfg.frames,
                                             size=(cfg.height, cfg.width), limit=m.get("train_clips"),
                                             options=dict(m.get("data_options") or {})))
            extra += [data] * m.get("repeat", 1)  # the same clips again: a larger share of the draws
        return ConcatDataset([build_dataset(req), *extra])

    def _writer(self):
        if self.writer is None and self.info.is_main:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(self.paths.logs))
        return self.writer

    # ----------------------------------------------------------------------------------------------
    def run(self) -> Path | None:
        """Train every stage; returns the path of the final model (rank 0), or None if interrupted."""
        start_stage, start_step, global_step = 0, 0, 0
        resumed_state = latest_state(self.paths.checkpoints) if self.resume else None
        elapsed_before = 0.0
        if resumed_state is not None:
            meta = json.loads(resumed_state.with_suffix(".json").read_text())["info"]
            start_stage, start_step, global_step = meta["stage"], meta["step_in_stage"], meta["global_step"]
            elapsed_before = meta.get("elapsed_s", 0.0)
            self.history = meta.get("history", [])
            self.skipped_steps = meta.get("skipped_steps", 0)
            if self.info.is_main:
                print(f"resuming from step {global_step} ({resumed_state.name})", file=sys.stderr, flush=True)
        elif self.info.is_main:
            atomic_write_text(self.paths.run_file, json.dumps({"config": self.config.to_dict(),
                                                               "command": self.command}, indent=1))
        self._t0 = time.time() - elapsed_before
        previous = signal.signal(signal.SIGINT, self._on_sigint) if self.info.is_main else None
        try:
            for s_index in range(start_stage, len(self.config.stages)):
                stage = self.config.stages[s_index]
                first = start_step if s_index == start_stage else 0
                global_step = self._run_stage(s_index, stage, first, global_step, resumed_state)
                resumed_state = None
                if self._interrupted or (self.stop_after is not None and global_step >= self.stop_after):
                    return None
            return self._finish(global_step)
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
            if self.writer is not None:
                self.writer.close()
            D.cleanup(self.info)

    def _on_sigint(self, signum, frame) -> None:
        if self._interrupted:  # a second Ctrl-C stops at once
            raise KeyboardInterrupt
        self._interrupted = True
        print("\ninterrupted: saving a checkpoint, then exiting (Ctrl-C again to stop at once)", file=sys.stderr)

    def _run_stage(self, s_index: int, stage: StageConfig, first: int, global_step: int, resumed_state) -> int:
        dataset = self._dataset(stage, "train", stage.train_clips)
        sampler = DistributedSampler(dataset, num_replicas=self.info.world_size, rank=self.info.rank, shuffle=True,
                                     seed=self.config.seed + s_index, drop_last=True)
        opts = self._optimizers(stage)
        # the weight average starts with the stage (from its first step's weights)
        average = WeightAverage(self.model, stage.ema_decay) if stage.ema_decay > 0 else None
        if resumed_state is not None:
            info = load_training_state(resumed_state, self.model, opts, average=average)
            self.cache.index = dict(info.get("cache_index", {}))
            self.cache.prune()
        batches = StepBatches(sampler, stage.batch_size, first, stage.steps)
        # the loader's own generator: creating its iterator draws a base seed, which from the global
        # generator would put a resumed run's random state a draw ahead of an uninterrupted one
        loader_gen = torch.Generator().manual_seed(mix_seed(self.config.seed, s_index, first, self.info.rank, 0, 3))
        loader = DataLoader(StepClips(dataset, self.config, s_index, self.info.rank), batch_sampler=batches,
                            collate_fn=collate, num_workers=self.config.num_workers, generator=loader_gen)
        self.net.train()
        set_stage_mode(self.model, stage)
        bar = None
        if self.info.is_main and self.show_progress:
            from tqdm import tqdm

            bar = tqdm(total=stage.steps, initial=first, desc=f"{stage.name} ({stage.kind})", dynamic_ncols=True)
        step = first
        t_last, n_last = time.time(), 0
        for batch in loader:
            batch = batch.to(self.info.device)
            self._set_lr(opts, stage, step)
            gen = torch.Generator().manual_seed(mix_seed(self.config.seed, s_index, step, self.info.rank, 0, 2))
            self.model.zero_grad(set_to_none=True)  # every parameter, also those no optimiser holds
            if stage.kind == "motion":
                run_step = partial(motion_step, batch=batch, stage=stage, config=self.config, gen=gen,
                                   precision=self.precision)
            elif stage.kind == "uncertainty":
                run_step = partial(uncertainty_step, batch=batch, config=self.config, precision=self.precision)
            else:
                run_step = partial(joint_step, batch=batch, stage=stage, config=self.config, gen=gen,
                                   step=step, cache=self.cache, precision=self.precision)
            result = self._forward(run_step)
            bad = not bool(torch.isfinite(result.loss))
            if not bad:
                result.loss.backward()
                bad = any(p.grad is not None and not bool(torch.isfinite(p.grad).all())
                          for p in self.model.parameters())
            if D.all_flag(bad, self.info):
                self.skipped_steps += 1
                warnings.warn(f"step {global_step}: non-finite loss or gradient, step skipped", stacklevel=1)
                for opt in opts.values():
                    opt.zero_grad(set_to_none=True)
            else:
                torch.nn.utils.clip_grad_value_(self.model.parameters(), self.config.grad_clip)
                for opt in opts.values():
                    opt.step()
                if average is not None:
                    average.update(self.model)
                # the cache feeds the joint stages' motion network; stored un-augmented (a mirrored
                # prediction is un-flipped)
                if result.depth is not None and stage.kind == "joint":
                    store_predictions(self.cache, batch.meta, result.depth, global_step)
            step += 1
            global_step += 1
            n_last += batch.images.shape[0]
            if self.info.is_main:
                self._log(global_step, stage, result, bad, batch)
                if bar is not None:
                    rate = n_last / max(time.time() - t_last, 1e-9)
                    bar.set_postfix(loss=f"{float(result.loss.detach()):.4f}", clips_s=f"{rate:.2f}")
                    bar.update(1)
                    if n_last > 50:
                        t_last, n_last = time.time(), 0
            done = step >= stage.steps
            stop = self._interrupted or (self.stop_after is not None and global_step >= self.stop_after)
            if done and average is not None:
                average.copy_to(self.model)  # the stage ends with its average
            if (self.config.val_every and global_step % self.config.val_every == 0) or done:
                self._validate(global_step, stage, self.model if average is None or done else average.module)
            if global_step % self.config.checkpoint_every == 0 or done or stop:
                self._checkpoint(s_index, step, global_step, opts, stage, done, None if done else average)
            if stop:
                break
        if bar is not None:
            bar.close()
        return global_step

    def _forward(self, run_step):
        """Run one step's forward pass and loss; under torchrun, inside DDP's ``forward``.

        DistributedDataParallel expects one ``forward`` per backward; a step calls the motion and
        the depth network, so the whole step runs as that one ``forward``.
        """
        if not self.info.enabled:
            return run_step(self.model)
        _, result = self.net(run_step)
        return result

    def _log(self, global_step: int, stage: StageConfig, result, bad: bool, batch) -> None:
        if global_step % self.config.log_every != 0:
            return
        writer = self._writer()
        writer.add_scalar(f"loss/{stage.name}", float(result.loss.detach()), global_step)
        for k, v in result.parts.items():
            writer.add_scalar(f"parts/{k}", v, global_step)
        if result.depth is not None and global_step % (10 * self.config.log_every) == 0:
            from ..viz import colorize

            writer.add_image("depth", colorize(result.depth[0], "magma_r"), global_step, dataformats="HWC")
            if result.sigma is not None:
                writer.add_image("sigma", colorize(result.sigma[0], "viridis"), global_step, dataformats="HWC")
            gt = torch.nan_to_num(batch.depth[0], nan=0.0)
            if bool((gt > 0).any()):  # a semi-supervised data set may have no depth at all
                err = (result.depth[0] - gt).abs() / gt.clamp_min(1e-3)
                writer.add_image("abs_rel_error", colorize(err, "inferno", 0, 0.3, valid=gt > 0), global_step,
                                 dataformats="HWC")

    def _validate(self, global_step: int, stage: StageConfig, model: torch.nn.Module) -> None:
        """Validate ``model``: the trained one, or the stage's weight average where it keeps one."""
        if not self.info.is_main or stage.kind == "motion" or self.config.val_clips <= 0:
            return
        try:
            val = self._dataset(stage, "val", self.config.val_clips)
        except ValueError as exc:  # a data set without a validation split
            warnings.warn(f"validation skipped: {exc}", stacklevel=1)
            return
        metrics = validate(model, val, precision=self.precision)
        # validation puts the whole model back in train mode: the stage's frozen parts again in eval
        set_stage_mode(self.model, stage)
        if not metrics:
            warnings.warn(f"validation skipped: the {stage.data} validation clips have no depth ground truth",
                          stacklevel=1)
            return
        entry = {"global_step": global_step, "stage": stage.name, **metrics}
        if model is not self.model:
            entry["weights"] = "average"
        self.history.append(entry)
        writer = self._writer()
        for k, v in metrics.items():
            writer.add_scalar(f"val/{k}", v, global_step)
        which = ", weight average" if "weights" in entry else ""
        values = ", ".join(f"{k} {v:.4f}" for k, v in metrics.items())
        print(f"[val] step {global_step} ({stage.name}{which}): {values}", file=sys.stderr)

    def _checkpoint(self, s_index: int, step: int, global_step: int, opts, stage: StageConfig, done: bool,
                    average: WeightAverage | None) -> None:
        if not self.info.is_main:
            D.barrier(self.info)
            return
        # a finished stage resumes at the start of the next one, with fresh optimisers
        next_stage, next_step = (s_index + 1, 0) if done else (s_index, step)
        info = {
            "stage": next_stage, "step_in_stage": next_step, "global_step": global_step,
            "cache_index": dict(self.cache.index), "elapsed_s": time.time() - self._t0,
            "history": self.history, "skipped_steps": self.skipped_steps,
        }
        save_training_state(self.paths.checkpoints, global_step, self.model, {} if done else opts, info, average)
        self.cache.prune()
        D.barrier(self.info)

    def _finish(self, global_step: int) -> Path | None:
        if not self.info.is_main:
            return None
        record = {
            "config": self.config.to_dict(),
            "command": self.command,
            "steps": global_step,
            "stages": [{"name": s.name, "kind": s.kind, "data": s.data, "steps": s.steps} for s in self.config.stages],
            "wall_time_s": round(time.time() - self._t0, 1),
            "skipped_steps": self.skipped_steps,
            "validation": self.history,
            "final_validation": self.history[-1] if self.history else None,
            "torch": torch.__version__,
            "precision": self.precision,
        }
        if self._init_record:
            record["init"] = self._init_record
        self.model.save(self.paths.model, record=record)
        return self.paths.model


class EntryPoints(torch.nn.Module):
    """A module whose ``forward(run_step)`` runs ``run_step(model)``: a whole training step's forward.

    Wrapped in DistributedDataParallel (it holds the model's parameters), it makes a step that
    calls several of the model's entry points one synchronised ``forward``. It returns
    ``(loss, result)`` so that DDP finds the loss tensor among its outputs.
    """

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, run_step):
        result = run_step(self.model)
        return result.loss, result
