"""Moved to :mod:`cartpipe.apps.synth` (issue #17); this name keeps scripts written for cartpipe 0.1 working."""

import warnings

from cartpipe.apps.synth import *  # noqa: F403
from cartpipe.apps.synth import __all__  # noqa: F401

warnings.warn("cartpipe.synth moved to cartpipe.apps.synth; import it from there", DeprecationWarning, stacklevel=2)
