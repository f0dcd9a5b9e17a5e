"""Configuration of the physical platform: geometry, cylinders, valves, friction, sensors, loads.

Two kinds of numbers live here and must not be confused:

* ``nominal`` values are what a controller is allowed to know (datasheets, Table 1 of the paper);
* ``plant`` values are the simulated platform's truth, deliberately different from the nominal
  ones (another null voltage and dead zone, another area curve, LuGre friction instead of the
  controller's viscous + smooth-Coulomb model). Only the plant and ground-truth analysis read them.

All values are SI (Pa, not bar; m, not mm); ``platform.yaml`` says where each number comes from.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .schema import ConfigError, choice, load_section, merge, quantity, read_yaml

DEFAULT_PLATFORM_YAML = Path(__file__).with_name("platform.yaml")


@dataclass(frozen=True)
class GeometryConfig:
    """3-RPS geometry (Fig. 1). Leg i sits at ``leg_angles[i]`` about z; A_1 and B_1 on the x axis.

    Attributes
    ----------
    base_radius : float
        r_A = |O_A A_i| (m; (0.05, 2]).
    platform_radius : float
        r_B = |O_B B_i| (m; (0.05, 2]).
    mid_stroke_length : float
        L_0i: |A_i B_i| at l_i = 0 (m; [0.1, 3]).
    leg_angles : tuple of float
        0, 120, 240 deg (rad; [-7, 7]).
    stroke_margin : float
        IK refuses |l_i| > L/2 - margin (keeps off the end stops) (m; [0, 0.05]).
    max_tilt : float
        |roll|, |pitch| beyond this are outside the workspace (rad; (0, 1.2]).
    """
    base_radius: float = quantity(unit="m", lo=0.05, hi=2.0, lo_open=True, doc="r_A = |O_A A_i|")
    platform_radius: float = quantity(unit="m", lo=0.05, hi=2.0, lo_open=True, doc="r_B = |O_B B_i|")
    mid_stroke_length: float = quantity(unit="m", lo=0.1, hi=3.0, doc="L_0i: |A_i B_i| at l_i = 0")
    leg_angles: tuple[float, ...] = quantity(unit="rad", lo=-7.0, hi=7.0, doc="0, 120, 240 deg")
    stroke_margin: float = quantity(unit="m", lo=0.0, hi=0.05,
                                    doc="IK refuses |l_i| > L/2 - margin (keeps off the end stops)")
    max_tilt: float = quantity(unit="rad", lo=0.0, hi=1.2, lo_open=True,
                               doc="|roll|, |pitch| beyond this are outside the workspace")

    def validate(self, where: str) -> None:
        """Cross-field checks that the per-field ranges cannot express.

        Parameters
        ----------
        where : str
            Dotted path of this section in its file, for the error message.

        Raises
        ------
        ConfigError
            Naming the field and the limit.
        """
        if len(self.leg_angles) != 3:
            raise ConfigError(f"{where}.leg_angles: expected 3 angles, got {len(self.leg_angles)}")


@dataclass(frozen=True)
class CylinderConfig:
    """ISO 15552 double-acting cylinder (Table 1). x = 0 at mid-stroke, |x| <= stroke/2.

    Attributes
    ----------
    bore_area : float
        A_a, cap side (m^2; > 0).
    annulus_area : float
        A_b, rod side (m^2; > 0).
    bore_diameter : float
        D (heat-exchange area) (m; > 0).
    stroke : float
        L (m; > 0).
    dead_volume : float
        V_0a = V_0b (m^3; > 0).
    moving_mass : float
        piston + rod, moving along the leg (kg; >= 0).
    """
    bore_area: float = quantity(unit="m^2", lo=0.0, lo_open=True, doc="A_a, cap side")
    annulus_area: float = quantity(unit="m^2", lo=0.0, lo_open=True, doc="A_b, rod side")
    bore_diameter: float = quantity(unit="m", lo=0.0, lo_open=True, doc="D (heat-exchange area)")
    stroke: float = quantity(unit="m", lo=0.0, lo_open=True, doc="L")
    dead_volume: float = quantity(unit="m^3", lo=0.0, lo_open=True, doc="V_0a = V_0b")
    moving_mass: float = quantity(unit="kg", lo=0.0, doc="piston + rod, moving along the leg")

    def validate(self, where: str) -> None:
        """Cross-field checks that the per-field ranges cannot express.

        Parameters
        ----------
        where : str
            Dotted path of this section in its file, for the error message.

        Raises
        ------
        ConfigError
            Naming the field and the limit.
        """
        if self.annulus_area >= self.bore_area:
            raise ConfigError(f"{where}.annulus_area = {self.annulus_area:g} m^2: must be < "
                              f"bore_area = {self.bore_area:g} m^2")

    @property
    def area_ratio(self) -> float:
        """k_area = A_b / A_a (Eq. 6, note on Eqs. 6-7)."""
        return self.annulus_area / self.bore_area


@dataclass(frozen=True)
class AirConfig:
    """Air and supply (Table 1; p_s is not in the paper).

    Attributes
    ----------
    gas_constant : float
        R (J/(kg*K); > 0).
    heat_capacity_ratio : float
        gamma_a ((1, 2]).
    supply_temperature : float
        T_s (K; [200, 400]).
    supply_pressure : float
        p_s, absolute (Pa; [150000, 1.2e+06]).
    atmospheric_pressure : float
        p_0, absolute (Pa; [50000, 120000]).
    heat_transfer_coefficient : float
        h (W/(m^2*K); >= 0).
    """
    gas_constant: float = quantity(unit="J/(kg*K)", lo=0.0, lo_open=True, doc="R")
    heat_capacity_ratio: float = quantity(unit="1", lo=1.0, hi=2.0, lo_open=True, doc="gamma_a")
    supply_temperature: float = quantity(unit="K", lo=200.0, hi=400.0, doc="T_s")
    supply_pressure: float = quantity(unit="Pa", lo=1.5e5, hi=1.2e6, doc="p_s, absolute")
    atmospheric_pressure: float = quantity(unit="Pa", lo=5e4, hi=1.2e5, doc="p_0, absolute")
    heat_transfer_coefficient: float = quantity(unit="W/(m^2*K)", lo=0.0, doc="h")


@dataclass(frozen=True)
class OrificeConfig:
    """Eq. (5) flow law, ISO 6358 form with the corrected laminar branch.

    See docs/equations.md, Eq. 5.

    Attributes
    ----------
    critical_ratio : float
        p_r ([0.05, 0.95]).
    laminar_ratio : float
        lambda ([0.9, 0.99999]).
    discharge_offset : float
        C_d = offset - slope * P_d/P_u ([0, 2]).
    discharge_slope : float
        C_d slope ([-1, 1]).
    """
    critical_ratio: float = quantity(unit="1", lo=0.05, hi=0.95, doc="p_r")
    laminar_ratio: float = quantity(unit="1", lo=0.9, hi=0.99999, doc="lambda")
    discharge_offset: float = quantity(unit="1", lo=0.0, hi=2.0, doc="C_d = offset - slope * P_d/P_u")
    discharge_slope: float = quantity(unit="1", lo=-1.0, hi=1.0, doc="C_d slope")

    def validate(self, where: str) -> None:
        """Cross-field checks that the per-field ranges cannot express.

        Parameters
        ----------
        where : str
            Dotted path of this section in its file, for the error message.

        Raises
        ------
        ConfigError
            Naming the field and the limit.
        """
        if self.laminar_ratio <= self.critical_ratio:
            raise ConfigError(f"{where}.laminar_ratio = {self.laminar_ratio:g}: must be > "
                              f"critical_ratio = {self.critical_ratio:g}")


@dataclass(frozen=True)
class ValveNominalConfig:
    """What the controller is told about its valves (datasheet + Table 1 + Eq. 48).

    Attributes
    ----------
    null_voltage : float
        u_m (Table 1 'u_c' = 5.02 V) (V; [0, 10]).
    dead_zone : float
        u_dz, compared with |u - u_m| (V; [0, 2]).
    max_area : float
        effective area at full opening (m^2; > 0).
    voltage_min : float
        command range lower rail (V; [0, 10]).
    voltage_max : float
        command range upper rail (V; [0, 10]).
    bandwidth : float
        spool bandwidth (datasheet) (Hz; [1, 2000]).
    """
    null_voltage: float = quantity(unit="V", lo=0.0, hi=10.0, doc="u_m (Table 1 'u_c' = 5.02 V)")
    dead_zone: float = quantity(unit="V", lo=0.0, hi=2.0, doc="u_dz, compared with |u - u_m|")
    max_area: float = quantity(unit="m^2", lo=0.0, lo_open=True, doc="effective area at full opening")
    voltage_min: float = quantity(unit="V", lo=0.0, hi=10.0, doc="command range lower rail")
    voltage_max: float = quantity(unit="V", lo=0.0, hi=10.0, doc="command range upper rail")
    bandwidth: float = quantity(unit="Hz", lo=1.0, hi=2000.0, doc="spool bandwidth (datasheet)")

    def validate(self, where: str) -> None:
        """Cross-field checks that the per-field ranges cannot express.

        Parameters
        ----------
        where : str
            Dotted path of this section in its file, for the error message.

        Raises
        ------
        ConfigError
            Naming the field and the limit.
        """
        if not self.voltage_min < self.null_voltage < self.voltage_max:
            raise ConfigError(f"{where}.null_voltage = {self.null_voltage:g} V: must lie inside "
                              f"({self.voltage_min:g}, {self.voltage_max:g}) V")


@dataclass(frozen=True)
class ValvePlantConfig:
    """The simulated valves' truth: differs from ValveNominalConfig on purpose.

    Attributes
    ----------
    null_voltage : tuple of float
        per valve (V; [0, 10]).
    dead_zone : tuple of float
        per valve (V; [0, 2]).
    max_area : tuple of float
        per valve (m^2; > 0).
    area_exponent : float
        A = A_max * opening^exponent (the controller fits a quadratic) ([0.5, 3]).
    leakage_area : float
        null leakage, each of the four paths (m^2; >= 0).
    natural_frequency : float
        spool omega_v / 2 pi (Hz; [1, 2000]).
    damping_ratio : float
        spool zeta ([0.05, 3]).
    """
    null_voltage: tuple[float, ...] = quantity(unit="V", lo=0.0, hi=10.0, doc="per valve")
    dead_zone: tuple[float, ...] = quantity(unit="V", lo=0.0, hi=2.0, doc="per valve")
    max_area: tuple[float, ...] = quantity(unit="m^2", lo=0.0, lo_open=True, doc="per valve")
    area_exponent: float = quantity(unit="1", lo=0.5, hi=3.0,
                                    doc="A = A_max * opening^exponent (the controller fits a quadratic)")
    leakage_area: float = quantity(unit="m^2", lo=0.0, doc="null leakage, each of the four paths")
    natural_frequency: float = quantity(unit="Hz", lo=1.0, hi=2000.0, doc="spool omega_v / 2 pi")
    damping_ratio: float = quantity(unit="1", lo=0.05, hi=3.0, doc="spool zeta")

    def validate(self, where: str) -> None:
        """Cross-field checks that the per-field ranges cannot express.

        Parameters
        ----------
        where : str
            Dotted path of this section in its file, for the error message.

        Raises
        ------
        ConfigError
            Naming the field and the limit.
        """
        for name in ("null_voltage", "dead_zone", "max_area"):
            if len(getattr(self, name)) != 3:
                raise ConfigError(f"{where}.{name}: expected 3 values (one per valve)")


@dataclass(frozen=True)
class FrictionPlantConfig:
    """LuGre friction of each cylinder (Canudas de Wit 1995); not the controller's model.

    Attributes
    ----------
    coulomb : tuple of float
        F_c per cylinder (N; >= 0).
    static : tuple of float
        F_s per cylinder (>= F_c) (N; >= 0).
    stribeck_velocity : float
        v_s (m/s; > 0).
    viscous : tuple of float
        sigma_2 per cylinder (N*s/m; >= 0).
    bristle_stiffness : float
        sigma_0 (N/m; > 0).
    bristle_damping : float
        sigma_1 (N*s/m; >= 0).
    smoothing_velocity : float
        tanh width of sign(v) in the stribeck model (m/s; > 0).
    model : str
        lugre: bristle state; stribeck: static Stribeck + viscous.
    """
    coulomb: tuple[float, ...] = quantity(unit="N", lo=0.0, doc="F_c per cylinder")
    static: tuple[float, ...] = quantity(unit="N", lo=0.0, doc="F_s per cylinder (>= F_c)")
    stribeck_velocity: float = quantity(unit="m/s", lo=0.0, lo_open=True, doc="v_s")
    viscous: tuple[float, ...] = quantity(unit="N*s/m", lo=0.0, doc="sigma_2 per cylinder")
    bristle_stiffness: float = quantity(unit="N/m", lo=0.0, lo_open=True, doc="sigma_0")
    bristle_damping: float = quantity(unit="N*s/m", lo=0.0, doc="sigma_1")
    smoothing_velocity: float = quantity(unit="m/s", lo=0.0, lo_open=True,
                                         doc="tanh width of sign(v) in the stribeck model")
    model: str = choice("lugre", ("lugre", "stribeck"),
                        doc="lugre: bristle state; stribeck: static Stribeck + viscous")

    def validate(self, where: str) -> None:
        """Cross-field checks that the per-field ranges cannot express.

        Parameters
        ----------
        where : str
            Dotted path of this section in its file, for the error message.

        Raises
        ------
        ConfigError
            Naming the field and the limit.
        """
        for name in ("coulomb", "static", "viscous"):
            if len(getattr(self, name)) != 3:
                raise ConfigError(f"{where}.{name}: expected 3 values (one per cylinder)")
        for i, (fc, fs) in enumerate(zip(self.coulomb, self.static)):
            if fs < fc:
                raise ConfigError(f"{where}.static[{i}] = {fs:g} N: must be >= coulomb[{i}] = {fc:g} N")


@dataclass(frozen=True)
class EndStopConfig:
    """Cushioned end stops at x = +-L/2 (spring-damper acting only beyond the stop).

    Attributes
    ----------
    stiffness : float
        Cushion stiffness beyond the stroke (N/m; > 0).
    damping : float
        Cushion damping (N*s/m; >= 0).
    """
    stiffness: float = quantity(unit="N/m", lo=0.0, lo_open=True)
    damping: float = quantity(unit="N*s/m", lo=0.0)


@dataclass(frozen=True)
class RigidBodyConfig:
    """Mass properties of a rigid body in the platform frame O_B (Table 2 for the empty board).

    Attributes
    ----------
    mass : float
        m of the empty board (kg; >= 0).
    first_moment : tuple of float
        m c = (mc_x, mc_y, mc_z) about O_B (kg*m; [-100, 100]).
    inertia : tuple of float
        (I11, I12, I13, I22, I23, I33) about O_B (kg*m^2; [-100, 100]).
    """
    mass: float = quantity(unit="kg", lo=0.0)
    first_moment: tuple[float, ...] = quantity(unit="kg*m", lo=-100.0, hi=100.0,
                                               doc="m c = (mc_x, mc_y, mc_z) about O_B")
    inertia: tuple[float, ...] = quantity(unit="kg*m^2", lo=-100.0, hi=100.0,
                                          doc="(I11, I12, I13, I22, I23, I33) about O_B")

    def validate(self, where: str) -> None:
        """Cross-field checks that the per-field ranges cannot express.

        Parameters
        ----------
        where : str
            Dotted path of this section in its file, for the error message.

        Raises
        ------
        ConfigError
            Naming the field and the limit.
        """
        if len(self.first_moment) != 3:
            raise ConfigError(f"{where}.first_moment: expected 3 values")
        if len(self.inertia) != 6:
            raise ConfigError(f"{where}.inertia: expected 6 values (I11 I12 I13 I22 I23 I33)")


@dataclass(frozen=True)
class LoadConfig:
    """A seat load (seat + person) fixed to the moving board: a point-like body.

    Attributes
    ----------
    mass : float
        m_L of the seat load (kg; [0, 300]).
    com_offset : tuple of float
        load centre of mass in the O_B frame (m; [-1, 1]).
    radius_of_gyration : tuple of float
        about the load's own COM, x y z (m; [0, 1]).
    """
    mass: float = quantity(unit="kg", lo=0.0, hi=300.0)
    com_offset: tuple[float, ...] = quantity(unit="m", lo=-1.0, hi=1.0,
                                             doc="load centre of mass in the O_B frame")
    radius_of_gyration: tuple[float, ...] = quantity(unit="m", lo=0.0, hi=1.0,
                                                     doc="about the load's own COM, x y z")

    def validate(self, where: str) -> None:
        """Cross-field checks that the per-field ranges cannot express.

        Parameters
        ----------
        where : str
            Dotted path of this section in its file, for the error message.

        Raises
        ------
        ConfigError
            Naming the field and the limit.
        """
        if len(self.com_offset) != 3 or len(self.radius_of_gyration) != 3:
            raise ConfigError(f"{where}: com_offset and radius_of_gyration need 3 values each")


@dataclass(frozen=True)
class SensorConfig:
    """Sensors of the real platform (velocity is not measured).

    Attributes
    ----------
    position_resolution : float
        quantisation step of l_i (m; >= 0).
    position_noise : float
        standard deviation (m; >= 0).
    pressure_resolution : float
        Quantum of the pressure readings (Pa; >= 0).
    pressure_noise : float
        standard deviation (Pa; >= 0).
    pressure_range : float
        transducer full scale, absolute (Pa; >= 100000).
    """
    position_resolution: float = quantity(unit="m", lo=0.0, doc="quantisation step of l_i")
    position_noise: float = quantity(unit="m", lo=0.0, doc="standard deviation")
    pressure_resolution: float = quantity(unit="Pa", lo=0.0)
    pressure_noise: float = quantity(unit="Pa", lo=0.0, doc="standard deviation")
    pressure_range: float = quantity(unit="Pa", lo=1e5, doc="transducer full scale, absolute")


@dataclass(frozen=True)
class SimulationConfig:
    """Fixed-step integration inside each control period.

    Attributes
    ----------
    control_period : float
        1 ms (s; [0.0001, 0.1]).
    substeps : int
        RK4 steps per control period ([1, 1000]).
    gravity : float
        |g| (m/s^2; [0, 20]).
    constraint_stabilisation : float
        Baumgarte rate for the leg-plane constraints (1/s; >= 0).
    command_delay : float
        plant truth: a valve command acts this long after the measurement it answers (the
        computation and messaging of a real loop); a multiple of control_period / substeps (s; [0,
        0.02]).
    """
    control_period: float = quantity(unit="s", lo=1e-4, hi=0.1, doc="1 ms")
    substeps: int = quantity(unit="1", lo=1, hi=1000, doc="RK4 steps per control period")
    gravity: float = quantity(unit="m/s^2", lo=0.0, hi=20.0, doc="|g|")
    constraint_stabilisation: float = quantity(unit="1/s", lo=0.0,
                                               doc="Baumgarte rate for the leg-plane constraints")
    command_delay: float = quantity(0.0, unit="s", lo=0.0, hi=0.02,
                                    doc="plant truth: a valve command acts this long after the "
                                        "measurement it answers (the computation and messaging of "
                                        "a real loop); a multiple of control_period / substeps")

    def validate(self, where: str) -> None:
        """Cross-field checks that the per-field ranges cannot express.

        Parameters
        ----------
        where : str
            Dotted path of this section in its file, for the error message.

        Raises
        ------
        ConfigError
            Naming the field and the limit.
        """
        step = self.control_period / self.substeps
        steps = self.command_delay / step
        if abs(steps - round(steps)) > 1e-6:
            raise ConfigError(f"{where}.command_delay = {self.command_delay:g} s: must be a multiple "
                              f"of the {step:g} s substep (control_period / substeps)")

    @property
    def delay_substeps(self) -> int:
        """command_delay in RK4 substeps (the plant's grid)."""
        return int(round(self.command_delay * self.substeps / self.control_period))


@dataclass(frozen=True)
class ShutoffValveConfig:
    """The supply shut-off valve block in front of the valve manifold (issue 13): a spool stuck
    open cannot be closed by any voltage, so the block cuts the supply instead. Closed, no air
    reaches the valves (the supply gallery's own volume neglected) and their exhaust runs through
    the block's throttle: a rod whose valve stays open drifts at the rate the throttle sets instead
    of being driven (rps3.safety.SupplyShutoff says when it closes).

    Attributes
    ----------
    exhaust_area : float
        the throttle's effective area, in series with each valve path (m^2; > 0).
    """
    exhaust_area: float = quantity(0.3e-6, unit="m^2", lo=0.0, lo_open=True,
                                   doc="the throttle's effective area, in series with each valve path")


@dataclass(frozen=True)
class PlantTruthConfig:
    """The simulated plant's own copies of constants that a controller is also told (cylinder, air,
    sensors sections): factors on the told values. All 1.0 = the plant has exactly what the
    controller is told. Only the plant reads them (a Monte Carlo campaign perturbs them).

    Attributes
    ----------
    cylinder_area_scale : float
        plant A_a and A_b = told cylinder areas x this ([0.5, 1.5]).
    dead_volume_scale : float
        plant V_0 = told cylinder.dead_volume x this ([0.1, 10]).
    supply_pressure_scale : float
        plant p_s = told air.supply_pressure x this ([0.2, 1.7]).
    sensor_noise_scale : float
        plant rod and pressure noise = sensors' x this ([0, 20]).
    load_step_time : float
        an occupant sits down or stands up at this time of a run (0: no step) (s; [0, 3600]).
    load_step_mass : float
        the carried load's mass changes by this (same centre of mass and radii; never below 0 kg)
        (kg; [-300, 300]).
    load_step_load : str
        The load step applies when the plant carries this named load ("": any).
    """
    cylinder_area_scale: float = quantity(1.0, unit="1", lo=0.5, hi=1.5,
                                          doc="plant A_a and A_b = told cylinder areas x this")
    dead_volume_scale: float = quantity(1.0, unit="1", lo=0.1, hi=10.0,
                                        doc="plant V_0 = told cylinder.dead_volume x this")
    supply_pressure_scale: float = quantity(1.0, unit="1", lo=0.2, hi=1.7,
                                            doc="plant p_s = told air.supply_pressure x this")
    sensor_noise_scale: float = quantity(1.0, unit="1", lo=0.0, hi=20.0,
                                         doc="plant rod and pressure noise = sensors' x this")
    load_step_time: float = quantity(0.0, unit="s", lo=0.0, hi=3600.0,
                                     doc="an occupant sits down or stands up at this time of a run "
                                         "(0: no step)")
    load_step_mass: float = quantity(0.0, unit="kg", lo=-300.0, hi=300.0,
                                     doc="the carried load's mass changes by this (same centre of "
                                         "mass and radii; never below 0 kg)")
    load_step_load: str = ""         # the step applies when the plant carries this named load ("" any)


@dataclass(frozen=True)
class PlatformConfig:
    """Everything physical about one platform.

    Attributes
    ----------
    geometry : GeometryConfig
        platform.yaml ``geometry``.
    cylinder : CylinderConfig
        platform.yaml ``cylinder``.
    air : AirConfig
        platform.yaml ``air``.
    orifice : OrificeConfig
        platform.yaml ``orifice``.
    valve : ValveNominalConfig
        platform.yaml ``valve``: what the controllers are told.
    valve_plant : ValvePlantConfig
        platform.yaml ``valve_plant``: the simulated valves' truth.
    friction_plant : FrictionPlantConfig
        platform.yaml ``friction_plant``: the simulated friction's truth.
    end_stop : EndStopConfig
        platform.yaml ``end_stop``.
    board : RigidBodyConfig
        platform.yaml ``board``: the empty board (Table 2).
    loads : dict
        platform.yaml ``loads``: seat loads by name.
    sensors : SensorConfig
        platform.yaml ``sensors``.
    simulation : SimulationConfig
        platform.yaml ``simulation``.
    plant_truth : PlantTruthConfig
        platform.yaml ``plant_truth``: the plant's own copies of told constants, as factors.
    shutoff : ShutoffValveConfig
        platform.yaml ``shutoff``: the supply shut-off valve block.
    """
    geometry: GeometryConfig
    cylinder: CylinderConfig
    air: AirConfig
    orifice: OrificeConfig
    valve: ValveNominalConfig
    valve_plant: ValvePlantConfig
    friction_plant: FrictionPlantConfig
    end_stop: EndStopConfig
    board: RigidBodyConfig
    loads: dict
    sensors: SensorConfig
    simulation: SimulationConfig
    plant_truth: PlantTruthConfig = field(default_factory=PlantTruthConfig)
    shutoff: ShutoffValveConfig = field(default_factory=ShutoffValveConfig)

    def load(self, name: str) -> LoadConfig:
        """The named seat load (``loads`` in platform.yaml).

        Parameters
        ----------
        name : str
            A load name, e.g. ``"50kg"``.

        Returns
        -------
        LoadConfig
            The load.

        Raises
        ------
        ConfigError
            For an unknown name, listing the known ones.
        """
        try:
            return self.loads[name]
        except KeyError:
            raise ConfigError(f"loads.{name}: unknown load (known: {', '.join(self.loads)})") from None


def _load_platform(data: dict, where: str = "") -> PlatformConfig:
    data = dict(data)
    loads_raw = data.pop("loads", None)
    if not isinstance(loads_raw, dict) or not loads_raw:
        raise ConfigError("loads: required mapping of named seat loads is missing")
    loads = {str(name): load_section(LoadConfig, spec, f"loads.{name}")
             for name, spec in loads_raw.items()}
    sections = {}
    hints = {"geometry": GeometryConfig, "cylinder": CylinderConfig, "air": AirConfig,
             "orifice": OrificeConfig, "valve": ValveNominalConfig, "valve_plant": ValvePlantConfig,
             "friction_plant": FrictionPlantConfig, "end_stop": EndStopConfig,
             "board": RigidBodyConfig, "sensors": SensorConfig, "simulation": SimulationConfig}
    # absent: the plant has the told constants; the shut-off block has its default throttle
    optional = {"plant_truth": PlantTruthConfig, "shutoff": ShutoffValveConfig}
    unknown = sorted(set(data) - set(hints) - set(optional))
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown section (known: {', '.join(hints)}, "
                          f"{', '.join(optional)}, loads)")
    for name, cls in hints.items():
        if name not in data:
            raise ConfigError(f"{name}: required section is missing")
        sections[name] = load_section(cls, data[name], name)
    for name, cls in optional.items():
        if name in data:
            sections[name] = load_section(cls, data[name] or {}, name)
    return PlatformConfig(loads=loads, **sections)


def load_platform_config(path: str | Path | None = None, overrides: dict | None = None) -> PlatformConfig:
    """Read and validate ``platform.yaml`` (the packaged default when ``path`` is None).

    Parameters
    ----------
    path : str or Path, optional
        A YAML file in the same format.
    overrides : dict, optional
        A nested mapping merged over the file (scenarios, tests, node parameters).

    Returns
    -------
    PlatformConfig
        The validated configuration.

    Raises
    ------
    ConfigError
        Naming the field and the limit.
    """
    data = read_yaml(path or DEFAULT_PLATFORM_YAML)
    if overrides:
        data = merge(data, overrides)
    return _load_platform(data)
