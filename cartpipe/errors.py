"""Errors a user can act on (exit code 2) versus internal errors (exit code 1)."""

from __future__ import annotations


class CartpipeError(Exception):
    """Base class of every error cartpipe raises on purpose."""


class UserError(CartpipeError):
    """Bad input from the user: a pipeline, a mesh file, a parameter.

    Parameters
    ----------
    message : str
        What is wrong, in one sentence.
    file : str, optional
        The file the problem is in (pipeline or mesh).
    line : int, optional
        1-based line number in ``file`` (pipeline files).
    step : str, optional
        The step, e.g. ``"step 3 (stitch)"``.
    hint : str, optional
        What the user should do about it.
    """

    exit_code = 2

    def __init__(self, message, *, file=None, line=None, step=None, hint=None):
        super().__init__(message)
        self.message = message
        self.file = None if file is None else str(file)
        self.line = line
        self.step = step
        self.hint = hint

    def located(self, *, file=None, line=None, step=None):
        """Fill in location fields that are still unknown and return self."""
        if self.file is None and file is not None:
            self.file = str(file)
        if self.line is None:
            self.line = line
        if self.step is None:
            self.step = step
        return self

    def __str__(self):
        where = ""
        if self.file:
            where = self.file + (f":{self.line}" if self.line else "")
        parts = [p for p in (where, self.step) if p]
        text = (": ".join(parts) + ": " if parts else "") + self.message
        if self.hint:
            text += f" ({self.hint})"
        return text


class KernelError(UserError):
    """A kernel refuses its input (e.g. volume of an open mesh, d0 too small).

    The executor adds the pipeline file, line and step before reporting it.
    """


class PipelineError(UserError):
    """The pipeline file itself is invalid (syntax, unknown kernel, stack check)."""


class MeshFileError(UserError):
    """A mesh file cannot be read, is empty, or holds NaN/Inf coordinates.

    ``file`` is the mesh file; it is shown after the pipeline's location (file:line and
    step, added by the executor), never with a pipeline line number attached to it.
    """

    def __init__(self, message, *, file=None, line=None, step=None, hint=None):
        super().__init__(message, line=line, step=step, hint=hint)
        self.mesh_file = None if file is None else str(file)

    def __str__(self):
        where = ""
        if self.file:
            where = self.file + (f":{self.line}" if self.line else "")
        parts = [p for p in (where, self.step, self.mesh_file) if p]
        text = (": ".join(parts) + ": " if parts else "") + self.message
        if self.hint:
            text += f" ({self.hint})"
        return text
