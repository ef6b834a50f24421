"""The daemon's Zenoh login and access control, built from ``[commands]`` (pure: reads one file).

With ``commands.auth = "usrpwd"`` the daemon's session takes only peers that log in with a user
and password of ``commands.users_file`` (Zenoh's ``transport/auth/usrpwd`` dictionary file): a
peer without credentials, or with wrong ones, gets no link at all. Its access control
(``access_control``) then denies the queries on ``<prefix>/cmd/**`` (the commands) at ingress to
every user of that file who is not in ``commands.operators``: such a peer may watch the
telemetry and query ``<prefix>/state``, but its command never reaches the daemon (its ``get``
gets no reply). The daemon reads the file to list those users; Zenoh reads it to check logins.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from controller.config import ServiceConfig


class SecurityError(ValueError):
    """``[commands]`` cannot be made into a secure session (the message names the field)."""


def read_users(path: Path) -> list[str]:
    """The user names of a Zenoh usrpwd dictionary file (``user:password`` lines)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SecurityError(f"commands.users_file: cannot read {path}: {exc}") from None
    users = []
    for k, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        name, sep, password = line.partition(":")
        if not sep or not name or not password:
            raise SecurityError(f"commands.users_file: {path} line {k} is not user:password")
        users.append(name)
    if not users:
        raise SecurityError(f"commands.users_file: {path} lists no user")
    return users


def command_security(cfg: ServiceConfig) -> dict[str, Any]:
    """The Zenoh config fragment (merged over ``telemetry.zenoh``) that authenticates peers and
    keeps the commands to the operators; ``{}`` with ``auth = "none"`` (simulation only).

    Raises SecurityError naming the field: no users file, an operator not in it, ``auth =
    "none"`` on a real robot, or a ``telemetry.zenoh`` fragment that sets its own login or
    access control (one of the two would silently lose).
    """
    c = cfg.commands
    own = cfg.telemetry.zenoh
    if "access_control" in own or "usrpwd" in own.get("transport", {}).get("auth", {}):
        raise SecurityError(
            "telemetry.zenoh: sets its own access_control or transport.auth.usrpwd; the daemon "
            "builds both from [commands] (users_file, operators)"
        )
    if c.auth == "none":
        if not cfg.sim.enabled:
            raise SecurityError(
                'commands.auth = "none": only with the embedded simulation (sim.enabled = true); '
                'a robot takes commands from authenticated operators only (commands.auth = "usrpwd")'
            )
        return {}
    if c.users_file is None:
        raise SecurityError('commands.users_file: needed with commands.auth = "usrpwd" (user:password lines)')
    path = Path(c.users_file)
    users = read_users(path)
    if not c.operators:
        raise SecurityError("commands.operators: name the users of commands.users_file allowed to command")
    missing = [u for u in c.operators if u not in users]
    if missing:
        raise SecurityError(f"commands.operators: {missing} not in commands.users_file {path}")
    prefix = cfg.telemetry.key_prefix
    others = sorted(set(users) - set(c.operators))
    fragment: dict[str, Any] = {"transport": {"auth": {"usrpwd": {"dictionary_file": str(path)}}}}
    if others:
        fragment["access_control"] = {
            "enabled": True,
            "default_permission": "allow",
            "rules": [
                {
                    "id": "no-commands",
                    "permission": "deny",
                    "flows": ["ingress"],
                    "messages": ["query", "put", "delete"],
                    "key_exprs": [f"{prefix}/cmd/**"],
                }
            ],
            "subjects": [{"id": "not-operators", "usernames": others}],
            "policies": [{"rules": ["no-commands"], "subjects": ["not-operators"]}],
        }
    return fragment
