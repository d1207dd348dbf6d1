"""The wire contract, read at run time from proto/ (keys.json and the JSON
Schemas generated from the Rust types), so the plant never drifts from it."""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any, Callable

import jsonschema
import jsonschema.validators


class ProtoError(Exception):
    """proto/ is missing or malformed, or a message breaks its schema."""


def _has_keys(d: Path) -> bool:
    return (d / "keys.json").is_file()


def find_proto_dir(explicit: str | os.PathLike | None = None) -> Path:
    """--proto, else $GRIP_PROTO, else the first `proto/keys.json` found
    walking up from the cwd, then from this file (an editable install)."""
    if explicit is None:
        explicit = os.environ.get("GRIP_PROTO") or None
        source = "GRIP_PROTO"
    else:
        source = "--proto"
    if explicit is not None:
        d = Path(explicit)
        if not _has_keys(d):
            raise ProtoError(f"{source} {d}: no keys.json there (expected the repository's proto/ directory)")
        return d
    for start in (Path.cwd(), Path(__file__).resolve().parent):
        for d in (start, *start.parents):
            if _has_keys(d / "proto"):
                return d / "proto"
    raise ProtoError(
        "no proto/ directory with keys.json found above the current directory or the package; "
        "pass --proto DIR or set GRIP_PROTO"
    )


class _NonFinite(ValueError):
    pass


def _reject_constant(name: str) -> Any:
    raise _NonFinite(f"{name} is not a finite number")


def _finite(x: Any) -> bool:
    if isinstance(x, float):
        return math.isfinite(x)
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    if isinstance(x, list):
        return all(_finite(v) for v in x)
    return True


class DecodeError(Exception):
    """A payload that is not a message; `reason` is decode, non_finite or schema."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


# The same cap as grip_proto::wire::MAX_PAYLOAD: checked before parsing.
MAX_PAYLOAD = 1 << 20


def loads_strict(text: str | bytes, **json_kw: Any) -> Any:
    """JSON as serde_json reads it: no NaN/Infinity, no number that overflows
    to infinity, at most MAX_PAYLOAD bytes. Raises
    DecodeError(reason=decode|non_finite|too_large)."""
    size = len(text.encode("utf-8") if isinstance(text, str) else text)
    if size > MAX_PAYLOAD:
        raise DecodeError("too_large", f"payload of {size} bytes exceeds the {MAX_PAYLOAD}-byte limit")
    try:
        if isinstance(text, (bytes, bytearray, memoryview)):
            text = bytes(text).decode("utf-8")
        value = json.loads(text, parse_constant=_reject_constant, **json_kw)
        finite = _finite(value)
    except _NonFinite as e:
        raise DecodeError("non_finite", str(e)) from None
    except (UnicodeDecodeError, ValueError) as e:
        raise DecodeError("decode", str(e)) from None
    except RecursionError:
        # "[[[[..." deep enough: json and _finite recurse once per level.
        raise DecodeError("decode", "nested too deeply") from None
    if not finite:
        raise DecodeError("non_finite", "a number overflows to infinity")
    return value


def _first_error(validator, value: Any) -> str | None:
    err = jsonschema.exceptions.best_match(validator.iter_errors(value))
    if err is None:
        return None
    where = "/".join(str(p) for p in err.absolute_path) or "(root)"
    return f"{where}: {err.message}"


class Proto:
    """keys.json plus one compiled validator per message schema (and one for scenario files)."""

    def __init__(self, directory: str | os.PathLike | None = None):
        self.dir = find_proto_dir(directory)
        try:
            self.keys = json.loads((self.dir / "keys.json").read_text())
            self.schema_version = int(self.keys["schema_version"])
            self._name_re = re.compile(self.keys["name"]["pattern"])
            self._name_max = int(self.keys["name"]["max_len"])
            self.services = list(self.keys["services"])
            self.link_rx_limit = int(self.keys["limits"]["link_rx_limit"])
            if int(self.keys["limits"]["max_payload"]) != MAX_PAYLOAD:
                raise ValueError(f"limits.max_payload is {self.keys['limits']['max_payload']}, this plant caps at {MAX_PAYLOAD}")
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ProtoError(f"{self.dir / 'keys.json'}: {e!r}") from None
        self._validators: dict[str, Any] = {}
        self._schema_text: dict[str, str] = {}

    # -- names and keys ---------------------------------------------------

    def name_error(self, name: Any) -> str | None:
        """Why `name` is not a valid fleet/robot/terrain/instance name, or None."""
        if not isinstance(name, str):
            return f"expected a string, got {json.dumps(name)}"
        if not name or len(name) > self._name_max:
            return f"{json.dumps(name)} must be 1 to {self._name_max} characters"
        if not self._name_re.fullmatch(name):
            return f"{json.dumps(name)} does not match {self._name_re.pattern}"
        return None

    def check_name(self, what: str, name: str) -> str:
        why = self.name_error(name)
        if why:
            raise ProtoError(f"{what} {why}")
        return name

    def _fill(self, template: str, **parts: str) -> str:
        key = template
        for k, v in parts.items():
            key = key.replace("{" + k + "}", v)
        if "{" in key:
            raise ProtoError(f"key template {template!r}: unfilled part in {key!r}")
        return key

    def robot_topics(self) -> list[str]:
        return list(self.keys["robot"])

    def robot_key(self, topic: str, fleet: str, robot: str) -> str:
        entry = self.keys["robot"].get(topic)
        if entry is None:
            raise ProtoError(f"keys.json has no robot topic {topic!r}")
        return self._fill(entry["key"], fleet=self.check_name("fleet", fleet), robot=self.check_name("robot", robot))

    def robot_message(self, topic: str) -> str:
        return self.keys["robot"][topic]["message"]

    def _service(self, service: str) -> str:
        if service not in self.services:
            raise ProtoError(f"service {service!r} is not in keys.json's services {self.services}")
        return service

    def alive_key(self, fleet: str, service: str, instance: str) -> str:
        return self._fill(
            self.keys["alive"]["key"],
            fleet=self.check_name("fleet", fleet),
            service=self._service(service),
            instance=self.check_name("instance", instance),
        )

    def alive_pattern(self, fleet: str, service: str) -> str:
        """Every instance's token of `service`: the alive key with instance `*`."""
        return self._fill(
            self.keys["alive"]["key"], fleet=self.check_name("fleet", fleet), service=self._service(service), instance="*"
        )

    def health_key(self, fleet: str, service: str, instance: str) -> str:
        return self._fill(
            self.keys["health"]["key"],
            fleet=self.check_name("fleet", fleet),
            service=self._service(service),
            instance=self.check_name("instance", instance),
        )

    # -- schemas ----------------------------------------------------------

    def schema_text(self, message: str) -> str:
        if message not in self._schema_text:
            path = self.dir / "schemas" / f"{message}.json"
            try:
                self._schema_text[message] = path.read_text()
            except OSError as e:
                raise ProtoError(f"schema {path}: {e.strerror}") from None
        return self._schema_text[message]

    def _compile(self, key: str, text: Callable[[], str]):
        v = self._validators.get(key)
        if v is None:
            schema = json.loads(text())
            cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
            cls.check_schema(schema)
            v = self._validators[key] = cls(schema)
        return v

    def validator(self, message: str):
        return self._compile(message, lambda: self.schema_text(message))

    def schema_error(self, message: str, value: Any) -> str | None:
        """The first way `value` breaks `message`'s schema, or None."""
        why = _first_error(self.validator(message), value)
        if why is None and isinstance(value, dict) and value.get("schema_version", self.schema_version) != self.schema_version:
            return f"schema_version {value['schema_version']} is not {self.schema_version}"
        return why

    @property
    def scenario_schema_path(self) -> Path:
        return self.dir / "scenario.schema.json"

    def scenario_error(self, doc: Any) -> str | None:
        """The first way a scenario document breaks scenario.schema.json (generated
        from grip_world::Scenario, as the message schemas are), or None."""

        def text() -> str:
            try:
                return self.scenario_schema_path.read_text()
            except OSError as e:
                raise ProtoError(f"schema {self.scenario_schema_path}: {e.strerror}") from None

        return _first_error(self._compile("scenario", text), doc)

    def encode(self, message: str, value: dict) -> bytes:
        """Validated JSON bytes of an outgoing message."""
        why = self.schema_error(message, value)
        if why:
            raise ProtoError(f"outgoing {message} breaks its schema: {why}")
        return json.dumps(value, allow_nan=False, separators=(",", ":")).encode()

    def decode(self, message: str, payload: bytes | str) -> dict:
        """An incoming message, strictly parsed and validated (DecodeError)."""
        value = loads_strict(payload)
        try:
            why = self.schema_error(message, value)
        except RecursionError:
            raise DecodeError("decode", "nested too deeply") from None
        if why:
            raise DecodeError("schema", why)
        return value
