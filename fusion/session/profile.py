"""Session profiles: the estimator and pipeline settings a kind of session runs with.

A profile lives in ``configs/session/<name>.yaml``: ``demo`` (``vtloc demo`` and ``bench accuracy``),
``online`` (``vtloc run``) and ``replay`` (``vtloc replay`` of a log that records no settings of its own).
``estimator`` overrides keys of ``configs/estimator/default.yaml``; ``pipeline`` sets the
``PipelineSettings``; ``scenario_overrides`` (sim sessions only) override keys of the scenario.
Unknown keys and impossible values are refused at load, naming the file and the key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vtloc.frontends.core import typed_config
from vtloc.fusion.estimator.config import EstimatorConfig, load_estimator_config
from vtloc.fusion.pipeline.settings import PipelineSettings


@dataclass(frozen=True)
class SessionProfile:
    estimator: dict[str, Any] = field(default_factory=dict)
    pipeline: PipelineSettings = field(default_factory=PipelineSettings)
    scenario_overrides: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        known = {f.name for f in dataclasses.fields(EstimatorConfig)}
        unknown = sorted(set(self.estimator) - known)
        if unknown:
            raise ValueError(f"estimator.{unknown[0]}: not an estimator setting (known: {', '.join(sorted(known))})")

    def estimator_config(self, base: EstimatorConfig | None = None,
                         source: str = "session profile") -> EstimatorConfig:
        """``base`` (default: ``configs/estimator/default.yaml``) with this profile's overrides, checked."""
        data = {**typed_config.to_dict(base or load_estimator_config()), **self.estimator}
        return typed_config.from_dict(EstimatorConfig, data, source, where="estimator")


def load_session_profile(name_or_path: str | Path = "demo") -> SessionProfile:
    """A profile by name (``configs/session/<name>.yaml``) or by path; its estimator overrides are checked
    at load too, naming the file and the key."""
    path = typed_config.resolve_config("session", name_or_path)
    profile = typed_config.load_yaml(SessionProfile, path)
    profile.estimator_config(source=str(path))
    return profile
