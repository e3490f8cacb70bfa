"""Error types that end a command with a one-line message and exit code 2."""


class SfdeployError(Exception):
    """A user-facing problem (bad input, unreachable link, unsafe file).

    The CLI prints ``error: <message>`` on one line and exits with code 2.
    """


class InputError(SfdeployError):
    """A file or argument given by the user is missing, malformed or out of range."""


class UnsafeCheckpointError(SfdeployError):
    """A checkpoint refers to code outside the allow-list (possible code execution)."""


class LinkError(SfdeployError):
    """A vehicle link could not be opened, or failed during flight."""


class SafetyStop(SfdeployError):
    """The safety monitor stopped the flight; the message says why."""
