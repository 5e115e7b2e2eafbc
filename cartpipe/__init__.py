"""cartpipe: a stack machine for meshes that measures articular cartilage.

The engine lives here (values, registry, pipeline loading, executor, I/O, batch, the
Python API), the numerical library in ``cartpipe.geometry`` and ``cartpipe.stats``, the
kernels in ``cartpipe.kernels`` (the repository's top-level ``kernels/`` folder), the
applications (command line, synth, precision, inspect) in ``cartpipe.apps`` and the
built-in pipelines in ``cartpipe.pipelines`` (``pipelines/``).
"""

from importlib.metadata import PackageNotFoundError, version as _dist_version


def _map_checkout_folders():
    """In a source checkout, import ``kernels/`` and ``pipelines/`` as ``cartpipe.kernels``/``.pipelines``.

    An install maps them so (pyproject.toml's package-dir); a checkout on ``sys.path``
    (tests, a clone without install, several worktrees sharing one venv) gets the same
    names for its own folders, never another checkout's.
    """
    import importlib.util
    import sys
    from pathlib import Path

    here = Path(__file__).resolve().parent
    root = here.parent
    if not (root / "pyproject.toml").is_file():
        return
    for name in ("kernels", "pipelines"):
        init = root / name / "__init__.py"
        if f"cartpipe.{name}" in sys.modules or (here / name).exists() or not init.is_file():
            continue
        spec = importlib.util.spec_from_file_location(f"cartpipe.{name}", init,
                                                      submodule_search_locations=[str(init.parent)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        globals()[name] = module


_map_checkout_folders()

try:
    __version__ = _dist_version("cartpipe")
except PackageNotFoundError:  # running from a source checkout that is not installed
    __version__ = "0.1.0+source"

from cartpipe.errors import CartpipeError, KernelError, UserError

# Everything else is imported on first use (module __getattr__), so that `import cartpipe`
# stays cheap: the kernel-writing names pull in numpy, the Python API the engine.
_LAZY = {
    "Input": "cartpipe.registry",
    "Output": "cartpipe.registry",
    "Param": "cartpipe.registry",
    "kernel": "cartpipe.registry",
    "Mesh": "cartpipe.values",
    "Scalar": "cartpipe.values",
    "run": "cartpipe.api",
    "Result": "cartpipe.api",
    "BatchResult": "cartpipe.api",
}


def __getattr__(name):
    import importlib

    if name == "batch":  # the `cartpipe batch` command's module, callable as the Python API
        return importlib.import_module("cartpipe.batch")
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'cartpipe' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_LAZY, "batch"])


__all__ = [
    "__version__",
    "CartpipeError",
    "KernelError",
    "UserError",
    "Input",
    "Output",
    "Param",
    "kernel",
    "Mesh",
    "Scalar",
    "run",
    "batch",
    "Result",
    "BatchResult",
]
