"""`duckiefollow keys`: the key registry as a Markdown table.

    duckiefollow keys            print it
    duckiefollow keys --readme   write it into README.md between its markers
"""

from __future__ import annotations

import argparse

from shared import keys
from tools.process_table import REPO

README = REPO / "README.md"
BEGIN, END = "<!-- keys:begin -->", "<!-- keys:end -->"


def readme_with_table(text: str) -> str:
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{keys.markdown_table()}\n{END}{tail}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="duckiefollow keys", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--readme", action="store_true", help="update the table in README.md")
    args = parser.parse_args(argv)
    if args.readme:
        README.write_text(readme_with_table(README.read_text()))
        print(f"updated the key table in {README}")
    else:
        print(keys.markdown_table())
    return 0
