"""The one way to join the bus: session configuration and the node helper.

A node opens one Zenoh session, declares a liveliness token, publishes typed
messages and receives typed, validated messages. Malformed payloads are counted
and logged once per kind of fault; they never reach the service or crash it.
Images go latest-only (a ring of one) so a slow consumer never builds a
backlog, and are dropped on a congested link (a newer one follows) unless the
publisher is lossless (the lockstep sim: a frame lost costs a timeout); small
messages queue FIFO and block rather than drop.

Defaults: client of a router at tcp/127.0.0.1:7447, multicast scouting off
(it does not cross Docker networks). Override with --connect/--listen/--mode/
--cfg or DUCKIEFOLLOW_CONNECT/_LISTEN/_MODE/_CONFIG. On a secure bus (`router
--secure`), --auth or DUCKIEFOLLOW_AUTH names the credentials (shared/auth.py):
each node logs in as its own process.
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Iterator, Optional

import zenoh

from shared import auth, keys, schema

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
FIFO_DEPTH = 256  # small messages; past this the oldest is dropped and counted
# Kinds of fault logged (once each) per key; past this a new kind is only counted, so varied garbage can
# neither fill the log nor grow the set without bound.
MAX_FAULT_KINDS = 32

log = logging.getLogger("duckiefollow.bus")


# --- configuration -------------------------------------------------------------


def add_bus_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    group = parser.add_argument_group("bus")
    env = os.environ.get
    group.add_argument("--connect", action="append", default=None,
                       help="endpoint to connect to, repeatable "
                            f"(env DUCKIEFOLLOW_CONNECT, comma-separated; default {DEFAULT_ROUTER})")
    group.add_argument("--listen", action="append", default=None,
                       help="endpoint to listen on, repeatable (env DUCKIEFOLLOW_LISTEN)")
    group.add_argument("--mode", choices=("client", "peer", "router"), default=env("DUCKIEFOLLOW_MODE", "client"),
                       help="Zenoh mode (env DUCKIEFOLLOW_MODE; default client)")
    group.add_argument("--cfg", default=env("DUCKIEFOLLOW_CONFIG"),
                       help="Zenoh JSON5 config file; flags above override it (env DUCKIEFOLLOW_CONFIG)")
    group.add_argument("--robot", default=env("DUCKIEFOLLOW_ROBOT", keys.DEFAULT_ROBOT),
                       help="robot namespace in the keys (env DUCKIEFOLLOW_ROBOT)")
    group.add_argument("--auth", default=env(auth.ENV), metavar="PATH",
                       help="credentials for a secure router: a USER.cred file, or the directory holding one per "
                            f"process (env {auth.ENV}; default: none, an open bus)")
    return parser


def _endpoints(flag_values: Optional[list[str]], env_name: str) -> Optional[list[str]]:
    if flag_values:
        return [e for value in flag_values for e in value.split(",") if e]
    value = os.environ.get(env_name)
    if value:
        return [e for e in value.split(",") if e]
    return None


def zenoh_config(args: Optional[argparse.Namespace] = None, node: Optional[str] = None) -> zenoh.Config:
    """A Zenoh config from the parsed bus args (or the environment alone). With credentials (``args.auth``,
    else DUCKIEFOLLOW_AUTH), it logs in as ``node``'s user (shared/auth.py; no node: the operator)."""
    if args is None:
        args = add_bus_args(argparse.ArgumentParser()).parse_args([])
    if args.cfg:
        if not os.path.exists(args.cfg):
            raise FileNotFoundError(f"Zenoh config file not found: {args.cfg}")
        conf = zenoh.Config.from_file(args.cfg)
    else:
        conf = zenoh.Config()
    mode = args.mode
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    connect = _endpoints(args.connect, "DUCKIEFOLLOW_CONNECT")
    listen = _endpoints(args.listen, "DUCKIEFOLLOW_LISTEN")
    if connect is None and mode == "client" and not args.cfg:
        connect = [DEFAULT_ROUTER]
    if connect is not None:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    credentials = getattr(args, "auth", None) or os.environ.get(auth.ENV)
    if credentials and mode != "router":
        login = auth.login_for(credentials, node)
        conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": login.user, "password": login.password}))
        if login.ca is not None:  # for tls/ endpoints: trust the router's certificate from this CA
            conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(login.ca)))
    return conf


def client_args(endpoint: Optional[str], robot: Optional[str] = None,
                auth: Optional[str] = None) -> argparse.Namespace:
    """Bus arguments for a client of the router at ``endpoint`` (a launcher's or a test's own node);
    None: the router the environment names, else the default. ``auth``: credentials, as --auth."""
    return argparse.Namespace(connect=[endpoint] if endpoint else None, listen=None, mode="client", cfg=None,
                              robot=robot, auth=auth)


def setup_logging(name: str, verbose: bool = False) -> logging.Logger:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format=f"%(asctime)s {name} %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
    )
    return logging.getLogger(f"duckiefollow.{name}")


# --- counters ------------------------------------------------------------------


@dataclass
class KeyStats:
    received: int = 0
    malformed: int = 0  # refused: failed to decode or validate, or too large (counted here too)
    too_large: int = 0  # over the topic's max_bytes: refused before it was copied or decoded
    dropped_stale: int = 0  # replaced in a latest-only ring or pushed out of a full FIFO
    bytes: int = 0
    fault_kinds: set = field(default_factory=set)  # logged once each; at most MAX_FAULT_KINDS

    def counts(self) -> schema.KeyCounts:
        return schema.KeyCounts(received=self.received, malformed=self.malformed, too_large=self.too_large,
                                dropped_stale=self.dropped_stale, bytes=self.bytes,
                                fault_kinds=sorted(self.fault_kinds))


# --- subscriptions -------------------------------------------------------------


@dataclass
class Received:
    key: str
    msg: schema.Message
    topic: keys.Topic
    received_at: float  # wall clock when it arrived here


class Subscription:
    """Typed messages from one key expression, latest-only or FIFO."""

    def __init__(self, node: "Node", topic: keys.Topic, key_expr: str, latest_only: bool):
        self.node, self.topic, self.key_expr = node, topic, key_expr
        self._queue: collections.deque[Received] = collections.deque(maxlen=1 if latest_only else FIFO_DEPTH)
        self._zsub = None

    def _on_sample(self, sample: "zenoh.Sample") -> None:
        key = str(sample.key_expr)
        stats = self.node.stats_for(key)
        payload = sample.payload  # a new Python object at each access: once
        size = len(payload)
        stats.received += 1
        stats.bytes += size
        try:
            if size > self.topic.max_bytes:  # before copying it out of Zenoh's buffer, let alone decoding it
                stats.too_large += 1
                raise schema.too_large(key, size, self.topic.max_bytes)
            msg = schema.decode(payload.to_bytes(), self.topic.type, key)
        except schema.SchemaError as err:
            stats.malformed += 1
            self._log_fault(stats, err)
            return
        with self.node._cond:
            if len(self._queue) == self._queue.maxlen:
                stats.dropped_stale += 1
            self._queue.append(Received(key, msg, self.topic, time.time()))
            self.node._cond.notify_all()

    def _log_fault(self, stats: KeyStats, err: schema.SchemaError) -> None:
        kind = err.kind
        if kind in stats.fault_kinds or len(stats.fault_kinds) > MAX_FAULT_KINDS:
            return
        if len(stats.fault_kinds) == MAX_FAULT_KINDS:
            stats.fault_kinds.add("(more kinds)")
            self.node.log.warning("dropped malformed message: %s (%d kinds of fault on %s: further ones are only "
                                  "counted)", str(err), MAX_FAULT_KINDS, err.key)
            return
        stats.fault_kinds.add(kind)
        self.node.log.warning("dropped malformed message: %s (further ones of this kind are only counted)", str(err))

    def pending(self) -> int:
        return len(self._queue)

    def take(self) -> Optional[Received]:
        with self.node._cond:
            return self._queue.popleft() if self._queue else None

    def recv(self, timeout: Optional[float] = None) -> Optional[Received]:
        """The next message, waiting up to ``timeout`` s (None: until shutdown)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self.node._cond:
            while not self._queue:
                if self.node.stopping:
                    return None
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self.node._cond.wait(0.1 if remaining is None else min(remaining, 0.1))
            return self._queue.popleft()


class Node:
    """One process on the bus. Use as a context manager::

        with Node("lane", args) as node:
            images = node.subscribe(keys.CAMERA_IMAGE)
            lanes = node.publisher(keys.LANE)
            while node.ok():
                frame = images.recv(timeout=0.5)
                ...
    """

    def __init__(self, name: str, args: Optional[argparse.Namespace] = None, *,
                 robot: Optional[str] = None, handle_signals: bool = True, verbose: bool = False):
        self.name = name
        self.args = args
        self.robot = robot or (getattr(args, "robot", None) if args else None) or keys.DEFAULT_ROBOT
        self.log = logging.getLogger(f"duckiefollow.{name}")
        self.stats: dict[str, KeyStats] = collections.defaultdict(KeyStats)
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._subs: list[Subscription] = []
        self._declared: list = []  # zenoh entities to undeclare, in order
        self._handle_signals = handle_signals
        self.session: Optional[zenoh.Session] = None

    # lifecycle

    def __enter__(self) -> "Node":
        conf = zenoh_config(self.args, self.name)
        try:
            self.session = zenoh.open(conf)
        except zenoh.ZError as err:
            if '"user":null' in conf.get_json("transport/auth/usrpwd"):
                raise
            raise zenoh.ZError(f"{err} (logging in with credentials: is the router started with --secure, "
                               "from the directory these credentials come from?)") from err
        self._token = self.session.liveliness().declare_token(keys.alive_key(self.name, self.robot))
        self._declared.append(self.session.declare_queryable(keys.stats_key(self.name, self.robot),
                                                             self._on_stats_query))
        if self._handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, self._on_signal)
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _on_signal(self, signum, _frame) -> None:
        self.log.info("received %s, shutting down", signal.Signals(signum).name)
        self.stop()

    def stop(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def ok(self) -> bool:
        return not self._stop.is_set()

    def sleep(self, seconds: float) -> bool:
        """Sleep, waking early on shutdown; returns ok()."""
        self._stop.wait(seconds)
        return self.ok()

    def close(self) -> None:
        """Undeclare everything, then close the session (a callback subscriber
        left declared can hang the process at exit)."""
        self.stop()
        if self.session is None:
            return
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception as err:  # already gone with the session: nothing to leak
                self.log.debug("undeclare failed: %s", err)
        self._declared.clear()
        try:
            self._token.undeclare()
        except Exception:
            pass
        self.session.close()
        self.session = None

    # counters

    def stats_for(self, key: str) -> KeyStats:
        return self.stats[key]

    def malformed_total(self) -> int:
        return sum(s.malformed for s in self.stats.values())

    def stats_message(self) -> schema.NodeStats:
        """This node's counters, per key it has received on (a copy: the callbacks go on counting)."""
        items = list(self.stats.items())  # one C call: safe against a callback adding a key meanwhile
        return schema.NodeStats(node=self.name, pid=os.getpid(), wall_time=time.time(),
                                per_key={key: stats.counts() for key, stats in items})

    def _on_stats_query(self, query: "zenoh.Query") -> None:
        # Any payload is ignored: the answer is the same for everyone. Nothing here may raise into Zenoh.
        try:
            query.reply(keys.stats_key(self.name, self.robot), schema.encode(self.stats_message()))
        except Exception as err:
            self.log.debug("stats query not answered: %s", err)
        finally:
            query.drop()

    def node_stats(self, node: str = "**", robot: Optional[str] = None,
                   timeout: float = 2.0) -> dict[str, schema.NodeStats]:
        """The counters of the nodes matching ``node`` (a name or a key expression, e.g. "tracker/*"), by node
        name, from their stats queryables (keys.STATS); a node that does not answer within ``timeout`` s is
        missing. On a secure bus only the operator may ask (tools/access.py)."""
        prefix = keys.stats_key("", robot or self.robot)
        got = {}
        for reply in self.session.get(keys.stats_key(node, robot or self.robot), timeout=timeout):
            if reply.ok is None:
                continue
            key = str(reply.ok.key_expr)
            try:
                got[key[len(prefix):]] = schema.decode(reply.ok.payload.to_bytes(), schema.NodeStats, key)
            except schema.SchemaError as err:
                self.log.warning("stats reply dropped: %s", err)
        return got

    # publishing

    def publisher(self, topic: keys.Topic, *, lossless: bool = False, **fmt) -> "TypedPublisher":
        """A typed publisher on ``topic``. A latest-only topic's messages are dropped when the link is
        congested (a newer one follows); ``lossless`` blocks instead, for a publisher that must not lose one
        (the lockstep sim: it waits for each frame's Command anyway, and a frame lost costs a timeout)."""
        key = topic.key(robot=fmt.pop("robot", self.robot), **fmt)
        if "*" in key:
            raise ValueError(f"cannot publish on a wildcard key {key!r}: name the tracker")
        block = lossless or not topic.latest_only
        zpub = self.session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.DATA if topic.latest_only else zenoh.Priority.INTERACTIVE_HIGH,
            express=not topic.latest_only,
        )
        self._declared.append(zpub)
        return TypedPublisher(self, topic, key, zpub)

    # subscribing

    def subscribe(self, topic: keys.Topic, *, key_expr: Optional[str] = None,
                  latest_only: Optional[bool] = None, **fmt) -> Subscription:
        key_expr = key_expr or topic.key(robot=fmt.pop("robot", self.robot), **fmt)
        sub = Subscription(self, topic, key_expr, topic.latest_only if latest_only is None else latest_only)
        sub._zsub = self.session.declare_subscriber(key_expr, sub._on_sample)
        self._declared.append(sub._zsub)
        self._subs.append(sub)
        return sub

    def subscribe_raw(self, key_expr: str, on_sample: Callable[["zenoh.Sample"], None]):
        """Undecoded samples, for tools that handle any key (tap, record)."""
        zsub = self.session.declare_subscriber(key_expr, on_sample)
        self._declared.append(zsub)
        return zsub

    def events(self, timeout: float = 0.5) -> Iterator[Optional[Received]]:
        """Every message from every subscription in arrival order per queue;
        yields None after ``timeout`` s with nothing new, so a loop can run its
        watchdog. Ends on shutdown."""
        while self.ok():
            got = None
            with self._cond:
                for sub in self._subs:
                    if sub._queue:
                        got = sub._queue.popleft()
                        break
                if got is None:
                    self._cond.wait(timeout)
                    for sub in self._subs:
                        if sub._queue:
                            got = sub._queue.popleft()
                            break
            yield got

    # liveliness

    def watch_alive(self, key_expr: str, on_change: Callable[[str, bool], None]):
        """Call ``on_change(key, alive)`` for each liveliness token matching
        ``key_expr``, including those alive already."""

        def _cb(sample: "zenoh.Sample") -> None:
            on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        lsub = self.session.liveliness().declare_subscriber(key_expr, _cb, history=True)
        self._declared.append(lsub)
        return lsub

    def alive(self, key_expr: str, timeout: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens matching ``key_expr`` right now."""
        replies = self.session.liveliness().get(key_expr, timeout=timeout)
        return sorted({str(r.ok.key_expr) for r in replies if r.ok is not None})

    # request / reply

    def queryable(self, key_expr: str, request_type: type[schema.Message],
                  handler: Callable[[schema.Message], schema.Message],
                  error_reply: Callable[[str], schema.Message]):
        """Answer queries on ``key_expr``: the payload decodes to
        ``request_type``, ``handler`` returns the reply message. A malformed
        request gets ``error_reply(text)``, never an exception."""

        def _cb(query: "zenoh.Query") -> None:
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                request = schema.decode(payload, request_type, key_expr)
                reply = handler(request)
            except schema.SchemaError as err:
                self.log.warning("bad request on %s: %s", key_expr, str(err))
                reply = error_reply(str(err))
            except Exception as err:  # a handler bug must not take the node down
                self.log.exception("request on %s failed", key_expr)
                reply = error_reply(f"{type(err).__name__}: {err}")
            query.reply(key_expr, schema.encode(reply))
            # Finalise now: the query only completes for the asker when this
            # object is dropped, and a logged traceback can keep it alive.
            query.drop()

        q = self.session.declare_queryable(key_expr, _cb)
        self._declared.append(q)
        return q

    def request(self, key_expr: str, request: schema.Message, reply_type: type[schema.Message],
                timeout: float = 10.0) -> schema.Message:
        replies = list(self.session.get(key_expr, payload=schema.encode(request), timeout=timeout))
        for reply in replies:
            if reply.ok is not None:
                return schema.decode(reply.ok.payload.to_bytes(), reply_type, key_expr)
        raise TimeoutError(f"no reply on {key_expr} within {timeout} s (is the service running?)")


def serve_camera(node: Node, on_info: Callable[[schema.CameraInfo], None],
                 on_image: Callable[[schema.Image], schema.Message], out: "TypedPublisher",
                 also: Optional[dict[keys.Topic, Callable[[schema.Message], None]]] = None) -> None:
    """The loop of every camera consumer: each frame in (latest only), one message out.

    CameraInfo already waiting when a frame comes is applied first, so a frame
    never runs ahead of its camera model; so is whatever came on the topics of
    ``also`` (each to its callback: the DOLO tracker hears our commands). A fault
    in ``on_image`` is logged (once per kind) and that frame gets no answer; the
    loop keeps going.
    """
    infos = node.subscribe(keys.CAMERA_INFO)
    node.subscribe(keys.CAMERA_IMAGE)
    others = {topic: (node.subscribe(topic), callback) for topic, callback in (also or {}).items()}
    faults: set[str] = set()
    for event in node.events(timeout=0.5):
        if event is None:
            continue
        if event.topic is keys.CAMERA_INFO:
            on_info(event.msg)
        elif event.topic in others:
            others[event.topic][1](event.msg)
        elif event.topic is keys.CAMERA_IMAGE:
            while infos.pending():
                on_info(infos.take().msg)
            for sub, callback in others.values():
                while sub.pending():
                    callback(sub.take().msg)
            try:
                result = on_image(event.msg)
            except Exception as err:  # an algorithm bug must not take the service down
                kind = f"{type(err).__name__}: {err}"[:120]
                if kind not in faults:
                    faults.add(kind)
                    node.log.exception("frame %d failed (further faults of this kind are only dropped)", event.msg.seq)
                continue
            out.put(result)


class TypedPublisher:
    def __init__(self, node: Node, topic: keys.Topic, key: str, zpub):
        self.node, self.topic, self.key, self._zpub = node, topic, key, zpub
        self.sent = 0

    def has_subscribers(self) -> bool:
        """Whether a subscriber on the bus matches this key now (Zenoh's matching status)."""
        return bool(self._zpub.matching_status.matching)

    def put(self, msg: schema.Message) -> None:
        if not isinstance(msg, self.topic.type):
            raise TypeError(f"{self.key} carries {self.topic.type.__name__}, not {type(msg).__name__}")
        if isinstance(msg, schema.Stamped):
            schema.stamp_now(msg)
        self._zpub.put(schema.encode(msg))
        self.sent += 1
