"""Test peer: amcl's and move_base's dynamic_reconfigure servers (dynamic_reconfigure's own Server, with
the parameters of their .cfg files), or, with argv[1] == "hang", a /amcl/set_parameters service that
takes each call and never answers (until a line "release" on stdin).

Prints {"ready": true}, then {"node": ..., "config": {...}} for each configuration a server takes.
"""

from __future__ import annotations

import json
import sys
import threading
from typing import Any

import rospy
from dynamic_reconfigure.server import Server
from dynamic_reconfigure.srv import Reconfigure

from pnav.ros.ros1.reconfigure import AMCL_PARAMETERS, MOVE_BASE_PARAMETERS, config_type

EMIT_LOCK = threading.Lock()


def emit(record: object) -> None:
    """One whole line per record (the servers' callbacks run on threads of their own)."""
    with EMIT_LOCK:
        sys.stdout.write(json.dumps(record) + "\n")
        sys.stdout.flush()


def main() -> int:
    mode = sys.argv[1] if len(sys.argv) > 1 else "serve"
    rospy.init_node("navigation_peer", disable_signals=True)
    released = threading.Event()
    keep: list[Any] = []
    if mode == "hang":

        def never(_request: Any) -> Any:
            emit({"hung_call": True})
            released.wait()
            raise rospy.ServiceException("released")

        keep.append(rospy.Service("/amcl/set_parameters", Reconfigure, never))
    else:
        for node, parameters in (("/amcl", AMCL_PARAMETERS), ("/move_base", MOVE_BASE_PARAMETERS)):

            def taken(config: Any, level: int, node: str = node) -> Any:
                values = {key: config[key] for key in config if key != "groups"}
                emit({"node": node, "config": values})
                return config

            keep.append(Server(config_type(parameters), taken, namespace=node))
    emit({"ready": True})
    for line in sys.stdin:
        if line.strip() == "release":
            released.set()
    released.set()
    return 0


if __name__ == "__main__":
    sys.exit(main())
