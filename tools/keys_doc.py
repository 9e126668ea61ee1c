"""`duckiefollow keys`: the key registry as a Markdown table.

    duckiefollow keys            print it
    duckiefollow keys --readme   write it into README.md between its markers
"""

from __future__ import annotations

import argparse

from shared import keys
from tools import readme

README = readme.README
BLOCK = "keys"


def readme_with_table(text: str) -> str:
    return readme.splice(text, BLOCK, keys.markdown_table())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="duckiefollow keys", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--readme", action="store_true", help="update the table in README.md")
    args = parser.parse_args(argv)
    if args.readme:
        readme.write_block(BLOCK, keys.markdown_table())
        print(f"updated the key table in {README}")
    else:
        print(keys.markdown_table())
    return 0
