"""The transport: Eclipse Zenoh sessions that stay on the loopback interface.

Key expressions (``FLEET`` defaults to ``fleet``)::

    swarmsim/FLEET/configure     query to the node (JSON), its reply (JSON)
    swarmsim/FLEET/tracker/frame tracker -> node: frames (binary, schema.FRAME)
    swarmsim/FLEET/radio/up      cars (or the tracking computer) -> node: readings (schema.READINGS)
    swarmsim/FLEET/clock         simulator (or the lab's clock) -> node: one per control tick (schema.CLOCK)
    swarmsim/FLEET/radio/down    node -> radio bridge: one command per tick (schema.COMMAND)

Every session this project opens has multicast and gossip scouting off (Zenoh scouts by
default, and that sends multicast), listens only on an explicit ``tcp/127.0.0.1:PORT`` (a
peer would otherwise listen on every interface) and connects only to such endpoints. The
node is a peer that listens; the simulator is a client that connects (and reconnects,
within 0.1-1 s, to a node restarted on the same endpoint).
"""

from __future__ import annotations

import json
import re

ENDPOINT_ALLOWED = "tcp/127.0.0.1:PORT with PORT in 1-65535 (loopback only)"
_ENDPOINT = re.compile(r"tcp/127\.0\.0\.1:([0-9]{1,5})")
_FLEET = re.compile(r"[A-Za-z0-9_-]{1,64}")
FLEET_ALLOWED = "1-64 letters, digits, '_' or '-'"


#: Where Zenoh's Rust sources raised an error (" at /home/.../tcp.rs:61."): the build machine's paths.
_RUST_SOURCE = re.compile(r"\s*\bat \S+\.rs:\d+\.?")


def zenoh_error_line(exc: BaseException) -> str:
    """One line of a Zenoh error for a user: its first line without the Rust source locations."""
    text = str(exc).strip()
    line = _RUST_SOURCE.sub("", text.splitlines()[0]).strip() if text else ""
    return line or type(exc).__name__


def check_endpoint(text: str) -> str:
    """``text`` if it is a loopback TCP endpoint, else ValueError (one line, with what is allowed)."""
    m = _ENDPOINT.fullmatch(text or "")
    if not m or not 1 <= int(m.group(1)) <= 65535:
        raise ValueError(f"{text!r} is not a loopback endpoint; allowed: {ENDPOINT_ALLOWED}")
    return text


def check_fleet(text: str) -> str:
    if not _FLEET.fullmatch(text or ""):
        raise ValueError(f"{text!r} is not a fleet name; allowed: {FLEET_ALLOWED}")
    return text


def keys(fleet: str = "fleet") -> dict[str, str]:
    """The key expressions of a fleet (see the module docstring)."""
    check_fleet(fleet)
    base = f"swarmsim/{fleet}"
    return {"configure": f"{base}/configure", "frame": f"{base}/tracker/frame", "up": f"{base}/radio/up",
            "clock": f"{base}/clock", "down": f"{base}/radio/down"}


def session_config(mode: str, listen: tuple[str, ...] = (), connect: tuple[str, ...] = ()):
    """A ``zenoh.Config`` for ``mode`` (``peer`` or ``client``) on loopback endpoints only, no scouting."""
    import zenoh  # noqa: PLC0415 (the controller's kernels do not need the transport)

    if mode not in ("peer", "client"):
        raise ValueError(f"zenoh mode {mode!r}; allowed: peer, client")
    for endpoint in (*listen, *connect):
        check_endpoint(endpoint)
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    if connect:
        # Give up opening after 2 s when nothing listens; once open, retry a lost link every 0.1-1 s.
        config.insert_json5("connect/timeout_ms", "2000")
        config.insert_json5("connect/exit_on_failure", "true")
        config.insert_json5("connect/retry", json.dumps({"period_init_ms": 100, "period_max_ms": 1000,
                                                         "period_increase_factor": 2}))
    return config
