"""`duckiefollow router`: a Zenoh router for the pipeline (zenoh-python in router mode)."""

from __future__ import annotations

import argparse
import signal
import threading

import zenoh

from shared import bus

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def router_config(listen: list[str], cfg: str | None = None) -> zenoh.Config:
    args = argparse.Namespace(connect=None, listen=listen, mode="router", cfg=cfg, robot=None)
    conf = bus.zenoh_config(args)
    # Read-only admin space: what each session declared, for `duckiefollow graph --live` and tests/test_graph.py.
    conf.insert_json5("adminspace", '{"enabled": true, "permissions": {"read": true, "write": false}}')
    return conf


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="duckiefollow router", description=__doc__)
    parser.add_argument("--listen", action="append", default=None,
                        help=f"endpoint to listen on, repeatable (default {DEFAULT_LISTEN}; "
                             "in a container tcp/0.0.0.0:7447)")
    parser.add_argument("--cfg", default=None, help="Zenoh JSON5 config file")
    args = parser.parse_args(argv)
    log = bus.setup_logging("router")
    listen = args.listen or [DEFAULT_LISTEN]
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    try:
        session = zenoh.open(router_config(listen, args.cfg))
    except zenoh.ZError as err:
        log.error("cannot start the router on %s: %s (is another router already listening there?)", listen, err)
        return 1
    log.info("router %s listening on %s", session.info.zid(), ", ".join(listen))
    done.wait()
    session.close()
    log.info("router stopped")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
