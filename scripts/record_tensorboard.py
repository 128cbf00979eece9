"""What TensorBoard's own reader makes of the event files in a folder, as JSON on stdout.

Hand-run by scripts/record-tensorboard.sh in a throwaway venv with tensorboard 2.20.0.
For each event file: every record's offset, length and both masked CRC-32Cs as
TensorBoard computes them; then every scalar that EventAccumulator loads from the
folder (no sampling: size_guidance 0), by tag, as [step, value] in the order it
yields them.
"""
import json
import os
import struct
import sys

import tensorboard
from tensorboard.backend.event_processing import event_accumulator
from tensorboard.compat.tensorflow_stub.pywrap_tensorflow import masked_crc32c


def records(path):
    out = []
    with open(path, "rb") as f:
        data = f.read()
    at = 0
    while at < len(data):
        header = data[at : at + 8]
        (length,) = struct.unpack("<Q", header)
        (length_crc,) = struct.unpack("<I", data[at + 8 : at + 12])
        payload = data[at + 12 : at + 12 + length]
        (data_crc,) = struct.unpack("<I", data[at + 12 + length : at + 16 + length])
        assert masked_crc32c(header) == length_crc, (path, at, "length crc")
        assert masked_crc32c(payload) == data_crc, (path, at, "data crc")
        out.append(
            {"offset": at, "length": length, "length_crc": length_crc, "data_crc": data_crc}
        )
        at += 16 + length
    return out


def main(folder):
    files = sorted(n for n in os.listdir(folder) if "tfevents" in n)
    acc = event_accumulator.EventAccumulator(
        folder, size_guidance={event_accumulator.SCALARS: 0}
    )
    acc.Reload()
    scalars = {
        tag: [[e.step, e.value] for e in acc.Scalars(tag)] for tag in sorted(acc.Tags()["scalars"])
    }
    json.dump(
        {
            "tensorboard": tensorboard.__version__,
            "files": [
                {"name": n, "records": records(os.path.join(folder, n))} for n in files
            ],
            "scalars": scalars,
        },
        sys.stdout,
        indent=1,
    )
    sys.stdout.write("\n")


if __name__ == "__main__":
    main(sys.argv[1])
