"""Service parameters: defaults in one YAML file per service, overridable per run.

    params = load_params(Path(__file__).with_name("defaults.yaml"), args.params, args.set)

``--params FILE`` merges a YAML file over the defaults; ``--set a.b=1`` sets one
value (parsed as YAML, so numbers and lists work). An override that names a key
the defaults do not have is an error: a typo must not pass silently.

A service that wants its parameters typed converts the merged dict into its own
structs with ``convert_params`` (msgspec), which names the key of any value that
does not fit. A value whose home is elsewhere (shared/contract.py) comes in with
``fill`` and can still be overridden.
"""

from __future__ import annotations

import argparse
import copy
import re
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, TypeVar

import yaml

T = TypeVar("T")


class ParamError(ValueError):
    pass


def add_param_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("--params", default=None, help="YAML file merged over the defaults")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override one parameter, e.g. --set hough.threshold=20 (repeatable)")
    return parser


def _merge(base: dict, override: dict, where: str) -> None:
    for key, value in override.items():
        path = f"{where}{key}"
        if key not in base:
            raise ParamError(f"unknown parameter {path!r} (known here: {', '.join(sorted(base))})")
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise ParamError(f"parameter {path!r} is a group; set its members, e.g. {path}.<name>")
            _merge(base[key], value, path + ".")
        else:
            base[key] = value


def _fill(base: dict, extra: Mapping, where: str) -> None:
    for key, value in extra.items():
        path = f"{where}{key}"
        if isinstance(value, Mapping):
            group = base.setdefault(key, {})
            if not isinstance(group, dict):
                raise ParamError(f"parameter {path!r} is a value in the defaults file, not a group")
            _fill(group, value, path + ".")
        elif key in base:
            raise ParamError(f"parameter {path!r} is both in the defaults file and filled in: give it one home")
        else:
            base[key] = copy.deepcopy(value)


def load_params(defaults: Path, params_file: Optional[str] = None, sets: Iterable[str] = (), *,
                fill: Optional[Mapping] = None) -> dict[str, Any]:
    """``fill``: nested values that live elsewhere, added to the defaults before the overrides apply."""
    if not defaults.exists():
        raise ParamError(f"defaults file missing: {defaults}")
    params = yaml.safe_load(defaults.read_text()) or {}
    if fill:
        _fill(params, fill, "")
    if params_file:
        path = Path(params_file)
        if not path.exists():
            raise ParamError(f"parameter file not found: {path}")
        _merge(params, yaml.safe_load(path.read_text()) or {}, "")
    for item in sets:
        if "=" not in item:
            raise ParamError(f"--set needs KEY=VALUE, got {item!r}")
        dotted, raw = item.split("=", 1)
        override: dict = {}
        cursor = override
        parts = dotted.strip().split(".")
        for part in parts[:-1]:
            cursor = cursor.setdefault(part, {})
        cursor[parts[-1]] = yaml.safe_load(raw)
        _merge(params, override, "")
    return copy.deepcopy(params)


def convert_params(params: dict[str, Any], into: type[T]) -> T:
    """The merged parameters as typed structs (msgspec); a value that does not fit names its key."""
    import msgspec  # here, not at the top: services that keep plain dicts need not have it

    try:
        return msgspec.convert(params, into)
    except msgspec.ValidationError as err:
        raise ParamError(_explain(str(err))) from None


def _explain(message: str) -> str:
    """msgspec's "Expected `float`, got `str` - at `$.gap.kp`" as "parameter 'gap.kp': expected ..."."""
    match = re.fullmatch(r"(?s)(.*?)(?: - at `\$\.?(.*)`)?", message)
    what, where = match.group(1), match.group(2) or ""
    named = re.fullmatch(r"Object (contains unknown|missing required) field `(.*)`", what)
    if named:
        key = f"{where}.{named.group(2)}" if where else named.group(2)
        return f"unknown parameter {key!r}" if named.group(1) == "contains unknown" else f"parameter {key!r} missing"
    return f"parameter {where!r}: {what[:1].lower()}{what[1:]}" if where else f"parameters: {what}"
