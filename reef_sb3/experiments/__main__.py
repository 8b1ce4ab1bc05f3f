"""``python -m reef_sb3.experiments`` (console script ``reef-experiment``): see
:mod:`reef_sb3.experiments.cli`."""

import sys

from reef_sb3.experiments.cli import main

sys.exit(main())
