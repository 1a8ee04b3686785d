"""``vtloc inspect LOG.mcap``: what a log holds and what is wrong with it.

Topics with schema names and message counts, the time range, metadata and the rig, which topic feeds
which input, the records that decode, and the problems found: truncation, damaged chunks, skipped frames
and missing expected topics. A ROS 2 bag (``vtloc inspect BAG [--map MAP]``) is read through its topic
map: the report says which bag topic feeds which input, what is missing by name, and whether the bag can
be replayed.
``--json PATH`` (``-`` = stdout) writes the same as JSON. ``--example OUT.mcap`` first writes a small
synthetic log with every record type, then inspects it.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", nargs="?", type=Path, help="the MCAP log or ROS 2 bag to inspect")
    parser.add_argument("--map", metavar="MAP", default=None,
                        help="topic map of a ROS 2 bag: a name in configs/ros2/ or a YAML path (default: default)")
    parser.add_argument("--json", metavar="PATH", help="also write the report as JSON (- = stdout)")
    parser.add_argument("--example", metavar="OUT.mcap", type=Path,
                        help="write a small synthetic log with every record type to OUT.mcap, then inspect it")
    parser.add_argument("--require", metavar="TOPIC", action="append", default=[],
                        help="report TOPIC as missing if the log lacks it (repeatable)")
    parser.add_argument("--no-decode", action="store_true",
                        help="skip decoding the messages (faster; bad frames, and damaged chunks of a log "
                             "that has a summary, are then not found)")
    parser.add_argument("--strict", action="store_true", help="exit with status 1 when any problem is found")
    from vtloc.fusion.cli.options import add_force

    add_force(parser)


def expected_topics(rig) -> list[str]:
    """The topics a vtloc log recorded with ``rig`` should have."""
    from vtloc.fusion.log import topics

    return topics.expected(rig)


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else path.stat().st_size


def inspect_log(path: str | Path, decode: bool = True, require: list[str] | tuple = (), topic_map=None) -> dict:
    """The inspection report of one log or bag, as a JSON-ready dict."""
    from vtloc.fusion.log.source import open_log

    reader = open_log(path, topic_map, warn=False)     # the report lists the problems: no warnings beside it
    rig = reader.rig
    expected = list(require) + reader.expected_topics()
    have = set(reader.topic_info())
    missing = sorted({t for t in expected if t not in have})
    refused = reader.refusal()
    records: Counter = Counter()
    if decode and not refused:
        from tqdm import tqdm

        # disable=None: a progress bar on an interactive stderr only, never in pipes or CI logs
        for rec in tqdm(reader.records(estimates=True), desc="decoding", unit=" records",
                        disable=None, leave=False, file=sys.stderr):
            records[type(rec).__name__] += 1
    span = reader.time_range_ns
    problems = list(reader.problems)
    partial = getattr(reader, "partial", None)      # a vtloc log that was not finished (a bag has no mark)
    if partial is not None:
        problems.insert(0, "partial: " + ", ".join(f"{k} {v}" for k, v in partial.items()))
    problems += [f"cannot replay: {line}" for line in refused]
    problems += [f"missing expected topic {t}" for t in missing]
    bag = "ros2_bag" in reader.metadata
    if bag:      # a vtloc log's inputs are its expected topics, reported above
        problems += [f"missing input: {i.line()}" for i in reader.inputs if not i.ok and not i.required]
    else:
        problems += _settings_problems(reader.metadata)
    problems += [f"{n} bad message(s) skipped on {t}" for t, n in sorted(reader.skipped.items())]
    return {
        "path": str(path),
        "kind": "ros2 bag" if bag else "vtloc log",
        "size_bytes": _size(Path(path)),
        "complete": reader.complete and partial is None,
        "partial": partial,
        "messages": reader.message_count,
        "time_range_ns": list(span) if span else None,
        "duration_s": (span[1] - span[0]) / 1e9 if span else 0.0,
        "topics": [{"topic": i.topic, "schema": i.schema_name, "encoding": i.message_encoding,
                    "messages": i.messages, "first_ns": i.first_ns, "last_ns": i.last_ns}
                   for i in reader.topic_info().values()],
        "metadata": reader.metadata,
        "rig": None if rig is None else {
            "name": rig.name,
            "cameras": [{"name": c.name, "width": c.width, "height": c.height, "fx": c.fx, "fy": c.fy,
                         "cx": c.cx, "cy": c.cy, "has_depth": c.has_depth} for c in rig.cameras],
            "gelsight": {"width": rig.gelsight.width, "height": rig.gelsight.height,
                         "pixmm": rig.gelsight.pixmm, "gel_distance_mm": rig.gelsight.gel_distance_mm},
        },
        "inputs": [i.to_json() for i in reader.inputs],
        "notes": list(getattr(reader, "notes", [])),
        "decoded": decode and not refused,
        "records": dict(sorted(records.items())),
        "skipped": dict(sorted(reader.skipped.items())),
        "missing_topics": missing,
        "problems": problems,
    }


def _settings_problems(metadata: dict) -> list[str]:
    """What is wrong with the session settings the log records (a replay would fall back to its profile)."""
    from vtloc.fusion.session.logged_settings import settings_from

    problems: list[str] = []
    settings_from(metadata, problems)
    return problems


def format_report(report: dict) -> str:
    from vtloc.fusion.eval.report import markdown_table

    partial = report.get("partial")
    state = ("complete" if report["complete"] else
             f"PARTIAL ({partial.get('reason', 'unknown')})" if partial else "INCOMPLETE (truncated or damaged)")
    what = "bag" if report.get("kind") == "ros2 bag" else "log"
    lines = [f"{what}: {report['path']} ({report['size_bytes']} bytes, {state})"]
    span = report["time_range_ns"]
    if span:
        lines.append(f"time: {span[0]} .. {span[1]} ns ({report['duration_s']:.3f} s), "
                     f"{report['messages']} messages")
    else:
        lines.append("time: no messages")
    rig = report["rig"]
    if rig:
        cams = ", ".join(f"{c['name']} {c['width']}x{c['height']} fx={c['fx']:g}" +
                         (" +depth" if c["has_depth"] else "") for c in rig["cameras"])
        gs = rig["gelsight"]
        lines.append(f"rig: {rig['name']}: cameras {cams}; GelSight {gs['width']}x{gs['height']} "
                     f"at {gs['pixmm']:g} mm/px")
    else:
        lines.append("rig: none recorded")
    meta = {k: v for k, v in report["metadata"].items() if k != "rig"}
    for name, entries in meta.items():
        lines.append(f"metadata {name}: " + ", ".join(f"{k}={v}" for k, v in entries.items()
                                                       if not k.endswith("_json")))
    lines.append("")
    rows = [[t["topic"], t["schema"] or "(none)", t["encoding"], t["messages"]] for t in report["topics"]]
    lines.append(markdown_table(["topic", "schema", "encoding", "messages"], rows) if rows else "no topics")
    if report["inputs"]:
        lines.append("")
        rows = [[i["input"], i["topic"] or "-", i["msgtype"] or "-", i["messages"],
                 i["status"] + (f" ({i['detail']})" if i["detail"] else "")] for i in report["inputs"]]
        lines.append(markdown_table(["input", "topic", "type", "messages", "status"], rows))
    for note in report["notes"]:
        lines.append(f"note: {note}")
    if report["decoded"]:
        lines.append("")
        lines.append("records: " + (", ".join(f"{k} {v}" for k, v in report["records"].items()) or "none"))
    lines.append("")
    if report["problems"]:
        lines.append(f"problems ({len(report['problems'])}):")
        lines += [f"  - {p}" for p in report["problems"]]
    else:
        lines.append("problems: none")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from vtloc.frontends.core.outputs import check_outputs
    from vtloc.fusion.eval.report import write_json

    if (args.log is None) == (args.example is None):
        print("vtloc inspect: error: give LOG.mcap, or --example OUT.mcap to write a sample log and inspect it "
              "(not both)", file=sys.stderr)
        return 2
    check_outputs((args.example, args.json), (args.log,), force=args.force)
    if args.example is not None:
        from vtloc.fusion.log.example import write_example_log

        path = write_example_log(args.example, overwrite=args.force)
    else:
        path = args.log
    report = inspect_log(path, decode=not args.no_decode, require=args.require, topic_map=args.map)
    if args.json != "-":
        print(format_report(report))
    if args.json:
        write_json(args.json, report, inputs=(path,), overwrite=args.force)
    return 1 if args.strict and report["problems"] else 0
