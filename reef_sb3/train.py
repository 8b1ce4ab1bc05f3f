"""``python -m reef_sb3.train`` (console script ``reef-train``): see :mod:`reef_sb3.zoo.train`."""

import sys

from reef_sb3.zoo.train import main

if __name__ == "__main__":
    sys.exit(main())
