"""Open3D's TSDF (Open3D 0.16, Debian's python3-open3d) as a mabdi-bench method: the VoxelBlockGrid
of open3d.t.geometry (Dong et al. 2021, "ASH"), KinectFusion-style fusion into 8^3-voxel blocks in
a hash map, meshed by marching cubes. Its defaults are the built-in TSDF's (baselines/tsdf_mapper.hpp):
1 cm voxels, a truncation of 4 voxels, the sensor's range. Suites: "python": "open3d_tsdf.py:Open3dTsdf"
(scenes/suites/peers.json)."""
import time

import numpy as np
import open3d as o3d
import open3d.core as o3c


class Open3dTsdf:
    def __init__(self, voxel_size_m=0.01, truncation_vox=4.0, block_resolution=8, block_count=1000,
                 weight_threshold=1.0, device="CPU:0"):
        if voxel_size_m <= 0 or truncation_vox <= 0 or block_resolution <= 0 or block_count <= 0:
            raise ValueError("voxel_size_m, truncation_vox, block_resolution and block_count must be > 0 (block_count: the "
                             "hash map's initial capacity in blocks; it grows as needed)")
        self.p = dict(voxel_size_m=voxel_size_m, truncation_vox=truncation_vox, block_resolution=block_resolution,
                      block_count=block_count, weight_threshold=weight_threshold, device=device)
        self.device = o3c.Device(device)
        self.reset()

    def reset(self):
        p = self.p
        self.vbg = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight"), attr_dtypes=(o3c.float32, o3c.float32), attr_channels=((1), (1)),
            voxel_size=p["voxel_size_m"], block_resolution=p["block_resolution"], block_count=p["block_count"],
            device=self.device)
        self.last_mesh = None

    def integrate(self, frame):
        K = frame.K
        t0 = time.perf_counter()
        # The sensor's range, as the built-ins read it: depth outside [min, max] is no measurement.
        depth = np.where((frame.depth_m >= K.min_depth_m) & (frame.depth_m <= K.max_depth_m), frame.depth_m, 0).astype(np.float32)
        depth_o3d = o3d.t.geometry.Image(o3c.Tensor(depth, device=self.device))
        intrinsic = o3c.Tensor([[K.fx, 0, K.cx], [0, K.fy, K.cy], [0, 0, 1]], o3c.float64)
        extrinsic = o3c.Tensor(np.linalg.inv(frame.T_W_C), o3c.float64)  # world to camera
        t1 = time.perf_counter()
        blocks = self.vbg.compute_unique_block_coordinates(depth_o3d, intrinsic, extrinsic, 1.0, K.max_depth_m,
                                                           self.p["truncation_vox"])
        t2 = time.perf_counter()
        self.vbg.integrate(blocks, depth_o3d, intrinsic, extrinsic, 1.0, K.max_depth_m, self.p["truncation_vox"])
        t3 = time.perf_counter()
        self.last_mesh = None
        return {"stages_ms": {"prepare": 1e3 * (t1 - t0), "allocate": 1e3 * (t2 - t1), "integrate": 1e3 * (t3 - t2)},
                "counters": {"blocks_touched": int(blocks.shape[0])}}

    def _blocks(self):
        return int(self.vbg.hashmap().size())

    def stats(self):
        n = self._blocks()
        voxels = n * self.p["block_resolution"] ** 3
        # tsdf and weight, float32 each, per voxel of an active block; the hash map's keys (3 int32) per
        # block. The hash map grows from block_count blocks as needed: allocated_bytes is its capacity's.
        per_block = self.p["block_resolution"] ** 3 * 8 + 12
        s = {"vertices": None, "faces": None, "voxels": voxels, "map_bytes": n * per_block,
             "allocated_bytes": int(self.vbg.hashmap().capacity()) * per_block}
        if self.last_mesh is not None:
            s["vertices"], s["faces"] = len(self.last_mesh[0]), len(self.last_mesh[1])
        return s

    def finish(self):
        self.mesh()

    def mesh(self):
        if self.last_mesh is None:
            m = self.vbg.extract_triangle_mesh(weight_threshold=self.p["weight_threshold"])
            V = m.vertex.positions.cpu().numpy().astype(np.float32) if "positions" in m.vertex else np.zeros((0, 3), np.float32)
            F = m.triangle.indices.cpu().numpy() if "indices" in m.triangle else np.zeros((0, 3), np.int32)
            self.last_mesh = (V, F)
        return self.last_mesh
