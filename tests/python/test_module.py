"""The Python module (ctest python_module, PYTHONPATH=build/python, Debian's python3): a plane
rendered by the simulator, integrated into the built-in TSDF through the module; its mesh lies on
the plane. Also: depth and mesh arrays are views (no copy), and bad input raises naming the field."""
import math
import os
import tempfile
import unittest

import numpy as np

import mabdi_bench as mb

# A wall whose front face is the plane z = 2 m, seen head-on from the origin.
WALL_Z_M = 2.0
SCENE = {
    "name": "plane",
    "objects": [{"name": "wall", "box": {"size_m": [6, 6, 0.1], "center_m": [0, 0, WALL_Z_M + 0.05]}}],
    "sensor": {"width_px": 80, "height_px": 60, "vfov_deg": 60, "min_depth_m": 0.5, "max_depth_m": 4.0},
    "trajectory": {"type": "static", "eye_m": [0, 0, 0], "look_at_m": [0, 0, 1]},
    "frames": 4,
}


def pose(x_m, y_m):
    T = np.eye(4)
    T[0, 3], T[1, 3] = x_m, y_m
    return T


class Module(unittest.TestCase):
    def test_plane_through_the_tsdf(self):
        sim = mb.Simulator(SCENE, noise="none")
        tsdf = mb.Mapper("tsdf", {"voxel_size_m": 0.02, "truncation_vox": 4})
        for k, (x, y) in enumerate([(0, 0), (0.1, 0), (0, 0.1), (-0.1, -0.1)]):
            frame = sim.render(pose(x, y), k)
            # Head-on, every pixel sees the wall at z = 2 m (depth is along the optical axis).
            self.assertEqual(frame.valid_px, 80 * 60)
            self.assertTrue(np.allclose(frame.depth_m, WALL_Z_M, atol=1e-4))
            result = tsdf.integrate(frame)
            self.assertIn("integrate", result["stages_ms"])
        tsdf.finish()
        V, F = tsdf.mesh()
        self.assertEqual(V.dtype, np.float32)
        self.assertEqual(V.shape[1], 3)
        self.assertGreater(len(F), 1000)
        self.assertLess(int(F.max()), len(V))
        # The seen part of the plane: at z = 2 m, +-2 tan(30 deg) = 1.155 m high (the 60-degree
        # field) and the camera's 0.1 m moves; a voxel's margin at the edges.
        half_h = WALL_Z_M * math.tan(math.radians(30))
        self.assertGreater(float(V[:, 1].max()), half_h - 0.02)
        self.assertLess(float(V[:, 1].max()), half_h + 0.1 + 0.04)
        # Marching cubes on an exact plane: inside the seen part, every vertex on it to 1e-4 m (the
        # border rows, where a voxel's neighbours are unseen, may lie up to half a truncation off).
        inner = (np.abs(V[:, 0]) < np.abs(V[:, 0]).max() - 0.1) & (np.abs(V[:, 1]) < np.abs(V[:, 1]).max() - 0.1)
        self.assertGreater(int(inner.sum()), len(V) // 2)
        self.assertLess(float(np.max(np.abs(V[inner, 2] - WALL_Z_M))), 1e-4)
        self.assertLess(float(np.max(np.abs(V[:, 2] - WALL_Z_M))), 0.04)
        stats = tsdf.stats()
        self.assertEqual(stats["faces"], len(F))
        self.assertGreater(stats["voxels"], 0)
        # The mesh arrays are views of the extracted mesh, not copies.
        self.assertFalse(V.flags.owndata)
        self.assertFalse(F.flags.owndata)

    def test_depth_is_a_read_only_view(self):
        frame = mb.Simulator(SCENE).frame(0)
        d = frame.depth_m
        self.assertFalse(d.flags.writeable)
        self.assertFalse(d.flags.owndata)
        self.assertTrue(np.shares_memory(d, frame.depth_m))
        with self.assertRaises(ValueError):
            d[0, 0] = 1.0

    def test_own_frames_into_every_mapper(self):
        K = mb.Intrinsics(width_px=80, height_px=60, fx=52.0, fy=52.0, cx=39.5, cy=29.5, min_depth_m=0.5, max_depth_m=4.0)
        depth = np.full((60, 80), 1.5, np.float32)
        for name in ("mabdi", "append", "tsdf"):
            m = mb.Mapper(name)
            m.integrate(depth, K, np.eye(4))
            m.finish()
            V, F = m.mesh()
            self.assertGreater(len(F), 0, name)
            self.assertTrue(np.allclose(V[:, 2], 1.5, atol=0.02), name)
        self.assertEqual(mb.Mapper("append").params, mb.default_params("append"))

    def test_bad_input_names_the_field(self):
        with self.assertRaises(ValueError) as e:
            mb.Mapper("tsdf", {"voxel_size_mm": 1})
        self.assertIn("voxel_size_mm", str(e.exception))
        with self.assertRaises(ValueError) as e:
            mb.Mapper("no_such_method")
        self.assertIn("one of: mabdi, append, tsdf", str(e.exception))
        K = mb.Intrinsics(width_px=80, height_px=60)
        with self.assertRaises(ValueError) as e:
            mb.Mapper("tsdf").integrate(np.zeros((10, 10), np.float32), K, np.eye(4))
        self.assertIn("depth_m", str(e.exception))
        self.assertIn("(60, 80)", str(e.exception))

    def test_a_suite_run_and_its_reports_read(self):
        self.assertIn("thesis", mb.builtin_suites())
        suite = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data", "tiny_suite.json")
        with tempfile.TemporaryDirectory() as out:
            r = mb.run_suite(suite, out, ["--runs", "static", "--methods", "append,tsdf", "--no-render", "--no-plots"])
            self.assertEqual(r["exit_code"], 0, r["stderr"])
            self.assertIsNone(r["index_html"])  # --no-plots: no page
            summary = mb.read_report(out)
            self.assertEqual(summary["cells"]["total"], 2)
            report = mb.read_report(os.path.join(out, "static"))
            append = report["methods"]["append"]
            self.assertEqual(append["status"], "ok")
            self.assertEqual(len(append["frames"]), 4)
            # Append keeps every frame's pixel grid: its faces only grow.
            faces = [f["faces"] for f in append["frames"]]
            self.assertEqual(faces, sorted(faces))
            self.assertEqual(summary["runs"][0]["methods"]["append"]["faces"], faces[-1])


if __name__ == "__main__":
    unittest.main(verbosity=2)
