"""The daemon's Zenoh login and access control, built from ``[commands]`` (pure: reads one file).

With ``commands.auth = "usrpwd"`` the daemon's session takes only peers that log in with a user
and password of ``commands.users_file`` (Zenoh's ``transport/auth/usrpwd`` dictionary file): a
peer without credentials, or with wrong ones, gets no link at all. Its access control
(``access_control``) is an allow-list: what a logged-in peer sends the daemon is dropped at
ingress unless a rule allows it for that peer's user.

Why an allow-list: Zenoh matches an ACL rule by key-expression *inclusion* (a rule covers a
message when the rule's key expression includes the message's). A deny rule on
``<prefix>/cmd/**`` therefore does not cover a query on ``**/lease`` or ``<prefix>/*/lease``,
which still reaches the daemon's ``cmd/lease`` queryable; no finite set of deny rules covers
every wildcard form. An allow rule on ``<prefix>/state`` covers only keys inside it, so every
wildcard form falls to the default, ``deny``. The daemon checks the exact key once more itself
(:meth:`controller.telemetry.Telemetry.serve`): a query on a wildcard never gets an answer.

Every user of the file may watch: subscribe (``**`` and the advanced publishers' ``@adv``
caches), query liveliness, ``<prefix>/state`` and ``<prefix>/config``; the daemon's own messages
flow out to everyone. With ``telemetry.ros2.enabled`` that includes the ROS 2 graph: the node's
and publishers' liveliness tokens under ``@ros2_lv`` (a verbatim chunk: ``**`` does not span it,
so without its own rule ``ros2 topic list`` would see nothing) and the queries of
``/robot_description``'s cache (``<domain>/**/@adv/**``). On top of that:

- ``commands.operators`` may query ``<prefix>/cmd/<name>`` (the commands);
- ``commands.budget_publishers`` may put on ``<prefix>/<budget.reservoir_key>`` (the battery
  reading of a ``reservoir`` budget); nobody else may put or delete anything, declare a
  queryable or a liveliness token (which could spoof the daemon's ``<prefix>/alive``).

The daemon reads the file to list those users; Zenoh reads it to check logins.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from controller.config import ServiceConfig


class SecurityError(ValueError):
    """``[commands]`` cannot be made into a secure session (the message names the field)."""


#: every message kind of Zenoh 1.x's access control (``access_control.rules[].messages``)
ALL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
#: ``**`` never spans a verbatim chunk (``@adv``, the advanced publishers' cache and liveliness
#: keys; ``@ros2_lv``, rmw_zenoh's graph tokens): those are named on their own
EVERY_KEY = ("**", "**/@adv/**", "@adv/**", "@ros2_lv/**")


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


def _allow(rule_id: str, flow: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys}


def access_control(
    prefix: str,
    budget_key: str,
    users: list[str],
    operators: list[str],
    publishers: list[str],
    ros2_domain: int | None = None,
) -> dict[str, Any]:
    """The allow-list ACL (Zenoh's ``access_control`` section) of the module docstring;
    ``ros2_domain``: the ROS 2 domain the daemon publishes in (None: no ROS 2 topics)."""
    watching = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
    readable = [f"{prefix}/state", f"{prefix}/config", f"{prefix}/**/@adv/**"]
    if ros2_domain is not None:  # /robot_description's cache (transient local, rmw_zenoh's way)
        readable.append(f"{ros2_domain}/**/@adv/**")
    rules = [
        _allow("to-peers", "egress", list(ALL_MESSAGES), list(EVERY_KEY)),
        _allow("watch", "ingress", watching, list(EVERY_KEY)),
        _allow("read", "ingress", ["query"], readable),
        _allow("command", "ingress", ["query"], [f"{prefix}/cmd/*"]),
        _allow("budget", "ingress", ["put"], [f"{prefix}/{budget_key}"]),
    ]
    subjects = [{"id": f"user-{k}", "usernames": [user]} for k, user in enumerate(users)]
    policies = []
    for k, user in enumerate(users):
        granted = ["to-peers", "watch", "read"]
        if user in operators:
            granted.append("command")
        if user in publishers:
            granted.append("budget")
        policies.append({"rules": granted, "subjects": [f"user-{k}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def command_security(cfg: ServiceConfig) -> dict[str, Any]:
    """The Zenoh config fragment (merged over ``telemetry.zenoh``) that authenticates peers and
    keeps the commands to the operators and the budget key to its publishers; ``{}`` with
    ``auth = "none"`` (simulation only).

    Raises SecurityError naming the field: no users file, an operator or budget publisher not in
    it, a ``reservoir`` budget nobody may publish, ``auth = "none"`` on a real robot, or a
    ``telemetry.zenoh`` fragment that sets its own login or access control (one of the two would
    silently lose).
    """
    c = cfg.commands
    own = cfg.telemetry.zenoh
    if "access_control" in own or "usrpwd" in own.get("transport", {}).get("auth", {}):
        raise SecurityError(
            "telemetry.zenoh: sets its own access_control or transport.auth.usrpwd; the daemon "
            "builds both from [commands] (users_file, operators, budget_publishers)"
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
    for field, names in (("operators", c.operators), ("budget_publishers", c.budget_publishers)):
        missing = [u for u in names if u not in users]
        if missing:
            raise SecurityError(f"commands.{field}: {missing} not in commands.users_file {path}")
    if cfg.budget.source == "reservoir" and not c.budget_publishers:
        raise SecurityError(
            'commands.budget_publishers: budget.source = "reservoir" reads '
            f"{cfg.telemetry.key_prefix}/{cfg.budget.reservoir_key}; name the users of commands.users_file "
            "that publish it (nobody else may)"
        )
    return {
        "transport": {"auth": {"usrpwd": {"dictionary_file": str(path)}}},
        "access_control": access_control(
            cfg.telemetry.key_prefix,
            cfg.budget.reservoir_key,
            users,
            list(c.operators),
            list(c.budget_publishers),
            cfg.telemetry.ros2.domain_id if cfg.telemetry.ros2.enabled else None,
        ),
    }
