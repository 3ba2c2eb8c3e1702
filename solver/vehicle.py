"""Parameters of one railway car for the detailed train model (docs/architecture.md §4.3).

:class:`Vehicle` is a frozen dataclass in SI units (N, m, kg, kg m^2, N/m, N s/m, m/s; the
flange angle in degrees). Every field carries ``metadata`` with its ``unit``, its provenance
``source`` (``"paper"`` — the RTRI paper; ``"source"`` — public literature or codes;
``"est"`` — an engineering estimate confirmed or calibrated by the checks of
docs/architecture.md §6; ``"paper-derived"``) and a short ``doc``. :meth:`Vehicle.shinkansen`
is the default car. Vehicles load from and save to TOML (``tomllib`` / ``tomli_w``) and JSON;
unknown keys and physically impossible values raise ``ValueError`` naming the field.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import tomli_w

from solver.units import G


def _f(default: float, unit: str, source: str, doc: str) -> Any:
    return field(default=default, metadata={"unit": unit, "source": source, "doc": doc})


_MAY_BE_ZERO = frozenset({"yaw_damper_c"})


@dataclass(frozen=True)
class Vehicle:
    """One car: carbody, two truck frames, four wheelsets (31 DOF) and the wheel-rail contact.

    Geometry: x forward, y lateral (left positive), z up; heights are above the rail top.
    Spring and damper values are per element as stated in each field's ``doc``. See
    :data:`FIELD_TABLE` (or ``Vehicle.describe()``) for units and provenance.
    """

    # ---- weights (paper)
    carbody_weight: float = _f(312e3, "N", "paper", "carbody weight (empty car)")
    truck_weight: float = _f(31e3, "N", "paper", "weight of one truck frame")
    wheelset_weight: float = _f(18e3, "N", "paper", "weight of one wheelset")
    # ---- geometry
    car_length: float = _f(25.0, "m", "paper", "car length (= structure length per car)")
    bogie_half_distance: float = _f(8.75, "m", "source", "half distance between bogie centres")
    wheelbase_half: float = _f(1.25, "m", "source", "half wheelbase of a truck")
    wheel_radius: float = _f(0.43, "m", "source", "nominal wheel rolling radius r0")
    contact_half_distance: float = _f(
        0.745, "m", "source", "half lateral distance between the two wheel-rail contacts b0"
    )
    axle_box_half_spacing: float = _f(
        1.0, "m", "est", "lateral half spacing of the axle boxes (axle springs)"
    )
    air_spring_half_spacing: float = _f(
        1.23, "m", "est", "lateral half spacing of the two air springs of a truck"
    )
    carbody_cg_height: float = _f(
        1.40, "m", "est", "carbody centre of gravity above rail (calibrated within 1.25-1.45)"
    )
    air_spring_height: float = _f(
        1.05, "m", "est", "air spring (bolster level) above rail; lateral spring acts here"
    )
    truck_cg_height: float = _f(0.65, "m", "est", "truck frame centre of gravity above rail")
    lateral_damper_height: float = _f(
        1.05, "m", "est", "height above rail of the lateral damper line of action"
    )
    lateral_stopper_height: float = _f(
        1.05, "m", "est", "height above rail of the lateral (bolster) stopper"
    )
    # ---- inertias
    carbody_Ix: float = _f(8.0e4, "kg m^2", "est", "carbody roll inertia")
    carbody_Iy: float = _f(1.6e6, "kg m^2", "est", "carbody pitch inertia")
    carbody_Iz: float = _f(1.6e6, "kg m^2", "est", "carbody yaw inertia")
    truck_Ix: float = _f(2.0e3, "kg m^2", "est", "truck frame roll inertia")
    truck_Iy: float = _f(3.9e3, "kg m^2", "est", "truck frame pitch inertia")
    truck_Iz: float = _f(4.5e3, "kg m^2", "est", "truck frame yaw inertia")
    wheelset_Ix: float = _f(1.0e3, "kg m^2", "est", "wheelset roll inertia")
    wheelset_Iz: float = _f(1.0e3, "kg m^2", "est", "wheelset yaw inertia")
    # ---- secondary suspension (per air spring = per side of a truck)
    air_spring_kz: float = _f(300e3, "N/m", "paper", "air spring vertical stiffness, per side")
    air_spring_ky: float = _f(180e3, "N/m", "paper", "air spring lateral stiffness, per side")
    air_spring_kx: float = _f(150e3, "N/m", "est", "air spring longitudinal stiffness, per side")
    air_spring_cz: float = _f(50e3, "N s/m", "paper", "air spring vertical damping, per side")
    lateral_damper_c: float = _f(40e3, "N s/m", "paper", "lateral damper, one per truck")
    yaw_damper_c: float = _f(
        1.0e6,
        "N s/m",
        "est",
        "yaw (anti-hunting) damper, longitudinal, per side of a truck (0 = none); not in the"
        " paper, added for the stability of the kinematic (hunting) modes, see"
        " docs/detailed-model.md",
    )
    yaw_damper_half_spacing: float = _f(
        1.3, "m", "est", "lateral half spacing of the two yaw dampers of a truck"
    )
    lateral_stopper_gap: float = _f(
        0.020, "m", "paper", "lateral stopper gap (paper: 20-30 mm; calibrated), one per truck"
    )
    lateral_stopper_k: float = _f(5e6, "N/m", "est", "lateral stopper stiffness after contact")
    vertical_stopper_gap: float = _f(
        0.030, "m", "est", "vertical (bolster) stopper gap from the static position, per side"
    )
    vertical_stopper_k: float = _f(
        5e6, "N/m", "est", "vertical stopper stiffness after contact, per side"
    )
    # ---- primary suspension (per axle box; two per wheelset)
    axle_spring_kz: float = _f(1200e3, "N/m", "paper", "axle spring vertical, per axle box")
    axle_damper_cz: float = _f(40e3, "N s/m", "paper", "axle damper vertical, per axle box")
    axle_box_ky: float = _f(4e6, "N/m", "est", "axle box lateral stiffness, per axle box")
    axle_box_kx: float = _f(10e6, "N/m", "est", "axle box longitudinal stiffness, per axle box")
    # ---- running and wheel-rail contact
    speed: float = _f(260.0 / 3.6, "m/s", "paper", "running speed (260 km/h)")
    hertz_G: float = _f(
        4.57e-8 * 0.43**-0.149,
        "m/N^(2/3)",
        "source",
        "Hertz constant, Q = (delta/G)^1.5; G = 4.57e-8 r0^-0.149",
    )
    friction_coefficient: float = _f(
        0.35, "-", "paper-derived", "wheel-rail friction coefficient (19.6 kN / 55.75 kN)"
    )
    kalker_f11: float = _f(10e6, "N", "est", "longitudinal Kalker coefficient per wheel at Q0")
    kalker_f22: float = _f(9e6, "N", "est", "lateral Kalker coefficient per wheel at Q0")
    flange_gap: float = _f(0.005, "m", "paper", "lateral wheel-rail gap before flange contact")
    rail_tilt_k: float = _f(
        5e7, "N/m", "est", "rail tilting spring per wheel-rail contact (range 1e7-5e7; calibrated)"
    )
    flange_angle_deg: float = _f(65.0, "deg", "est", "flange contact angle")
    conicity: float = _f(1.0 / 40.0, "-", "source", "tread conicity (rolling radius gradient)")
    derail_limit: float = _f(
        0.070, "m", "source", "derailment limit: relative lateral wheel-rail displacement"
    )
    lift_limit: float = _f(
        0.030,
        "m",
        "est",
        "flange height: a wheel lifted higher above the rail is derailed (overturning)",
    )

    # ------------------------------------------------------------------ validation
    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{f.name}: {v!r}; must be a number ({f.metadata['unit']})")
            v = float(v)
            object.__setattr__(self, f.name, v)
            if not math.isfinite(v):
                raise ValueError(f"{f.name}: {v!r}; must be finite ({f.metadata['unit']})")
            if v < 0.0 or (v == 0.0 and f.name not in _MAY_BE_ZERO):
                raise ValueError(
                    f"{f.name}: {v!r} {f.metadata['unit']}; must be > 0 ({f.metadata['doc']})"
                    if f.name not in _MAY_BE_ZERO
                    else f"{f.name}: {v!r} {f.metadata['unit']}; must be >= 0"
                )
        lim = self.derail_limit
        for name in ("flange_gap", "lateral_stopper_gap"):
            if getattr(self, name) >= lim:
                raise ValueError(
                    f"{name}: {getattr(self, name)!r} m; must be below derail_limit = {lim} m"
                )
        if not self.friction_coefficient < 2.0:
            raise ValueError(
                f"friction_coefficient: {self.friction_coefficient!r}; allowed range (0, 2)"
            )
        if not self.flange_angle_deg < 90.0:
            raise ValueError(f"flange_angle_deg: {self.flange_angle_deg!r}; allowed (0, 90) deg")
        if not self.conicity < 0.5:
            raise ValueError(f"conicity: {self.conicity!r}; allowed range (0, 0.5)")
        if not self.wheelbase_half < self.bogie_half_distance:
            raise ValueError(
                f"wheelbase_half: {self.wheelbase_half!r} m; must be < bogie_half_distance"
            )
        if not 2.0 * self.bogie_half_distance < self.car_length:
            raise ValueError(
                f"bogie_half_distance: {self.bogie_half_distance!r} m; must be < car_length/2"
            )

    # ------------------------------------------------------------------ derived values
    @property
    def total_weight(self) -> float:
        """Weight of the car, N (carbody + 2 trucks + 4 wheelsets)."""
        return self.carbody_weight + 2 * self.truck_weight + 4 * self.wheelset_weight

    @property
    def static_wheel_load(self) -> float:
        """Static wheel load Q0 = total weight / 8, N."""
        return self.total_weight / 8.0

    @property
    def carbody_mass(self) -> float:
        """kg."""
        return self.carbody_weight / G

    @property
    def truck_mass(self) -> float:
        """kg."""
        return self.truck_weight / G

    @property
    def wheelset_mass(self) -> float:
        """kg."""
        return self.wheelset_weight / G

    # ------------------------------------------------------------------ constructors / IO
    @classmethod
    def shinkansen(cls) -> Vehicle:
        """The default car of docs/architecture.md §4.3 (a recent high-speed Shinkansen car,
        empty)."""
        return cls()

    def replace(self, **changes: float) -> Vehicle:
        """A copy with some fields changed (validated)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"{sorted(unknown)[0]}: unknown Vehicle field")
        return replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        """All fields, SI units, as a plain dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Vehicle:
        """Build from a dict of field values (missing fields take the Shinkansen defaults)."""
        if not isinstance(data, dict):
            raise ValueError("vehicle: expected a table/object of field values")
        names = {f.name for f in fields(cls)}
        for k in data:
            if k not in names:
                raise ValueError(f"{k}: unknown Vehicle field")
        return cls(**data)

    def to_toml(self, path: str | Path | None = None) -> str:
        """TOML text of all fields (written to ``path`` if given)."""
        text = tomli_w.dumps(self.to_dict())
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_toml(cls, source: str | Path) -> Vehicle:
        """Load from a TOML file path or TOML text (a ``[vehicle]`` table is accepted)."""
        if isinstance(source, Path) or ("\n" not in source and "=" not in source):
            text = Path(source).read_text()
        else:
            text = source
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"vehicle: invalid TOML ({exc})") from None
        if set(data) == {"vehicle"}:
            data = data["vehicle"]
        return cls.from_dict(data)

    def to_json(self, path: str | Path | None = None) -> str:
        """JSON text of all fields (written to ``path`` if given)."""
        text = json.dumps(self.to_dict(), indent=2)
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_json(cls, source: str | Path) -> Vehicle:
        """Load from a JSON file path or JSON text."""
        s = str(source)
        text = s if s.lstrip().startswith("{") else Path(s).read_text()
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"vehicle: invalid JSON ({exc})") from None
        return cls.from_dict(data)

    @classmethod
    def describe(cls) -> list[tuple[str, float, str, str, str]]:
        """(name, default, unit, source, doc) for every field."""
        out: list[tuple[str, float, str, str, str]] = []
        for f in fields(cls):
            if not isinstance(f.default, float):  # every field has a float default
                raise TypeError(f"Vehicle.{f.name}: the default must be a float")
            out.append(
                (f.name, f.default, f.metadata["unit"], f.metadata["source"], f.metadata["doc"])
            )
        return out


#: (name, default, unit, source, doc) of every field
FIELD_TABLE = Vehicle.describe()
