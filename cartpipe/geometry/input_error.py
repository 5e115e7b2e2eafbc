"""The error a geometry algorithm raises for input it cannot measure (kernels turn it into KernelError)."""

from __future__ import annotations


class InputError(ValueError):
    """Input an algorithm refuses: the message names what is wrong, ``hint`` what to do.

    Examples
    --------
    >>> error = InputError("the two surfaces are the same", hint="give two different files")
    >>> str(error), error.hint
    ('the two surfaces are the same', 'give two different files')
    """

    def __init__(self, message: str, hint: str | None = None):
        super().__init__(message)
        self.hint = hint
