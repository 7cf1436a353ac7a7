"""Reads a colonav run's TensorBoard directory with TensorBoard's own
`EventAccumulator` (PyPI `tensorboard`) and prints it as JSON:
`{"scalars": {tag: [[step, value], ...]}, "images": {tag: [[step, width, height], ...]}}`.
"""
import json
import sys

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def main(path: str) -> int:
    acc = EventAccumulator(path, size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    tags = acc.Tags()
    out = {
        "scalars": {t: [[e.step, e.value] for e in acc.Scalars(t)] for t in tags["scalars"]},
        "images": {t: [[e.step, e.width, e.height] for e in acc.Images(t)] for t in tags["images"]},
    }
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
