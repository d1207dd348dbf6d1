"""Zenoh: the plant's publishers, command subscribers, liveliness token and
health queryable. Payloads are validated JSON (proto.encode / CommandGate)."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Callable

import zenoh

from grip_sim.commands import CommandGate
from grip_sim.proto import Proto

log = logging.getLogger("grip_sim.net")

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
JSON = zenoh.Encoding.APPLICATION_JSON


# Where Zenoh keeps a link's receive limit, and its own default (1 GiB).
RX_LIMIT_KEY = "transport/link/rx/max_message_size"
ZENOH_DEFAULT_RX_LIMIT = 1 << 30


def make_config(connect: list[str] | None, listen: list[str] | None, config_file: str | None,
                rx_limit: int | None = None) -> zenoh.Config:
    """The embedded default (a peer on loopback, multicast scouting off, so
    nothing leaves the machine), or a config file; --connect/--listen on top.
    `rx_limit` (keys.json's limits.link_rx_limit) replaces Zenoh's 1 GiB
    receive limit unless the file chose its own, so an oversized message is
    dropped while it is reassembled, before any copy or decode."""
    if config_file:
        if not Path(config_file).is_file():
            raise ValueError(f"--zenoh-config {config_file}: no such file")
        try:
            config = zenoh.Config.from_file(config_file)
        except zenoh.ZError as e:
            raise ValueError(f"--zenoh-config {config_file}: {e}") from None
    else:
        config = zenoh.Config.from_json5(
            json.dumps(
                {
                    "mode": "peer",
                    "connect": {"endpoints": [DEFAULT_ENDPOINT] if not connect else []},
                    "listen": {"endpoints": []},
                    "scouting": {"multicast": {"enabled": False}},
                }
            )
        )
    try:
        if connect:
            config.insert_json5("connect/endpoints", json.dumps(connect))
        if listen:
            config.insert_json5("listen/endpoints", json.dumps(listen))
    except zenoh.ZError as e:
        raise ValueError(f"zenoh endpoints {connect or ''} {listen or ''}: {e}") from None
    if rx_limit is not None and configured_rx_limit(config) == ZENOH_DEFAULT_RX_LIMIT:
        config.insert_json5(RX_LIMIT_KEY, str(int(rx_limit)))
    return config


def configured_rx_limit(config: zenoh.Config) -> int:
    """The largest message the configuration lets a link reassemble."""
    try:
        return int(json.loads(config.get_json(RX_LIMIT_KEY)))
    except (zenoh.ZError, ValueError, TypeError):
        return ZENOH_DEFAULT_RX_LIMIT


class ZenohLink:
    """Everything the plant says and hears on the network."""

    TOPICS = ("odom", "cmd_applied", "collision")

    def __init__(self, proto: Proto, config: zenoh.Config, fleet: str, robots: list[str], instance: str):
        self.proto, self.fleet, self.instance = proto, fleet, instance
        try:
            self.session = zenoh.open(config)
        except zenoh.ZError as e:
            raise ValueError(f"opening the zenoh session: {e}") from None
        self._pubs: dict[tuple[str, str], tuple[zenoh.Publisher, str]] = {}
        self._subs: list = []
        self._token = None
        self._queryable = None
        try:
            for r in robots:
                for t in self.TOPICS:
                    key = proto.robot_key(t, fleet, r)
                    self._pubs[(t, r)] = (self.session.declare_publisher(key, encoding=JSON), proto.robot_message(t))
        except BaseException:
            self.session.close()  # an open session keeps the interpreter from exiting
            raise

    def put(self, topic: str, robot: str, message: dict) -> None:
        pub, schema = self._pubs[(topic, robot)]
        pub.put(self.proto.encode(schema, message))

    def subscribe_commands(self, gate: CommandGate) -> None:
        if self.proto.robot_message("cmd") != "Twist":
            raise ValueError(f"keys.json says cmd carries {self.proto.robot_message('cmd')}, this plant speaks Twist")
        for r in gate.robots:
            key = self.proto.robot_key("cmd", self.fleet, r)

            def on_cmd(sample: zenoh.Sample, robot: str = r) -> None:
                if sample.kind != zenoh.SampleKind.PUT:
                    return
                try:
                    gate.offer(robot, sample.payload.to_bytes())
                except Exception as e:  # offer counts every known refusal; nothing may kill zenoh's thread
                    log.error("cmd for %s: unexpected %s: %s", robot, type(e).__name__, e)

            self._subs.append(self.session.declare_subscriber(key, on_cmd))

    def serve_health(self, health: Callable[[], dict]) -> None:
        """Liveliness token plus the health queryable."""
        self._token = self.session.liveliness().declare_token(self.proto.alive_key(self.fleet, "plant", self.instance))
        key = self.proto.health_key(self.fleet, "plant", self.instance)

        def on_query(query: zenoh.Query) -> None:
            try:
                query.reply(key, self.proto.encode("Health", health()), encoding=JSON)
            except Exception as e:  # a broken reply must not kill zenoh's thread
                log.warning("health reply failed: %s", e)

        self._queryable = self.session.declare_queryable(key, on_query)

    def planner_alive(self, timeout: float = 0.5) -> bool:
        pattern = self.proto.alive_pattern(self.fleet, "planner")
        for reply in self.session.liveliness().get(pattern, timeout=timeout):
            if reply.ok is not None:
                return True
        return False

    def wait_for_planner(self, limit: float, stopped: Callable[[], bool]) -> bool:
        deadline = time.monotonic() + limit
        pattern = self.proto.alive_pattern(self.fleet, "planner")
        log.info("lockstep: waiting up to %.0f s for a planner (%s)", limit, pattern)
        while time.monotonic() < deadline and not stopped():
            if self.planner_alive():
                return True
            time.sleep(0.2)
        return False

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        if self._queryable is not None:
            self._queryable.undeclare()
        if self._token is not None:
            self._token.undeclare()
        self.session.close()
