"""`duckiefollow COMMAND ...`: one entry point for every tool."""

from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "router": ("tools.router", "run a Zenoh router for the pipeline"),
    "up": ("tools.up", "start the router and the pipeline's services"),
    "tap": ("tools.tap", "print the messages on a key expression, or their rates"),
    "record": ("tools.record", "record messages from the bus to a file (MCAP, or .dfrec)"),
    "replay": ("tools.replay", "publish a recording back on the bus, timed as recorded or as fast as possible"),
    "dataset": ("tools.dataset", "record sim episodes (camera + ground truth) to files"),
    "view": ("tools.view", "watch a running pipeline: annotated video and contact sheet"),
    "compose": ("tools.compose", "generate or check compose.yaml from the process table"),
    "keys": ("tools.keys_doc", "print the key registry as a table"),
    "graph": ("tools.graph", "print the dataflow the process table declares, or check a running pipeline against it"),
    "replan": ("tools.eval.replan", "run the planner again over a recorded episode, frame by frame, off the bus"),
    "eval": ("tools.eval.cli", "run a suite of episodes, recorded and scored from ground truth; report, compare"),
    "dolo": ("dolo.cli", "DOLO: dataset, train, export, eval, detect, table3"),
}


def usage() -> str:
    lines = ["usage: duckiefollow COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<10} {doc}" for name, (_, doc) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"duckiefollow: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    return module.main(rest) or 0


if __name__ == "__main__":
    raise SystemExit(main())
