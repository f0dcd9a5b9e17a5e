"""``rps3 experiment``: the paper's experiments on the simulated plant (Tables 3-4, Figs. 5-10).

For each scenario x load: identification under PID (when ARCPI is asked for), tracking with each
controller, Eq. (52) over the last 10 s. Prints Tables 3 (e_F) and 4 (e_rms) beside the paper's
figures, with each controller's valve rail share and > 20 Hz pressure ripple, and writes

* ``<out>/tables.json``: ``{"runs": [{"scenario", "load_kg", "seed", "controllers": {name: {axis:
  {"e_F", "e_rms", "e_F_rel", "e_rms_rel", "amplitude", "peak_to_peak", "e_F_rel_peak_to_peak",
  "e_rms_rel_peak_to_peak", ...}, "valve_rail_share": [3], "pressure_ripple_pa": [3]}},
  "identification": {"estimated", "true", "relative_error"}}], "normalisation": ...}`` (SI: rad, m;
  ``*_rel`` are fractions of the trajectory's amplitude A_m, half its peak-to-peak range: the
  paper's definition; ``*_rel_peak_to_peak`` the same errors over the peak-to-peak range);
* ``<out>/<scenario>_<load>_{errors,tracking,parameters}.png``.

Besides the issue's four controllers, ``--controllers`` takes ``SMC-integral`` (the sliding-mode
baseline with an integral surface) and ``--model both`` adds ``ARC-paper-model`` and
``ARCPI-paper-model`` (the paper's constant diagonal M_e, theta_3 carrying the whole load) beside
the rigid-body ARC and ARCPI; they appear in tables.json under those names. tables.json also
records the ``command`` that produced it.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

PAPER = {  # Tao et al. 2017, Tables 3-4 (50 kg, compound); Table 4 pitch SMC 0.0740 read as 0.0074 (notes)
    "e_F": {"SMC": (0.0110, 0.0130, 3.6e-3), "ARC": (0.0046, 0.0057, 2.0e-3), "ARCPI": (0.0032, 0.0037, 1.4e-3)},
    "e_F_rel": {"SMC": (0.039, 0.041, 0.040), "ARC": (0.016, 0.018, 0.022), "ARCPI": (0.011, 0.012, 0.016)},
    "e_rms": {"SMC": (0.0070, 0.0074, 2.1e-3), "ARC": (0.0023, 0.0028, 0.85e-3), "ARCPI": (0.0016, 0.0020, 0.54e-3)},
    "e_rms_rel": {"SMC": (0.027, 0.023, 0.023), "ARC": (0.0082, 0.0088, 0.0094), "ARCPI": (0.0057, 0.0063, 0.0060)},
}
AXES = ("roll", "pitch", "heave")
NORMALISATION = ("e_*_rel = e / A_m with A_m the amplitude of the desired posture on that axis, half "
                 "its peak-to-peak range over the run (the paper's definition, Sec. 4; "
                 "e_*_rel_amplitude is the same value); e_*_rel_peak_to_peak = e / (2 A_m), half as "
                 "large. The paper's own figures are e / A_m with its A_m. Errors are true posture - "
                 "desired posture over the last 10 s (Eq. 52).")


def register(subparsers) -> None:
    from ..config.scenario import ALL_CONTROLLERS, CONTROLLERS, available_scenarios
    p = subparsers.add_parser("experiment", help="run the paper's experiments (Tables 3-4, Figs. 5-10)",
                              description=__doc__, formatter_class=_Formatter)
    p.add_argument("--scenario", nargs="+", default=["compound"], metavar="NAME",
                   help=f"scenario names or YAML paths (packaged: {', '.join(available_scenarios())})")
    p.add_argument("--load", nargs="+", default=None, metavar="LOAD",
                   help="loads from platform.yaml (20kg 50kg 75kg ...); default: each scenario's own")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=ALL_CONTROLLERS,
                   metavar="NAME", help="PID SMC ARC ARCPI (and SMC-integral, SMC/ARC/ARCPI-paper-model)")
    p.add_argument("--seed", type=int, default=None, help="sensor-noise seed (default: the scenario's)")
    p.add_argument("--duration", type=float, default=None, help="tracking duration in s (>= 10)")
    p.add_argument("--out", type=Path, default=Path("experiment-out"), help="output folder")
    p.add_argument("--jobs", type=int, default=2, help="processes for independent runs")
    p.add_argument("--model", choices=("rigid-body", "paper", "both"), default="rigid-body",
                   help="controllers' model: posture-dependent rigid body (default) or the paper's "
                        "constant diagonal M_e with theta_3 carrying the whole load; 'both' adds "
                        "ARC-paper-model and ARCPI-paper-model beside ARC and ARCPI (rigid body)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=main)


class _Formatter(__import__("argparse").RawDescriptionHelpFormatter):
    pass


def _log(message: str) -> None:
    print(f"rps3 experiment: {message}", file=sys.stderr, flush=True)


def build_scenarios(args) -> list:
    from ..config.scenario import load_scenario
    out = []
    for name in args.scenario:
        base = load_scenario(name)
        controllers = list(dict.fromkeys(args.controllers))
        if getattr(args, "model", "rigid-body") == "both":
            controllers += [f"{n}-paper-model" for n in ("ARC", "ARCPI") if n in controllers
                            and f"{n}-paper-model" not in controllers]
        changes = {"controllers": tuple(controllers)}
        if args.seed is not None:
            changes["seed"] = args.seed
        if args.duration is not None:
            if not args.duration >= 10.0:
                raise SystemExit(f"rps3 experiment: --duration {args.duration:g} s: must be >= 10 s "
                                 f"(Eq. 52 uses the last 10 s)")
            changes["duration"] = float(args.duration)
        for load in (args.load or [base.load]):
            out.append(base.with_options(load=load, **changes))
    return out


def main(args) -> int:
    from ..config.platform import load_platform_config
    from ..experiment import run_matrix

    platform = load_platform_config()
    scenarios = build_scenarios(args)
    for sc in scenarios:
        platform.load(sc.load)          # refuse an unknown load before anything runs
        platform.load(sc.told_load)
    _log(f"{len(scenarios)} scenario run(s), controllers {' '.join(scenarios[0].controllers)}, "
         f"{args.jobs} process(es), model {args.model}")
    started = time.perf_counter()
    results = run_matrix(scenarios, jobs=max(1, args.jobs), rigid_body=(args.model != "paper"),
                         keep_record=10, progress=_log)
    _log(f"done in {time.perf_counter() - started:.1f} s")
    args.out.mkdir(parents=True, exist_ok=True)
    tables = tables_json(results, args.model)
    tables["command"] = " ".join(["rps3 experiment"] + sys.argv[2:])
    (args.out / "tables.json").write_text(json.dumps(tables, indent=1))
    for result in results:
        print(format_tables(result))
    if not args.no_figures:
        from ..figures import write_figures
        for result in results:
            for path in write_figures(result, args.out):
                _log(f"wrote {path}")
    _log(f"wrote {args.out / 'tables.json'}")
    return 0


def _clean(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "tolist"):
        return _clean(value.tolist())
    return value


def tables_json(results, model: str = "rigid-body") -> dict:
    runs = []
    for r in results:
        controllers = {}
        for name, c in r.controllers.items():
            entry = {axis: dict(c.errors[axis]) for axis in AXES}
            entry["valve_rail_share"] = list(c.rail_share)
            entry["pressure_ripple_pa"] = list(c.ripple)
            controllers[name] = entry
        ident = None
        if r.identification is not None:
            ident = {"estimated": r.identification.estimated, "true": r.identification.true,
                     "relative_error": r.identification.relative_errors}
        runs.append({"scenario": r.scenario.name, "load_kg": r.load_kg, "seed": r.seed,
                     "load": r.load, "told_load": r.scenario.told_load,
                     "duration": r.scenario.duration, "peak_to_peak": list(r.peak_to_peak),
                     "controllers": controllers, "identification": ident})
    if model == "both":
        model = "rigid-body; controllers named *-paper-model: paper"
    return _clean({"runs": runs, "normalisation": NORMALISATION, "controller_model": model,
                   "units": {"roll": "rad", "pitch": "rad", "heave": "m", "pressure_ripple_pa": "Pa"}})


def _label(name: str) -> str:
    """Column label: "ARCPI-paper-model" -> "ARCPI/paper" (fits the 12-character columns)."""
    return name.replace("-paper-model", "/paper").replace("-integral", "-I")


def format_tables(result) -> str:
    names = list(result.controllers)
    paper = result.scenario.name == "compound" and result.load == "50kg"
    cols = [_label(n) for n in names] + ([f"paper {n}" for n in ("SMC", "ARC", "ARCPI")] if paper else [])
    lines = [f"\n== {result.scenario.name}, load {result.load} ({result.load_kg:g} kg on the board), "
             f"told {result.scenario.told_load}, seed {result.seed}, {result.scenario.duration:g} s =="]
    scale = {"roll": (1.0, "rad"), "pitch": (1.0, "rad"), "heave": (1e3, "mm")}
    for table, key in (("Table 3: e_F (max |e|, last 10 s)", "e_F"), ("Table 4: e_rms (last 10 s)", "e_rms")):
        lines.append(f"{table}; rel = / amplitude A_m (the paper's), ptp = / peak-to-peak (2 A_m)")
        lines.append(f"{'':14s}" + "".join(f"{c:>12s}" for c in cols))
        for i, axis in enumerate(AXES):
            factor, unit = scale[axis]
            row = f"{axis + ' (' + unit + ')':14s}"
            rel = f"{axis + '_rel':14s}"
            ptp = f"{axis + '_ptp':14s}"
            percent = lambda v: f"{'-' if v is None else format(v * 100, '.3f') + '%':>12s}"
            for n in names:
                e = result.controllers[n].errors[axis]
                row += f"{e[key] * factor:12.4g}"
                rel += percent(e[key + '_rel'])
                ptp += percent(e.get(key + '_rel_peak_to_peak'))
            if paper:
                for n in ("SMC", "ARC", "ARCPI"):
                    row += f"{PAPER[key][n][i] * factor:12.4g}"
                    rel += f"{PAPER[key + '_rel'][n][i] * 100:11.2f}%"
                    ptp += f"{'-':>12s}"
            lines.append(row)
            lines.append(rel)
            lines.append(ptp)
    lines.append("Valve rail share (0/10 V) per valve; p_L ripple > 20 Hz per cylinder (mbar):")
    for n in names:
        c = result.controllers[n]
        lines.append(f"  {_label(n):11s} rail {' '.join(f'{100 * v:6.2f}%' for v in c.rail_share)}   "
                     f"ripple {' '.join(f'{v / 100:6.1f}' for v in c.ripple)}")
    if result.identification is not None:
        ident = result.identification
        rel = ident.relative_errors
        lines.append(f"Identification ({result.scenario.told_load}, cond {ident.condition_number:.1f}): "
                     f"mass {ident.estimated['mass']:.2f} kg (true {ident.true['mass']:.2f}, "
                     f"{100 * rel['mass'][0]:.2f}%), first moment "
                     f"{[round(v, 3) for v in ident.estimated['first_moment']]} "
                     f"(true {[round(v, 3) for v in ident.true['first_moment']]}, "
                     f"max {100 * max(rel['first_moment']):.2f}%), viscous max {100 * max(rel['viscous']):.2f}%, "
                     f"Coulomb max {100 * max(rel['coulomb']):.2f}%")
    return "\n".join(lines)
