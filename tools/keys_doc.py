"""`duckiefollow keys`: the key registry as a Markdown table (the README's copy comes from here)."""

from shared import keys


def main(argv=None) -> int:
    print(keys.markdown_table())
    return 0
