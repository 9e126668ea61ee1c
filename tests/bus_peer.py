"""A separate process for bus tests: publishes one example of every streamed
message type (and some garbage) on its registered key, a few times over."""

import argparse

from shared import bus, keys, schema
from tests.samples import examples


def main() -> None:
    parser = bus.add_bus_args(argparse.ArgumentParser())
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--garbage", action="store_true", help="also publish malformed payloads on the lane key")
    args = parser.parse_args()
    samples = examples()
    with bus.Node("peer", args) as node:
        pubs = {}
        for topic in keys.TOPICS:
            fmt = {"tracker": "aruco"} if "{tracker}" in topic.pattern else {}
            pubs[topic.name] = (node.publisher(topic, **fmt), samples[topic.type.__name__])
        raw = node.session.declare_publisher(keys.LANE.key(node.robot)) if args.garbage else None
        for _ in range(args.rounds):
            if not node.ok():
                break
            for pub, msg in pubs.values():
                pub.put(msg)
            if raw is not None:
                raw.put(b"\xc1 not msgpack at all")  # 0xc1 is never valid msgpack
                raw.put(schema.encode(schema.Command(linear_mps=0.1, angular_radps=0.0)))  # wrong type for the key
            node.sleep(0.1)
        if raw is not None:
            raw.undeclare()


if __name__ == "__main__":
    main()
