"""Moved to :mod:`cartpipe.apps.precision_synth` (issue #17); this name keeps scripts written for cartpipe 0.1 working."""

import warnings

from cartpipe.apps.precision_synth import *  # noqa: F403
from cartpipe.apps.precision_synth import RescanOptions, make_rescans, random_rigid_motion  # noqa: F401

warnings.warn("cartpipe.precision_synth moved to cartpipe.apps.precision_synth; import it from there",
              DeprecationWarning, stacklevel=2)
