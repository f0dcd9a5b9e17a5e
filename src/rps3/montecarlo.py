"""Robust performance over an envelope of plants: a seeded Monte Carlo campaign (issue 15).

N plants are drawn from ``config/montecarlo.yaml``'s envelope (:func:`draw_plants`; plant i from
the generator seeded ``(seed, i)``, so it is the same plant whatever N is and wherever it runs).
Each plant is a copy of the platform configuration whose *truth* only is perturbed
(:func:`plant_platform`): ``valve_plant`` (null, dead zone, area, area-curve exponent, spool),
``friction_plant`` (x per cylinder), ``simulation.command_delay``, ``plant_truth`` (cylinder areas,
dead volume, supply, sensor noise) and the carried load, an occupant of random mass with its
centre of mass anywhere in a box. What a controller is told (``valve``, ``cylinder``, ``air``,
``sensors``, the told load) is the nominal configuration's, unchanged.

On each plant (:func:`run_plant`, one task): the paper's protocol through the experiment's public
functions: :func:`rps3.experiment.run_identification` (PID excitation carrying the *told* load, on
this plant), then :func:`rps3.experiment.run_controller` for each controller with the occupant on
board (``scenario.load``) and the told load as ``scenario.identification_load``: the occupant is
never told. Every figure is relative to the trajectory's amplitude (the paper's definition).

:func:`run_campaign` runs the tasks serially, over local processes (default) or on a Dask cluster
(``scheduler``); results are sorted by plant and do not depend on where they ran.
:func:`summarise` gives per controller and axis the median, 95th percentile (linear interpolation)
and worst of e_rms and e_F, the rail share and > 20 Hz ripple (worst valve / cylinder of each run),
the limit-cycle count, and the issue's targets with whether each is met.
"""
from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from .config.montecarlo import MonteCarloConfig
from .config.platform import LoadConfig, PlatformConfig

AXES = ("roll", "pitch", "heave")
OCCUPANT = "occupant"           # the carried load's name in each plant's platform.loads
ORDERING = ("SMC", "ARC", "ARCPI")


@dataclass(frozen=True)
class PlantDraw:
    """One plant's truth as drawn from the envelope (SI; per-valve / per-cylinder tuples of 3)."""
    index: int
    seed: int                          # the tracking runs' sensor-noise seed (scenario.seed)
    valve_null_voltage: tuple
    valve_dead_zone: tuple
    valve_max_area: tuple
    valve_area_exponent: float
    spool_frequency: float
    friction_scale: tuple
    supply_pressure: float
    dead_volume_scale: float
    cylinder_area_scale: float
    sensor_noise_scale: float
    command_delay: float
    occupant_mass: float
    occupant_com: tuple


def draw_plants(cfg: MonteCarloConfig, platform: PlatformConfig, plants: int | None = None,
                seed: int | None = None) -> list[PlantDraw]:
    """The campaign's plants, drawn uniformly from ``cfg.envelope`` (see the module docstring)."""
    env = cfg.envelope
    n = cfg.plants if plants is None else int(plants)
    seed = cfg.seed if seed is None else int(seed)
    if n < 1:
        raise ValueError(f"plants = {n}: must be >= 1")
    sim = platform.simulation
    substep = sim.control_period / sim.substeps
    delay_steps = (int(round(env.command_delay[0] / substep)), int(round(env.command_delay[1] / substep)))
    out = []
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        u = lambda rng_range, size=None: rng.uniform(rng_range[0], rng_range[1], size)
        null = platform.valve.null_voltage + u(env.valve_null_offset, 3)
        dead = u(env.valve_dead_zone, 3)
        area = platform.valve.max_area * u(env.valve_area_scale, 3)
        exponent = float(u(env.valve_area_exponent))
        spool = float(u(env.spool_frequency))
        friction = u(env.friction_scale, 3)
        supply = float(u(env.supply_pressure))
        dead_volume = float(u(env.dead_volume_scale))
        cyl_area = float(u(env.cylinder_area_scale))
        noise = float(u(env.sensor_noise_scale))
        delay = int(rng.integers(delay_steps[0], delay_steps[1] + 1)) * substep
        mass = float(u(env.occupant_mass))
        com = rng.uniform(env.occupant_com_low, env.occupant_com_high)
        out.append(PlantDraw(i, seed * 100_000 + i, tuple(null.tolist()), tuple(dead.tolist()),
                             tuple(area.tolist()), exponent, spool, tuple(friction.tolist()), supply,
                             dead_volume, cyl_area, noise, delay, mass, tuple(com.tolist())))
    return out


def plant_platform(draw: PlantDraw, base: PlatformConfig, radius_of_gyration,
                   load_step_mass: float = 0.0, load_step_time: float = 0.0) -> PlatformConfig:
    """``base`` with this plant's truth; every section a controller reads is ``base``'s own.

    ``load_step_mass`` (kg, 0: none): at ``load_step_time`` the occupant's mass changes by it; for
    a negative step the occupant starts that much heavier (someone stands up and leaves the drawn
    occupant). Only the carried occupant steps, not the identification's told load."""
    vp, fp, sim = base.valve_plant, base.friction_plant, base.simulation
    scale = draw.friction_scale
    friction = replace(fp, coulomb=tuple(c * s for c, s in zip(fp.coulomb, scale)),
                       static=tuple(c * s for c, s in zip(fp.static, scale)),
                       viscous=tuple(c * s for c, s in zip(fp.viscous, scale)))
    valves = replace(vp, null_voltage=draw.valve_null_voltage, dead_zone=draw.valve_dead_zone,
                     max_area=draw.valve_max_area, area_exponent=draw.valve_area_exponent,
                     natural_frequency=draw.spool_frequency)
    simulation = replace(sim, command_delay=draw.command_delay)
    truth = replace(base.plant_truth, cylinder_area_scale=draw.cylinder_area_scale,
                    dead_volume_scale=draw.dead_volume_scale,
                    supply_pressure_scale=draw.supply_pressure / base.air.supply_pressure,
                    sensor_noise_scale=draw.sensor_noise_scale,
                    load_step_time=load_step_time if load_step_mass else 0.0,
                    load_step_mass=load_step_mass, load_step_load=OCCUPANT)
    for section, name in ((friction, "friction_plant"), (valves, "valve_plant"), (simulation, "simulation")):
        section.validate(f"plant {draw.index}: {name}")
    occupant = LoadConfig(mass=draw.occupant_mass + max(0.0, -load_step_mass), com_offset=draw.occupant_com,
                          radius_of_gyration=tuple(radius_of_gyration))
    return replace(base, valve_plant=valves, friction_plant=friction, simulation=simulation,
                   plant_truth=truth, loads={**base.loads, OCCUPANT: occupant})


@dataclass(frozen=True)
class CampaignJob:
    """Everything one plant's task needs (picklable: it travels to a process or a Dask worker)."""
    draw: PlantDraw
    settings: object                   # rps3.experiment.Settings, nominal (what controllers are told)
    scenario: object                   # rps3.config.scenario.Scenario, load = OCCUPANT
    controllers: tuple
    radius_of_gyration: tuple
    rail_limit: float
    ripple_limit: float
    load_step_mass: float = 0.0        # kg, 0: no load step
    load_step_time: float = 0.0        # s from the start of tracking


def run_plant(job: CampaignJob) -> tuple[dict, float]:
    """One plant: its identification, then each controller's tracking run. (record, CPU seconds).

    A stage that fails (identification refused, plant diverged, ...) is recorded with its error;
    the controllers that needed it are marked failed, the others still run.
    """
    from .experiment import run_controller, run_identification
    cpu = time.process_time()
    draw = job.draw
    platform = plant_platform(draw, job.settings.platform, job.radius_of_gyration,
                              job.load_step_mass, job.load_step_time)
    settings = replace(job.settings, platform=platform)     # control, estimation, pid: as told
    scenario = job.scenario.with_options(seed=draw.seed)
    record = {"index": draw.index, "draw": asdict(draw), "identification": None, "controllers": {}}
    identification, ident_error = None, None
    if any(name.startswith("ARCPI") for name in job.controllers):
        try:
            identification = run_identification(settings, scenario)
            record["identification"] = {
                "condition_number": float(identification.condition_number),
                "mass": float(identification.estimated["mass"]),
                "mass_relative_error": float(identification.relative_errors["mass"][0])}
        except Exception as exc:          # noqa: BLE001 - a refused identification is a result
            ident_error = f"identification: {type(exc).__name__}: {exc}"
            record["identification"] = {"error": ident_error}
    for name in job.controllers:
        if name.startswith("ARCPI") and identification is None:
            record["controllers"][name] = {"error": ident_error}
            continue
        try:
            result = run_controller(name, settings, scenario, None, identification,
                                    keep_record=bool(job.load_step_mass))
        except Exception as exc:          # noqa: BLE001
            record["controllers"][name] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        entry = {}
        for axis in AXES:
            e = result.errors[axis]
            entry[axis] = {key: e[key] for key in ("e_rms_rel", "e_F_rel", "e_rms", "e_F",
                                                   "e_rms_rel_peak_to_peak", "e_F_rel_peak_to_peak")}
        entry["rail_share"] = [float(v) for v in result.rail_share]
        entry["ripple_pa"] = [float(v) for v in result.ripple]
        entry["limit_cycle"] = bool(max(entry["rail_share"]) > job.rail_limit
                                    or max(entry["ripple_pa"]) > job.ripple_limit)
        if job.load_step_mass:
            entry["recovery_s"] = recovery_after_step(result.record.time, result.record.error,
                                                      job.load_step_time)
        record["controllers"][name] = entry
    return record, time.process_time() - cpu


def recovery_after_step(time, error, step_time: float, before: float = 2.0,
                        margin: float = 1.5) -> list:
    """Per axis, seconds from ``step_time`` until |e| stays within ``margin`` x its largest value
    over the ``before`` seconds before the step (0: never left it; the run's remaining time when it
    is still outside at the end)."""
    time = np.asarray(time, float)
    error = np.abs(np.asarray(error, float))
    pre = (time >= step_time - before) & (time < step_time)
    post = time >= step_time
    if not pre.any() or not post.any():
        raise ValueError(f"load step at {step_time:g} s: needs {before:g} s of tracking before it "
                         f"and some after")
    out = []
    for i in range(error.shape[1]):
        bound = margin * float(np.max(error[pre, i]))
        outside = np.nonzero(post & (error[:, i] > bound))[0]
        out.append(0.0 if outside.size == 0 else float(time[outside[-1]] - step_time))
    return out


# ------------------------------------------------------------------------------------------------

def build_jobs(cfg: MonteCarloConfig, settings=None, plants: int | None = None, seed: int | None = None,
               duration: float | None = None, identification_duration: float | None = None,
               controllers=None, load_step_mass: float | None = None,
               load_step_time: float | None = None) -> list[CampaignJob]:
    """The campaign's tasks, one per plant (the nominal settings are read once, here)."""
    from .config.scenario import load_scenario
    from .experiment import Settings
    settings = settings or Settings.default()
    platform = settings.platform
    platform.load(cfg.told_load)                 # refuse an unknown told load before anything runs
    controllers = tuple(controllers or cfg.controllers)
    base = load_scenario(cfg.scenario)
    ident = replace(base.identification, duration=float(identification_duration or cfg.identification_duration))
    if ident.settle_time >= ident.duration:
        raise ValueError(f"identification_duration = {ident.duration:g} s: must exceed the "
                         f"scenario's settle_time {ident.settle_time:g} s")
    duration = float(duration or cfg.duration)
    if not duration >= 10.0:
        raise ValueError(f"duration = {duration:g} s: must be >= 10 s (Eq. 52 uses the last 10 s)")
    step_mass = float(cfg.load_step_mass if load_step_mass is None else load_step_mass)
    step_time = float(cfg.load_step_time if load_step_time is None else load_step_time)
    if step_mass and not 2.0 <= step_time < duration:
        raise ValueError(f"load_step_time = {step_time:g} s: must be within [2, {duration:g}) s "
                         f"(the tracking run)")
    if not -300.0 <= step_mass <= 300.0:
        raise ValueError(f"load_step_mass = {step_mass:g} kg: must be within [-300, 300] kg")
    scenario = base.with_options(load=OCCUPANT, identification_load=cfg.told_load,
                                 controllers=controllers, duration=duration, identification=ident)
    draws = draw_plants(cfg, platform, plants, seed)
    return [CampaignJob(d, settings, scenario, controllers,
                        tuple(cfg.envelope.occupant_radius_of_gyration), cfg.limit_cycle.rail_share,
                        cfg.limit_cycle.ripple, step_mass, step_time) for d in draws]


class ProgressBar:
    """``[#####.....] 3/20 plants  41 s, about 230 s left`` on stderr, rewritten in place."""

    def __init__(self, total: int, stream=None, width: int = 30):
        self.total, self.done, self.width = total, 0, width
        self.stream = stream if stream is not None else sys.stderr
        self.started = time.perf_counter()
        self._draw()

    def advance(self, note: str = "") -> None:
        self.done += 1
        self._draw(note)

    def close(self) -> None:
        print(file=self.stream, flush=True)

    def _draw(self, note: str = "") -> None:
        elapsed = time.perf_counter() - self.started
        filled = int(self.width * self.done / max(self.total, 1))
        left = f", about {elapsed / self.done * (self.total - self.done):.0f} s left" if self.done else ""
        print(f"\r[{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total} plants "
              f"{elapsed:5.0f} s{left} {note}".rstrip(), end="", file=self.stream, flush=True)


def run_campaign(cfg: MonteCarloConfig, settings=None, plants: int | None = None,
                 seed: int | None = None, jobs: int | None = None, scheduler: str | None = None,
                 duration: float | None = None, identification_duration: float | None = None,
                 controllers=None, progress: bool = True, load_step_mass: float | None = None,
                 load_step_time: float | None = None) -> dict:
    """Draw, run and summarise a campaign; see the module docstring. ``jobs``: local processes
    (default: every CPU; 1 runs in this process); ``scheduler``: a Dask scheduler's address
    (``tcp://host:8786``), which runs the same tasks on its workers instead."""
    tasks = build_jobs(cfg, settings, plants, seed, duration, identification_duration, controllers,
                       load_step_mass, load_step_time)
    jobs = (os.cpu_count() or 1) if jobs is None else max(1, int(jobs))
    bar = ProgressBar(len(tasks)) if progress else None
    records: dict = {}
    cpu: dict = {}
    started = time.perf_counter()

    def note(index, outcome):
        records[index], cpu[index] = outcome
        if bar is not None:
            bar.advance(f"(plant {index})")

    try:
        if scheduler:
            where = f"dask {scheduler}"
            _run_dask(tasks, scheduler, note)
        elif jobs > 1 and len(tasks) > 1:
            where = f"{min(jobs, len(tasks))} local processes"
            _run_processes(tasks, jobs, note)
        else:
            where = "this process"
            for task in tasks:
                note(task.draw.index, run_plant(task))
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - started
    ordered = [records[i] for i in sorted(records)]
    first = tasks[0]
    return {
        "campaign": {"plants": len(tasks), "seed": int(cfg.seed if seed is None else seed),
                     "scenario": cfg.scenario, "told_load": cfg.told_load,
                     "carried_load": "occupant drawn per plant (untold)",
                     "controllers": list(first.controllers), "duration": first.scenario.duration,
                     "identification_duration": first.scenario.identification.duration,
                     "envelope": asdict(cfg.envelope), "limit_cycle": asdict(cfg.limit_cycle),
                     "targets": asdict(cfg.targets),
                     "load_step": {"mass": first.load_step_mass, "time": first.load_step_time,
                                   "recovery_target": cfg.recovery_time},
                     "normalisation": "e_*_rel = e / A_m, A_m the amplitude (half the peak-to-peak "
                                      "range) of the desired posture per axis (the paper's); "
                                      "*_peak_to_peak = e / (2 A_m)"},
        "summary": summarise(ordered, cfg, list(first.controllers)),
        "plants": ordered,
        "timing": {"wall_seconds": wall, "ran_on": where,
                   "cpu_seconds_per_plant": [cpu[i] for i in sorted(cpu)],
                   "simulated_seconds_per_plant": _simulated_seconds(first)},
    }


def _simulated_seconds(job: CampaignJob) -> float:
    ident = job.scenario.identification.duration if any(n.startswith("ARCPI") for n in job.controllers) else 0.0
    return ident + job.scenario.duration * len(job.controllers)


def _run_processes(tasks, jobs: int, note) -> None:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    # fork: the workers inherit the imported modules and the compiled kernels
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=mp.get_context("fork")) as pool:
        futures = {pool.submit(run_plant, task): task.draw.index for task in tasks}
        for future in as_completed(futures):
            note(futures[future], future.result())


def _run_dask(tasks, scheduler: str, note) -> None:
    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:               # pragma: no cover - dask is pinned in requirements.txt
        raise RuntimeError(f"--scheduler needs dask[distributed] ({exc})") from None
    with Client(scheduler, set_as_default=False) as client:
        futures = client.map(run_plant, tasks, key=[f"rps3-plant-{t.draw.seed}-{t.draw.index}" for t in tasks],
                             pure=False)
        index = {f.key: t.draw.index for f, t in zip(futures, tasks)}
        for future in as_completed(futures, loop=client.loop):
            note(index[future.key], future.result())


# ------------------------------------------------------------------------------------------------

def _stats(values) -> dict:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if v.size == 0:
        return {"median": None, "p95": None, "worst": None, "n": 0}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "worst": float(np.max(v)), "n": int(v.size)}


def summarise(records: list, cfg: MonteCarloConfig, controllers: list) -> dict:
    """Per controller and axis: distributions, limit cycles, failures; the targets and ordering."""
    out = {"controllers": {}, "targets": {}, "ordering": {}}
    for name in controllers:
        runs = [r["controllers"].get(name, {"error": "not run"}) for r in records]
        ok = [c for c in runs if "error" not in c]
        entry = {"runs": len(runs), "failed": len(runs) - len(ok),
                 "failures": {str(r["index"]): r["controllers"][name]["error"] for r in records
                              if "error" in r["controllers"].get(name, {})}}
        for axis in AXES:
            entry[axis] = {key: _stats(c[axis][key] for c in ok)
                           for key in ("e_rms_rel", "e_F_rel", "e_rms", "e_F")}
        entry["rail_share"] = _stats(max(c["rail_share"]) for c in ok)
        entry["ripple_pa"] = _stats(max(c["ripple_pa"]) for c in ok)
        entry["limit_cycles"] = sum(c["limit_cycle"] for c in ok)
        if any("recovery_s" in c for c in ok):
            entry["recovery_s"] = _stats(max(c["recovery_s"]) for c in ok)
        entry["limit_cycle_plants"] = [r["index"] for r in records
                                       if r["controllers"].get(name, {}).get("limit_cycle")]
        out["controllers"][name] = entry
    t, target = cfg.targets, cfg.targets.controller
    if target in out["controllers"]:
        c = out["controllers"][target]
        for axis in AXES:
            for stat, key, bound in (("median", "e_rms_rel", t.e_rms_median), ("p95", "e_rms_rel", t.e_rms_p95),
                                     ("worst", "e_rms_rel", t.e_rms_worst), ("p95", "e_F_rel", t.e_F_p95)):
                value = c[axis][key][stat]
                out["targets"][f"{target} {axis} {key} {stat}"] = {
                    "value": value, "target": bound,
                    "met": value is not None and value <= bound and c["failed"] == 0}
    if any("recovery_s" in e for e in out["controllers"].values()):
        slow = {n: sum(max(r["controllers"][n]["recovery_s"]) > cfg.recovery_time for r in records
                       if "recovery_s" in r["controllers"].get(n, {})) + e["failed"]
                for n, e in out["controllers"].items()}
        out["targets"][f"load step recovered within {cfg.recovery_time:g} s (plants that did not)"] = {
            "value": slow, "target": 0, "met": all(v == 0 for v in slow.values())}
    cycling = {n: e["limit_cycles"] + e["failed"] for n, e in out["controllers"].items()}
    out["targets"]["no limit cycles (any controller, any plant)"] = {
        "value": cycling, "target": 0, "met": all(v == 0 for v in cycling.values())}
    if all(n in out["controllers"] for n in ORDERING):
        for axis in AXES:
            med = [out["controllers"][n][axis]["e_rms_rel"]["median"] for n in ORDERING]
            out["ordering"][axis] = {"medians": dict(zip(ORDERING, med)),
                                     "SMC > ARC > ARCPI": None not in med and med[0] > med[1] > med[2]}
        out["targets"]["SMC > ARC > ARCPI at the median (e_rms, every axis)"] = {
            "value": {a: o["SMC > ARC > ARCPI"] for a, o in out["ordering"].items()}, "target": True,
            "met": all(o["SMC > ARC > ARCPI"] for o in out["ordering"].values())}
    return out


def format_summary(campaign: dict) -> str:
    """The summary as printed tables (percent of the amplitude; ripple in mbar)."""
    info, summary = campaign["campaign"], campaign["summary"]
    lines = [f"== Monte Carlo: {info['plants']} plants, seed {info['seed']}, {info['scenario']} "
             f"{info['duration']:g} s, told {info['told_load']}, occupant untold ==",
             "e / amplitude A_m (the paper's definition), median / p95 / worst over the plants"]
    head = f"{'':12s}{'axis':7s}{'e_rms %':>24s}{'e_F %':>24s}"
    lines.append(head)
    pct = lambda s: "/".join("-" if s[k] is None else f"{100 * s[k]:.3f}" for k in ("median", "p95", "worst"))
    for name, c in summary["controllers"].items():
        for axis in AXES:
            lines.append(f"{name:12s}{axis:7s}{pct(c[axis]['e_rms_rel']):>24s}{pct(c[axis]['e_F_rel']):>24s}")
    lines.append("rail share % (worst valve) and p_L ripple > 20 Hz mbar (worst cylinder), "
                 "median / p95 / worst; limit cycles; failed runs")
    for name, c in summary["controllers"].items():
        rail = pct(c["rail_share"])
        rip = "/".join("-" if c["ripple_pa"][k] is None else f"{c['ripple_pa'][k] / 100:.1f}"
                       for k in ("median", "p95", "worst"))
        lines.append(f"{name:12s}rail {rail:>22s}   ripple {rip:>18s}   limit cycles "
                     f"{c['limit_cycles']}/{c['runs']}   failed {c['failed']}")
    if any("recovery_s" in c for c in summary["controllers"].values()):
        step = info["load_step"]
        lines.append(f"load step {step['mass']:+g} kg at {step['time']:g} s: recovery (s, worst axis), "
                     f"median / p95 / worst")
        for name, c in summary["controllers"].items():
            if "recovery_s" in c:
                r = c["recovery_s"]
                lines.append(f"{name:12s}" + "/".join("-" if r[k] is None else f"{r[k]:.2f}"
                                                      for k in ("median", "p95", "worst")))
    lines.append("targets (issue 15):")
    for label, t in summary["targets"].items():
        value = t["value"]
        shown = f"{100 * value:.3f} % (target {100 * t['target']:.2f} %)" if isinstance(value, float) else f"{value}"
        lines.append(f"  {'MET ' if t['met'] else 'MISS'} {label}: {shown}")
    timing = campaign["timing"]
    lines.append(f"wall {timing['wall_seconds']:.1f} s on {timing['ran_on']}; CPU per plant "
                 f"{np.mean(timing['cpu_seconds_per_plant']):.1f} s for "
                 f"{timing['simulated_seconds_per_plant']:g} simulated s")
    return "\n".join(lines)


def write_figure(campaign: dict, path) -> None:
    """The distributions: per axis, e_rms and e_F of each controller over the plants (log scale),
    the ARCPI targets as lines; rail share and ripple per controller; ARCPI e_rms against the
    untold occupant's mass."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    summary, records = campaign["summary"], campaign["plants"]
    names = list(summary["controllers"])
    targets = campaign["campaign"]["targets"]
    fig, axes = plt.subplots(3, 3, figsize=(14, 11))

    def values(name, fn):
        out = []
        for r in records:
            c = r["controllers"].get(name, {})
            if "error" not in c and c:
                out.append(fn(c, r))
        return out

    for col, axis in enumerate(AXES):
        for row, key in enumerate(("e_rms_rel", "e_F_rel")):
            ax = axes[row, col]
            data = [[100 * v for v in values(n, lambda c, r: c[axis][key])] for n in names]
            _strip(ax, data, names)
            ax.set_yscale("log")
            ax.set_title(f"{axis}: {key.replace('_rel', '')} / amplitude (%)")
            if key == "e_rms_rel":
                for label, bound in (("median", targets["e_rms_median"]), ("p95", targets["e_rms_p95"]),
                                     ("worst", targets["e_rms_worst"])):
                    ax.axhline(100 * bound, lw=0.8, ls="--", color="grey")
                    ax.text(len(names) - 0.5, 100 * bound, f" {targets['controller']} {label}",
                            fontsize=7, va="bottom", ha="right", color="grey")
            else:
                ax.axhline(100 * targets["e_F_p95"], lw=0.8, ls="--", color="grey")
    limits = campaign["campaign"]["limit_cycle"]
    ax = axes[2, 0]
    _strip(ax, [[100 * v for v in values(n, lambda c, r: max(c["rail_share"]))] for n in names], names)
    ax.axhline(100 * limits["rail_share"], lw=0.8, ls="--", color="red")
    ax.set_title("rail share, worst valve (%)")
    ax = axes[2, 1]
    _strip(ax, [[v / 100 for v in values(n, lambda c, r: max(c["ripple_pa"]))] for n in names], names)
    ax.axhline(limits["ripple"] / 100, lw=0.8, ls="--", color="red")
    ax.set_yscale("log")
    ax.set_title("p_L ripple > 20 Hz, worst cylinder (mbar)")
    ax = axes[2, 2]
    target = targets["controller"]
    for axis, marker in zip(AXES, "o^s"):
        pts = values(target, lambda c, r: (r["draw"]["occupant_mass"], 100 * c[axis]["e_rms_rel"]))
        if pts:
            ax.scatter(*zip(*pts), marker=marker, s=14, label=axis)
    ax.set_xlabel("untold occupant (kg)")
    ax.set_title(f"{target} e_rms / amplitude (%)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    info = campaign["campaign"]
    fig.suptitle(f"rps3 montecarlo: {info['plants']} plants (seed {info['seed']}), "
                 f"{info['scenario']} {info['duration']:g} s, told {info['told_load']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _strip(ax, data, names) -> None:
    """One column of points per controller (jittered) with its median as a bar."""
    rng = np.random.default_rng(0)
    for i, vals in enumerate(data):
        if not vals:
            continue
        ax.scatter(i + rng.uniform(-0.18, 0.18, len(vals)), vals, s=10, alpha=0.6)
        ax.hlines(np.median(vals), i - 0.3, i + 0.3, color="black", lw=1.5)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names)
    ax.set_xlim(-0.6, len(names) - 0.4)
