"""The applications built on the engine, the geometry library and the kernels.

``cli`` (the ``cartpipe`` command), ``synth`` (synthetic specimens with analytic truth),
``precision`` and ``precision_synth`` (accuracy and precision studies) and ``inspect``
(what is wrong with a mesh file). Apps may import everything; nothing but apps imports
them (tests/test_layers.py).
"""
