"""Configuration of the online estimator (Sec. 3.1, Eqs. 13-21) and the one-shot identification
(Sec. 3.2, Eqs. 22-33, 50-51).

Sections: ``filter`` (G_f of Eq. 14), ``rls`` (the adaptation law of Eqs. 16-21), ``bounds`` (the
set B_theta of Eq. 12 for theta_a and theta_b), ``load_adaptation`` (the carried load's mass and
first moment, adapted online beside theta: rps3.estimation.LoadEstimator) and ``identification``. ``estimation.yaml`` says
where each number comes from (Table 1, Sec. 3.4, or a documented choice where the paper is silent).

Units: theta_a = [b, A_f, theta_3] is in N s/m, N, N (SI). theta_b and the pressure quantities of
Eq. (6) live in the paper's H_p-scaled units (p_L in bar, theta_b in bar/s), because the estimator's
interface is Eq. (6) itself; their fields are declared dimensionless and say so.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .schema import ConfigError, choice, load_config, quantity

DEFAULT_ESTIMATION_YAML = Path(__file__).with_name("estimation.yaml")

PARAMETER_NAMES = ("viscous", "coulomb", "load")


@dataclass(frozen=True)
class FilterConfig:
    """G_f = omega_f^2 / ((tau_f s + 1)(s^2 + 2 xi omega_f s + omega_f^2)) (Eq. 14, Table 1).

    Attributes
    ----------
    time_constant : float
        tau_f (s; [0.0001, 100]).
    natural_frequency : float
        omega_f (rad/s; [0.1, 2000]).
    damping_ratio : float
        xi ([0.01, 10]).
    """
    time_constant: float = quantity(unit="s", lo=1e-4, hi=100.0, doc="tau_f")
    natural_frequency: float = quantity(unit="rad/s", lo=0.1, hi=2000.0, doc="omega_f")
    damping_ratio: float = quantity(unit="1", lo=0.01, hi=10.0, doc="xi")


@dataclass(frozen=True)
class RlsConfig:
    """Eqs. (16)-(21): recursive least squares with fading, normalisation and bounds.

    Attributes
    ----------
    fading_factor : float
        alpha (Eq. 20) (1/s; [0, 1]).
    normalisation : float
        nu (Eqs. 20-21) (>= 0).
    initial_covariance : tuple of float
        Psi_i(0)_jj for [b, A_f, theta_3] (> 0).
    covariance_bound : tuple of float
        rho_M per parameter: Psi <= diag(rho_M) (> 0).
    rate_bound : tuple of float
        theta_M per parameter, units of theta per s (1/s; > 0).
    coulomb_velocity : float
        v_eps of S_f(v) = tanh(v / v_eps) (m/s; [1e-05, 1]).
    pressure_initial_covariance : float
        Psi_b(0) for theta_b (> 0).
    pressure_covariance_bound : float
        rho_M for theta_b (> 0).
    pressure_rate_bound : float
        theta_Mb, bar/s per s (1/s; > 0).
    health_time_constant : float
        window of the health() running averages (s; [0.001, 1000]).
    adaptation_sign : str
        corrected: tau = -phi eps/(...) (docs/equations.md, Eq. 21); printed: the paper's sign, kept
        only to demonstrate that it diverges.
    """
    fading_factor: float = quantity(unit="1/s", lo=0.0, hi=1.0, doc="alpha (Eq. 20)")
    normalisation: float = quantity(unit="1", lo=0.0, doc="nu (Eqs. 20-21)")
    initial_covariance: tuple[float, ...] = quantity(unit="1", lo=0.0, lo_open=True,
                                                     doc="Psi_i(0)_jj for [b, A_f, theta_3]")
    covariance_bound: tuple[float, ...] = quantity(unit="1", lo=0.0, lo_open=True,
                                                   doc="rho_M per parameter: Psi <= diag(rho_M)")
    rate_bound: tuple[float, ...] = quantity(unit="1/s", lo=0.0, lo_open=True,
                                             doc="theta_M per parameter, units of theta per s")
    coulomb_velocity: float = quantity(unit="m/s", lo=1e-5, hi=1.0,
                                       doc="v_eps of S_f(v) = tanh(v / v_eps)")
    pressure_initial_covariance: float = quantity(unit="1", lo=0.0, lo_open=True,
                                                  doc="Psi_b(0) for theta_b")
    pressure_covariance_bound: float = quantity(unit="1", lo=0.0, lo_open=True,
                                                doc="rho_M for theta_b")
    pressure_rate_bound: float = quantity(unit="1/s", lo=0.0, lo_open=True,
                                          doc="theta_Mb, bar/s per s")
    health_time_constant: float = quantity(unit="s", lo=1e-3, hi=1000.0,
                                           doc="window of the health() running averages")
    adaptation_sign: str = choice("corrected", ("corrected", "printed"),
                                  doc="corrected: tau = -phi eps/(...) (docs/equations.md, "
                                      "Eq. 21); printed: "
                                      "the paper's sign, kept only to demonstrate that it diverges")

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
        for name in ("initial_covariance", "covariance_bound", "rate_bound"):
            if len(getattr(self, name)) != 3:
                raise ConfigError(f"{where}.{name}: expected 3 values (b, A_f, theta_3)")
        for j, (psi0, rho) in enumerate(zip(self.initial_covariance, self.covariance_bound)):
            if psi0 > rho:
                raise ConfigError(f"{where}.initial_covariance[{j}] = {psi0:g}: must be <= "
                                  f"covariance_bound[{j}] = {rho:g}")
        if self.pressure_initial_covariance > self.pressure_covariance_bound:
            raise ConfigError(f"{where}.pressure_initial_covariance = "
                              f"{self.pressure_initial_covariance:g}: must be <= "
                              f"pressure_covariance_bound = {self.pressure_covariance_bound:g}")


@dataclass(frozen=True)
class BoundsConfig:
    """B_theta (Eq. 12, Theorem 1): theta_min <= theta_hat <= theta_max, the same on every axis.

    Attributes
    ----------
    viscous_min : float
        Lower bound of b in B_theta (N*s/m; >= 0).
    viscous_max : float
        Upper bound of b in B_theta (N*s/m; >= 0).
    coulomb_min : float
        Lower bound of A_f in B_theta (N; >= 0).
    coulomb_max : float
        Upper bound of A_f in B_theta (N; >= 0).
    load_min : float
        theta_3 = -F_L + f_n (N; [-100000, 100000]).
    load_max : float
        Upper bound of theta_3 in B_theta (N; [-100000, 100000]).
    pressure_min : float
        theta_b lower bound, bar/s ([-10000, 10000]).
    pressure_max : float
        theta_b upper bound, bar/s ([-10000, 10000]).
    """
    viscous_min: float = quantity(unit="N*s/m", lo=0.0)
    viscous_max: float = quantity(unit="N*s/m", lo=0.0)
    coulomb_min: float = quantity(unit="N", lo=0.0)
    coulomb_max: float = quantity(unit="N", lo=0.0)
    load_min: float = quantity(unit="N", lo=-1e5, hi=1e5, doc="theta_3 = -F_L + f_n")
    load_max: float = quantity(unit="N", lo=-1e5, hi=1e5)
    pressure_min: float = quantity(unit="1", lo=-1e4, hi=1e4, doc="theta_b lower bound, bar/s")
    pressure_max: float = quantity(unit="1", lo=-1e4, hi=1e4, doc="theta_b upper bound, bar/s")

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
        for name in (*PARAMETER_NAMES, "pressure"):
            lo, hi = getattr(self, f"{name}_min"), getattr(self, f"{name}_max")
            if not lo < hi:
                raise ConfigError(f"{where}.{name}_min = {lo:g}: must be < {name}_max = {hi:g}")

    @property
    def theta_min(self) -> tuple[float, float, float]:
        """Lower bounds of [b, A_f, theta_3]."""
        return (self.viscous_min, self.coulomb_min, self.load_min)

    @property
    def theta_max(self) -> tuple[float, float, float]:
        """Upper bounds of [b, A_f, theta_3]."""
        return (self.viscous_max, self.coulomb_max, self.load_max)


@dataclass(frozen=True)
class LoadAdaptationConfig:
    """The load's mass and first moment, adapted online beside theta (rps3.estimation.LoadEstimator).

    The estimate is the deviation pi = [dm, dh_x, dh_y, dh_z] of the carried load from the one the
    controller's rigid-body model holds (an occupant nobody told it about); the box below bounds the
    *total* load (the model's load plus pi), so the projection keeps it physical whatever the model.

    Attributes
    ----------
    initial_covariance : tuple of float
        Psi_pi(0)_jj for [m, h_x, h_y, h_z] (> 0).
    covariance_bound : tuple of float
        rho_M per parameter: Psi_pi <= diag(rho_M) (> 0).
    rate_bound : tuple of float
        the largest rate per parameter, kg/s and kg m/s (1/s; > 0).
    mass_max : float
        heaviest load the board may carry, beyond the empty board (kg; > 0).
    first_moment_min, first_moment_max : tuple of float
        the load's first moment m c in the board frame about O_B (kg*m).
    inertia_per_mass : tuple of float
        the diagonal inertia about O_B that each kg of load brings (m^2; >= 0): a seated person's
        radii of gyration and a centre of mass above the board (the inertia then follows the mass).
    controllers : str
        Who adapts the load (with the rigid-body model): ``none`` (theta only, the paper's
        estimator), ``ARCPI``, or ``both``. ARC stays the paper's baseline by default: with the
        load adapted it reaches ARCPI's steady state (docs/benchmarks.md, "Load adaptation"), and
        the initialisation then shows only in the transient.
    """
    initial_covariance: tuple[float, ...] = quantity(unit="1", lo=0.0, lo_open=True,
                                                     doc="Psi_pi(0)_jj for [m, h_x, h_y, h_z]")
    covariance_bound: tuple[float, ...] = quantity(unit="1", lo=0.0, lo_open=True,
                                                   doc="rho_M per parameter: Psi_pi <= diag(rho_M)")
    rate_bound: tuple[float, ...] = quantity(unit="1/s", lo=0.0, lo_open=True,
                                             doc="the largest rate per parameter, kg/s and kg m/s")
    mass_max: float = quantity(unit="kg", lo=0.0, lo_open=True,
                               doc="heaviest load the board may carry, beyond the empty board")
    first_moment_min: tuple[float, ...] = quantity(unit="kg*m", doc="the load's m c, lower corner")
    first_moment_max: tuple[float, ...] = quantity(unit="kg*m", doc="the load's m c, upper corner")
    inertia_per_mass: tuple[float, ...] = quantity(unit="m^2", lo=0.0,
                                                   doc="diagonal inertia about O_B per kg of load")
    controllers: str = choice("ARCPI", ("none", "ARCPI", "both"),
                              doc="who adapts the load: none (the paper's estimator), ARCPI, or "
                                  "both ARC and ARCPI")

    def adapts(self, controller: str) -> bool:
        """Whether ``controller`` adapts the load.

        Parameters
        ----------
        controller : str
            A controller's name (PID, SMC, ARC, ARCPI, ...).

        Returns
        -------
        bool
            True for the adaptive controllers ``controllers`` names.
        """
        return self.controllers == "both" and controller in ("ARC", "ARCPI") or \
            self.controllers == controller == "ARCPI"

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
        for name, size in (("initial_covariance", 4), ("covariance_bound", 4), ("rate_bound", 4),
                           ("first_moment_min", 3), ("first_moment_max", 3),
                           ("inertia_per_mass", 3)):
            if len(getattr(self, name)) != size:
                raise ConfigError(f"{where}.{name}: expected {size} values")
        for j, (psi0, rho) in enumerate(zip(self.initial_covariance, self.covariance_bound)):
            if psi0 > rho:
                raise ConfigError(f"{where}.initial_covariance[{j}] = {psi0:g}: must be <= "
                                  f"covariance_bound[{j}] = {rho:g}")
        for j, (lo, hi) in enumerate(zip(self.first_moment_min, self.first_moment_max)):
            if not lo < hi:
                raise ConfigError(f"{where}.first_moment_min[{j}] = {lo:g}: must be < "
                                  f"first_moment_max[{j}] = {hi:g}")


@dataclass(frozen=True)
class IdentificationConfig:
    """Sec. 3.2 / 4: least squares on excitation data, and its refusal limits.

    Attributes
    ----------
    smoothing_sigma : float
        standard deviation of the zero-phase Gaussian smoother (s; [0.002, 0.5]).
    sample_stride : int
        use every k-th smoothed sample ([1, 1000]).
    min_rod_speed : float
        rows whose leg is slower over the kernel are left out (m/s; [0, 1]).
    min_rows : int
        fewest equations accepted (>= 16).
    max_bridged_gap : float
        samples lost in a run at most this long are bridged linearly; rows whose kernel reaches a
        longer gap are left out (s; [0, 0.1]).
    max_condition_number : float
        of the column-scaled regressor of the observable set (>= 1).
    mass_scale : float
        typical m (column scaling) (kg; > 0).
    first_moment_scale : float
        typical m c (kg*m; > 0).
    inertia_scale : float
        typical I about O_B (kg*m^2; > 0).
    viscous_scale : float
        typical b (N*s/m; > 0).
    coulomb_scale : float
        typical A_f (N; > 0).
    min_roll_range : float
        peak-to-peak roll required (rad; >= 0).
    min_pitch_range : float
        peak-to-peak pitch required (rad; >= 0).
    min_heave_range : float
        peak-to-peak heave required (m; >= 0).
    max_sample_jitter : float
        allowed relative deviation of the sample interval ([0, 0.5]).
    """
    smoothing_sigma: float = quantity(unit="s", lo=0.002, hi=0.5,
                                      doc="standard deviation of the zero-phase Gaussian smoother")
    sample_stride: int = quantity(unit="1", lo=1, hi=1000, doc="use every k-th smoothed sample")
    min_rod_speed: float = quantity(unit="m/s", lo=0.0, hi=1.0,
                                    doc="rows whose leg is slower over the kernel are left out")
    min_rows: int = quantity(unit="1", lo=16, doc="fewest equations accepted")
    max_bridged_gap: float = quantity(unit="s", lo=0.0, hi=0.1,
                                      doc="samples lost in a run at most this long are bridged linearly; rows whose kernel reaches a longer gap are left out")
    max_condition_number: float = quantity(unit="1", lo=1.0,
                                           doc="of the column-scaled regressor of the observable set")
    mass_scale: float = quantity(unit="kg", lo=0.0, lo_open=True, doc="typical m (column scaling)")
    first_moment_scale: float = quantity(unit="kg*m", lo=0.0, lo_open=True, doc="typical m c")
    inertia_scale: float = quantity(unit="kg*m^2", lo=0.0, lo_open=True, doc="typical I about O_B")
    viscous_scale: float = quantity(unit="N*s/m", lo=0.0, lo_open=True, doc="typical b")
    coulomb_scale: float = quantity(unit="N", lo=0.0, lo_open=True, doc="typical A_f")
    min_roll_range: float = quantity(unit="rad", lo=0.0, doc="peak-to-peak roll required")
    min_pitch_range: float = quantity(unit="rad", lo=0.0, doc="peak-to-peak pitch required")
    min_heave_range: float = quantity(unit="m", lo=0.0, doc="peak-to-peak heave required")
    max_sample_jitter: float = quantity(unit="1", lo=0.0, hi=0.5,
                                        doc="allowed relative deviation of the sample interval")


@dataclass(frozen=True)
class EstimationConfig:
    """All constants of the online estimator and the identification.

    Attributes
    ----------
    filter : FilterConfig
        estimation.yaml ``filter``.
    rls : RlsConfig
        estimation.yaml ``rls``.
    bounds : BoundsConfig
        estimation.yaml ``bounds``.
    load_adaptation : LoadAdaptationConfig
        estimation.yaml ``load_adaptation``.
    identification : IdentificationConfig
        estimation.yaml ``identification``.
    """
    filter: FilterConfig
    rls: RlsConfig
    bounds: BoundsConfig
    load_adaptation: LoadAdaptationConfig
    identification: IdentificationConfig


def load_estimation_config(path: str | Path | None = None,
                           overrides: dict | None = None) -> EstimationConfig:
    """Read and validate ``estimation.yaml`` (the packaged default when ``path`` is None).

    Parameters
    ----------
    path : str or Path, optional
        A YAML file in the same format.
    overrides : dict, optional
        A nested mapping merged over the file (scenarios, tests, node parameters).

    Returns
    -------
    EstimationConfig
        The validated configuration.

    Raises
    ------
    ConfigError
        Naming the field and the limit.
    """
    return load_config(EstimationConfig, DEFAULT_ESTIMATION_YAML, path, overrides)
