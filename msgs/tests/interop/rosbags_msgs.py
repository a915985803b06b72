"""Cross-check ppt-msgs against the independent Python `rosbags` library.

Usage: rosbags_msgs.py MSG_ROOT CDR_DIR
Registers every MSG_ROOT/<pkg>/<Type>.msg in an empty rosbags typestore, then for each
CDR_DIR/<pkg>__<Type>.cdr (written by ppt-msgs) deserializes it with rosbags, serializes it
again and reports whether the bytes are identical, plus rosbags' RIHS01 hash of the type.
Prints one JSON object {ros_type: {"same_bytes": bool, "rihs01": str}}.
"""

import json
import pathlib
import sys

from rosbags.typesys import Stores, get_types_from_msg, get_typestore


def main() -> None:
    msg_root, cdr_dir = map(pathlib.Path, sys.argv[1:3])
    store = get_typestore(Stores.EMPTY)
    types = {}
    for path in sorted(msg_root.glob('*/*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'{path.parent.name}/msg/{path.stem}'))
    store.register(types)
    report = {}
    for path in sorted(cdr_dir.glob('*.cdr')):
        pkg, name = path.stem.split('__')
        ros_type = f'{pkg}/msg/{name}'
        raw = path.read_bytes()
        msg = store.deserialize_cdr(raw, ros_type)
        again = store.serialize_cdr(msg, ros_type)
        report[ros_type] = {'same_bytes': bytes(again) == raw, 'rihs01': store.hash_rihs01(ros_type)}
    json.dump(report, sys.stdout)


if __name__ == '__main__':
    main()
