"""Python methods that fail on purpose (tests/python/test_harness.py)."""
import numpy as np


class RaisesAtFrame3:
    def __init__(self, frame=3):
        self.frame = frame

    def integrate(self, frame):
        if frame.index == self.frame:
            raise ValueError("no map for frame %d" % frame.index)

    def stats(self):
        return {"vertices": 0}

    def mesh(self):
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32)


class NoIntegrate:
    def stats(self):
        return {}

    def mesh(self):
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32)


class MeshOfWrongShape:
    def integrate(self, frame):
        pass

    def stats(self):
        return {"vertices": 4, "faces": 1}

    def mesh(self):
        return np.zeros((4, 2), np.float32), np.array([[0, 1, 2]], np.int32)


class MeshOfWrongType:
    def integrate(self, frame):
        pass

    def stats(self):
        return {"vertices": 3, "faces": 1}

    def mesh(self):
        return np.zeros((3, 3), np.float32), np.array([[0.0, 1.0, 2.0]])


class KeepsTheView:
    def __init__(self):
        self.kept = None

    def integrate(self, frame):
        self.kept = frame.depth_m  # not a copy: the harness refuses it

    def stats(self):
        return {}

    def mesh(self):
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32)


class Probe:
    """Reports where frame.depth_m points and whether it is writeable: the view is the harness's buffer."""

    def __init__(self):
        self.address = 0
        self.writeable = 1
        self.owndata = 1
        self.pose_03 = 0.0

    def integrate(self, frame):
        self.address = frame.depth_m.__array_interface__["data"][0]
        self.writeable = int(frame.depth_m.flags.writeable)
        self.owndata = int(frame.depth_m.flags.owndata)
        self.pose_03 = float(frame.T_W_C[0, 3])
        self.shape = frame.depth_m.shape

    def stats(self):
        return {"address": float(self.address), "writeable": self.writeable, "owndata": self.owndata, "pose_03": self.pose_03}

    def mesh(self):
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32)
