"""cartpipe: a stack machine for meshes that measures articular cartilage.

The engine lives here (values, registry, pipeline loading, executor, I/O, CLI);
the geometry lives in the ``kernels`` package.
"""

from importlib.metadata import PackageNotFoundError, version as _dist_version

try:
    __version__ = _dist_version("cartpipe")
except PackageNotFoundError:  # running from a source checkout that is not installed
    __version__ = "0.1.0+source"

from cartpipe.errors import CartpipeError, KernelError, UserError
from cartpipe.registry import Input, Output, Param, kernel
from cartpipe.values import Mesh, Scalar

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
]
