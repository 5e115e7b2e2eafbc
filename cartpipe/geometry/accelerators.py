"""Optional compiled accelerators: imported when installed, never required.

cartpipe's spatial queries run everywhere on libigl (closest points and first ray hits,
float64), which has wheels for Linux x86_64 and aarch64, macOS, Windows and CPython
3.10-3.14. Two faster libraries are used instead where they are installed: fcpw for the
closest face (:mod:`cartpipe.geometry.closest_point`) and Embree, through embreex, for
rays (:mod:`cartpipe.geometry.raycast`). They have no Linux aarch64 wheels, so pip installs
them everywhere else (pyproject.toml's markers) and the code falls back on libigl where
they are missing. Both paths give the same results: the distances are computed on the
face found, in float64, by cartpipe's own code.

Set the environment variable ``CARTPIPE_ACCELERATORS=off`` to use libigl only (to
reproduce on x86_64 what an aarch64 machine computes).

Examples
--------
>>> optional_module("a_module_that_is_not_installed") is None
True
"""

from __future__ import annotations

import importlib
import os

#: Environment variable that turns the accelerators off (value ``off``, ``0`` or ``no``).
SWITCH = "CARTPIPE_ACCELERATORS"
# Modules found missing once: a failed import is not retried at every index built.
_MISSING: set = set()


def accelerators_enabled() -> bool:
    """Whether optional accelerators may be used (``CARTPIPE_ACCELERATORS`` is not off)."""
    return os.environ.get(SWITCH, "").strip().lower() not in {"off", "0", "no", "false"}


def optional_module(name: str):
    """The module ``name`` if it is installed and accelerators are enabled, else None.

    Parameters
    ----------
    name : str
        An importable module name, e.g. ``"fcpw"``.

    Returns
    -------
    module or None
    """
    if not accelerators_enabled() or name in _MISSING:
        return None
    try:
        return importlib.import_module(name)
    except ImportError:
        _MISSING.add(name)
        return None
