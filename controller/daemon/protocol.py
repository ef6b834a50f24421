"""The command protocol: request and reply as pydantic models, their JSON Schema (pure).

A command is a Zenoh query on ``<prefix>/cmd/<name>`` whose payload is a JSON request
(``ebplan.command/v1``); the one reply (``ebplan.reply/v1``) says ``accepted`` or refused, why
(``reason``), the state after it, the lease and what the command returns (``data``). The state
query ``<prefix>/state`` takes no payload and replies ``ebplan.state/v1``. The JSON Schemas in
``controller/daemon/schema/`` are generated from these models (:func:`json_schemas`; a test
keeps the files up to date), so a cell controller in another language can validate its messages.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from controller.config.loading import format_validation_error

REQUEST_SCHEMA = "ebplan.command/v1"
REPLY_SCHEMA = "ebplan.reply/v1"
STATE_SCHEMA = "ebplan.state/v1"
SCHEMA_DIR = Path(__file__).resolve().parent / "schema"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class _Base(_Model):
    schema_: Literal["ebplan.command/v1"] = Field(default="ebplan.command/v1", alias="schema")
    id: str | None = Field(default=None, max_length=128, description="echoed in the reply")
    client: str = Field(default="", max_length=128, description="who sends it (shown as the lease holder)")
    lease: str | None = Field(default=None, max_length=64, description="the lease token (lease acquire's reply)")


class NoArgs(_Model):
    """No arguments."""


class LeaseArgs(_Model):
    action: Literal["acquire", "renew", "release"]
    ttl_s: float | None = Field(default=None, gt=0.0, le=600.0, description="default commands.lease_s")


class RunArgs(_Model):
    path: str | None = Field(
        default=None, max_length=128, description=("a named path of the configuration ([paths.NAME]; default: [path])")
    )
    path_config: dict[str, Any] | None = Field(
        default=None, description=("a path sent with the command, validated like the configuration's [path] table")
    )
    budget: float | None = Field(default=None, gt=0.0, description="the path's budget (budget.initial's unit)")
    budget_source: Literal["currents", "model", "reservoir"] | None = None


class BudgetArgs(_Model):
    budget: float = Field(gt=0.0, description="the running path's new budget, in budget.initial's unit")


class GotoArgs(_Model):
    path: str | None = Field(default=None, max_length=128, description="named path (default: [path])")


class JogArgs(_Model):
    axis: int = Field(ge=1, le=64, description="1-based axis (joint) number")
    velocity_rad_s: float = Field(description="joint speed, |v| <= commissioning.jog_velocity_max_rad_s")


class LeaseRequest(_Base):
    command: Literal["lease"]
    args: LeaseArgs


class RunRequest(_Base):
    command: Literal["run"]
    args: RunArgs = RunArgs()


class BudgetRequest(_Base):
    command: Literal["budget"]
    args: BudgetArgs


class GotoRequest(_Base):
    command: Literal["goto-start"]
    args: GotoArgs = GotoArgs()


class JogRequest(_Base):
    command: Literal["jog"]
    args: JogArgs


class PlainRequest(_Base):
    command: Literal["enable", "disable", "stop", "quick-stop", "reset", "reload", "shutdown"]
    args: NoArgs = NoArgs()


#: every request, told apart by its ``command`` (what :func:`parse_request` returns)
AnyRequest = LeaseRequest | RunRequest | BudgetRequest | GotoRequest | JogRequest | PlainRequest
Request = Annotated[AnyRequest, Field(discriminator="command")]
_REQUEST: TypeAdapter[AnyRequest] = TypeAdapter(Request)


class LeaseInfo(_Model):
    holder: str
    token: str | None = Field(default=None, description="only in the reply to the holder's own lease command")
    expires_in_s: float


class Reply(_Model):
    schema_: Literal["ebplan.reply/v1"] = Field(default="ebplan.reply/v1", alias="schema")
    id: str | None = None
    command: str
    accepted: bool
    reason: str = ""
    state: str
    lease: LeaseInfo | None = None
    data: dict[str, Any] = Field(default_factory=dict)


class StateReply(_Model):
    schema_: Literal["ebplan.state/v1"] = Field(default="ebplan.state/v1", alias="schema")
    state: str
    previous: str | None = None
    message: str = ""
    seq: int = Field(description="transitions so far")
    since_s: float = Field(description="time in this state [s]")
    lease: LeaseInfo | None = None
    q: list[float] | None = Field(
        default=None, description="latest measured joints [rad]; null: none read since start-up (q_note says why)"
    )
    q_note: str = Field(default="", description="why q is null, or that it was read before the drives were disabled")
    run: dict[str, Any] | None = Field(default=None, description="the run in progress")
    last_run: dict[str, Any] | None = Field(default=None, description="the last run's summary")
    faults: list[str] = Field(default_factory=list)


class RequestError(ValueError):
    """A request that does not parse or validate (the message names the field)."""


def parse_request(command: str, payload: str) -> AnyRequest:
    """The request for ``<prefix>/cmd/<command>`` from its JSON payload (an empty payload is
    ``{}``); the key's command wins over one in the body, which must agree."""
    try:
        body = json.loads(payload) if payload.strip() else {}
    except ValueError as exc:
        raise RequestError(f"not JSON: {exc}") from None
    if not isinstance(body, dict):
        raise RequestError("the request must be a JSON object")
    if body.setdefault("command", command) != command:
        raise RequestError(f"the key says {command!r}, the body says {body['command']!r}")
    try:
        return _REQUEST.validate_python(body)
    except ValidationError as exc:
        raise RequestError(format_validation_error(exc)) from None


def json_schemas() -> dict[str, dict[str, Any]]:
    """The JSON Schemas of request, reply and state (file name → schema)."""
    out = {}
    for name, schema_id, schema in (
        ("command.schema.json", REQUEST_SCHEMA, _REQUEST.json_schema(by_alias=True)),
        ("reply.schema.json", REPLY_SCHEMA, Reply.model_json_schema(by_alias=True)),
        ("state.schema.json", STATE_SCHEMA, StateReply.model_json_schema(by_alias=True)),
    ):
        out[name] = {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": schema_id,
            "title": schema_id,
            **schema,
        }
    return out


def write_schemas(directory: Path = SCHEMA_DIR) -> list[Path]:
    """Writes :func:`json_schemas` into ``directory`` (the files shipped in the package)."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, schema in json_schemas().items():
        path = directory / name
        path.write_text(json.dumps(schema, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        paths.append(path)
    return paths


if __name__ == "__main__":  # python -m controller.daemon.protocol: regenerate the schema files
    for p in write_schemas():
        print(p)  # noqa: T201
