"""The frontend choice (fusion/pipeline/frontend_choice.py): spelled per frontend, checked by name, kept in
the pipeline settings and in a log's metadata, so that a replay reproduces it."""

import argparse
import dataclasses
import json

import pytest

from vtloc.frontends.core import typed_config
from vtloc.fusion.pipeline.frontend_choice import (
    FrontendChoice,
    frontends_type,
    parse_frontend_sets,
    parse_frontends,
)
from vtloc.fusion.pipeline.settings import PipelineSettings
from vtloc.fusion.session.logged_settings import settings_from


def test_a_method_name_sets_every_frontend_and_a_list_sets_each_named_one():
    assert parse_frontends("paper") == FrontendChoice("paper", "paper", "paper")
    assert parse_frontends("improved") == FrontendChoice()
    mixed = parse_frontends("edges=paper, poe=improved,tactile=paper")
    assert (mixed.edges, mixed.poe, mixed.tactile) == ("paper", "improved", "paper")
    assert parse_frontends("poe=paper") == FrontendChoice(poe="paper")     # the others stay improved
    assert mixed.name == "edges=paper,poe=improved,tactile=paper" and parse_frontends("paper").name == "paper"
    assert parse_frontend_sets("both") == (FrontendChoice(), FrontendChoice.uniform("paper"))
    assert parse_frontend_sets("edges=paper") == (FrontendChoice(edges="paper"),)


@pytest.mark.parametrize(("text", "named"), [
    ("fancy", "'fancy'"), ("edges=fancy", "'fancy'"), ("lidar=paper", "'lidar'"), ("edges=paper,edges=paper", "edges"),
    ("", "''"), ("edges=paper,", "''"),
])
def test_an_unknown_name_or_key_is_refused_by_name(text, named):
    with pytest.raises(ValueError, match=named):
        parse_frontends(text)


def test_both_is_refused_where_one_pipeline_runs_and_argparse_reports_a_usage_error():
    with pytest.raises(ValueError, match="both"):
        parse_frontend_sets("both", allow_both=False)
    with pytest.raises(argparse.ArgumentTypeError, match="'tactil'"):
        frontends_type()("tactil=paper")
    with pytest.raises(ValueError, match="edges"):
        FrontendChoice(edges="gradient")


def test_the_settings_hold_the_choice_and_refuse_an_unknown_key_or_method_naming_it():
    settings = typed_config.from_dict(PipelineSettings, {"frontends": {"edges": "paper"}}, source="profile.yaml")
    assert settings.frontends == FrontendChoice(edges="paper") and settings.sequential_from_paper
    assert not PipelineSettings().sequential_from_paper                  # improved edges: vision's prior
    assert PipelineSettings(frontends=FrontendChoice.uniform("paper")).heading_spacing_m == 0.10
    with pytest.raises(ValueError, match=r"frontends\.lidar"):
        typed_config.from_dict(PipelineSettings, {"frontends": {"lidar": "paper"}}, source="profile.yaml")
    with pytest.raises(ValueError, match="fancy"):
        typed_config.from_dict(PipelineSettings, {"frontends": {"poe": "fancy"}}, source="profile.yaml")


def _metadata(settings: PipelineSettings) -> dict:
    return {"vtloc_session": {"pipeline_settings": json.dumps(dataclasses.asdict(settings))}}


def test_a_log_records_the_choice_and_a_replay_reads_it_back():
    recorded = PipelineSettings(frontends=parse_frontends("edges=paper,tactile=paper"))
    _, replayed = settings_from(_metadata(recorded))
    assert replayed.frontends == recorded.frontends and replayed == recorded


def test_a_damaged_choice_in_a_log_is_reported_and_replaced_by_the_profiles():
    meta = _metadata(PipelineSettings())
    data = json.loads(meta["vtloc_session"]["pipeline_settings"])
    data["frontends"]["edges"] = "sparkly"
    meta["vtloc_session"]["pipeline_settings"] = json.dumps(data)
    problems: list[str] = []
    _, settings = settings_from(meta, problems)
    assert settings.frontends == FrontendChoice() and len(problems) == 1 and "sparkly" in problems[0]
