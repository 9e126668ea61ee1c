"""Generated blocks in README.md, each between its own begin/end markers (the key table, the flow diagram)."""

from __future__ import annotations

from tools.process_table import REPO

README = REPO / "README.md"


def markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}:begin -->", f"<!-- {name}:end -->"


def splice(text: str, name: str, body: str) -> str:
    """``text`` with what lies between the ``name`` markers replaced by ``body``."""
    begin, end = markers(name)
    if begin not in text or end not in text:
        raise ValueError(f"README.md has no {begin} ... {end} block")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{body}\n{end}{tail}"


def write_block(name: str, body: str) -> None:
    README.write_text(splice(README.read_text(), name, body))
