"""Faults injected into the simulated plant from a scenario file (issue 5, "Faults").

A fault scenario is a YAML list of timed faults::

    faults:
      - {kind: supply_drop, start: 5.0, pressure: "3 bar"}
      - {kind: chamber_leak, start: 8.0, cylinder: 1, chamber: a, area: "0.5 mm^2"}
      - {kind: stuck_valve, start: 10.0, end: 12.0, valve: 2}
      - {kind: stuck_valve, start: 11.0, valve: 1, position: "7 V"}
      - {kind: position_freeze, start: 14.0, end: 15.0, leg: 0}
      - {kind: position_dropout, start: 16.0, end: 16.5}
      - {kind: pressure_saturation, start: 18.0, cylinder: 0, chamber: b}
      - {kind: load_added, start: 20.0, load: 20kg}
      - {kind: node_kill, start: 22.0, end: 22.5, node: controller}

Plant faults (supply, leak, stuck valve, load) act on the physics through the plant's fault seam
(:meth:`rps3.plant.Plant.set_supply_pressure` and friends); sensor faults act on the measurement
the plant reports. ``start``/``end`` are simulation times in s; no ``end`` means until the run ends.
``node_kill`` is the in-process stand-in for SIGKILL of a node from ``start`` and its restart at
``end``: the node is silent in between (ask :meth:`FaultInjector.silenced`) and comes back in a
fresh state. The ROS graph kills the real processes (the launcher's job); the recorder's kill
exists only there (``GRAPH_ONLY_NODES``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config.schema import ConfigError, choice, load_section, quantity, read_yaml

PLANT_FAULTS = ("supply_drop", "chamber_leak", "stuck_valve", "load_added")
SENSOR_FAULTS = ("position_freeze", "position_dropout", "pressure_saturation")
GRAPH_FAULTS = ("node_kill",)
NODES = ("controller", "estimator", "trajectory", "recorder")
GRAPH_ONLY_NODES = ("recorder",)


@dataclass(frozen=True)
class FaultSpec:
    """One timed fault; fields not used by its ``kind`` keep their defaults."""
    kind: str = choice("supply_drop", PLANT_FAULTS + SENSOR_FAULTS + GRAPH_FAULTS)
    start: float = quantity(0.0, unit="s", lo=0.0)
    end: float = quantity(math.inf, unit="s", lo=0.0)
    pressure: float = quantity(1.013e5, unit="Pa", lo=0.0, hi=1.2e6, doc="supply_drop: new p_s")
    cylinder: int = quantity(0, lo=0, hi=2)
    chamber: str = choice("a", ("a", "b"))
    area: float = quantity(0.0, unit="m^2", lo=0.0, hi=1e-4, doc="chamber_leak: to atmosphere")
    valve: int = quantity(0, lo=0, hi=2)
    position: float = quantity(-1.0, unit="V", lo=-1.0, hi=10.0,
                               doc="stuck_valve: the spool sticks at this voltage's position (-1: where it is)")
    leg: int = quantity(-1, lo=-1, hi=2, doc="sensor faults: -1 = all legs")
    load: str = ""
    node: str = choice("controller", NODES, doc="node_kill: the node that dies")

    def validate(self, where: str) -> None:
        if self.end <= self.start:
            raise ConfigError(f"{where}.end = {self.end:g} s: must be > start = {self.start:g} s")
        if self.kind == "load_added" and not self.load:
            raise ConfigError(f"{where}.load: required for kind load_added (a name from platform.yaml loads)")

    def active(self, time: float) -> bool:
        """True over [start, end)."""
        return self.start <= time < self.end


def load_fault_scenario(path: str | Path | None = None, data: Any = None) -> tuple[FaultSpec, ...]:
    """Read ``faults:`` from a YAML file (or an already parsed mapping) and validate each entry."""
    if data is None:
        data = read_yaml(path)
    entries = data.get("faults", []) if isinstance(data, dict) else data
    if not isinstance(entries, list):
        raise ConfigError("faults: expected a list of faults")
    return tuple(load_section(FaultSpec, entry, f"faults[{i}]") for i, entry in enumerate(entries))


class FaultInjector:
    """Applies a fault scenario to a plant, step by step, in simulation time.

    Call :meth:`before_step` before each ``plant.step`` (it switches plant faults on and off at
    their times) and pass each measurement through :meth:`corrupt` (sensor faults). ``corrupt``
    returns ``None`` while the position sensor has dropped out: the driver publishes nothing.
    """

    def __init__(self, plant, faults: tuple[FaultSpec, ...], platform_cfg):
        self.plant = plant
        self.faults = faults
        self.platform_cfg = platform_cfg
        self._applied: set[int] = set()
        self._frozen: dict[int, float] = {}
        self.log: list[tuple[float, str]] = []

    def before_step(self, time: float) -> None:
        for index, fault in enumerate(self.faults):
            if fault.kind not in PLANT_FAULTS:
                continue
            on = fault.active(time)
            if on and index not in self._applied:
                self._apply(fault, True)
                self._applied.add(index)
                self.log.append((time, f"{fault.kind} on"))
            elif not on and index in self._applied and fault.kind != "load_added":
                self._apply(fault, False)
                self._applied.discard(index)
                self.log.append((time, f"{fault.kind} off"))

    def _apply(self, fault: FaultSpec, on: bool) -> None:
        plant = self.plant
        if fault.kind == "supply_drop":
            plant.set_supply_pressure(fault.pressure if on else self.platform_cfg.air.supply_pressure)
        elif fault.kind == "chamber_leak":
            plant.set_chamber_leak(fault.cylinder, fault.chamber, fault.area if on else 0.0)
        elif fault.kind == "stuck_valve":
            plant.set_valve_stuck(fault.valve, on, fault.position if fault.position >= 0.0 else None)
        elif fault.kind == "load_added":
            plant.add_load(self.platform_cfg.load(fault.load))

    def silenced(self, node: str, time: float) -> bool:
        """True while a ``node_kill`` of ``node`` is in force (the node publishes nothing)."""
        return any(f.kind == "node_kill" and f.node == node and f.active(time) for f in self.faults)

    def corrupt(self, measurement):
        """The measurement as the faulty sensors report it (``None`` during a position dropout)."""
        time = measurement.time
        rods = measurement.rod_position
        pressure_a, pressure_b = measurement.pressure_a, measurement.pressure_b
        changed = False
        for index, fault in enumerate(self.faults):
            if fault.kind not in SENSOR_FAULTS:
                continue
            if not fault.active(time):
                self._frozen.pop(index, None)
                continue
            legs = range(3) if fault.leg < 0 else (fault.leg,)
            if fault.kind == "position_dropout":
                return None
            if fault.kind == "position_freeze":
                if index not in self._frozen:
                    self._frozen[index] = rods.copy()
                rods = rods.copy()
                for leg in legs:
                    rods[leg] = self._frozen[index][leg]
                changed = True
            elif fault.kind == "pressure_saturation":
                full_scale = self.platform_cfg.sensors.pressure_range
                if fault.chamber == "a":
                    pressure_a = pressure_a.copy()
                    pressure_a[fault.cylinder] = full_scale
                else:
                    pressure_b = pressure_b.copy()
                    pressure_b[fault.cylinder] = full_scale
                changed = True
        if not changed:
            return measurement
        return dataclasses.replace(measurement, rod_position=np.asarray(rods),
                                   pressure_a=np.asarray(pressure_a), pressure_b=np.asarray(pressure_b))
