#!/usr/bin/env python3
"""Write a small rosbag2 (MCAP storage, metadata version 9) bag with the `rosbags` library.

Used by the `ppt-rosbag` interop tests: the Rust reader must read back exactly the messages this
script reports. Usage: rosbags_write.py OUT_DIR  (OUT_DIR must not exist yet).
Prints JSON: {"topics": {name: {"type": str, "messages": [[log_time_ns, data_hex], ...]}},
"strings": [...], "points": [[x, y, z], ...], "total": int}.
"""

import json
import sys
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

STRING = 'std_msgs/msg/String'
POINT = 'geometry_msgs/msg/Point'


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    out = Path(sys.argv[1])
    store = get_typestore(Stores.ROS2_JAZZY)
    string_cls = store.types[STRING]
    point_cls = store.types[POINT]
    strings = ['hello', 'rosbag2 from python', '', 'ünïcödé']
    points = [[1.0, -2.5, 3.25], [0.0, 0.0, 0.0], [1e9, -1e-9, 42.0]]
    topics: dict[str, dict[str, object]] = {
        '/chatter': {'type': STRING, 'messages': []},
        '/points': {'type': POINT, 'messages': []},
    }
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        chatter = writer.add_connection('/chatter', STRING, typestore=store)
        pts = writer.add_connection('/points', POINT, typestore=store)
        t0 = 1_700_000_000_000_000_000
        for i, text in enumerate(strings):
            stamp = t0 + i * 100_000_000
            raw = bytes(store.serialize_cdr(string_cls(data=text), STRING))
            writer.write(chatter, stamp, raw)
            topics['/chatter']['messages'].append([stamp, raw.hex()])
        for i, (x, y, z) in enumerate(points):
            stamp = t0 + 50_000_000 + i * 100_000_000
            raw = bytes(store.serialize_cdr(point_cls(x=x, y=y, z=z), POINT))
            writer.write(pts, stamp, raw)
            topics['/points']['messages'].append([stamp, raw.hex()])
    total = sum(len(t['messages']) for t in topics.values())
    print(json.dumps({'topics': topics, 'strings': strings, 'points': points, 'total': total}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
