"""`duckiefollow graph`: the dataflow the process table declares, as the README's flow diagram.

    duckiefollow graph            print it
    duckiefollow graph --readme   write it into README.md between its markers
    duckiefollow graph --live     compare a running pipeline's nodes with the table (exit 1 if they differ)

One line per topic a process publishes: the topic, its message type and the
processes that subscribe to it; then the queryables each serves.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

import zenoh

from shared import bus, keys
from tools import bus_graph, readme
from tools.process_table import PROCESSES, Process

BLOCK = "graph"
NO_READER = "(no service: tools, tests)"


def diagram(procs: Sequence[Process] = PROCESSES) -> str:
    width = max(len(p.name) for p in procs)
    rows: list[tuple[str, str, str, str]] = []  # (left margin, topic, message, readers)
    for proc in procs:
        for i, name in enumerate(proc.publishes):
            only, first, last = len(proc.publishes) == 1, i == 0, i == len(proc.publishes) - 1
            branch = "───" if only else "─┬─" if first else " └─" if last else " ├─"
            margin = f"{proc.name if first else '':<{width}} {branch}"
            readers = [p.name for p in procs if name in p.subscribes]
            rows.append((margin, name, keys.topic(name).type.__name__, ", ".join(readers) or NO_READER))
    topic_w = max(len(r[1]) for r in rows)
    type_w = max(len(r[2]) for r in rows)
    lines = [f"{m} {t:<{topic_w}}  {ty:<{type_w}} ──▶ {readers}" for m, t, ty, readers in rows]
    for proc in procs:
        for name in proc.serves:
            q = keys.queryable(name)
            lines.append(f"{proc.name:<{width}} ◀── {name}: {q.request.__name__} → {q.reply.__name__} (queryable)")
    return "```\n" + "\n".join(lines) + "\n```"


def readme_with_diagram(text: str) -> str:
    return readme.splice(text, BLOCK, diagram())


def live(args: argparse.Namespace) -> int:
    session = zenoh.open(bus.zenoh_config(args))
    try:
        seen = bus_graph.on_bus(session, args.robot)
    finally:
        session.close()
    running = [p for p in PROCESSES if p.node_name in seen]
    problems = bus_graph.differences(running, seen, args.robot)
    for line in problems:
        print(line)
    absent = [p.name for p in PROCESSES if p not in running]
    print(f"{len(running)} of the table's processes on the bus" + (f" (not: {', '.join(absent)})" if absent else "")
          + (f"; {len(problems)} differences" if problems else "; each declares what the table says"))
    return 1 if problems else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="duckiefollow graph", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    action = parser.add_mutually_exclusive_group()
    action.add_argument("--readme", action="store_true", help="update the flow diagram in README.md")
    action.add_argument("--live", action="store_true", help="check the running nodes against the table")
    bus.add_bus_args(parser)
    args = parser.parse_args(argv)
    if args.readme:
        readme.write_block(BLOCK, diagram())
        print(f"updated the flow diagram in {readme.README}")
    elif args.live:
        return live(args)
    else:
        sys.stdout.write(diagram() + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
