"""Scenarios: what one experiment runs (trajectory, load, controllers, seed, identification).

A scenario is a typed, frozen dataclass read from YAML (``scenarios/<name>.yaml`` next to this
file); an experiment is a pure function of it (experiment.py). Amplitudes are half the
peak-to-peak range of each axis: the paper's A_m (about 0.28 rad roll, 0.32 rad pitch, 90 mm heave)
fits our 200 mm strokes as a peak-to-peak range (docs/equations.md, Eq. 52).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from .schema import ConfigError, load_section, quantity, read_yaml

SCENARIO_DIR = Path(__file__).with_name("scenarios")
AXES = ("roll", "pitch", "heave")
CONTROLLERS = ("PID", "SMC", "ARC", "ARCPI")
PAPER_MODEL_SUFFIX = "-paper-model"
# The model-based controllers with the paper's model (constant diagonal M_e, theta_3 carrying the
# whole load) instead of the posture-dependent rigid body, run beside the others for comparison.
PAPER_MODEL_VARIANTS = tuple(n + PAPER_MODEL_SUFFIX for n in ("SMC", "ARC", "ARCPI"))
# The sliding-mode baseline with an integral sliding surface (control.yaml smc.surface_integral).
EXTRA_BASELINES = ("SMC-integral",)
ALL_CONTROLLERS = CONTROLLERS + EXTRA_BASELINES + PAPER_MODEL_VARIANTS


def split_controller(name: str) -> tuple[str, bool]:
    """``"ARCPI-paper-model"`` -> ("ARCPI", True); ``"ARC"`` -> ("ARC", False).

    Parameters
    ----------
    name : str
        A controller name, possibly with the "-paper-model" suffix.

    Returns
    -------
    tuple
        (base name, whether the suffix was there).
    """
    if name.endswith(PAPER_MODEL_SUFFIX):
        return name[:-len(PAPER_MODEL_SUFFIX)], True
    return name, False


@dataclass(frozen=True)
class SineConfig:
    """One sine term of one workspace axis: amplitude * sin(2 pi f t + phase).

    Attributes
    ----------
    amplitude : float
        half the peak-to-peak range: rad for roll/pitch, m for heave ([-1, 1]).
    frequency : float
        Frequency f of the sine (Hz; [0, 5]).
    phase : float
        Phase of the sine (rad; [-7, 7]).
    """
    amplitude: float = quantity(unit="1", lo=-1.0, hi=1.0,
                                doc="half the peak-to-peak range: rad for roll/pitch, m for heave")
    frequency: float = quantity(unit="Hz", lo=0.0, hi=5.0)
    phase: float = quantity(0.0, unit="rad", lo=-7.0, hi=7.0)


def _angle_or_length(value, axis: str, where: str):
    """Amplitudes may be written with units: 'deg'/'rad' for roll and pitch, 'mm'/'m' for heave."""
    from .schema import _to_si  # the same unit table as every other section
    unit = "m" if axis == "heave" else "rad"
    return _to_si(value, unit, where)


@dataclass(frozen=True)
class TrajectoryConfig:
    """Workspace trajectory: a sum of sines per axis about ``offset``, ramped from rest.

    Attributes
    ----------
    roll : tuple of SineConfig
        Sines on roll (amplitudes in rad).
    pitch : tuple of SineConfig
        Sines on pitch (amplitudes in rad).
    heave : tuple of SineConfig
        Sines on heave (amplitudes in m).
    offset : tuple of float
        [roll rad, pitch rad, heave m] about which it moves ([-1, 1]).
    """
    roll: tuple[SineConfig, ...] = ()
    pitch: tuple[SineConfig, ...] = ()
    heave: tuple[SineConfig, ...] = ()
    offset: tuple[float, ...] = quantity([0.0, 0.0, 0.0], unit="1", lo=-1.0, hi=1.0,
                                         doc="[roll rad, pitch rad, heave m] about which it moves")

    def components(self, axis: str) -> tuple[SineConfig, ...]:
        """The sines of one axis.

        Parameters
        ----------
        axis : str
            ``"roll"``, ``"pitch"`` or ``"heave"``.

        Returns
        -------
        tuple of SineConfig
            That axis's terms.
        """
        return getattr(self, axis)


@dataclass(frozen=True)
class IdentificationConfig:
    """The paper's first step (Sec. 4): PID on a compound-sine excitation, then Eq. (50).

    Attributes
    ----------
    enabled : bool
        Whether ARCPI's identification runs first.
    duration : float
        Length of the excitation (s; [1, 600]).
    settle_time : float
        samples before this are not used (s; [0, 60]).
    trajectory : TrajectoryConfig
        The excitation trajectory (a compound sine under PID).
    """
    enabled: bool = True
    duration: float = quantity(30.0, unit="s", lo=1.0, hi=600.0)
    settle_time: float = quantity(3.0, unit="s", lo=0.0, hi=60.0, doc="samples before this are not used")
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)


@dataclass(frozen=True)
class Scenario:
    """One experiment: the trajectory, its duration, the load, the controllers and the seed.

    Attributes
    ----------
    name : str
        Scenario name (its file name for a packaged one).
    trajectory : TrajectoryConfig
        The tracked workspace trajectory.
    duration : float
        Tracking duration (s).
    load : str
        The load the plant carries: a platform.yaml ``loads`` name.
    identification_load : str
        The load carried during identification ("": the tracked load; another name: the
        controller was identified with another load than it carries).
    controllers : tuple of str
        Controllers to run, in order.
    seed : int
        Sensor-noise seed.
    identification : IdentificationConfig
        The identification run before ARCPI.
    description : str
        One line on what the scenario tests.
    cueing : str
        A telemetry file (rps3.cueing_input) whose motion cueing the tracking follows instead of
        ``trajectory`` ("": ``trajectory``).
    """
    name: str
    trajectory: TrajectoryConfig
    duration: float
    load: str = "50kg"
    identification_load: str = ""       # "" = the tracked load; another name = the controller was
                                        # told (identified) a different load than it carries
    controllers: tuple[str, ...] = CONTROLLERS
    seed: int = 0
    identification: IdentificationConfig = field(default_factory=IdentificationConfig)
    description: str = ""
    cueing: str = ""

    @property
    def told_load(self) -> str:
        return self.identification_load or self.load

    def with_options(self, **changes) -> "Scenario":
        """A copy with some fields replaced (the run's overrides).

        Parameters
        ----------
        **changes
            Field names and their new values.

        Returns
        -------
        Scenario
            The changed copy.
        """
        return replace(self, **changes)


def _trajectory(data, where: str) -> TrajectoryConfig:
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping of axes")
    data = dict(data)
    unknown = sorted(set(data) - set(AXES) - {"offset"})
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown key (known: {', '.join(AXES)}, offset)")
    kwargs = {}
    for axis in AXES:
        terms = data.get(axis, [])
        if isinstance(terms, dict):
            terms = [terms]
        if not isinstance(terms, list):
            raise ConfigError(f"{where}.{axis}: expected a list of sine terms")
        out = []
        for i, term in enumerate(terms):
            if not isinstance(term, dict):
                raise ConfigError(f"{where}.{axis}[{i}]: expected a mapping")
            term = dict(term)
            if "amplitude" in term:
                term["amplitude"] = _angle_or_length(term["amplitude"], axis, f"{where}.{axis}[{i}].amplitude")
            out.append(load_section(SineConfig, term, f"{where}.{axis}[{i}]"))
        kwargs[axis] = tuple(out)
    if "offset" in data:
        offset = data["offset"]
        if not isinstance(offset, list) or len(offset) != 3:
            raise ConfigError(f"{where}.offset: expected [roll, pitch, heave]")
        kwargs["offset"] = tuple(_angle_or_length(v, axis, f"{where}.offset[{i}]")
                                 for i, (v, axis) in enumerate(zip(offset, AXES)))
    return TrajectoryConfig(**kwargs)


def scenario_from_dict(data: dict, name: str) -> Scenario:
    """Build and validate a scenario from its parsed YAML.

    Parameters
    ----------
    data : dict
        The file's mapping: trajectory, duration, load, identification_load, controllers, seed,
        identification, description.
    name : str
        The scenario's name, for messages.

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    ConfigError
        For an unknown key, a missing trajectory, a duration outside [10, 3600] s, an unknown
        controller or a bad seed.
    """
    data = dict(data)
    known = {"trajectory", "duration", "load", "identification_load", "controllers", "seed",
             "identification", "description"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"scenario {name}: {unknown[0]}: unknown key (known: {', '.join(sorted(known))})")
    if "trajectory" not in data:
        raise ConfigError(f"scenario {name}: trajectory: required key is missing")
    from .schema import _to_si
    duration = _to_si(data.get("duration", 40.0), "s", f"scenario {name}.duration")
    if not 10.0 <= duration <= 3600.0:
        raise ConfigError(f"scenario {name}.duration = {duration:g} s: must be within [10, 3600] s "
                          f"(Eq. 52 uses the last 10 s)")
    controllers = tuple(data.get("controllers", CONTROLLERS))
    for c in controllers:
        if c not in ALL_CONTROLLERS:
            raise ConfigError(f"scenario {name}.controllers: {c!r} unknown (known: {', '.join(ALL_CONTROLLERS)})")
    ident = dict(data.get("identification", {}) or {})
    ident_traj = ident.pop("trajectory", None)
    ident_cfg = load_section(IdentificationConfig, ident, f"scenario {name}.identification")
    if ident_traj is not None:
        ident_cfg = replace(ident_cfg, trajectory=_trajectory(ident_traj, f"scenario {name}.identification.trajectory"))
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"scenario {name}.seed: expected a non-negative integer, got {seed!r}")
    return Scenario(name=name, trajectory=_trajectory(data["trajectory"], f"scenario {name}.trajectory"),
                    duration=duration, load=str(data.get("load", "50kg")),
                    identification_load=str(data.get("identification_load", "") or ""),
                    controllers=controllers, seed=seed, identification=ident_cfg,
                    description=str(data.get("description", "")))


def available_scenarios() -> list[str]:
    """The names of the packaged scenarios (``src/rps3/config/scenarios/*.yaml``), sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A scenario by name (``scenarios/<name>.yaml``) or by file path.

    Parameters
    ----------
    name_or_path : str or Path
        A packaged scenario's name or a YAML path.

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    ConfigError
        For an unknown name, listing the known ones.
    """
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = SCENARIO_DIR / f"{name_or_path}.yaml"
        if not path.exists():
            raise ConfigError(f"scenario {name_or_path!r}: unknown (known: {', '.join(available_scenarios())})")
    return scenario_from_dict(read_yaml(path), path.stem)
