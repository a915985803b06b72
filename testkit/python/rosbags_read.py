#!/usr/bin/env python3
"""Read a rosbag2 bag with the `rosbags` library as an independent check of `ppt-rosbag`.

The typestore is built ONLY from the message definitions stored inside the bag (each
connection's msgdef), every message is deserialized and re-serialized, and the bytes must be
identical. Usage: rosbags_read.py BAG (a bag directory or a single .mcap file).
Prints JSON: {"topics": {name: {"type": str, "count": int, "messages": [[log_time_ns, data_hex]]}},
"total": int}. Exits non-zero (with a traceback) on any mismatch or read error.
"""

import json
import sys
from pathlib import Path

from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    store = get_typestore(Stores.EMPTY)
    topics: dict[str, dict[str, object]] = {}
    total = 0
    with Reader(Path(sys.argv[1])) as reader:
        types = {}
        for conn in reader.connections:
            if not conn.msgdef.data:
                raise SystemExit(f'connection {conn.topic} carries no message definition')
            types.update(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            topics[conn.topic] = {'type': conn.msgtype, 'count': 0, 'messages': []}
        store.register(types)
        for conn, stamp, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            again = bytes(store.serialize_cdr(msg, conn.msgtype))
            if again != bytes(raw):
                raise SystemExit(
                    f'{conn.topic} @ {stamp}: re-serialized bytes differ: {again.hex()} != {bytes(raw).hex()}'
                )
            entry = topics[conn.topic]
            entry['count'] += 1
            entry['messages'].append([stamp, bytes(raw).hex()])
            total += 1
        if total != reader.message_count:
            raise SystemExit(f'read {total} messages but metadata says {reader.message_count}')
    print(json.dumps({'topics': topics, 'total': total}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
