"""The simulated pneumatic 3-RPS platform: the stand-in for the real machine (issue 2).

``Plant`` couples (see each module's docstring for the equations and the notes it follows):

* :mod:`rps3.dynamics` - the board + seat load as a constrained rigid body; the parasitic x, y, yaw of
  Eq. (2) emerge from the leg-plane constraints instead of being imposed;
* :mod:`rps3.pneumatics` - per cylinder two chambers (Eq. 4 with heat exchange, state p and m) fed by a
  5/3 proportional valve (Eq. 5 with the corrected laminar branch, bidirectional, null leakage on all
  four paths), whose spool is a second-order system with its own (true) dead zone and null voltage;
* :mod:`rps3.friction` - LuGre (or Stribeck + viscous) friction and cushioned end stops;
* :mod:`rps3.sensors` - quantised, noisy rod positions and pressures (no velocity).

The model (constants, :class:`PlantModel`) and the state (:class:`PlantState`) are separate objects:
constants are built once from configuration; the state is a float64 array with named views that a
node can step and a test can inspect. Integration is fixed-step RK4 (``simulation.substeps`` per
``simulation.control_period``) in a numba kernel (``_plant_kernel``), the valve commands held over the
period. The plant's truth (``ground_truth``, ``true_parameters``) is for tests and analysis only,
never for a controller.

Computational delay (``simulation.command_delay``, issue 15): the command given to ``step`` at t_k
(answering the measurement of t_k) reaches the valves at t_k + d, with d a whole number of RK4
substeps (0.1 ms grid; whole periods are multiples of it). Until then the valves keep the command
before it (at reset: their null voltage). A period is integrated as at most two held segments: the
previous command for d mod T, the new one for the rest (delays of whole periods shift the queue).
d = 0 is the undelayed plant, the same kernel call, bit for bit.

``plant_truth`` gives the plant its own cylinder areas, dead volume, supply pressure and sensor
noise (factors on what the controller is told; all 1 by default), and optionally a load step: at
``load_step_time`` the carried load's mass changes by ``load_step_mass`` (an occupant sits down or
stands up; the state carries on, the model is rebuilt; ``reset`` restores the load before it).

Why numba: a 1 ms step is 40 evaluations of a 33-state derivative with a 9x9 KKT solve; NumPy on
such small arrays costs ~1.7 ms per step (notes), scalar Python ~100x the budget. The scalar kernel
costs ~35 us per step (``rps3 bench plant``), inside the 50 us target.

Sign conventions: a valve voltage above its null opens P->A and B->R, so the rod extends (l grows)
and the board rises; rod positions are 0 at mid-stroke.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from . import _plant_kernel as kern
from .config.platform import LoadConfig, PlatformConfig
from .dynamics import combined_mass_properties
from .kinematics import PlatformGeometry, full_pose, inverse_kinematics, rotation_matrix
from .pneumatics import balance_pressure, sonic_flow_constant
from .sensors import Sensors


class ValveInputError(ValueError):
    """A valve command that is not a finite voltage inside the valve's range."""


class PlantDivergedError(RuntimeError):
    """The integrator produced a non-finite state (a bug or a physically impossible input)."""


@dataclass(frozen=True)
class Measurement:
    """What the platform's sensors report at ``time`` (s). Pressures are absolute (Pa)."""
    time: float
    rod_position: np.ndarray     # (3,) m, 0 at mid-stroke
    pressure_a: np.ndarray       # (3,) cap side
    pressure_b: np.ndarray       # (3,) rod side
    supply_pressure: float


@dataclass(frozen=True)
class GroundTruth:
    """The plant's true state at ``time`` (tests and analysis only)."""
    time: float
    posture: np.ndarray          # (3,) roll, pitch, heave above home height
    pose: np.ndarray             # (6,) X, Y, Z of O_B (base frame, Z absolute), alpha, beta, gamma
    twist: np.ndarray            # (6,) velocity of O_B and angular velocity, base frame
    rod_position: np.ndarray     # (3,) m
    rod_velocity: np.ndarray     # (3,) m/s
    cylinder_force: np.ndarray   # (3,) p_a A_a - p_b A_b - p_atm (A_a - A_b), N
    friction_force: np.ndarray   # (3,) N, opposing rod_velocity
    end_stop_force: np.ndarray   # (3,) N, positive pushes the rod out
    pressure_a: np.ndarray       # (3,) Pa
    pressure_b: np.ndarray       # (3,) Pa
    temperature_a: np.ndarray    # (3,) K
    temperature_b: np.ndarray    # (3,) K
    mass_a: np.ndarray           # (3,) kg of air
    mass_b: np.ndarray           # (3,) kg of air
    spool_position: np.ndarray   # (3,) V (the voltage the spool's position corresponds to)
    supply_pressure: float       # Pa
    plane_residual: np.ndarray   # (3,) u_i . B_i, m (0 when the leg-plane constraints hold)


class PlantModel:
    """Immutable constants of one simulated platform with one seat load, built from configuration."""

    def __init__(self, platform: PlatformConfig, load: LoadConfig, extra_loads: tuple = ()):
        self.platform = platform
        self.load = load
        self.extra_loads = tuple(extra_loads)
        self.geometry = PlatformGeometry.from_config(platform.geometry, platform.cylinder)
        self.mass, self.first_moment, self.inertia = combined_mass_properties(
            platform.board, load, *self.extra_loads)
        air, orifice, cyl = platform.air, platform.orifice, platform.cylinder
        vp, fp, sim = platform.valve_plant, platform.friction_plant, platform.simulation
        truth = platform.plant_truth
        # the plant's own copies of constants the controller is told (plant_truth, factors)
        self.bore_area = cyl.bore_area * truth.cylinder_area_scale
        self.annulus_area = cyl.annulus_area * truth.cylinder_area_scale
        self.dead_volume = cyl.dead_volume * truth.dead_volume_scale
        self.supply_pressure = air.supply_pressure * truth.supply_pressure_scale
        scale = truth.sensor_noise_scale
        self.sensors = replace(platform.sensors, position_noise=platform.sensors.position_noise * scale,
                               pressure_noise=platform.sensors.pressure_noise * scale)
        self.delay_substeps = sim.delay_substeps
        self.sonic_constant = sonic_flow_constant(air.heat_capacity_ratio, air.gas_constant)
        self.balance_pressure = balance_pressure(
            self.supply_pressure, air.atmospheric_pressure, air.supply_temperature,
            orifice.critical_ratio, orifice.laminar_ratio, orifice.discharge_offset,
            orifice.discharge_slope, self.sonic_constant)
        self.control_period = sim.control_period
        self.substeps = sim.substeps

        k = np.zeros(kern.N_CONST)
        k[kern.K_BASE:kern.K_BASE + 9] = self.geometry.base_joints.ravel()
        k[kern.K_PLAT:kern.K_PLAT + 9] = self.geometry.platform_joints.ravel()
        k[kern.K_AXIS:kern.K_AXIS + 9] = self.geometry.revolute_axes.ravel()
        k[kern.K_L0] = self.geometry.mid_stroke_length
        k[kern.K_HALF] = self.geometry.half_stroke
        k[kern.K_AA], k[kern.K_AB] = self.bore_area, self.annulus_area
        k[kern.K_DIAM], k[kern.K_V0], k[kern.K_ROD_MASS] = cyl.bore_diameter, self.dead_volume, cyl.moving_mass
        k[kern.K_GAS], k[kern.K_GAMMA] = air.gas_constant, air.heat_capacity_ratio
        k[kern.K_TS], k[kern.K_PATM] = air.supply_temperature, air.atmospheric_pressure
        k[kern.K_HEAT] = air.heat_transfer_coefficient
        k[kern.K_PR], k[kern.K_LAMBDA] = orifice.critical_ratio, orifice.laminar_ratio
        k[kern.K_CD0], k[kern.K_CD1] = orifice.discharge_offset, orifice.discharge_slope
        k[kern.K_CA] = self.sonic_constant
        k[kern.K_NULL:kern.K_NULL + 3] = vp.null_voltage
        k[kern.K_DZ:kern.K_DZ + 3] = vp.dead_zone
        k[kern.K_AMAX:kern.K_AMAX + 3] = vp.max_area
        k[kern.K_EXP], k[kern.K_LEAK] = vp.area_exponent, vp.leakage_area
        k[kern.K_WN], k[kern.K_ZETA] = 2.0 * np.pi * vp.natural_frequency, vp.damping_ratio
        k[kern.K_VMIN], k[kern.K_VMAX] = platform.valve.voltage_min, platform.valve.voltage_max
        k[kern.K_FMODEL] = 0.0 if fp.model == "lugre" else 1.0
        k[kern.K_FC:kern.K_FC + 3] = fp.coulomb
        k[kern.K_FS:kern.K_FS + 3] = fp.static
        k[kern.K_VS] = fp.stribeck_velocity
        k[kern.K_FV:kern.K_FV + 3] = fp.viscous
        k[kern.K_SIGMA0], k[kern.K_SIGMA1] = fp.bristle_stiffness, fp.bristle_damping
        k[kern.K_VEPS] = fp.smoothing_velocity
        k[kern.K_STOP_K], k[kern.K_STOP_C] = platform.end_stop.stiffness, platform.end_stop.damping
        k[kern.K_MASS] = self.mass
        k[kern.K_FIRST:kern.K_FIRST + 3] = self.first_moment
        k[kern.K_INERTIA:kern.K_INERTIA + 9] = self.inertia.ravel()
        k[kern.K_GRAV] = sim.gravity
        k[kern.K_BAUM] = sim.constraint_stabilisation
        k[kern.K_DT] = sim.control_period / sim.substeps
        k[kern.K_SHUTOFF_AREA] = platform.shutoff.exhaust_area
        k.flags.writeable = False
        self.constants = k
        for i, (null, dead) in enumerate(zip(vp.null_voltage, vp.dead_zone)):
            if not platform.valve.voltage_min < null - dead < null + dead < platform.valve.voltage_max:
                raise ValueError(f"valve_plant.dead_zone[{i}] = {dead:g} V around null_voltage[{i}] = "
                                 f"{null:g} V: must stay inside the valve's "
                                 f"{platform.valve.voltage_min:g}-{platform.valve.voltage_max:g} V range")

    def static_leg_forces(self, posture) -> np.ndarray:
        """Axial leg forces (N) that hold the board + load + rods at rest at ``posture``.

        Solves [G, C^T] [F; lambda] = -W_gravity: the leg forces along n_i (G, force Jacobian) and the
        constraint forces along the revolute axes u_i (C^T) balance gravity on the board + load and on
        the rods (lumped at B_i).
        """
        geom = self.geometry
        pose = full_pose(geom, posture)
        rot = rotation_matrix(*pose[3:])
        arms = geom.platform_joints @ rot.T
        joints = pose[:3] + arms
        legs = joints - geom.base_joints
        n = legs / np.linalg.norm(legs, axis=1, keepdims=True)
        g = np.array([0.0, 0.0, -self.platform.simulation.gravity])
        rod_mass = self.platform.cylinder.moving_mass
        force = self.mass * g + 3 * rod_mass * g
        torque = np.cross(rot @ self.first_moment, g) + rod_mass * np.cross(arms, g).sum(axis=0)
        columns = np.hstack([np.vstack([n.T, np.cross(arms, n).T]),
                             np.vstack([geom.revolute_axes.T, np.cross(arms, geom.revolute_axes).T])])
        solution = np.linalg.solve(columns, -np.concatenate([force, torque]))
        return solution[:3]


class PlantState:
    """Everything that changes: the kernel's state vector with named views, the environment and time.

    ``environment`` holds what a later fault layer may change while running (issue 5):
    ``supply_pressure`` (Pa), ``leak_area_a``/``leak_area_b`` (3,) m^2 from each chamber to the
    atmosphere, ``valve_stuck`` (3,) 1.0 = the spool stays where it is, ``shutoff`` (1,) 1.0 = the
    supply shut-off valve closed.
    """

    def __init__(self):
        self.x = np.zeros(kern.N_STATE)
        self.environment = np.zeros(kern.N_ENV)
        self.time = 0.0
        x, env = self.x, self.environment
        self.position = x[kern.X_POS:kern.X_POS + 3]
        self.angles = x[kern.X_ANG:kern.X_ANG + 3]
        self.velocity = x[kern.X_VEL:kern.X_VEL + 3]
        self.angular_velocity = x[kern.X_OMEGA:kern.X_OMEGA + 3]
        chambers = x[kern.X_CHAMBERS:kern.X_CHAMBERS + 12].reshape(3, 4)
        self.pressure_a, self.mass_a = chambers[:, 0], chambers[:, 1]
        self.pressure_b, self.mass_b = chambers[:, 2], chambers[:, 3]
        spools = x[kern.X_SPOOL:kern.X_SPOOL + 6].reshape(3, 2)
        self.spool_position, self.spool_rate = spools[:, 0], spools[:, 1]
        self.bristle = x[kern.X_BRISTLE:kern.X_BRISTLE + 3]
        self.leak_area_a = env[kern.E_LEAK_A:kern.E_LEAK_A + 3]
        self.leak_area_b = env[kern.E_LEAK_B:kern.E_LEAK_B + 3]
        self.valve_stuck = env[kern.E_STUCK:kern.E_STUCK + 3]
        self.shutoff = env[kern.E_SHUTOFF:kern.E_SHUTOFF + 1]

    @property
    def supply_pressure(self) -> float:
        return float(self.environment[kern.E_SUPPLY])

    @supply_pressure.setter
    def supply_pressure(self, value: float) -> None:
        self.environment[kern.E_SUPPLY] = value


class _Workspace:
    """Scratch arrays of the kernel, allocated once per plant."""

    def __init__(self):
        self.stages = np.zeros((5, kern.N_STATE))
        self.rot = np.zeros((3, 3))
        self.arm = np.zeros((3, 3))
        self.direction = np.zeros((3, 3))
        self.legs = np.zeros((kern.N_LEG_FIELDS, 3))
        self.kkt = np.zeros((9, 10))
        self.scratch = np.zeros(kern.N_STATE)


class Plant:
    """The simulated platform: ``reset``, then ``step(u)`` once per control period (1 ms).

    ``load`` is a :class:`LoadConfig` or the name of one in ``platform.loads`` (e.g. ``"50kg"``).
    """

    def __init__(self, platform: PlatformConfig, load: LoadConfig | str, seed: int = 0):
        self._load_name = load if isinstance(load, str) else ""
        if isinstance(load, str):
            load = platform.load(load)
        self.model = PlantModel(platform, load)
        truth = platform.plant_truth
        self._load_step = (truth.load_step_time > 0.0 and truth.load_step_mass != 0.0
                           and truth.load_step_load in ("", self._load_name))
        self._before_step: PlantModel | None = None      # the model before the load step, once taken
        self.state = PlantState()
        self._seed = seed
        self._work = _Workspace()
        self._command = np.zeros(3)          # what the valves receive (delayed: an older command)
        self._pending: deque = deque()       # commands given but not yet (wholly) at the valves
        self._voltage_range = (platform.valve.voltage_min, platform.valve.voltage_max)
        self._measurement: Measurement | None = None
        self.reset()

    @property
    def time(self) -> float:
        return self.state.time

    def reset(self, posture=None, seed: int | None = None) -> Measurement:
        """At rest at ``posture`` (default home), chambers at static equilibrium, spools at their null.

        The chamber pressures carry the static leg forces with their mean at the valve-null balance
        pressure p_bal (so the valves hold the load near their null). A posture outside the workspace
        raises :class:`rps3.kinematics.WorkspaceError`. ``seed`` restarts the sensor noise.
        """
        model, st = self.model, self.state
        posture = np.zeros(3) if posture is None else np.asarray(posture, dtype=float)
        inverse_kinematics(model.geometry, posture, check=True)
        if seed is not None:
            self._seed = seed
        self._sensors = Sensors(model.sensors, self._seed)
        st.x[:] = 0.0
        st.time = 0.0
        pose = full_pose(model.geometry, posture)
        st.position[:] = pose[:3]
        st.angles[:] = pose[3:]
        env = st.environment
        env[:] = 0.0
        st.supply_pressure = model.supply_pressure

        air = model.platform.air
        a_a, a_b, v_0 = model.bore_area, model.annulus_area, model.dead_volume
        force = model.static_leg_forces(posture)
        p_bal, p_atm = model.balance_pressure, air.atmospheric_pressure
        p_a = (force + p_atm * (a_a - a_b) + 2.0 * p_bal * a_b) / (a_a + a_b)
        p_b = 2.0 * p_bal - p_a
        rods = inverse_kinematics(model.geometry, posture, check=False)
        half = model.geometry.half_stroke
        vol_a = v_0 + a_a * (half + rods)
        vol_b = v_0 + a_b * (half - rods)
        st.pressure_a[:], st.pressure_b[:] = p_a, p_b
        st.mass_a[:] = p_a * vol_a / (air.gas_constant * air.supply_temperature)
        st.mass_b[:] = p_b * vol_b / (air.gas_constant * air.supply_temperature)
        null = np.asarray(model.platform.valve_plant.null_voltage)
        st.spool_position[:] = null
        self._command[:] = null
        self._pending.clear()
        if self._before_step is not None:
            self.model, self._before_step = self._before_step, None
        self._evaluate()
        self._measurement = self._read()
        return self._measurement

    def warm_up(self) -> None:
        """One period on copies of this plant's state, so that numba loads the plant's kernel now
        (10-20 ms here) and not in the first period of a real-time episode, whose loop then missed
        its first deadlines with the valves held at the first command. The copies are of the
        arrays the kernel writes; it reads this plant's own constants, whose types pick the
        kernel's compiled version (a deep copy of the whole plant picked another)."""
        w, st, model = self._work, self.state, self.model
        kern.advance(st.x.copy(), self._command.copy(), model.constants, st.environment.copy(),
                     model.substeps, *(a.copy() for a in (w.stages, w.rot, w.arm, w.direction, w.legs, w.kkt)))

    def measure(self) -> Measurement:
        """The latest measurement (drawn once per control period; repeated calls return the same)."""
        return self._measurement

    def step(self, u) -> Measurement:
        """Hold valve voltages ``u`` (3,) for one control period; returns the new measurement."""
        command = self._command
        lo, hi = self._voltage_range
        values = np.asarray(u, dtype=float)
        if values.shape != (3,):
            raise ValveInputError(f"valve_voltage: expected 3 voltages, got shape {values.shape}")
        for i in range(3):
            v = float(values[i])
            if not lo <= v <= hi:  # False for NaN too
                raise ValveInputError(f"valve_voltage[{i}] = {v!r} V: must be a finite voltage in "
                                      f"{lo:g}-{hi:g} V")
        if self._load_step and self._before_step is None and \
                self.state.time >= self.model.platform.plant_truth.load_step_time - 1e-9:
            self._step_load()
        w, st, model = self._work, self.state, self.model
        delay = model.delay_substeps
        if delay == 0:
            command[:] = values
            finite = kern.advance(st.x, command, model.constants, st.environment, model.substeps,
                                  w.stages, w.rot, w.arm, w.direction, w.legs, w.kkt)
        else:
            finite = self._advance_delayed(values, delay)
        st.time += self.model.control_period
        if not finite:
            raise PlantDivergedError(f"plant state became non-finite at t = {st.time:.4f} s "
                                     f"(last valve voltages {command.tolist()} V)")
        self._measurement = self._read()
        return self._measurement

    def _advance_delayed(self, values: np.ndarray, delay: int) -> bool:
        """One period with the command acting ``delay`` substeps after it was given (see module).

        The command given at period k reaches the valves at substep k S + delay: in period k the
        valves hold the command of period k - q - 1 for r substeps, then that of k - q
        (q, r = divmod(delay, S)); before any command has arrived they hold their null.
        """
        model, w, st, command = self.model, self._work, self.state, self._command
        substeps = model.substeps
        whole, rest = divmod(delay, substeps)
        pending = self._pending
        pending.append(values.copy())
        finite = True
        if rest:
            # the command of period k - whole - 1 (still on the valves) for the first `rest` substeps
            finite = kern.advance(st.x, command, model.constants, st.environment, rest,
                                  w.stages, w.rot, w.arm, w.direction, w.legs, w.kkt)
        if len(pending) > whole:
            command[:] = pending.popleft()       # the command of period k - whole arrives
        if finite:
            finite = kern.advance(st.x, command, model.constants, st.environment, substeps - rest,
                                  w.stages, w.rot, w.arm, w.direction, w.legs, w.kkt)
        return finite

    # --- fault seam (issue 5): the physics a fault layer may change while running ----------------
    def set_supply_pressure(self, pressure: float) -> None:
        """Absolute supply pressure (Pa) from now on (a supply drop)."""
        if not np.isfinite(pressure) or not 0.0 <= pressure <= 1.2e6:
            raise ValueError(f"supply_pressure = {pressure!r} Pa: must be within 0-1.2e6 Pa")
        self.state.supply_pressure = float(pressure)

    def set_chamber_leak(self, cylinder: int, chamber: str, area: float) -> None:
        """Leak area (m^2) from chamber ``"a"`` or ``"b"`` of ``cylinder`` (0-2) to the atmosphere."""
        if cylinder not in (0, 1, 2):
            raise ValueError(f"cylinder = {cylinder!r}: must be 0, 1 or 2")
        if chamber not in ("a", "b"):
            raise ValueError(f"chamber = {chamber!r}: must be 'a' or 'b'")
        if not np.isfinite(area) or not 0.0 <= area <= 1e-4:
            raise ValueError(f"leak area = {area!r} m^2: must be within 0-1e-4 m^2")
        target = self.state.leak_area_a if chamber == "a" else self.state.leak_area_b
        target[cylinder] = area

    def set_valve_stuck(self, valve: int, stuck: bool, position: float | None = None) -> None:
        """Freeze (or release) the spool of ``valve`` (0-2) where it is, or at ``position`` (the
        voltage whose spool position it sticks at)."""
        if valve not in (0, 1, 2):
            raise ValueError(f"valve = {valve!r}: must be 0, 1 or 2")
        vmin, vmax = self.model.platform.valve.voltage_min, self.model.platform.valve.voltage_max
        if position is not None and not vmin <= position <= vmax:
            raise ValueError(f"position = {position!r} V: must be within {vmin:g}-{vmax:g} V")
        self.state.valve_stuck[valve] = 1.0 if stuck else 0.0
        if stuck:
            self.state.spool_rate[valve] = 0.0
            if position is not None:
                self.state.spool_position[valve] = position

    def set_supply_shutoff(self, closed: bool) -> None:
        """Close (or open) the supply shut-off valve (platform.yaml ``shutoff``): closed, the valves
        get no supply and their exhaust runs through the shut-off block's throttle; the supply
        sensor, downstream of it, reads the atmosphere."""
        self.state.shutoff[0] = 1.0 if closed else 0.0

    @property
    def supply_shut(self) -> bool:
        return bool(self.state.shutoff[0])

    def _step_load(self) -> None:
        """plant_truth's load step: the carried load's mass changes (the state carries on)."""
        model = self.model
        mass = max(0.0, model.load.mass + model.platform.plant_truth.load_step_mass)
        self._before_step = model
        self.model = PlantModel(model.platform, replace(model.load, mass=mass), model.extra_loads)
        self._evaluate()

    def add_load(self, load: LoadConfig) -> None:
        """Fix another load to the board from now on (the state carries on; the model is rebuilt)."""
        self.model = PlantModel(self.model.platform, self.model.load, self.model.extra_loads + (load,))
        self._evaluate()

    def _evaluate(self) -> None:
        w, st = self._work, self.state
        kern.derivative(st.x, self._command, self.model.constants, st.environment, w.scratch, w.rot,
                        w.arm, w.direction, w.legs, w.kkt)

    def _read(self) -> Measurement:
        st = self.state
        supply = self.model.platform.air.atmospheric_pressure if self.supply_shut else st.supply_pressure
        rods, p_a, p_b, p_s = self._sensors.read(self._work.legs[kern.L_ROD], st.pressure_a,
                                                 st.pressure_b, supply)
        return Measurement(st.time, rods, p_a, p_b, p_s)

    def ground_truth(self) -> GroundTruth:
        """The true state (tests and analysis; never a controller's input)."""
        st, legs = self.state, self._work.legs
        home = self.model.geometry.home_height
        pose = np.concatenate([st.position, st.angles])
        return GroundTruth(
            time=st.time,
            posture=np.array([st.angles[0], st.angles[1], st.position[2] - home]),
            pose=pose,
            twist=np.concatenate([st.velocity, st.angular_velocity]),
            rod_position=legs[kern.L_ROD].copy(),
            rod_velocity=legs[kern.L_ROD_RATE].copy(),
            cylinder_force=legs[kern.L_PRESSURE_FORCE].copy(),
            friction_force=legs[kern.L_FRICTION].copy(),
            end_stop_force=legs[kern.L_STOP].copy(),
            pressure_a=st.pressure_a.copy(),
            pressure_b=st.pressure_b.copy(),
            temperature_a=legs[kern.L_TEMP_A].copy(),
            temperature_b=legs[kern.L_TEMP_B].copy(),
            mass_a=st.mass_a.copy(),
            mass_b=st.mass_b.copy(),
            spool_position=st.spool_position.copy(),
            supply_pressure=st.supply_pressure,
            plane_residual=legs[kern.L_PLANE].copy())

    def true_parameters(self) -> dict:
        """The plant's true parameters (SI), for tests and for judging identification and estimation.

        ``mass``, ``first_moment`` (3,) and ``inertia`` (I11 I12 I13 I22 I23 I33) of board + load about
        O_B in the board frame; friction per cylinder; the true valve characteristics; the rods'
        moving mass; the valve-null balance pressure.
        """
        m, p = self.model, self.model.platform
        fp, vp = p.friction_plant, p.valve_plant
        inertia = m.inertia
        return {
            "mass": float(m.mass),
            "first_moment": m.first_moment.copy(),
            "center_of_mass": m.first_moment / m.mass if m.mass > 0 else np.zeros(3),
            "inertia": np.array([inertia[0, 0], inertia[0, 1], inertia[0, 2], inertia[1, 1],
                                 inertia[1, 2], inertia[2, 2]]),
            "rod_mass": p.cylinder.moving_mass,
            "friction_model": fp.model,
            "viscous": np.array(fp.viscous),
            "coulomb": np.array(fp.coulomb),
            "static": np.array(fp.static),
            "stribeck_velocity": fp.stribeck_velocity,
            "valve_null_voltage": np.array(vp.null_voltage),
            "valve_dead_zone": np.array(vp.dead_zone),
            "valve_max_area": np.array(vp.max_area),
            "valve_area_exponent": vp.area_exponent,
            "valve_leakage_area": vp.leakage_area,
            "balance_pressure": float(m.balance_pressure),
            "supply_pressure": self.state.supply_pressure,
            "bore_area": m.bore_area,
            "annulus_area": m.annulus_area,
            "dead_volume": m.dead_volume,
            "valve_natural_frequency": vp.natural_frequency,
            "command_delay": p.simulation.command_delay,
            "sensor_noise_scale": p.plant_truth.sensor_noise_scale,
        }
