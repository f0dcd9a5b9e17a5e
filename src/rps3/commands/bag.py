"""``rps3 bag info BAG`` and ``rps3 bag repair BAG``.

``info`` says what a recorded run holds (topics, types, counts, duration, the run's configuration),
like ``ros2 bag info`` and without ROS, and verifies it from the file itself rather than from
metadata.yaml (rps3.bag_repair.check_bag): every record's framing, every chunk's CRC, the data
section's and the summary's CRCs, the messages per topic counted in the file. Each thing damaged
gets one line (file, byte offset, what, the messages it cost per topic and their time range), as
does a metadata.yaml that is missing or disagrees with the file; the exit code is 1 then.

``repair`` rewrites a damaged file from every readable message and rebuilds metadata.yaml
(rps3.bag_repair.repair_bag), for each segment of the recording that needs it. It keeps every
original beside the repaired file (``<name>.mcap.orig``, ``metadata.yaml.orig``) and refuses,
before writing anything, when that would overwrite a file.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("bag", help="inspect recorded bags", description=__doc__)
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    info = verbs.add_parser("info", help="topics, counts, duration, run configuration; verifies the file",
                            description="Verify the bag from its bytes (framing, every chunk's CRC, data "
                                        "section and summary CRCs, messages counted per topic) and say "
                                        "what is damaged, one line each; exit code 1 when anything is.")
    info.add_argument("bag", type=Path)
    info.set_defaults(func=main_info)
    repair = verbs.add_parser(
        "repair", help="rewrite a damaged bag from what is readable, keeping the original",
        description="Rewrite each damaged segment's .mcap from every readable message (every intact chunk) "
                    "and rebuild metadata.yaml when it is missing or wrong. The original file is kept "
                    "beside it as <name>.mcap.orig (and an old metadata.yaml as metadata.yaml.orig); an "
                    "intact file is never rewritten; a repair that would overwrite a file is refused.")
    repair.add_argument("bag", type=Path, help="bag directory (its later segments too) or one .mcap file")
    repair.set_defaults(func=main_repair)
    p.set_defaults(func=lambda args: p.print_help() or 2)


def main_info(args) -> int:
    from ..bag import BagError
    from ..bag_repair import check_bag
    try:
        check = check_bag(args.bag)
    except BagError as exc:
        print(f"rps3 bag: {exc}", file=sys.stderr)
        return 2
    meta = check.metadata or {}
    stated = {}
    for entry in meta.get("topics_with_message_count") or []:
        try:
            stated[entry["topic_metadata"]["name"]] = int(entry["message_count"])
        except (KeyError, TypeError, ValueError):
            continue
    print(f"bag:       {args.bag}")
    if meta:
        print(f"storage:   {meta.get('storage_identifier', '?')} (rosbag2 version {meta.get('version', '?')})")
    for scan in check.scans:
        intact = sum(chunk.readable for chunk in scan.chunks)
        print(f"file:      {scan.path.name}: {scan.size} bytes, {len(scan.chunks)} chunks ({intact} intact), "
              f"summary and footer {'present' if scan.complete else 'MISSING'}")
    span = check.time_range
    print(f"duration:  {(span[1] - span[0]) / 1e9 if span else 0.0:.3f} s")
    counts, types = check.counts, check.types
    print(f"messages:  {sum(counts.values())} in the file"
          + (f" (metadata.yaml: {meta['message_count']})" if "message_count" in meta else ""))
    for topic in sorted(set(counts) | set(stated)):
        said = stated.get(topic)
        note = "" if said is None or said == counts.get(topic, 0) else f"  (metadata.yaml: {said})"
        print(f"  {topic:34s} {types.get(topic, '?'):38s} {counts.get(topic, 0):8d}{note}")
    run = check.custom_data.get("rps3_run")
    if isinstance(run, dict):
        print("run:       " + json.dumps(run.get("options"), sort_keys=True))
        for e in run.get("episodes") or []:
            try:
                print(f"  episode {e['index']}: {e['phase']:14s} {e['controller']:6s} load {e['load']} "
                      f"seed {e['seed']} {e['samples']} samples")
            except (KeyError, TypeError):
                print(f"  episode (malformed): {json.dumps(e)}")
    if not check.damaged:
        print("verified:  intact (every chunk's CRC, the data section and summary, metadata.yaml agrees)")
        return 0
    for line in check.lines():
        print(f"DAMAGED:   {line}")
    if any(d.offset == 0 and d.fatal for scan in check.scans for d in scan.damage):
        print("verified:  not an MCAP bag (nothing to repair from)")
    else:
        print(f"verified:  damaged; `rps3 bag repair {args.bag}` rewrites it from what is readable, "
              f"keeping the original")
    return 1


def main_repair(args) -> int:
    from ..bag import BagError
    from ..bag_repair import repair_bag, repair_recording
    try:
        reports = [repair_bag(args.bag)] if args.bag.is_file() else repair_recording(args.bag)
    except BagError as exc:
        print(f"rps3 bag repair: {exc}", file=sys.stderr)
        return 1
    for report in reports:
        print(report.summary())
    if not reports:
        print(f"{args.bag}: every segment verified intact, nothing to repair")
    return 0
