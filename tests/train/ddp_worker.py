"""Run under torchrun by test_distributed.py: train, then write this rank's weights."""

import os
import sys

from safetensors.torch import save_file

from deepv2cd.train import Trainer, load_config

config_path, out = sys.argv[1], sys.argv[2]
trainer = Trainer(load_config(config_path), out, show_progress=False)
model = trainer.model
rank = trainer.info.rank
trainer.run()
save_file({k: v.contiguous() for k, v in model.state_dict().items()}, os.path.join(out, f"rank{rank}.safetensors"))
