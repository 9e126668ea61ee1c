"""`duckiefollow up`: start the router and the chosen services as child processes (a tools.pipeline.Pipeline).

Each service runs with its own environment's interpreter (the sim has its own).
Output is prefixed per service. A service that dies is reported loudly and not
restarted. Ctrl-C (or SIGTERM) stops everything within 3 s; children also get
SIGTERM if the launcher itself is killed, so nothing is left orphaned.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
import threading

from tools import process_table
from tools.pipeline import Pipeline, PipelineError, RouterBusy


def main(argv: list[str] | None = None) -> int:
    names = [p.name for p in process_table.PROCESSES]
    default = ",".join(p.name for p in process_table.select(None))
    parser = argparse.ArgumentParser(prog="duckiefollow up", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--services", default=None,
                        help=f"comma-separated services to start (default: the whole pipeline: {default}; "
                             f"known: {','.join(names)})")
    parser.add_argument("--router", default="tcp/127.0.0.1:7447", help="router endpoint to start and connect to")
    parser.add_argument("--no-router", action="store_true", help="use a router that already runs at --router")
    parser.add_argument("--until", default=None, metavar="SERVICE",
                        help="stop everything when this service exits, and exit with its code (the demo uses sim)")
    parser.add_argument("--view", default=None, metavar="PATH",
                        help="also record what the follower saw: PATH.mp4 (annotated video) "
                             "and PATH.png (contact sheet)")
    for name in names:
        parser.add_argument(f"--{name}-args", default="", metavar="ARGS",
                            help=f"extra arguments for {name}, as one quoted string")
    args = parser.parse_args(argv)

    def log(text: str) -> None:
        print(f"{'up':>8} | {text}", flush=True)

    try:
        chosen = process_table.select(args.services)
        extra = {p.name: shlex.split(getattr(args, f"{p.name}_args")) for p in chosen}
        for proc in chosen:  # a missing environment is an error before anything starts
            process_table.command(proc, tuple(extra[proc.name]))
    except (KeyError, FileNotFoundError) as err:
        log(f"error: {err.args[0]}")
        return 2
    if args.until and args.until not in [p.name for p in chosen]:
        log(f"error: --until {args.until} is not among the services started")
        return 2

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    pipe = Pipeline(args.router, router=not args.no_router, console=sys.stdout, log=log)
    if not args.no_router:
        try:
            pipe.start_router()
        except RouterBusy as err:
            log(f"error: {err}; stop it or pass --no-router to use it")
            return 2
        except PipelineError as err:
            log(f"error: {err}")
            pipe.stop()
            return 1
    for proc in chosen:
        pipe.start(proc, extra[proc.name])
    if args.view:
        pipe.spawn("view", [sys.executable, "-m", "tools.view", "-o", args.view])

    exit_code = 0
    died = "\033[1;31m!!! {} DIED with exit code {}; not restarting it. Last lines:\033[0m" if sys.stdout.isatty() \
        else "!!! {} DIED with exit code {}; not restarting it. Last lines:"
    while not stop.is_set():
        for name, code in pipe.exited():
            if name == args.until:
                log(f"{name} exited with code {code}: stopping the pipeline")
                exit_code = code
                stop.set()
            elif code != 0:
                log(died.format(name, code))
                for line in pipe.children[name].tail():
                    log(f"    {line}")
                exit_code = exit_code or 1
            else:
                log(f"{name} exited (code 0)")
        if pipe.all_exited():
            break
        stop.wait(0.1)
    log("stopping all services")
    pipe.stop()
    log("all stopped")
    return exit_code


if __name__ == "__main__":
    raise SystemExit(main())
