"""Sub-commands of the ``deepv2cd`` command line, one module each (see :mod:`deepv2cd.cli`)."""
