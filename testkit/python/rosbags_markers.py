#!/usr/bin/env python3
"""Read the marker topics of a `ppt run` bag with `rosbags`, as RViz or Foxglove would.

Unlike rosbags_read.py, the messages are decoded with rosbags' own ROS 2 Jazzy definitions of
visualization_msgs (not the definitions stored in the bag), so a field that differs from
upstream fails here. The bag's recorded type hash must equal rosbags' RIHS01 of the type.
Usage: rosbags_markers.py BAG MAX_FRAMES TOPIC... (the first MAX_FRAMES messages of each topic:
rosbags decodes in pure Python, about 30 ms per frame of 200 markers). Prints JSON: {topic: {"frames": [[log_time_ns,
{"first_action": int, "frame_ids": [str], "by_ns_type": {"ns/type": count}, "lifetime_ns":
[int], "finite": bool}]], "rihs01": str (rosbags'), "bag_type_hash": str (the bag's)}}.
"""

import json
import math
import sys
from collections import Counter
from pathlib import Path

from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

MARKER_ARRAY = 'visualization_msgs/msg/MarkerArray'


def points_of(marker):
    yield marker.pose.position
    yield from marker.points


def main() -> int:
    bag, max_frames, topics = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3:]
    store = get_typestore(Stores.ROS2_JAZZY)
    report = {t: {'frames': []} for t in topics}
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        missing = set(topics) - {c.topic for c in conns}
        if missing:
            raise SystemExit(f'topics not in the bag: {sorted(missing)}')
        for c in conns:
            if c.msgtype != MARKER_ARRAY:
                raise SystemExit(f'{c.topic} is {c.msgtype}')
        for conn, stamp, raw in reader.messages(connections=conns):
            if len(report[conn.topic]['frames']) >= max_frames:
                continue
            msg = store.deserialize_cdr(raw, MARKER_ARRAY)
            again = bytes(store.serialize_cdr(msg, MARKER_ARRAY))
            if again != bytes(raw):
                raise SystemExit(f'{conn.topic} @ {stamp}: re-serialized bytes differ')
            kinds = Counter(f'{m.ns}/{m.type}' for m in msg.markers)
            report[conn.topic]['frames'].append([stamp, {
                'first_action': msg.markers[0].action if msg.markers else None,
                'frame_ids': sorted({m.header.frame_id for m in msg.markers}),
                'by_ns_type': dict(kinds),
                'lifetime_ns': sorted({m.lifetime.sec * 10**9 + m.lifetime.nanosec
                                       for m in msg.markers[1:]}),
                'finite': all(math.isfinite(v) for m in msg.markers for p in points_of(m)
                              for v in (p.x, p.y, p.z)),
            }])
        for c in conns:
            report[c.topic]['rihs01'] = store.hash_rihs01(MARKER_ARRAY)
            report[c.topic]['bag_type_hash'] = c.digest
    json.dump(report, sys.stdout)
    return 0


if __name__ == '__main__':
    sys.exit(main())
