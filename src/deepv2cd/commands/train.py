"""``deepv2cd train``: run a training configuration (two stages, resumable, torchrun-ready)."""

from __future__ import annotations

import argparse
import shlex
import sys

NAME = "train"
HELP = "train a model from a YAML configuration (resumable; torchrun for several GPUs)"
DESCRIPTION = """Train DeepV2cD (or plain DeepV2D with model.uncertainty_head=false) from a YAML file that
holds every setting; --set KEY=VALUE overrides any one of them (dotted keys, list indices, YAML
values). Checkpoints are written atomically every checkpoint_every steps and at exit (Ctrl-C saves
and exits); --resume continues a killed run from its last checkpoint with the same result."""
EXAMPLE = """examples:
  deepv2cd train --config configs/cpu-synthdrive.yaml --out runs/cpu
  deepv2cd train --config configs/cpu-synthdrive.yaml --out runs/cpu --resume
  deepv2cd train --config configs/cpu-synthdrive.yaml --out runs/quick --set stages.1.steps=50
  deepv2cd train --out runs/cpu --export-latest runs/cpu/model-latest
  deepv2cd train --out runs/cpu --release weights/my-model --description "what it is"
  torchrun --nproc_per_node 4 -m deepv2cd train --config configs/paper-vkitti2-kitti.yaml --out runs/paper"""


def add_arguments(parser) -> None:
    parser.add_argument("--config", help="YAML file with the run's settings")
    parser.add_argument("--out", default=None, help="run folder (default: runs/<config name>)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override one setting, e.g. --set stages.0.steps=100 (repeatable)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--stop-after", type=int, default=None, metavar="STEP",
                        help="checkpoint and stop after this global step (continue later with --resume)")
    parser.add_argument("--export-latest", metavar="PATH", default=None,
                        help="write the model of the latest checkpoint of the run in --out to PATH and exit "
                             "(for a run stopped before its end)")
    parser.add_argument("--release", metavar="PATH", default=None,
                        help="write the finished model of the run in --out to PATH with a record listing every "
                             "run it descends from (init chains), their commands, steps and validation, and exit")
    parser.add_argument("--description", default="", help="with --release: one sentence on what the model is")
    parser.add_argument("--refine-poses", action=argparse.BooleanOptionalAction, default=None,
                        help="with --release: turn the photometric pose refinement of predict on (or off) in the "
                             "released model (default: as the run's model config)")


def run(args) -> int:
    from pathlib import Path

    from ..train import Trainer, load_config

    if args.export_latest:
        if not args.out:
            raise ValueError("--export-latest: name the run folder with --out")
        from ..train.state import export_latest

        path = export_latest(args.out, args.export_latest)
        print(f"model of {args.out}'s latest checkpoint written to {path}.safetensors (+ .json)")
        return 0
    if args.release:
        if not args.out:
            raise ValueError("--release: name the finished run's folder with --out")
        from ..models import DeepV2cD
        from ..train.state import release_record

        source = Path(args.out) / "model"
        if not source.with_suffix(".safetensors").is_file():
            raise FileNotFoundError(f"{source}.safetensors: the run in {args.out} has not finished "
                                    "(use --export-latest for a stopped run)")
        model = DeepV2cD.from_pretrained(str(source))
        if args.refine_poses is not None:  # an inference setting: the weights are the run's
            model = model.with_settings(photometric_refinement=args.refine_poses)
        model.save(args.release, record=release_record(model.training_record, args.description))
        print(f"{source} released as {args.release}.safetensors (+ .json)")
        return 0
    if not args.config:
        raise ValueError("--config: a training run needs a configuration file")
    config = load_config(args.config, args.overrides)
    out = Path(args.out) if args.out else Path("runs") / Path(args.config).stem
    command = "deepv2cd " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    model_path = Trainer(config, out, resume=args.resume, command=command,
                         show_progress=not args.no_progress, stop_after=args.stop_after).run()
    if model_path is not None:
        print(f"model written to {model_path}.safetensors (+ .json)")
    return 0
