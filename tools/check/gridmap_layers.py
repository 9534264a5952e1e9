"""The GridMap layers of two maps.mcap files: every layer of the first must be in the second,
equal on every message; prints the layers the second adds. Exit status 1 when not."""
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def grids(path):
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, _, _, ros in reader.iter_decoded_messages():
            if schema.name.endswith("GridMap"):
                # As bytes, so that two NaNs (cells never seen) compare equal.
                out.append({name: struct.pack(f"<{len(d.data)}f", *d.data) for name, d in zip(ros.layers, ros.data)})
    return out


def main(a_path, b_path):
    a, b = grids(a_path), grids(b_path)
    if len(a) != len(b) or not a:
        print(f"{b_path}: {len(b)} GridMaps, {a_path}: {len(a)}")
        return 1
    for i, (ga, gb) in enumerate(zip(a, b)):
        for name in ga:
            if ga[name] != gb.get(name):
                print(f"{b_path}: layer `{name}` differs in GridMap {i}")
                return 1
    added = [n for n in b[0] if n not in a[0]]
    print(f"{b_path}: {len(a)} GridMaps; layers {list(a[0])} identical; added {added}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
