"""``rps3 montecarlo``: robust performance over an envelope of plants (issue 15).

Draws N plants from ``src/rps3/config/montecarlo.yaml``'s envelope (valve null, dead zone, area,
area-curve exponent, spool, friction, supply, dead volume, cylinder area, sensor noise,
computational delay, an untold occupant), seeded and reproducible: plant i comes from the seed and
i alone. On each plant: its own identification under PID carrying the told load, then the
compound sine with the occupant on board under each controller. Prints, per controller and axis,
the median, 95th percentile and worst e_rms and e_F relative to the trajectory's amplitude (the
paper's definition), the rail share, the > 20 Hz pressure ripple and the limit cycles, against
the issue's targets, and writes

* ``<out>/montecarlo.json``: ``{"campaign", "summary", "plants": [{"index", "draw", "identification",
  "controllers": {name: {axis: {"e_rms_rel", "e_F_rel", ...}, "rail_share", "ripple_pa",
  "limit_cycle"}}}], "timing"}`` (SI, relative values as fractions);
* ``<out>/montecarlo.png``: the distributions.

``--load-step 50`` (or -50) adds a mid-run load change on every plant (an occupant sits down or
stands up at ``--load-step-time``), reported as each controller's recovery time.

The computational delay is the plant's (``simulation.command_delay`` in platform.yaml, drawn on
the 0.1 ms substep grid). Runs over local processes (``--jobs``, default every CPU), or on a Dask cluster with
``--scheduler tcp://HOST:8786`` (the same tasks and the same results; the workers need this
package installed). A progress bar goes to stderr.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(subparsers) -> None:
    from ..config.scenario import ALL_CONTROLLERS
    p = subparsers.add_parser("montecarlo", help="robust performance over an envelope of plants",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", type=Path, default=None,
                   help="campaign YAML (default: the packaged config/montecarlo.yaml)")
    p.add_argument("--plants", type=int, default=None, help="number of plants (default: the YAML's)")
    p.add_argument("--seed", type=int, default=None, help="campaign seed (default: the YAML's)")
    p.add_argument("--controllers", nargs="+", default=None, choices=ALL_CONTROLLERS, metavar="NAME",
                   help="controllers (default: the YAML's: PID SMC ARC ARCPI)")
    p.add_argument("--duration", type=float, default=None, help="tracking duration, s (>= 10)")
    p.add_argument("--identification-duration", type=float, default=None,
                   help="identification excitation, s")
    p.add_argument("--load-step", type=float, default=None, metavar="KG",
                   help="mid-run load change on every plant, kg (+50: an occupant sits down, -50: "
                        "one stands up; default: the YAML's, 0 = none)")
    p.add_argument("--load-step-time", type=float, default=None, metavar="S",
                   help="when, s from the start of tracking (default: the YAML's)")
    p.add_argument("--jobs", type=int, default=None, help="local processes (default: every CPU)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on this Dask scheduler (tcp://host:8786) instead of local processes")
    p.add_argument("--out", type=Path, default=Path("montecarlo-out"), help="output folder")
    p.add_argument("--no-figure", action="store_true", help="skip the PNG figure")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args) -> int:
    from ..config.montecarlo import load_montecarlo_config
    from ..config.schema import ConfigError
    from ..montecarlo import format_summary, run_campaign, write_figure
    try:
        cfg = load_montecarlo_config(args.config)
        if args.plants is not None and args.plants < 1:
            raise ConfigError(f"--plants {args.plants}: must be >= 1")
        if args.seed is not None and args.seed < 0:
            raise ConfigError(f"--seed {args.seed}: must be >= 0")
        campaign = run_campaign(cfg, plants=args.plants, seed=args.seed, jobs=args.jobs,
                                scheduler=args.scheduler, duration=args.duration,
                                identification_duration=args.identification_duration,
                                controllers=args.controllers, progress=not args.quiet,
                                load_step_mass=args.load_step, load_step_time=args.load_step_time)
    except (ConfigError, ValueError) as exc:
        print(f"rps3 montecarlo: {exc}", file=sys.stderr)
        return 2
    campaign["campaign"]["command"] = " ".join(["rps3 montecarlo"] + sys.argv[2:])
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "montecarlo.json").write_text(json.dumps(campaign, indent=1))
    print(format_summary(campaign))
    if not args.no_figure:
        write_figure(campaign, args.out / "montecarlo.png")
        print(f"rps3 montecarlo: wrote {args.out / 'montecarlo.png'}", file=sys.stderr)
    print(f"rps3 montecarlo: wrote {args.out / 'montecarlo.json'}", file=sys.stderr)
    return 0
