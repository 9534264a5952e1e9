#!/usr/bin/env python3
"""What a rerun recording holds, read back with rerun's own reader (pip install rerun-sdk==0.36.3):
for each entity, its rows, the `time` values they were logged at, the size of each image and the
length of each point or line batch, printed as JSON for `crates/salon-cli/tests/rerun_view.rs`.

    python3 tools/rerun/rrd_summary.py FILE.rrd

Exits 77 when rerun-sdk is not installed (the test skips, except in CI).
"""

import json
import sys

try:
    from rerun.experimental import RrdReader
except ImportError:
    print("rrd_summary: rerun-sdk is not installed (pip install rerun-sdk==0.36.3)", file=sys.stderr)
    sys.exit(77)


def main():
    entities = {}
    for chunk in RrdReader(sys.argv[1]).stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        entry = entities.setdefault(chunk.entity_path, {"rows": 0, "times_s": [], "images": [], "lengths": []})
        entry["rows"] += chunk.num_rows
        if "time" in batch.schema.names:
            entry["times_s"] += [t.total_seconds() for t in batch.column("time").to_pylist()]
        if "Image:format" in batch.schema.names:
            entry["images"] += [[f[0]["width"], f[0]["height"]] for f in batch.column("Image:format").to_pylist()]
        for column in ("Points3D:positions", "LineStrips3D:strips"):
            if column in batch.schema.names:
                entry["lengths"] += [len(v) for v in batch.column(column).to_pylist()]
    print(json.dumps(entities, sort_keys=True))


if __name__ == "__main__":
    main()
