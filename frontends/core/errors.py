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
