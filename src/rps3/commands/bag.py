"""``rps3 bag info BAG``: what a recorded run holds (topics, types, counts, duration, the run's
configuration), like ``ros2 bag info``, without ROS."""
from __future__ import annotations

import json
import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("bag", help="inspect recorded bags", description=__doc__)
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    info = verbs.add_parser("info", help="topics, counts, duration and run configuration")
    info.add_argument("bag", type=Path)
    info.set_defaults(func=main_info)
    p.set_defaults(func=lambda args: p.print_help() or 2)


def main_info(args) -> int:
    from ..bag import BagError, custom_data, read_metadata
    try:
        meta = read_metadata(args.bag)
        config = custom_data(args.bag)
    except BagError as exc:
        print(f"rps3 bag: {exc}", file=sys.stderr)
        return 2
    print(f"bag:       {args.bag}")
    print(f"storage:   {meta['storage_identifier']} (rosbag2 version {meta['version']})")
    print(f"duration:  {meta['duration']['nanoseconds'] / 1e9:.3f} s")
    print(f"messages:  {meta['message_count']}")
    for entry in meta["topics_with_message_count"]:
        t = entry["topic_metadata"]
        print(f"  {t['name']:34s} {t['type']:38s} {entry['message_count']:8d}")
    run = config.get("rps3_run")
    if run:
        print("run:       " + json.dumps(run["options"], sort_keys=True))
        for e in run["episodes"]:
            print(f"  episode {e['index']}: {e['phase']:14s} {e['controller']:6s} load {e['load']} "
                  f"seed {e['seed']} {e['samples']} samples")
    return 0
