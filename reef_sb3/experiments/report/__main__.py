"""``python -m reef_sb3.experiments.report DIR ...``: :func:`reef_sb3.experiments.report.main`."""

import sys

from reef_sb3.experiments.report.command import main

sys.exit(main())
