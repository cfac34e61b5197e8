"""The exceptions of the package.

Every error of the runtime arrives as one of `LoadError` (the model file), `RunError` (a
call's inputs: point counts, non-finite coordinates, too many objects, ...) or
`TokenizerError` (a token the model's vocabulary lacks), each carrying the runtime's stable
integer `code` (the same numbers as the C ABI's status codes) and the `variant` name of the
error (`"PointCount"`, `"CrcMismatch"`, ...). An instruction that cannot be read (English the
parser refuses, or a structured word outside the choices) is an `InstructionError`, which has
no runtime code. All of them derive from `StructFormerError`.
"""


class StructFormerError(Exception):
    """Base class of the package's errors: `code` (int or None) and `variant` (str or None)."""

    def __init__(self, message, code=None, variant=None):
        super().__init__(message)
        self.message = message
        self.code = code
        self.variant = variant

    def __str__(self):
        if self.code is None:
            return self.message
        return f"{self.message} (code {self.code}, {self.variant})"


class LoadError(StructFormerError):
    """The model file cannot be used (bad magic, CRC mismatch, unsupported configuration, ...)."""


class RunError(StructFormerError):
    """A call's inputs cannot be run (point count, non-finite point, too many objects, ...)."""


class TokenizerError(StructFormerError):
    """A token or value the model's vocabulary does not have."""


class InstructionError(StructFormerError, ValueError):
    """An instruction that cannot be read: the parser's message, or the structured word and its choices."""
