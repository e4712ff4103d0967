"""Exceptions. `UserError`s become one line on stderr and exit code 2, never a traceback."""


class MpcBenchError(Exception):
    """Base class of mpcbench's own errors."""


class UserError(MpcBenchError):
    """Bad input from the user (file, key, CLI argument): exit code 2."""


class ProblemError(UserError):
    """A problem or solver file is invalid: `FILE: KEY: expected ..., got ...`."""

    def __init__(self, file: str, key: str, expected: str, got: object):
        self.file, self.key, self.expected, self.got = str(file), key, expected, got
        super().__init__(f"{file}: {key}: expected {expected}, got {_show(got)}")


class BackendUnavailable(UserError):
    """A solver preset needs a package that is not installed."""


def _show(value: object) -> str:
    if isinstance(value, str):
        return value if value.startswith(("<", "'")) else repr(value)
    text = repr(value)
    return text if len(text) < 80 else text[:77] + "..."
