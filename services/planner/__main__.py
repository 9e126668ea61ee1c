"""`python -m services.planner [--policy prefer=aruco,dolo | fuse] [--params F] [--set k=v]`."""

from __future__ import annotations

import argparse
import sys

from services.planner import params as planner_params
from services.planner.node import main
from services.planner.trackers import Policy
from shared.bus import add_bus_args, setup_logging
from shared.params import ParamError, add_param_args


def cli(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.planner", description=__doc__)
    parser.add_argument("--policy", default=None,
                        help="tracker policy: prefer=NAME[,NAME...] (first fresh one wins) or fuse "
                             "(default: trackers.policy in defaults.yaml)")
    parser.add_argument("--verbose", action="store_true")
    add_param_args(parser)
    add_bus_args(parser)
    args = parser.parse_args(argv)
    log = setup_logging("planner", args.verbose)
    try:
        params = planner_params.load(args.params, args.set)
        Policy.parse(args.policy or params.trackers.policy)
    except (ParamError, ValueError) as err:
        log.error("%s", err)
        return 2
    return main(args, params)


if __name__ == "__main__":
    sys.exit(cli())
