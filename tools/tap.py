"""`duckiefollow tap KEYEXPR`: see what flows on the bus.

    duckiefollow tap 'duckiefollow/follower/**'         one decoded line per message
    duckiefollow tap 'duckiefollow/**' --hz             rate and bandwidth per key, flagged below its registered rate
    duckiefollow tap 'duckiefollow/*/lane' --json | jq  JSON lines for piping

Images are summarised (size, encoding, bytes), never printed. A payload that
does not decode is shown as MALFORMED with the reason; tap never crashes on it.

--hz compares each key with the rate the registry (shared/keys.py) gives its
topic: a per-frame topic against its robot's camera frame rate as seen on the
bus, a timed one against its floor in Hz. A key below it is flagged SLOW once
it has been watched for a whole window.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from collections import defaultdict, deque

import msgspec

from shared import bus, keys, schema


def summarise(msg: schema.Message) -> dict:
    """A message as a plain dict, with image bytes replaced by their count."""
    data = msgspec.to_builtins(msg, enc_hook=lambda obj: repr(obj))
    if isinstance(msg, schema.Image):
        data["data"] = f"<{len(msg.data)} bytes>"
    return data


def describe(key: str, payload: bytes) -> dict:
    topic = keys.topic_for_key(key)
    if topic is None:
        return {"key": key, "unknown_key": True, "bytes": len(payload)}
    try:
        msg = schema.decode(payload, topic.type, key)
    except schema.SchemaError as err:
        return {"key": key, "malformed": str(err), "bytes": len(payload)}
    out = {"key": key, "type": topic.type.__name__, "msg": summarise(msg)}
    wall = getattr(msg, "wall_time", 0.0)
    if wall:
        out["latency_ms"] = round((time.time() - wall) * 1000.0, 2)
    return out


def one_line(entry: dict) -> str:
    if entry.get("malformed"):
        return f"{entry['key']}  MALFORMED ({entry['bytes']} B): {entry['malformed']}"
    if entry.get("unknown_key"):
        return f"{entry['key']}  <{entry['bytes']} B, key not in the registry>"
    msg = dict(entry["msg"])
    msg.pop("v", None)
    if entry["type"] == "Image":
        text = (f"seq={msg['seq']} stamp={msg['stamp']:.3f} {msg['width']}x{msg['height']} "
                f"{msg['encoding']} {msg['data']}")
    else:
        text = " ".join(f"{k}={_short(v)}" for k, v in msg.items() if k != "wall_time")
    latency = f" ({entry['latency_ms']:.1f} ms)" if "latency_ms" in entry else ""
    return f"{entry['key']}  {entry['type']}{latency}  {text}"


def _short(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, dict)):
        text = json.dumps(value, default=str)
        return text if len(text) < 120 else text[:117] + "..."
    return str(value)


class RateMeter:
    """Per-key rate and bandwidth over a sliding window, like `ros2 topic hz/bw`, checked against the registry."""

    def __init__(self, window_s: float = 5.0):
        self.window_s = window_s
        self.samples: dict[str, deque] = defaultdict(deque)
        self.malformed: dict[str, int] = defaultdict(int)
        self.first_seen: dict[str, float] = {}
        self.lock = threading.Lock()

    def add(self, key: str, size: int, ok: bool, now: float) -> None:
        with self.lock:
            self.samples[key].append((now, size))
            self.first_seen.setdefault(key, now)
            if not ok:
                self.malformed[key] += 1

    def report(self, now: float) -> list[dict]:
        rows = []
        with self.lock:
            for key in sorted(self.samples):
                q = self.samples[key]
                while q and q[0][0] < now - self.window_s:
                    q.popleft()
                if len(q) >= 2:
                    span = q[-1][0] - q[0][0]
                    hz = (len(q) - 1) / span if span > 0 else 0.0
                else:
                    hz = 0.0
                total = sum(size for _, size in q)
                rows.append({"key": key, "hz": round(hz, 2), "bytes_per_s": round(total / self.window_s, 1),
                             "mean_bytes": round(total / len(q), 1) if q else 0, "malformed": self.malformed[key]})
            watched = {key: now - t >= self.window_s for key, t in self.first_seen.items()}
        self._judge(rows, watched)
        return rows

    def _judge(self, rows: list[dict], watched: dict[str, bool]) -> None:
        """Add each row's registered floor (``floor_hz``, None when nothing can be said) and ``slow``."""
        camera_hz = {keys.robot_of(r["key"]): r["hz"] for r in rows if keys.CAMERA_IMAGE.matches(r["key"])}
        for row in rows:
            topic = keys.topic_for_key(row["key"])
            robot = keys.robot_of(row["key"])
            # Per-robot keys follow their own camera; the sim's (truth, episode) follow the fastest camera.
            frame_hz = camera_hz.get(robot) if robot is not None else max(camera_hz.values(), default=None)
            floor = topic.rate.floor_hz(frame_hz) if topic is not None else None
            # A floor is only judged over a full window holding at least two of its periods.
            if floor is not None and (not watched[row["key"]] or floor * self.window_s < 2):
                floor = None
            row["floor_hz"] = None if floor is None else round(floor, 2)
            row["slow"] = floor is not None and row["hz"] < floor * keys.RATE_TOLERANCE


NOTHING_YET = {"key": "(nothing yet)", "hz": 0, "bytes_per_s": 0, "mean_bytes": 0, "malformed": 0, "floor_hz": None,
               "slow": False}


def rate_line(row: dict) -> str:
    bad = f"  malformed={row['malformed']}" if row["malformed"] else ""
    floor = f"  (registered >= {row['floor_hz']:.2f} Hz)" if row["floor_hz"] is not None else ""
    slow = "  SLOW" if row["slow"] else ""
    return (f"{row['key']:<55} {row['hz']:8.2f} Hz {row['bytes_per_s'] / 1024:10.1f} KiB/s"
            f"  mean {row['mean_bytes']:.0f} B{bad}{floor}{slow}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="duckiefollow tap", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("keyexpr", nargs="?", default=f"{keys.ROOT}/**", help="key expression (default: everything)")
    parser.add_argument("--hz", action="store_true", help="print rate and bandwidth per key instead of messages")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    parser.add_argument("--count", type=int, default=None, help="exit after this many messages")
    parser.add_argument("--duration", type=float, default=None, help="exit after this many seconds")
    parser.add_argument("--window", type=float, default=5.0, help="--hz averaging window, seconds")
    bus.add_bus_args(parser)
    args = parser.parse_args(argv)
    bus.setup_logging("tap")
    meter = RateMeter(args.window)
    printed = 0
    lock = threading.Lock()

    with bus.Node("tap", args) as node:
        def on_sample(sample) -> None:
            nonlocal printed
            key, payload = str(sample.key_expr), sample.payload.to_bytes()
            entry = describe(key, payload)
            if args.hz:
                meter.add(key, len(payload), "malformed" not in entry, time.time())
                return
            with lock:
                if args.count is not None and printed >= args.count:
                    return
                line = json.dumps(entry, default=str) if args.json else one_line(entry)
                print(line, flush=True)
                printed += 1
                if args.count is not None and printed >= args.count:
                    node.stop()

        node.subscribe_raw(args.keyexpr, on_sample)
        started = time.monotonic()
        last_report = started
        while node.ok():
            if args.duration is not None and time.monotonic() - started >= args.duration:
                break
            node.sleep(0.1)
            if args.hz and time.monotonic() - last_report >= 1.0:
                last_report = time.monotonic()
                rows = meter.report(time.time())
                if args.json:
                    print(json.dumps({"t": round(time.time(), 3), "keys": rows}), flush=True)
                else:
                    print(f"--- {time.strftime('%H:%M:%S')} ({args.window:.0f} s window)")
                    for row in rows or [NOTHING_YET]:
                        print(rate_line(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
