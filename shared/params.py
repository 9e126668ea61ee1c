"""Service parameters: defaults in one YAML file per service, overridable per run.

    params = load_params(Path(__file__).with_name("defaults.yaml"), args.params, args.set)

``--params FILE`` merges a YAML file over the defaults; ``--set a.b=1`` sets one
value (parsed as YAML, so numbers and lists work). An override that names a key
the defaults do not have is an error: a typo must not pass silently.
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path
from typing import Any, Iterable, Optional

import yaml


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


def load_params(defaults: Path, params_file: Optional[str] = None, sets: Iterable[str] = ()) -> dict[str, Any]:
    if not defaults.exists():
        raise ParamError(f"defaults file missing: {defaults}")
    params = yaml.safe_load(defaults.read_text()) or {}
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
