"""Configuration of the control side: trajectory checks, velocity observer, valve map, ARC, SMC.

Every gain of the controllers lives in ``control.yaml`` (which says where each number comes from:
Table 1 of Tao et al. 2017, docs/equations.md, or our own tuning). SI units except where the paper's
own scaling is kept on purpose: pressures inside the controllers are in bar (H_p = 1e5, Eq. 6),
so the gains of the pressure loop are per bar, as in Table 1.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .schema import ConfigError, load_section, quantity, read_yaml

DEFAULT_CONTROL_YAML = Path(__file__).with_name("control.yaml")


def _three(name: str, values, where: str) -> None:
    if len(values) != 3:
        raise ConfigError(f"{where}.{name}: expected 3 values (one per axis), got {len(values)}")


@dataclass(frozen=True)
class TrajectoryCheckConfig:
    """Smooth start and the pre-motion check of a trajectory (nothing moves if it fails).

    Attributes
    ----------
    ramp_time : float
        C3 ramp of the amplitudes from rest (s; [0, 60]).
    stroke_margin : float
        extra margin beyond geometry.stroke_margin: |l| <= L/2 - both (m; [0, 0.05]).
    max_condition : float
        largest accepted condition number of the velocity Jacobian ([1, 1e+06]).
    check_interval : float
        spacing of the Jacobian-conditioning check (strokes: every sample) (s; [0.0001, 1]).
    """
    ramp_time: float = quantity(unit="s", lo=0.0, hi=60.0,
                                doc="C3 ramp of the amplitudes from rest")
    stroke_margin: float = quantity(unit="m", lo=0.0, hi=0.05,
                                    doc="extra margin beyond geometry.stroke_margin: |l| <= L/2 - both")
    max_condition: float = quantity(unit="1", lo=1.0, hi=1e6,
                                    doc="largest accepted condition number of the velocity Jacobian")
    check_interval: float = quantity(unit="s", lo=1e-4, hi=1.0,
                                     doc="spacing of the Jacobian-conditioning check (strokes: every sample)")


@dataclass(frozen=True)
class VelocityConfig:
    """Kalman observer of rod velocity from the quantised, noisy position (velocity.py).

    Attributes
    ----------
    bandwidth : float
        sets the jerk process noise: q = (2 pi f)^6 R dt (Hz; [0.5, 400]).
    """
    bandwidth: float = quantity(unit="Hz", lo=0.5, hi=400.0,
                                doc="sets the jerk process noise: q = (2 pi f)^6 R dt")


@dataclass(frozen=True)
class ValveMapConfig:
    """Nominal area map of Eq. (48), fitted to platform.yaml `valve` (never `valve_plant`).

    Attributes
    ----------
    curvature : float
        share of the opening's area span carried by the quadratic term ([0, 0.9]).
    band_area : float
        area at the dead-zone edge: the linear band inside the dead zone ends here, so the inverse
        has no jump (docs/equations.md, Eqs. 48-49) (m^2; > 0).
    """
    curvature: float = quantity(unit="1", lo=0.0, hi=0.9,
                                doc="share of the opening's area span carried by the quadratic term")
    band_area: float = quantity(unit="m^2", lo=0.0, lo_open=True,
                                doc="area at the dead-zone edge: the linear band inside the dead zone "
                                    "ends here, so the inverse has no jump "
                                    "(docs/equations.md, Eqs. 48-49)")


@dataclass(frozen=True)
class ArcConfig:
    """Gains of the ARC / ARCPI backstepping controller (Sec. 3.3, Table 1).

    Attributes
    ----------
    position_gain : tuple of float
        K_x (1/s; > 0).
    force_gain : tuple of float
        K_p (Table 1: in N per m/s) (N*s/m; >= 0).
    robust_h1 : float
        H_1 (Eq. 39) (>= 0).
    robust_eta1 : float
        eta_1 (Eq. 39) (> 0).
    pressure_gain : tuple of float
        K_q (1/s; >= 0).
    robust_h2 : float
        H_2 (Eq. 45) (>= 0).
    robust_eta2 : float
        eta_2 (Eq. 45) (> 0).
    es_weight : float
        weight of Eq. (42)'s -A_a_bar e_s term (1 = as printed) ([0, 10]).
    gamma1 : tuple of float
        adaptation rate of d_c1 (N per m/s per s) (>= 0).
    gamma2 : tuple of float
        adaptation rate of d_c2 (bar/s per bar per s) (>= 0).
    dc1_max : float
        d_c1M, bound of the force-level compensator (N; >= 0).
    dc2_max : float
        d_c2M, bound of the flow-level compensator (bar/s) (>= 0).
    dc1_release_time : float
        time constant of the release of the force a bumpless start holds (the pressures that
        hold the load there, which the model and the bounded d_c1 cannot explain) (s; > 0).
    friction_velocity : float
        S_f(v) = tanh(v / friction_velocity) (docs/equations.md, Eqs. 8-12) (m/s; > 0).
    initial_theta : tuple of float
        theta_hat_i(0) without initialisation (Sec. 3.4) ([-10000, 10000]).
    jerk_feedforward : bool
        x_d''' (the M_e x_d''' term of dF_ff/dt) in the computable part of dp_Ld/dt.
    """
    position_gain: tuple[float, ...] = quantity(unit="1/s", lo=0.0, lo_open=True, doc="K_x")
    force_gain: tuple[float, ...] = quantity(unit="N*s/m", lo=0.0, doc="K_p (Table 1: in N per m/s)")
    robust_h1: float = quantity(unit="1", lo=0.0, doc="H_1 (Eq. 39)")
    robust_eta1: float = quantity(unit="1", lo=0.0, lo_open=True, doc="eta_1 (Eq. 39)")
    pressure_gain: tuple[float, ...] = quantity(unit="1/s", lo=0.0, doc="K_q")
    robust_h2: float = quantity(unit="1", lo=0.0, doc="H_2 (Eq. 45)")
    robust_eta2: float = quantity(unit="1", lo=0.0, lo_open=True, doc="eta_2 (Eq. 45)")
    es_weight: float = quantity(unit="1", lo=0.0, hi=10.0,
                                doc="weight of Eq. (42)'s -A_a_bar e_s term (1 = as printed)")
    gamma1: tuple[float, ...] = quantity(unit="1", lo=0.0, doc="adaptation rate of d_c1 (N per m/s per s)")
    gamma2: tuple[float, ...] = quantity(unit="1", lo=0.0, doc="adaptation rate of d_c2 (bar/s per bar per s)")
    dc1_max: float = quantity(unit="N", lo=0.0, doc="d_c1M, bound of the force-level compensator")
    dc2_max: float = quantity(unit="1", lo=0.0, doc="d_c2M, bound of the flow-level compensator (bar/s)")
    dc1_release_time: float = quantity(unit="s", lo=0.0, lo_open=True, hi=10.0,
                                       doc="time constant of the release of the force a "
                                           "bumpless start holds")
    friction_velocity: float = quantity(unit="m/s", lo=0.0, lo_open=True,
                                        doc="S_f(v) = tanh(v / friction_velocity) "
                                            "(docs/equations.md, Eqs. 8-12)")
    initial_theta: tuple[float, ...] = quantity(unit="1", lo=-1e4, hi=1e4,
                                                doc="theta_hat_i(0) without initialisation (Sec. 3.4)")
    jerk_feedforward: bool = True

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
        for name in ("position_gain", "force_gain", "pressure_gain", "gamma1", "gamma2",
                     "initial_theta"):
            _three(name, getattr(self, name), where)


@dataclass(frozen=True)
class SmcConfig:
    """Pressure-level sliding-mode baseline with boundary layers (smc.py).

    Attributes
    ----------
    surface_slope : tuple of float
        lambda, s = e_dot + lambda e (1/s; > 0).
    switching_gain : tuple of float
        K_1 of K_1 sat(s / phi_1) (N; >= 0).
    boundary_layer : float
        phi_1 (m/s; > 0).
    pressure_switching_gain : float
        K_2 (bar/s) of K_2 sat(e_p / phi_2) (>= 0).
    pressure_boundary_layer : float
        phi_2 (bar) (> 0).
    nominal_theta : tuple of float
        fixed [b, A_f, theta_3] of the nominal model ([-10000, 10000]).
    surface_integral : float
        lambda_I in 1/s^2, s = e_dot + lambda e + lambda_I int e ([0, 100000]).
    """
    surface_slope: tuple[float, ...] = quantity(unit="1/s", lo=0.0, lo_open=True, doc="lambda, s = e_dot + lambda e")
    switching_gain: tuple[float, ...] = quantity(unit="N", lo=0.0, doc="K_1 of K_1 sat(s / phi_1)")
    boundary_layer: float = quantity(unit="m/s", lo=0.0, lo_open=True, doc="phi_1")
    pressure_switching_gain: float = quantity(unit="1", lo=0.0, doc="K_2 (bar/s) of K_2 sat(e_p / phi_2)")
    pressure_boundary_layer: float = quantity(unit="1", lo=0.0, lo_open=True, doc="phi_2 (bar)")
    nominal_theta: tuple[float, ...] = quantity(unit="1", lo=-1e4, hi=1e4,
                                                doc="fixed [b, A_f, theta_3] of the nominal model")
    surface_integral: float = quantity(0.0, unit="1", lo=0.0, hi=1e5,
                                       doc="lambda_I in 1/s^2, s = e_dot + lambda e + lambda_I int e")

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
        for name in ("surface_slope", "switching_gain", "nominal_theta"):
            _three(name, getattr(self, name), where)


@dataclass(frozen=True)
class ControlConfig:
    """ControlConfig

    Attributes
    ----------
    trajectory : TrajectoryCheckConfig
        control.yaml ``trajectory``.
    velocity : VelocityConfig
        control.yaml ``velocity``.
    valve_map : ValveMapConfig
        control.yaml ``valve_map``.
    arc : ArcConfig
        control.yaml ``arc``.
    smc : SmcConfig
        control.yaml ``smc``.
    nominal_load : str
        The load ARC and SMC are told about without identification: a platform.yaml ``loads``
        name, ``none`` for the empty board.
    feedback_mass : str
        ``board``: the feedback gain M_e of Eq. 36 is the empty board's; ``model``: the
        controller's own model (docs/equations.md, Eqs. 34-39).
    """
    trajectory: TrajectoryCheckConfig
    velocity: VelocityConfig
    valve_map: ValveMapConfig
    arc: ArcConfig
    smc: SmcConfig
    nominal_load: str = "none"
    feedback_mass: str = "board"     # "board": M_e as a feedback gain is the empty board's (the
                                     # lightest plant: a load only adds mass); "model": the
                                     # controller's own model (Eq. 36's exact cancellation)


FEEDBACK_MASS = ("board", "model")

_SECTIONS = {"trajectory": TrajectoryCheckConfig, "velocity": VelocityConfig,
             "valve_map": ValveMapConfig, "arc": ArcConfig, "smc": SmcConfig}


def load_control_config(path: str | Path | None = None, overrides: dict | None = None) -> ControlConfig:
    """Read and validate ``control.yaml`` (the packaged default when ``path`` is None).

    Parameters
    ----------
    path : str or Path, optional
        A YAML file in the same format.
    overrides : dict, optional
        A nested mapping merged over the file (scenarios, tests, node parameters).

    Returns
    -------
    ControlConfig
        The validated configuration.

    Raises
    ------
    ConfigError
        Naming the field and the limit.
    """
    from .platform import merge

    data = read_yaml(path or DEFAULT_CONTROL_YAML)
    if overrides:
        data = merge(data, overrides)
    data = dict(data)
    nominal_load = data.pop("nominal_load", "none")
    if not isinstance(nominal_load, str):
        raise ConfigError(f"nominal_load: expected a load name, got {nominal_load!r}")
    feedback_mass = data.pop("feedback_mass", "board")
    if feedback_mass not in FEEDBACK_MASS:
        raise ConfigError(f"feedback_mass: {feedback_mass!r} unknown (known: {', '.join(FEEDBACK_MASS)})")
    unknown = sorted(set(data) - set(_SECTIONS))
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown section (known: {', '.join(_SECTIONS)}, "
                          f"nominal_load, feedback_mass)")
    sections = {}
    for name, cls in _SECTIONS.items():
        if name not in data:
            raise ConfigError(f"{name}: required section is missing")
        sections[name] = load_section(cls, data[name], name)
    return ControlConfig(nominal_load=nominal_load, feedback_mass=feedback_mass, **sections)
