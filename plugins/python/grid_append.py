"""A Python method in 30 lines: every frame's every 4th pixel meshed on its grid and appended to the
map (no triangle across a depth jump past max_jump_m). README, "Benchmark your own method in Python"."""
import numpy as np


class GridAppend:
    def __init__(self, stride_px=4, max_jump_m=0.05):  # the parameters: their defaults give their types
        self.stride, self.max_jump = stride_px, max_jump_m
        self.vertices, self.triangles, self.n = [], [], 0

    def integrate(self, frame):  # frame.depth_m: a read-only view (rows, cols) of the harness's buffer
        K, s = frame.K, self.stride
        z = frame.depth_m[::s, ::s]
        rows, cols = np.mgrid[0:frame.depth_m.shape[0]:s, 0:frame.depth_m.shape[1]:s]
        p_C = np.stack([(cols - K.cx) / K.fx * z, (rows - K.cy) / K.fy * z, z, np.ones_like(z)], -1)
        self.vertices.append((p_C.reshape(-1, 4) @ frame.T_W_C.T)[:, :3].astype(np.float32))
        ok = (z >= K.min_depth_m) & (z <= K.max_depth_m)
        i = np.arange(z.size).reshape(z.shape) + self.n
        a, b, c, d = i[:-1, :-1], i[:-1, 1:], i[1:, :-1], i[1:, 1:]
        quad = ok[:-1, :-1] & ok[:-1, 1:] & ok[1:, :-1] & ok[1:, 1:]
        zq = np.stack([z[:-1, :-1], z[:-1, 1:], z[1:, :-1], z[1:, 1:]])
        quad &= zq.max(0) - zq.min(0) <= self.max_jump
        self.triangles += [np.stack([a[quad], c[quad], b[quad]], 1), np.stack([b[quad], c[quad], d[quad]], 1)]
        self.n += z.size

    def stats(self):
        faces = sum(len(t) for t in self.triangles)
        return {"vertices": self.n, "faces": faces, "map_bytes": 12 * self.n + 12 * faces}

    def mesh(self):
        if not self.vertices:
            return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64)
        return np.concatenate(self.vertices), np.concatenate(self.triangles)
