"""Settings of the drivers as pydantic models (pure: no I/O): their base, and where the CAN bus is.

The driver's settings are the configuration's ``[drives]`` table itself
(:class:`~drivers.epos2.config.Epos2Config`, which is a :class:`BusSpec`): every field is declared
once, with its one default, bounds and description, and validated once, whether it comes from a
TOML file through the service configuration or is built in code (tests, tools). A value the
driver cannot take raises pydantic's ``ValidationError`` (a ``ValueError``) naming the field.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Interface = Literal["virtual", "socketcand", "socketcan"]

DEFAULT_SOCKETCAND_PORT = 29536


class DriverSettings(BaseModel):
    """Base of every settings model of the drivers: frozen, unknown keys refused, NaN/inf refused
    (the same rules as the service configuration's models)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class BusSpec(DriverSettings):
    """Where the CAN bus is (:func:`drivers.bus.open_bus`)."""

    interface: Interface = Field(
        default="virtual",
        description=(
            "virtual: python-can's in-process bus (the embedded demo); socketcand: a socketcand server "
            "over TCP (sim.devices.socketcand_hub); socketcan: a Linux CAN interface (a real robot)"
        ),
    )
    channel: str = Field(
        default="ebplan0",
        min_length=1,
        max_length=255,
        description=(
            "socketcan: the interface (can0; at most 15 characters, Linux's IFNAMSIZ); socketcand: the "
            "server's bus; virtual: a name"
        ),
    )
    host: str = Field(default="127.0.0.1", min_length=1, description="socketcand: the server's address")
    port: int = Field(default=DEFAULT_SOCKETCAND_PORT, ge=1, le=65535, description="socketcand: the server's port")
    connect_timeout_s: float = Field(
        default=2.0, gt=0.0, le=30.0, description="socketcand: give up connecting to the server after this long [s]"
    )
    bitrate: int = Field(
        default=1_000_000,
        ge=10_000,
        le=1_000_000,
        description=(
            "bit/s of the bus, for the bus-load check (socketcan: the link is set up outside, "
            "deploy/80-can0.network; the drives' own bitrate must match)"
        ),
    )

    @field_validator("channel", "host")
    @classmethod
    def _no_space(cls, v: str) -> str:
        if any(c.isspace() for c in v):
            raise ValueError(f"no whitespace allowed, got {v!r}")
        return v

    @model_validator(mode="after")
    def _interface_name(self) -> BusSpec:
        if self.interface == "socketcan" and len(self.channel) > 15:
            raise ValueError(
                f"channel: {self.channel!r} is {len(self.channel)} characters, longer than a Linux network "
                "interface name (15)"
            )
        return self
