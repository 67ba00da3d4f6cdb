"""The rig spec: every physical number of the rig, typed, immutable and validated.

The numbers live in ``rig_spec.toml`` beside this file, each with its unit and source.
:func:`load_spec` reads that file, a full spec of another rig, or an overlay that changes a
few fields of a base spec (what ``ballbeam identify --write-spec`` writes). Every value is
checked against the field's unit and constraint; the first bad one raises :class:`SpecError`
naming the file and the field, before anything runs.

Everything derived from the spec (J_bm, the rolling factor, counts per radian, ...) is a
property computed here, so no number is typed twice.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

__all__ = ["SpecError", "RigSpec", "load_spec", "default_spec_path", "spec_to_toml", "data_path",
           "LAYOUTS", "BUILTIN_SPECS", "BUILTIN_FOR_LAYOUT", "LeverArm"]

#: how the beam is driven: ``direct`` (the thesis' beam on the motor shaft) or ``lever_arm``
#: (a servo arm and coupling link lift one end of a beam pivoted at the other, Quanser's BB01)
LAYOUTS = ("direct", "lever_arm")
#: built-in spec names accepted wherever a spec path is (``--spec bb01``)
BUILTIN_SPECS = {"thesis": "rig_spec.toml", "default": "rig_spec.toml", "bb01": "bb01_spec.toml"}
#: the built-in spec of each layout's rig (:attr:`RigSpec.builtin_name`)
BUILTIN_FOR_LAYOUT = {"direct": "thesis", "lever_arm": "bb01"}


class SpecError(ValueError):
    """A rig spec file is malformed: the message names the file and the field."""


def _f(unit: str, check: str = "positive", *, lo: float | None = None, hi: float | None = None,
       why: str = "") -> Any:
    """A spec field of a unit and a constraint (positive, nonnegative, real, sign, count, channel, mask), and a
    range of its own (``lo``..``hi``, with the reason ``why``) where the general one
    (:data:`MAGNITUDE_RANGE`, :data:`COUNT_MAX`) is not enough."""
    return field(metadata={"unit": unit, "check": check, "lo": lo, "hi": hi, "why": why})


#: the magnitude of every non-zero number of a spec, in its SI unit: the shipped specs span 1e-7 (a
#: noise power) to 1024 (encoder lines), and beyond 1e-12..1e6 a number is a unit slip or a typo (a
#: product of two such numbers stays far from float64's limits)
MAGNITUDE_RANGE = (1e-12, 1e6)
#: the largest whole-number field (encoder lines; counts and channels have tighter ranges of their own)
COUNT_MAX = 1_000_000
#: at most this many keys in one section of a spec file (a section has at most 20 fields; the
#: refusal of a file of a million keys comes before they are looked at one by one)
MAX_KEYS = 256


@dataclass(frozen=True)
class Environment:
    gravity_m_s2: float = _f("m/s^2")


@dataclass(frozen=True)
class Ball:
    radius_m: float = _f("m")
    mass_kg: float = _f("kg")
    contact_depth_m: float = _f("m")
    rolling_resistance_coefficient: float = _f("1", "nonnegative")


@dataclass(frozen=True)
class Beam:
    length_m: float = _f("m")
    mass_kg: float = _f("kg")
    inertia_kg_m2: float = _f("kg m^2")
    channel_width_m: float = _f("m")
    channel_wall_m: float = _f("m")
    channel_height_m: float = _f("m")
    insert_height_m: float = _f("m")
    rail_diameter_m: float = _f("m")
    rail_resistance_ohm_per_m: float = _f("ohm/m")
    stop_height_m: float = _f("m")


@dataclass(frozen=True)
class Structure:
    base_thickness_m: float = _f("m")
    base_length_m: float = _f("m")
    base_width_m: float = _f("m")
    support_thickness_m: float = _f("m")
    pivot_height_m: float = _f("m")
    shaft_length_m: float = _f("m")
    motor_diameter_m: float = _f("m")
    motor_length_m: float = _f("m")


@dataclass(frozen=True)
class Motor:
    gear_ratio: float = _f("1", lo=0.01, hi=1e4, why="bench gearboxes are 1:1 to a few 1000:1; below 0.01 the "
                           "encoder's counts per output revolution round to nothing")
    torque_constant_N_m_per_A: float = _f("N m/A")
    back_emf_V_s_per_rad: float = _f("V s/rad")
    resistance_ohm: float = _f("ohm")
    inductance_H: float = _f("H")
    inertia_kg_m2: float = _f("kg m^2")
    damping_N_m_s_per_rad: float = _f("N m s/rad", "nonnegative")
    rated_voltage_V: float = _f("V")
    peak_current_A: float = _f("A")
    max_speed_rad_s: float = _f("rad/s")
    encoder_lines: int = _f("1", "count")
    encoder_decoding: int = _f("1", "count", hi=4, why="quadrature decoding is x1, x2 or x4")


@dataclass(frozen=True)
class MotorFriction:
    viscous_N_m_s_per_rad: float = _f("N m s/rad", "nonnegative")
    coulomb_positive_N_m: float = _f("N m", "nonnegative")
    coulomb_negative_N_m: float = _f("N m", "nonnegative")
    polarity: int = _f("1", "sign")


@dataclass(frozen=True)
class Electronics:
    board_ao_bits: int = _f("1", "count", hi=32, why="converters have 8 to 24 bits; 2**bits stays an exact float")
    board_ai_bits: int = _f("1", "count", hi=32, why="converters have 8 to 24 bits; 2**bits stays an exact float")
    board_ao_range_V: float = _f("V")
    board_ai_range_V: float = _f("V")
    board_command_limit_V: float = _f("V")
    amplifier_gain: float = _f("V/V")
    amplifier_max_V: float = _f("V")
    amplifier_max_current_A: float = _f("A")
    command_filter_cutoff_Hz: float = _f("Hz")
    sensor_supply_V: float = _f("V")
    sensor_amplifier_gain: float = _f("V/V")
    sensor_filter_cutoff_Hz: float = _f("Hz")
    #: the position sensor's reading at the beam's centre, as a fraction of its full-span volts:
    #: it reads ``gain supply (centre - x / L)`` (0.5: the thesis' wire divider, eq. 6.1; 0: the BB01's)
    sensor_centre_fraction: float = _f("1", "nonnegative")
    encoder_channel: int = _f("1", "channel")
    position_input_channel: int = _f("1", "channel")
    motor_output_channel: int = _f("1", "channel")
    #: the measured angle at which the encoder is zeroed (rad): 0 where the beam is levelled by hand (the
    #: thesis' rig), Quanser's ``THETA_OFF`` where the SRV02 is zeroed at rest (the BB01's, -56 deg)
    encoder_zero_angle_rad: float = _f("rad", "real")
    #: digital outputs that enable the amplifier, as a bit mask of terminal-board lines (bit k: output
    #: k + 1; 0: none), and the level of each that enables it (bit k set: high)
    amplifier_enable_lines: int = _f("1", "mask")
    amplifier_enable_levels: int = _f("1", "mask")


@dataclass(frozen=True)
class Limits:
    ball_travel_m: float = _f("m")
    beam_angle_rad: float = _f("rad")
    thesis_simulation_voltage_V: float = _f("V")


@dataclass(frozen=True)
class Noise:
    position_std_m: float = _f("m", "nonnegative")
    angle_std_rad: float = _f("rad", "nonnegative")
    input_std_V: float = _f("V", "nonnegative")
    thesis_input_power: float = _f("1", "nonnegative")
    thesis_position_power: float = _f("1", "nonnegative")
    thesis_angle_power: float = _f("1", "nonnegative")


_RATE_WHY = "1 Hz to 100 kHz: the rig runs at 1 kHz; a Python step does not fit a shorter period"


@dataclass(frozen=True)
class Sampling:
    control_rate_Hz: float = _f("Hz", lo=1.0, hi=1e5, why=_RATE_WHY)
    thesis_simulation_rate_Hz: float = _f("Hz", lo=1.0, hi=1e5, why=_RATE_WHY)
    #: the physics step of the MJCF model and of every plant, batch and env built from the spec (s),
    #: unless a run asks for another (``--physics-dt``); a divisor of the control period
    physics_dt_s: float = _f("s", lo=1e-6, hi=0.01, why="MuJoCo's step for a bench rig: the motor's 105/s pole and "
                                                        "the contacts need well under 10 ms; below 1 us a second "
                                                        "is a million steps")


@dataclass(frozen=True)
class Calibration:
    pendulum_pivot_to_com_m: float = _f("m")
    pendulum_period_s: float = _f("s")


@dataclass(frozen=True)
class LeverArm:
    """The lever-arm layout's own numbers (section ``[lever_arm]``, required when ``layout = "lever_arm"``)."""

    arm_radius_m: float = _f("m")
    link_length_m: float = _f("m")
    servo_angle_limit_rad: float = _f("rad")
    gearbox_efficiency: float = _f("1")
    motor_efficiency: float = _f("1")
    gear_inertia_kg_m2: float = _f("kg m^2", "nonnegative")
    arm_mass_kg: float = _f("kg")
    link_mass_kg: float = _f("kg")


_SECTIONS: dict[str, type] = {
    "environment": Environment,
    "ball": Ball,
    "beam": Beam,
    "structure": Structure,
    "motor": Motor,
    "motor_friction": MotorFriction,
    "electronics": Electronics,
    "limits": Limits,
    "noise": Noise,
    "sampling": Sampling,
    "calibration": Calibration,
}


@dataclass(frozen=True)
class RigSpec:
    """The rig's physical numbers (SI units; the unit is in each field's name).

    Built by :func:`load_spec`; immutable. ``dataclasses.replace`` on a section and on the
    spec gives a perturbed copy (see :meth:`with_values`).
    """

    environment: Environment
    ball: Ball
    beam: Beam
    structure: Structure
    motor: Motor
    motor_friction: MotorFriction
    electronics: Electronics
    limits: Limits
    noise: Noise
    sampling: Sampling
    calibration: Calibration
    source: str = "<built>"
    sources: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)
    layout: str = "direct"
    lever_arm: LeverArm | None = None

    # --- derived numbers -------------------------------------------------------------
    @property
    def rolling_factor(self) -> float:
        """1 + 2/5 (Rb/a1)^2: the ball's effective inertia factor on the rails (2.6)."""
        return 1.0 + 0.4 * (self.ball.radius_m / self.ball.contact_depth_m) ** 2

    @property
    def rail_half_spacing_m(self) -> float:
        """Lateral distance of each rail contact from the beam axis, sqrt(Rb^2 - a1^2) (m)."""
        rb, a1 = self.ball.radius_m, self.ball.contact_depth_m
        return math.sqrt(rb * rb - a1 * a1)

    @property
    def ball_inertia_kg_m2(self) -> float:
        """2/5 M Rb^2, a solid sphere (kg m^2)."""
        return 0.4 * self.ball.mass_kg * self.ball.radius_m**2

    @property
    def inertia_total_kg_m2(self) -> float:
        """J_bm = J_beam + J_motor about the shaft (kg m^2), eq. 3.9."""
        return self.beam.inertia_kg_m2 + self.motor.inertia_kg_m2

    @property
    def counts_per_rev(self) -> int:
        """Encoder counts per output revolution: lines x decoding x gear ratio (x 1 for the lever-arm
        layout, whose SRV02 encoder is on the load shaft, config_servo.m:164)."""
        gear = 1.0 if self.layout == "lever_arm" else self.motor.gear_ratio
        return int(round(self.motor.encoder_lines * self.motor.encoder_decoding * gear))

    @property
    def rad_per_count(self) -> float:
        """Beam angle per encoder count (rad), Table F.1."""
        return 2.0 * math.pi / self.counts_per_rev

    @property
    def measured_angle_limit_rad(self) -> float:
        """Limit of the angle the encoder measures (rad): the beam's (``limits.beam_angle_rad``) on the
        direct layout, the servo's (``lever_arm.servo_angle_limit_rad``) on the lever-arm layout."""
        if self.layout == "lever_arm":
            return self.lever_arm.servo_angle_limit_rad
        return self.limits.beam_angle_rad

    @property
    def builtin_name(self) -> str:
        """The built-in spec of the same rig (``thesis`` for the direct layout, ``bb01`` for the lever-arm
        one): the rig an overlay or a full spec of that layout is taken to describe."""
        return BUILTIN_FOR_LAYOUT[self.layout]

    @property
    def electrical_time_constant_s(self) -> float:
        """L/R of the armature (s)."""
        return self.motor.inductance_H / self.motor.resistance_ohm

    @property
    def motor_voltage_limit_V(self) -> float:
        """Largest voltage the motor may see: board limit x amplifier gain, capped by the amplifier (V)."""
        e = self.electronics
        return min(e.board_command_limit_V * e.amplifier_gain, e.amplifier_max_V, self.motor.rated_voltage_V)

    def value(self, dotted: str) -> float:
        """The value of a field named ``section.field``."""
        section, name = _split(dotted)
        return getattr(getattr(self, section), name)

    def with_values(self, values: Mapping[str, float]) -> "RigSpec":
        """A copy with some fields changed, e.g. ``{"motor.damping_N_m_s_per_rad": 2.0}``.

        The new values are validated like a file's.
        """
        raw = {s: dataclasses.asdict(getattr(self, s)) for s in _SECTIONS}
        raw["layout"] = self.layout
        if self.lever_arm is not None:
            raw["lever_arm"] = dataclasses.asdict(self.lever_arm)
        for dotted, v in values.items():
            section, name = _split(dotted)
            if section not in raw or name not in raw[section]:
                raise SpecError(f"{self.source}: unknown field {dotted!r}")
            raw[section][name] = v
        return _build(raw, self.source, dict(self.sources))


def _split(dotted: str) -> tuple[str, str]:
    if dotted.count(".") != 1:
        raise SpecError(f"field names are 'section.field', got {dotted!r}")
    a, b = dotted.split(".")
    return a, b


def default_spec_path() -> Path:
    """Path of the bundled spec of the thesis' rig."""
    return Path(str(resources.files(__package__).joinpath("rig_spec.toml")))


def data_path(name: str) -> Path:
    """Path of a data file shipped in ``models/data`` (e.g. the Table 6.2 CSV)."""
    return Path(str(resources.files(__package__).joinpath("data", name)))


@functools.lru_cache(maxsize=8)
def _parse_toml(text: str) -> dict:
    """The parse of a spec's text, kept for the next load of the same text (tomllib takes ~14 ms for the
    built-in spec, which a run loads several times: the spec, the ceiling of the hard limits, an overlay's
    base); the file is read and checked every time."""
    return tomllib.loads(text)


def _read_toml(path: Path) -> dict:
    from .files import InputFileError, read_text

    try:
        text = read_text(path, "spec")    # a regular file of at most 1 MiB (models/files.py)
    except InputFileError as exc:
        raise SpecError(str(exc)) from None
    try:
        return copy.deepcopy(_parse_toml(text))        # a copy: the callers pop and merge
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML ({exc})") from None
    except RecursionError:
        raise SpecError(f"{path}: not valid TOML (arrays or tables nested too deep)") from None


def _entry(where: str, dotted: str, raw: Any, unit: str) -> tuple[Any, str]:
    """Unwrap ``{value, unit, source}`` or a plain value; check the unit."""
    source = ""
    if isinstance(raw, dict):
        extra = set(raw) - {"value", "unit", "source"}
        if extra or "value" not in raw:
            raise SpecError(f"{where}: field {dotted}: expected a number or {{value, unit, source}}, got keys {sorted(raw)}")
        if "unit" in raw and raw["unit"] != unit:
            raise SpecError(f"{where}: field {dotted}: unit must be {unit!r}, got {raw['unit']!r}")
        source = str(raw.get("source", ""))
        raw = raw["value"]
    return raw, source


def _check(where: str, dotted: str, v: Any, meta: Mapping[str, Any]) -> float | int:
    """The value of one field, checked: a number (a whole one for counts, channels and signs; an
    integer no larger than 2**53 before it is converted), finite, of the field's constraint, and
    within its range (its own, else :data:`MAGNITUDE_RANGE`)."""
    check = meta["check"]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SpecError(f"{where}: field {dotted}: expected a number, got {type(v).__name__} {_short(v)}")
    if isinstance(v, int) and abs(v) > 2**53:     # before float(): 10**400 would overflow
        raise SpecError(f"{where}: field {dotted}: {_short(v)} is beyond 2**53, float64's whole numbers "
                        f"(and any rig's: {MAGNITUDE_RANGE[1]:g} at most)")
    if not math.isfinite(v):
        raise SpecError(f"{where}: field {dotted}: must be finite, got {v!r}")
    lo, hi, why = meta.get("lo"), meta.get("hi"), meta.get("why") or ""
    if check in ("count", "channel", "sign", "mask"):
        if float(v) != int(v):
            raise SpecError(f"{where}: field {dotted}: must be a whole number, got {v!r}")
        v = int(v)
        if check == "sign" and v not in (-1, 1):
            raise SpecError(f"{where}: field {dotted}: must be -1 or +1, got {v}")
        if check in ("count", "channel") and v < 1:
            raise SpecError(f"{where}: field {dotted}: must be at least 1, got {v}")
        if check == "mask" and not 0 <= v < 1 << 32:
            raise SpecError(f"{where}: field {dotted}: must be a bit mask from 0 to 2^32 - 1, got {v}")
        if hi is None and check in ("count", "channel"):
            hi, why = ((256, "terminal boards have a few dozen channels at most") if check == "channel" else
                       (COUNT_MAX, "encoders have at most ~10^5 lines"))
        if hi is not None and v > hi:
            raise SpecError(f"{where}: field {dotted}: must be at most {hi:g}, got {v} ({why})")
        return v
    v = float(v)
    if check == "positive" and not v > 0:
        raise SpecError(f"{where}: field {dotted}: must be positive, got {v!r}")
    if check == "nonnegative" and v < 0:
        raise SpecError(f"{where}: field {dotted}: must not be negative, got {v!r}")
    if lo is None and hi is None:
        lo, hi = MAGNITUDE_RANGE
        why = ("a bench rig's numbers lie within 1e-12 to 1e6 of their SI unit; beyond that it is a unit slip "
               "or a typo")
    if v != 0 and lo is not None and abs(v) < lo:
        raise SpecError(f"{where}: field {dotted}: must be 0 or at least {lo:g}, got {v!r} ({why})"
                        if check == "nonnegative" else f"{where}: field {dotted}: must be at least {lo:g}, got {v!r} ({why})")
    if hi is not None and abs(v) > hi:
        raise SpecError(f"{where}: field {dotted}: must be at most {hi:g}, got {v!r} ({why})")
    return v


def _short(v: Any) -> str:
    """``repr(v)``, cut to 40 characters (a 400-digit integer is not echoed whole)."""
    r = repr(v) if not isinstance(v, int) or abs(v) < 10**30 else f"an integer of {len(str(abs(v)))} digits"
    return r if len(r) <= 40 else r[:37] + "..."


def _section(cls: type, sname: str, table: Any, where: str, sources: dict[str, str]):
    if not isinstance(table, dict):
        raise SpecError(f"{where}: missing section [{sname}]")
    names = {f.name: f for f in fields(cls)}
    if len(table) > MAX_KEYS:
        raise SpecError(f"{where}: section [{sname}] has {len(table)} keys; a section has at most {len(names)} "
                        f"fields (and a spec file at most {MAX_KEYS} keys a section)")
    for key in table:
        if key not in names:
            raise SpecError(f"{where}: unknown field {sname}.{key}")
    kwargs = {}
    for name, f in names.items():
        dotted = f"{sname}.{name}"
        if name not in table:
            raise SpecError(f"{where}: missing field {dotted}")
        v, src = _entry(where, dotted, table[name], f.metadata["unit"])
        kwargs[name] = _check(where, dotted, v, f.metadata)
        if src:
            sources[dotted] = src
    return cls(**kwargs)


def _build(raw: Mapping[str, Any], where: str, sources: dict[str, str] | None = None) -> RigSpec:
    sources = dict(sources or {})
    raw = dict(raw)
    layout = raw.pop("layout", "direct")
    if layout not in LAYOUTS:
        raise SpecError(f"{where}: field layout: must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    lever_raw = raw.pop("lever_arm", None)
    if layout == "lever_arm" and lever_raw is None:
        raise SpecError(f"{where}: missing section [lever_arm] (layout = \"lever_arm\")")
    if layout != "lever_arm" and lever_raw is not None:
        raise SpecError(f"{where}: section [lever_arm] needs layout = \"lever_arm\"")
    lever = None if lever_raw is None else _section(LeverArm, "lever_arm", lever_raw, where, sources)
    unknown = set(raw) - set(_SECTIONS)
    if unknown:
        raise SpecError(f"{where}: unknown section [{sorted(unknown)[0]}]")
    built = {}
    for sname, cls in _SECTIONS.items():
        built[sname] = _section(cls, sname, raw.get(sname), where, sources)
    spec = RigSpec(**built, source=where, sources=sources, layout=layout, lever_arm=lever)
    _check_consistency(spec, where)
    return spec


def _check_consistency(spec: RigSpec, where: str) -> None:
    if spec.ball.contact_depth_m >= spec.ball.radius_m:
        raise SpecError(f"{where}: field ball.contact_depth_m: must be less than ball.radius_m "
                        f"({spec.ball.contact_depth_m} >= {spec.ball.radius_m})")
    if spec.limits.ball_travel_m > spec.beam.length_m / 2:
        raise SpecError(f"{where}: field limits.ball_travel_m: beyond the beam's half length")
    if spec.limits.beam_angle_rad >= math.pi / 2:
        raise SpecError(f"{where}: field limits.beam_angle_rad: must be below pi/2")
    if spec.counts_per_rev < 1:
        raise SpecError(f"{where}: field motor.gear_ratio: encoder lines x decoding x gear ratio must give at least "
                        f"one count a revolution, got {spec.counts_per_rev}")
    e = spec.electronics
    if e.amplifier_enable_levels & ~e.amplifier_enable_lines:
        raise SpecError(f"{where}: field electronics.amplifier_enable_levels: sets a level for a line that is not "
                        f"in electronics.amplifier_enable_lines")
    if spec.electronics.board_command_limit_V > spec.electronics.board_ao_range_V:
        raise SpecError(f"{where}: field electronics.board_command_limit_V: beyond the board's output range")


def _merge(base: dict, over: dict) -> dict:
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    for sname, table in over.items():
        if sname == "layout":
            out[sname] = table
            continue
        if not isinstance(table, dict):
            raise SpecError(f"section [{sname}] must be a table")
        out.setdefault(sname, {})
        out[sname].update(table)
    return out


def _raw(path: Path, depth: int = 0) -> dict:
    data = _read_toml(path)
    over = data.pop("overlay", None)
    if over is None:
        return data
    if depth > 4:
        raise SpecError(f"{path}: overlays nest too deep")
    if not isinstance(over, dict) or "base" not in over:
        raise SpecError(f"{path}: [overlay] needs base = \"default\" or a spec path")
    extra = set(over) - {"base", "note"}
    if extra:
        raise SpecError(f"{path}: unknown field overlay.{sorted(extra)[0]}")
    base = over["base"]
    if not isinstance(base, str):
        raise SpecError(f"{path}: field overlay.base: expected a string")
    base_path = _builtin(base) or (path.parent / base)
    try:
        merged = _merge(_raw(base_path, depth + 1), data)
    except SpecError as exc:
        msg = str(exc)
        raise SpecError(msg if msg.startswith(str(base_path)) else f"{path}: {msg}") from None
    return merged


def load_spec(path: str | Path | None = None) -> RigSpec:
    """Load and validate a rig spec.

    Parameters
    ----------
    path : str or Path, optional
        A full spec file, or an overlay (``[overlay] base = "default"``). ``None`` loads the
        bundled spec of the thesis' rig.

    Returns
    -------
    RigSpec

    Raises
    ------
    SpecError
        With one line naming the file and the field at fault.
    """
    p = default_spec_path() if path is None else (_builtin(str(path)) or Path(path))
    return _build(_raw(p), str(p))


def _builtin(name: str) -> Path | None:
    """The bundled file of a built-in spec name (``thesis``, ``default``, ``bb01``), unless a file of that name exists."""
    if name not in BUILTIN_SPECS or Path(name).exists():
        return None
    return Path(str(resources.files(__package__).joinpath(BUILTIN_SPECS[name])))


def spec_to_toml(values: Mapping[str, float], *, base: str = "default", note: str = "",
                 sources: Mapping[str, str] | None = None) -> str:
    """Text of an overlay spec file that changes ``values`` ({"section.field": value})."""
    lines = ["[overlay]", f'base = "{base}"']
    if note:
        lines.append(f"note = {_toml_str(note)}")
    by_section: dict[str, list[str]] = {}
    for dotted, v in values.items():
        s, n = _split(dotted)
        if s not in _SECTIONS or n not in {f.name for f in fields(_SECTIONS[s])}:
            raise SpecError(f"unknown field {dotted!r}")
        unit = next(f.metadata["unit"] for f in fields(_SECTIONS[s]) if f.name == n)
        src = (sources or {}).get(dotted, "")
        entry = f"{n} = {{ value = {float(v)!r}, unit = {_toml_str(unit)}"
        entry += f", source = {_toml_str(src)} }}" if src else " }"
        by_section.setdefault(s, []).append(entry)
    for s, entries in by_section.items():
        lines += ["", f"[{s}]", *entries]
    return "\n".join(lines) + "\n"


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'
