"""Test-suite settings.

Small torch networks on a 2-core machine run far slower with torch's default intra-op
threads than with one (the threads contend with the env and with each other), so the suite
uses one thread.
"""

import torch

torch.set_num_threads(1)
