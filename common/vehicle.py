"""Vehicle parameters as data: a YAML file per vehicle, validated here, shared by Verdandi (plant)
and Njord (controller gains and allocation)."""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

VEHICLE_DIR = Path(__file__).parent / "vehicles"
#: The four controlled degrees of freedom and their index in 6-DOF vectors (roll, pitch passive).
DOF4 = (0, 1, 2, 5)


class Thrusters(BaseModel):
    model_config = ConfigDict(extra="forbid")
    names: list[str]
    configuration: list[list[float]] = Field(description="6 x n thruster configuration matrix")
    diameter_m: list[float]
    k_forward: list[float] = Field(description="bollard thrust coefficient, N/(rev/s)^2, positive rpm")
    k_reverse: list[float] = Field(description="bollard thrust coefficient, N/(rev/s)^2, negative rpm")
    max_rpm: list[float]
    time_constant_s: float = Field(0.2, gt=0.0)
    kt_forward: list[float] = Field(
        default_factory=lambda: [1.0], description="K_T(J) polynomial a0, a1, ... for positive rpm (shape only)"
    )
    kt_reverse: list[float] = Field(
        default_factory=lambda: [1.0], description="K_T(J) polynomial a0, a1, ... for negative rpm (shape only)"
    )
    max_power_w: list[float] | None = Field(None, description="electrical power per thruster at max_rpm, W")
    channels: list[list[int]] | None = Field(
        None, description="command channels as lists of 0-based thruster indices sharing one rpm (e.g. a vertical pair)"
    )

    @model_validator(mode="after")
    def _shapes(self) -> Thrusters:
        n = len(self.names)
        if len(self.configuration) != 6 or any(len(r) != n for r in self.configuration):
            raise ValueError(f"configuration must be 6 rows of {n} columns")
        for f in ("diameter_m", "k_forward", "k_reverse", "max_rpm"):
            if len(getattr(self, f)) != n:
                raise ValueError(f"{f} must have {n} entries, one per thruster")
        if min(self.k_forward + self.k_reverse) <= 0 or min(self.max_rpm) <= 0:
            raise ValueError("thrust coefficients and max_rpm must be positive")
        for f in ("kt_forward", "kt_reverse"):
            if not getattr(self, f) or getattr(self, f)[0] <= 0:
                raise ValueError(f"{f} must start with a positive a0 (the J = 0 value)")
        if self.max_power_w is not None and len(self.max_power_w) != n:
            raise ValueError(f"max_power_w must have {n} entries, one per thruster")
        if self.channels is not None:
            flat = sorted(i for ch in self.channels for i in ch)
            if flat != list(range(n)) or any(not ch for ch in self.channels):
                raise ValueError(f"channels must use every thruster index 0..{n - 1} exactly once")
        return self

    @property
    def count(self) -> int:
        return len(self.names)

    def config4(self) -> list[list[float]]:
        """Rows surge, sway, heave, yaw of the configuration matrix."""
        return [self.configuration[i] for i in DOF4]


class Battery(BaseModel):
    """Energy store: what Verdandi drains (thrusters plus hotel load) and the dock refills."""

    model_config = ConfigDict(extra="forbid")
    capacity_wh: float = Field(2000.0, gt=0.0)
    hotel_load_w: float = Field(150.0, ge=0.0, description="electronics, lights, sensors: drawn all the time")
    charge_power_w: float = Field(1000.0, gt=0.0, description="power delivered by the dock while docked")


class ControlParams(BaseModel):
    """Njord's tuning per vehicle (optional; Verdandi ignores it). 4-vectors are in the order north,
    east, depth, heading for the reference model and surge, sway, heave, yaw for the PID."""

    model_config = ConfigDict(extra="forbid")
    reference_omega: list[float] = Field(
        default_factory=lambda: [0.25, 0.25, 0.3, 0.4], min_length=4, max_length=4, description="rad/s"
    )
    reference_zeta: list[float] = Field(default_factory=lambda: [1.0, 1.0, 1.0, 1.0], min_length=4, max_length=4)
    max_yaw_rate_deg_s: float = Field(8.0, gt=0.0, description="yaw-rate limit of the heading reference")
    max_accel_mps2: float = Field(0.05, gt=0.0, description="acceleration limit of the position references")
    pid_omega: list[float] = Field(
        default_factory=lambda: [0.35, 0.35, 0.4, 0.5], min_length=4, max_length=4, description="rad/s"
    )
    pid_zeta: float = Field(1.0, gt=0.0)
    ki_ratio: float = Field(0.1, ge=0.0, description="Ki = Kp * omega * ki_ratio")
    integral_authority: float = Field(0.3, ge=0.0, le=1.0, description="share of each DOF's force the integral may use")
    allocation_weights: list[float] | None = Field(None, description="thrust cost per thruster (default all 1)")
    turn_first: bool = Field(False, description="turn to the course before moving off (thesis 8.3)")
    turn_first_tol_deg: float = Field(10.0, gt=0.0)

    @model_validator(mode="after")
    def _positive(self) -> ControlParams:
        for f in ("reference_omega", "reference_zeta", "pid_omega"):
            if min(getattr(self, f)) <= 0:
                raise ValueError(f"{f} must be positive")
        if self.allocation_weights is not None and min(self.allocation_weights) <= 0:
            raise ValueError("allocation_weights must be positive")
        return self


class VehicleParams(BaseModel):
    """Fossen-model parameters (diagonal matrices), 6-DOF order surge, sway, heave, roll, pitch, yaw."""

    model_config = ConfigDict(extra="forbid")
    name: str
    mass_kg: float = Field(gt=0.0)
    inertia: list[float] = Field(min_length=3, max_length=3, description="Ixx, Iyy, Izz, kg m^2")
    added_mass: list[float] = Field(min_length=6, max_length=6)
    linear_damping: list[float] = Field(min_length=6, max_length=6)
    quadratic_damping: list[float] = Field(min_length=6, max_length=6)
    net_buoyancy_n: float = 0.0
    hull_radius_m: float = Field(0.5, gt=0.0)
    cog_m: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0], min_length=3, max_length=3)
    cob_m: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0], min_length=3, max_length=3)
    thrusters: Thrusters
    battery: Battery = Field(default_factory=Battery)
    control: ControlParams = Field(default_factory=ControlParams)

    @model_validator(mode="after")
    def _control_shapes(self) -> VehicleParams:
        w = self.control.allocation_weights
        if w is not None and len(w) != self.thrusters.count:
            raise ValueError(f"control.allocation_weights must have {self.thrusters.count} entries, one per thruster")
        return self

    def mass4(self) -> tuple[float, float, float, float]:
        """Total (rigid-body plus added) mass in surge, sway, heave and yaw."""
        rb = (self.mass_kg, self.mass_kg, self.mass_kg, self.inertia[2])
        return tuple(rb[j] + self.added_mass[i] for j, i in enumerate(DOF4))  # type: ignore[return-value]

    def damping4(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(linear, quadratic) damping in surge, sway, heave and yaw."""
        return (
            tuple(self.linear_damping[i] for i in DOF4),
            tuple(self.quadratic_damping[i] for i in DOF4),
        )


class VehicleError(ValueError):
    pass


def load_vehicle(name_or_path: str) -> VehicleParams:
    """Load a vehicle by name (``minerva``, from common/vehicles) or by path to a YAML file."""
    p = Path(name_or_path)
    if not p.suffix:
        p = VEHICLE_DIR / f"{name_or_path}.yaml"
    if not p.is_file():
        known = ", ".join(sorted(x.stem for x in VEHICLE_DIR.glob("*.yaml")))
        raise VehicleError(f"vehicle '{name_or_path}': no such file ({p}); known vehicles: {known}")
    try:
        data = yaml.safe_load(p.read_text())
        return VehicleParams.model_validate(data)
    except yaml.YAMLError as exc:
        raise VehicleError(f"{p}: not valid YAML: {exc}") from None
    except ValidationError as exc:
        e = exc.errors()[0]
        raise VehicleError(f"{p}: {'.'.join(map(str, e['loc']))}: {e['msg']}") from None
