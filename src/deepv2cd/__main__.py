"""``python -m deepv2cd`` (and ``torchrun -m deepv2cd``) runs the command line."""

import sys

from .cli import main

sys.exit(main())
