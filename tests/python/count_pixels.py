"""A Python method that only counts pixels: the Python path's cost (bench/bench_python.cpp) and the
harness's counts of a Python method (tests/python/test_harness.py)."""
import json

import numpy as np


class CountPixels:
    def __init__(self, min_depth_m=0.0, log_path=""):
        self.min_depth_m = min_depth_m
        self.log_path = log_path
        self.valid = 0
        self.frames = 0
        self.log = []

    def integrate(self, frame):
        n = int(np.count_nonzero(frame.depth_m > self.min_depth_m))
        self.valid += n
        self.frames += 1
        if self.log_path:
            self.log.append({"frame": frame.index, "valid": self.valid})
            with open(self.log_path, "w") as f:
                json.dump(self.log, f)
        return {"counters": {"valid_px": n}}

    def stats(self):
        return {"vertices": self.valid, "faces": 0, "voxels": None, "map_bytes": 8 * self.frames}

    def mesh(self):
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32)


class CountOnly:
    """Counts frames and their size only: what remains is the crossing into Python and back."""

    def __init__(self):
        self.px = 0

    def integrate(self, frame):
        self.px += frame.depth_m.size

    def stats(self):
        return {"vertices": self.px}

    def mesh(self):
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32)
