"""Exception types. Every user-facing failure names the thing that is wrong and the fix."""


class SysidError(Exception):
    """Base class of all errors raised for user mistakes; the CLI prints these as one line."""


class DataError(SysidError, ValueError):
    """Bad input data: names the file, column, row and what to do about it."""


class FitError(SysidError, RuntimeError):
    """A fit cannot be done or did not converge: says what is missing and what to add."""
