"""Test peer: dynamic_reconfigure's own client reads a server's configuration (argv[1], e.g. /amcl) and
prints it as one JSON line."""

from __future__ import annotations

import json
import sys

import rospy
from dynamic_reconfigure.client import Client


def main() -> int:
    rospy.init_node("reconfigure_reader", anonymous=True, disable_signals=True)
    client = Client(sys.argv[1], timeout=20.0)
    config = client.get_configuration(timeout=20.0)
    print(json.dumps({key: config[key] for key in config if key != "groups"}), flush=True)
    client.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
