"""``--frontends`` on every command that runs the pipeline: an unknown frontend name or key is a usage
error naming it, before any work starts."""

import pytest

from vtloc.fusion.cli.main import main


def _cli(capsys, *argv) -> tuple[int, str]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:          # argparse: usage errors
        code = exc.code
    return code, capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    ["demo"], ["replay", "a.mcap", "--out", "b.mcap"], ["run", "--robot", "127.0.0.9", "--out", "x.mcap"],
    ["bench", "accuracy"],
])
@pytest.mark.parametrize("value, named", [("gradient", "'gradient'"), ("edge=paper", "'edge'"),
                                          ("poe=fast", "'fast'")])
def test_an_unknown_frontend_name_or_key_is_refused_by_name(argv, value, named, capsys):
    code, err = _cli(capsys, *argv, "--frontends", value)
    assert code == 2 and "argument --frontends" in err and named in err and "Traceback" not in err, err


@pytest.mark.parametrize("argv", [["replay", "a.mcap", "--out", "b.mcap"],
                                  ["run", "--robot", "127.0.0.9", "--out", "x.mcap"]])
def test_commands_that_run_one_pipeline_refuse_both(argv, capsys):
    code, err = _cli(capsys, *argv, "--frontends", "both")
    assert code == 2 and "both" in err, err
