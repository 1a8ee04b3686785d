"""The estimator and pipeline settings a log records, read defensively.

A fused session writes its ``EstimatorConfig`` and ``PipelineSettings`` into the log's ``vtloc_session``
metadata (JSON), so that a replay reproduces it; a sim log without them records its scenario, whose wrist
play the estimator takes. Metadata comes from a file and carries no checksum, so one flipped byte can
break it: every entry is parsed and checked as strictly as a config file, and a bad one is reported and
replaced by the ``replay`` session profile's settings, never raised.
"""

from __future__ import annotations

import dataclasses
import json
import logging

from vtloc.frontends.core import typed_config
from vtloc.frontends.core.errors import ConfigError
from vtloc.fusion.estimator.config import EstimatorConfig
from vtloc.fusion.pipeline.settings import PipelineSettings
from vtloc.fusion.session.profile import load_session_profile

log = logging.getLogger(__name__)


def settings_from(metadata: dict, problems: list[str] | None = None):
    """(EstimatorConfig, PipelineSettings) of a log: those it records, else the ``replay`` profile's.

    The metadata comes from a file and carries no checksum: an entry that does not parse or holds an
    unknown or impossible setting is replaced by the profile's, never raised, and reported: appended to
    ``problems`` when given (the caller says it), else logged as a warning.
    """
    session = metadata.get("vtloc_session", {})
    profile = load_session_profile("replay")
    base = profile.estimator_config()
    est = _logged(EstimatorConfig, base, session, "estimator_config", problems)
    if est is None:
        est = base
        if "estimator_config" not in session:
            est = _scenario_play(metadata, est, problems)
    settings = _logged(PipelineSettings, profile.pipeline, session, "pipeline_settings", problems)
    return est, settings or profile.pipeline


def _bad_entry(where: str, why, problems: list[str] | None) -> None:
    text = f"log metadata {where} is invalid ({why}); using the replay profile's settings instead"
    if problems is None:
        log.warning("%s", text)
    else:                 # the caller reports it (once)
        problems.append(text)


def _logged(cls, base, session: dict, key: str, problems: list[str] | None):
    """``cls`` from the JSON text at ``session[key]`` over ``base``; None when absent or invalid."""
    if key not in session:
        return None
    try:
        data = json.loads(session[key])
        if not isinstance(data, dict):
            raise ConfigError(f"expected a JSON object, got {type(data).__name__}")
        return typed_config.from_dict(cls, {**typed_config.to_dict(base), **data}, source="")
    except (ValueError, TypeError, RecursionError) as exc:
        _bad_entry(f"vtloc_session.{key}", str(exc).removeprefix(": "), problems)
        return None


def _scenario_play(metadata: dict, est: EstimatorConfig, problems: list[str] | None) -> EstimatorConfig:
    """A sim log without session settings: the estimator's wrist play is the scenario's."""
    try:
        scen = json.loads(metadata.get("sim", {}).get("scenario_config", "{}") or "{}")
        play = scen.get("play", {}).get("play_deg") if isinstance(scen, dict) else None
        if not play:
            return est
        return dataclasses.replace(est, play_deg=float(play))
    except (ValueError, TypeError, AttributeError, RecursionError) as exc:
        _bad_entry("sim.scenario_config", exc, problems)
        return est
