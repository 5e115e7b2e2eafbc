"""Built-in cartpipe kernels: one module per kernel (or per tight family).

Each module holds a pure numpy function that does the geometry (documented and
tested on its own) and a thin registered kernel that adapts it to the stack.
Modules starting with ``_`` are shared helpers, not kernels.
"""
