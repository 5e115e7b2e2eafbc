"""Statistics of measurements: summaries of a per-vertex field, and the precision and accuracy
estimators of Ateshian et al. (1991). numpy and scipy only, like :mod:`cartpipe.geometry`."""
