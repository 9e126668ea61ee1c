"""`duckiefollow up`: start the router and the chosen services as child processes.

Each service runs with its own environment's interpreter (the sim has its own).
Output is prefixed per service. A service that dies is reported loudly and not
restarted. Ctrl-C (or SIGTERM) stops everything within 3 s; children also get
SIGTERM if the launcher itself is killed, so nothing is left orphaned.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from typing import Optional

from tools import ports, process_table
from tools.process_table import REPO, Process

STOP_GRACE_S = 2.5
COLOURS = ["36", "33", "35", "32", "34", "31", "96", "93"]
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    # Runs in the child before exec: the kernel sends SIGTERM if the launcher dies.
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


class Child:
    def __init__(self, name: str, argv: list[str], colour: str, env: dict[str, str]):
        self.name, self.argv = name, argv
        self.prefix = f"\033[{colour}m{name:>8}\033[0m | " if sys.stdout.isatty() else f"{name:>8} | "
        self.proc = subprocess.Popen(
            argv, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True, preexec_fn=_die_with_parent, bufsize=1, text=True, errors="replace",
        )
        self.tail: list[str] = []
        self._pump = threading.Thread(target=self._copy_output, daemon=True)
        self._pump.start()

    def _copy_output(self) -> None:
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.tail = (self.tail + [line])[-10:]
            print(self.prefix + line, flush=True)

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass


def _port_busy(endpoint: str) -> bool:
    if not endpoint.startswith("tcp/"):
        return False
    host, port = ports.endpoint_host_port(endpoint)
    return ports.port_open(port, host)


def _wait_router(endpoint: str, timeout: float) -> bool:
    host, port = ports.endpoint_host_port(endpoint)
    return ports.wait_port(port, timeout, host)


def select(names: Optional[str]) -> list[Process]:
    if not names:
        return [p for p in process_table.PROCESSES if p.in_default]
    chosen = []
    for name in (n.strip() for n in names.split(",") if n.strip()):
        chosen.append(process_table.by_name(name))
    return chosen


def stop_all(children: list[Child], log) -> None:
    for child in children:
        child.signal(signal.SIGTERM)
    deadline = time.monotonic() + STOP_GRACE_S
    for child in children:
        try:
            child.proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log(f"{child.name} did not stop within {STOP_GRACE_S} s: killing it")
            child.signal(signal.SIGKILL)
            child.proc.wait()
    for child in children:
        child._pump.join(timeout=0.5)


def main(argv: list[str] | None = None) -> int:
    names = [p.name for p in process_table.PROCESSES]
    parser = argparse.ArgumentParser(prog="duckiefollow up", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--services", default=None,
                        help=f"comma-separated services to start (default: the whole pipeline: {','.join(select(None) and [p.name for p in select(None)])}; known: {','.join(names)})")
    parser.add_argument("--router", default="tcp/127.0.0.1:7447", help="router endpoint to start and connect to")
    parser.add_argument("--no-router", action="store_true", help="use a router that already runs at --router")
    parser.add_argument("--until", default=None, metavar="SERVICE",
                        help="stop everything when this service exits, and exit with its code (the demo uses sim)")
    parser.add_argument("--view", default=None, metavar="PATH",
                        help="also record what the follower saw: PATH.mp4 (annotated video) and PATH.png (contact sheet)")
    for name in names:
        parser.add_argument(f"--{name}-args", default="", metavar="ARGS",
                            help=f"extra arguments for {name}, as one quoted string")
    args = parser.parse_args(argv)

    def log(text: str) -> None:
        print(f"{'up':>8} | {text}", flush=True)

    try:
        chosen = select(args.services)
        commands = [(p.name, process_table.command(p, tuple(shlex.split(getattr(args, f"{p.name}_args"))))) for p in chosen]
    except (KeyError, FileNotFoundError) as err:
        log(f"error: {err.args[0]}")
        return 2
    if args.until and args.until not in [p.name for p in chosen]:
        log(f"error: --until {args.until} is not among the services started")
        return 2

    env = dict(os.environ, DUCKIEFOLLOW_CONNECT=args.router, PYTHONUNBUFFERED="1",
               PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    children: list[Child] = []
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())

    if not args.no_router:
        if _port_busy(args.router):
            log(f"error: something already listens on {args.router}; stop it or pass --no-router to use it")
            return 2
        children.append(Child("router", [sys.executable, "-m", "tools.router", "--listen", args.router],
                              COLOURS[0], env))
        if not _wait_router(args.router, 10.0):
            log(f"error: the router did not open {args.router} within 10 s")
            stop_all(children, log)
            return 1
    if args.view:
        commands.append(("view", [sys.executable, "-m", "tools.view", "-o", args.view]))
    for i, (name, argv_) in enumerate(commands, start=1):
        log(f"starting {name}: {' '.join(argv_)}")
        children.append(Child(name, argv_, COLOURS[i % len(COLOURS)], env))

    exit_code = 0
    reported: set[str] = set()
    while not stop.is_set():
        for child in children:
            code = child.proc.poll()
            if code is None or child.name in reported:
                continue
            reported.add(child.name)
            if child.name == args.until:
                log(f"{child.name} exited with code {code}: stopping the pipeline")
                exit_code = code
                stop.set()
            elif code != 0:
                log(f"\033[1;31m!!! {child.name} DIED with exit code {code}; not restarting it. Last lines:\033[0m"
                    if sys.stdout.isatty() else f"!!! {child.name} DIED with exit code {code}; not restarting it. Last lines:")
                for line in child.tail:
                    log(f"    {line}")
                exit_code = exit_code or 1
            else:
                log(f"{child.name} exited (code 0)")
        if all(c.proc.poll() is not None for c in children):
            break
        stop.wait(0.1)
    log("stopping all services")
    stop_all(children, log)
    log("all stopped")
    return exit_code


if __name__ == "__main__":
    raise SystemExit(main())
