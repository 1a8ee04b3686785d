"""vtloc's typed exceptions. Every error vtloc raises on purpose derives from VtlocError."""

from __future__ import annotations


class VtlocError(Exception):
    """Root of vtloc's own errors; a script can catch this one type."""


class ConfigError(VtlocError, ValueError):
    """A config file or value is invalid: unknown key, wrong type or impossible value."""


class MeshError(VtlocError):
    """A mesh cannot be loaded or is implausible (units, emptiness)."""


class InputError(VtlocError, ValueError):
    """An input record (image, pose, depth) is malformed."""


class MeasurementError(VtlocError, ValueError):
    """A measurement is non-finite or its covariance is not a valid covariance."""


class LogError(VtlocError):
    """An MCAP log cannot be read or written."""


class MissingTopicError(LogError):
    """A log lacks a topic that the reader requires."""


class RobotError(VtlocError):
    """The robot or its connection failed."""


class ConnectionLostError(RobotError):
    """The robot connection dropped or its data went stale."""


class SafetyError(RobotError):
    """A command was refused before sending because it breaks a safety limit."""


class EstimatorError(VtlocError):
    """The estimator was used wrongly (not for degenerate data, which it reports instead)."""


class ProtectiveStopError(RobotError):
    """The controller reports a protective stop."""


class OutputError(VtlocError):
    """An output cannot be written: it is an input, it exists (without ``--force``), another process
    writes it, or the disk refused the data."""


class Interrupted(KeyboardInterrupt):
    """A signal (SIGINT or SIGTERM) asked the process to stop; ``signum`` says which, so that the command
    line exits with 128 + signum (130, 143)."""

    def __init__(self, signum: int, detail: str = ""):
        import signal

        self.signum = int(signum)
        name = signal.Signals(self.signum).name if self.signum in signal.Signals._value2member_map_ else str(signum)
        super().__init__(f"interrupted by {name}" + (f"; {detail}" if detail else ""))
