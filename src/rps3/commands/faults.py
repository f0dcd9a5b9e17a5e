"""``rps3 faults``: the in-process fault-and-bad-input suite, bag repair and the disk check (issue 5).

* ``rps3 faults suite [NAME ...]`` runs the fault scenarios of ``config/faults/`` (all by default)
  on the ARCPI closed loop with the safety layer, the bad-input campaign and the recorder-kill
  stand-in, and prints the summary (exit 1 if any expectation failed);
* ``rps3 faults list`` names the scenarios and what each expects;
* ``rps3 faults attacks`` starts a real-time graph and attacks it from a process of the host,
  class by class, and prints what was tried, refused, reached a valve and how soon it was
  detected (rps3_plant.attacks; exit 1 if anything reached a valve or went undetected);
* ``rps3 faults repair BAG`` rebuilds a bag whose writer died (index, summary, metadata.yaml), and
  every later segment of the recording (``BAG.1``, ``BAG.2``... of a restarted recorder) that
  needs it;
* ``rps3 faults check-disk DIR --min-free MB`` says whether a recording could start there.
"""
from __future__ import annotations

import argparse
import sys


def register(subparsers) -> None:
    parser = subparsers.add_parser("faults", help="fault-and-bad-input suite, bag repair, disk check",
                                   description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    verbs = parser.add_subparsers(dest="verb", metavar="VERB")
    suite = verbs.add_parser("suite", help="run the fault scenarios and the bad-input campaign")
    suite.add_argument("names", nargs="*", help="scenario names (default: all in config/faults/)")
    suite.set_defaults(func=_suite)
    listing = verbs.add_parser("list", help="list the fault scenarios and their expectations")
    listing.set_defaults(func=_list)
    attacks = verbs.add_parser("attacks", help="attack a live real-time graph and summarise, by class")
    attacks.add_argument("--duration", type=float, default=60.0, help="s of tracking (default 60)")
    attacks.add_argument("--out", default="", help="run directory (default: a temporary one)")
    attacks.set_defaults(func=_attacks)
    repair = verbs.add_parser("repair", help="repair a bag whose writer died")
    repair.add_argument("bag", help="bag directory (its later segments too) or one .mcap file")
    repair.set_defaults(func=_repair)
    disk = verbs.add_parser("check-disk", help="can a recording start in this directory?")
    disk.add_argument("directory")
    disk.add_argument("--min-free", type=float, default=500.0, help="MB that must be free (default 500)")
    disk.set_defaults(func=_check_disk)
    parser.set_defaults(func=lambda args: parser.print_help() or 2)


def _suite(args) -> int:
    from ..config.schema import ConfigError
    from ..fault_suite import run_fault_suite

    try:
        report = run_fault_suite(args.names or None, progress=lambda text: print(text, file=sys.stderr))
    except ConfigError as exc:
        print(f"rps3 faults: {exc}", file=sys.stderr)
        return 2
    print(report.summary())
    return 0 if report.passed else 1


def _attacks(args) -> int:
    import tempfile
    from pathlib import Path
    from rps3_plant.attacks import format_summary, run_attacks

    run_dir = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="rps3-attacks-")) / "run"
    results = run_attacks(run_dir, duration=args.duration, progress=lambda text: print(text, file=sys.stderr))
    print(format_summary(results))
    print(f"run: {run_dir}")
    failed = [r.name for r in results if (r.reached or 0) > 0 or r.refused == 0 or r.notes[:1] not in ([], ["reached: the run's total"])]
    return 1 if failed else 0


def _list(args) -> int:
    from ..fault_suite import available_fault_scenarios, load_fault_file

    for name in available_fault_scenarios():
        scenario = load_fault_file(name)
        e = scenario.expect
        safe = f"safe within {' + '.join(map(str, e.safe_within))}" if e.safe_state else "rides it out"
        resume = (f", resumes within {' + '.join(map(str, e.resume_within))}" if e.resume_within
                  else (", keeps tracking" if e.resumes else ", holds until reset"))
        print(f"{name:20s} {scenario.description}\n{'':20s} expects: {safe}{resume}")
    return 0


def _repair(args) -> int:
    from ..bag import BagError
    from pathlib import Path

    from ..bag_repair import repair_bag, repair_recording

    try:
        reports = [repair_bag(args.bag)] if Path(args.bag).is_file() else repair_recording(args.bag)
    except BagError as exc:
        print(f"rps3 faults repair: {exc}", file=sys.stderr)
        return 1
    for report in reports:
        print(report.summary())
    if not reports:
        print(f"{args.bag}: every segment was closed by its writer, nothing to repair")
    return 0


def _check_disk(args) -> int:
    from ..bag import BagError
    from ..bag_repair import check_writable

    try:
        free = check_writable(args.directory, int(args.min_free * 1e6))
    except BagError as exc:
        print(f"rps3 faults check-disk: {exc}", file=sys.stderr)
        return 1
    print(f"{args.directory}: writable, {free / 1e6:.0f} MB free")
    return 0
