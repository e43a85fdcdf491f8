"""Strict loading of scenario files: TOML syntax, then types (msgspec), then values."""

from __future__ import annotations

import os
import re
import tomllib
from pathlib import Path

import msgspec

from protocol.scenario.checks import check
from protocol.scenario.errors import ScenarioError
from protocol.scenario.schema import FAULT_KINDS, Scenario

# msgspec says "<problem> - at `$.a.b[0]`"; we say "a.b[0]: <problem>".
_AT = re.compile(r"^(?P<problem>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.S)
_MISSING = re.compile(r"Object missing required field `(?P<field>[^`]+)`")
_UNKNOWN = re.compile(r"Object contains unknown field `(?P<field>[^`]+)`")
_EXPECTED = re.compile(r"Expected `(?P<want>[^`]+)`, got `(?P<got>[^`]+)`")


def _join(path: str, field: str) -> str:
    return f"{path}.{field}" if path else field


def _translate(err: msgspec.ValidationError) -> ScenarioError:
    m = _AT.match(str(err))
    assert m is not None  # the pattern matches any string
    problem, path = m["problem"], (m["path"] or "").lstrip(".")
    if mm := _MISSING.fullmatch(problem):
        return ScenarioError(_join(path, mm["field"]), "missing required key")
    if mm := _UNKNOWN.fullmatch(problem):
        return ScenarioError(_join(path, mm["field"]), "unknown key")
    if mm := _EXPECTED.fullmatch(problem):
        return ScenarioError(path, f"expected {mm['want']}, got {mm['got']}")
    if path.endswith(".kind"):
        problem += f"; a fault kind is one of {', '.join(FAULT_KINDS)}"
    return ScenarioError(path, problem[0].lower() + problem[1:])


def parse_scenario(text: str, source: str = "") -> Scenario:
    """Parse TOML text into a checked Scenario, or raise ScenarioError naming the key."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("", f"TOML syntax error: {exc}", source) from None
    except RecursionError:  # tomllib recurses per nesting level: 5000 levels crashed it
        raise ScenarioError("", "TOML nested too deeply to read", source) from None
    try:
        sc = msgspec.convert(raw, Scenario, strict=True)
        check(sc)
    except msgspec.ValidationError as exc:
        raise _translate(exc).located(source) from None
    except ScenarioError as exc:
        raise exc.located(source) from None
    return sc


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read and check a scenario file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError("", f"cannot read scenario ({exc.strerror})", str(p)) from None
    except UnicodeDecodeError:
        raise ScenarioError("", "not UTF-8 text", str(p)) from None
    return parse_scenario(text, str(p))
