"""Python methods driven by the harness, end to end (ctest python_methods): a Python mapper on a
tiny suite gives the counts it reported; a method that raises fails its own cell only, with the
exception's type, message and line; bad input (a module that does not import, a class without
integrate, an unknown parameter, a mesh of the wrong shape or type) fails with a message naming the
file, the field and the expected form.

usage: /usr/bin/python3 test_harness.py MABDI_BENCH TESTS_DATA_DIR
"""
import json
import os
import subprocess
import sys
import tempfile
import unittest

BIN, DATA = sys.argv[1], sys.argv[2]
HERE = os.path.dirname(os.path.abspath(__file__))
SCENE = os.path.join(DATA, "tiny_scene.json")


def write_suite(folder, methods, frames=4, name="tiny_python"):
    path = os.path.join(folder, "suite.json")
    with open(path, "w") as f:
        json.dump({"name": name, "methods": methods,
                   "runs": [{"name": "static", "scene": SCENE, "frames": frames, "noise": "none", "seed": 3}]}, f)
    return path


def run(suite, out, *extra, env=None):
    p = subprocess.run([BIN, "run", suite, "--out", out, "--no-render", *extra], capture_output=True, text=True, env=env)
    return p.returncode, p.stdout + p.stderr


def method_of(report, label):
    return report["methods"][label]


class PythonMethods(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.dir = self.tmp.name

    def tearDown(self):
        self.tmp.cleanup()

    def test_counts_it_reported(self):
        log = os.path.join(self.dir, "log.json")
        suite = write_suite(self.dir, {
            "count": {"python": os.path.join(HERE, "count_pixels.py") + ":CountPixels", "log_path": log},
            "tsdf": {"voxel_size_m": 0.04, "extract_every": 2}})
        code, text = run(suite, os.path.join(self.dir, "out"))
        self.assertEqual(code, 0, text)
        with open(os.path.join(self.dir, "out", "static", "report.json")) as f:
            report = json.load(f)
        with open(log) as f:
            logged = json.load(f)
        m = method_of(report, "count")
        self.assertEqual(m["status"], "ok")
        self.assertEqual(len(m["frames"]), 4)
        self.assertEqual([r["vertices"] for r in m["frames"]], [x["valid"] for x in logged])
        self.assertEqual([r["frame"] for r in m["frames"]], [x["frame"] for x in logged])
        # The tiny scene's 64x48 frames see the scene: a count, not zero.
        self.assertGreater(logged[-1]["valid"], 1000)
        for r in m["frames"]:
            self.assertIn("integrate", r["stages_ms"])
            self.assertGreater(r["frame_ms"], 0)
            self.assertEqual(r["map_bytes"], 8 * (r["frame"] + 1))
        # The same suite again: every cell finished with the same key, none runs.
        code, text = run(suite, os.path.join(self.dir, "out"))
        self.assertEqual(code, 0, text)
        self.assertIn("2 skipped", text)
        # The module's file changed: its cell runs again, the TSDF's does not.
        copy = os.path.join(self.dir, "count_copy.py")
        with open(os.path.join(HERE, "count_pixels.py")) as f:
            src = f.read()
        with open(copy, "w") as f:
            f.write(src)
        suite2 = write_suite(self.dir, {
            "count": {"python": "count_copy.py:CountPixels", "log_path": log},
            "tsdf": {"voxel_size_m": 0.04, "extract_every": 2}})
        code, _ = run(suite2, os.path.join(self.dir, "out2"))
        self.assertEqual(code, 0)
        with open(copy, "a") as f:
            f.write("\n# changed\n")
        code, text = run(suite2, os.path.join(self.dir, "out2"))
        self.assertEqual(code, 0, text)
        self.assertIn("1 skipped", text)

    def test_module_form_in_process(self):
        # "module:Class" from PYTHONPATH, run in the harness's own process (--no-isolate): the same counts.
        suite = write_suite(self.dir, {"count": {"python": "count_pixels:CountPixels"}})
        env = dict(os.environ, PYTHONPATH=HERE)
        code, text = run(suite, os.path.join(self.dir, "a"), env=env)
        self.assertEqual(code, 0, text)
        code, text = run(suite, os.path.join(self.dir, "b"), "--no-isolate", env=env)
        self.assertEqual(code, 0, text)
        counts = []
        for out in ("a", "b"):
            with open(os.path.join(self.dir, out, "static", "report.json")) as f:
                counts.append([r["vertices"] for r in method_of(json.load(f), "count")["frames"]])
        self.assertEqual(counts[0], counts[1])
        self.assertEqual(len(counts[0]), 4)
        # Without the module on the path: refused before anything runs, naming it.
        code, text = run(suite, os.path.join(self.dir, "c"), env=dict(os.environ, PYTHONPATH=""))
        self.assertNotEqual(code, 0)
        self.assertIn("module count_pixels: does not import", text)

    def test_raise_fails_its_own_cell(self):
        suite = write_suite(self.dir, {
            "raises": {"python": os.path.join(HERE, "faulty.py") + ":RaisesAtFrame3"},
            "count": {"python": os.path.join(HERE, "count_pixels.py") + ":CountPixels"},
            "tsdf": {"voxel_size_m": 0.04, "extract_every": 2}}, frames=5)
        code, text = run(suite, os.path.join(self.dir, "out"))
        self.assertNotEqual(code, 0, text)
        with open(os.path.join(self.dir, "out", "static", "report.json")) as f:
            report = json.load(f)
        bad = method_of(report, "raises")
        self.assertEqual(bad["status"], "failed")
        self.assertIn("frame 3", bad["error"])
        self.assertIn("ValueError: no map for frame 3", bad["error"])
        self.assertIn("faulty.py:11 in integrate", bad["error"])
        self.assertEqual(len(bad["frames"]), 3)
        for label in ("count", "tsdf"):
            self.assertEqual(method_of(report, label)["status"], "ok", label)

    def expect_refused(self, methods, *needles):
        suite = write_suite(self.dir, methods)
        out = os.path.join(self.dir, "out")
        code, text = run(suite, out)
        self.assertNotEqual(code, 0, text)
        for n in needles:
            self.assertIn(n, text)
        self.assertFalse(os.path.exists(os.path.join(out, "summary.json")), "no results for a suite refused")
        return text

    def test_module_that_does_not_import(self):
        self.expect_refused({"x": {"python": os.path.join(HERE, "does_not_import.py") + ":Never"}},
                            "suite.json", "methods.python", "does_not_import.py", "does not import",
                            "ModuleNotFoundError", "does_not_import.py:2", "expected a Python module")

    def test_class_without_integrate(self):
        self.expect_refused({"x": {"python": os.path.join(HERE, "faulty.py") + ":NoIntegrate"}},
                            "suite.json", "faulty.py", "class NoIntegrate has no integrate()", "expected a class with integrate(frame)")

    def test_no_such_class_or_file(self):
        self.expect_refused({"x": {"python": os.path.join(HERE, "faulty.py") + ":Nope"}}, "faulty.py", "no class Nope")
        self.expect_refused({"x": {"python": "missing_file.py:Nope"}}, "suite.json", "methods.x.python", "missing_file.py",
                            "no such file")
        self.expect_refused({"x": {"python": "no_colon"}}, "methods.x.python", "FILE.py:Class")

    def test_unknown_parameter(self):
        self.expect_refused({"x": {"python": os.path.join(HERE, "count_pixels.py") + ":CountPixels", "bogus": 1}},
                            "suite.json", "count_pixels.py:CountPixels", "bogus", "an unknown parameter",
                            "one of: min_depth_m, log_path")
        self.expect_refused({"x": {"python": os.path.join(HERE, "count_pixels.py") + ":CountPixels", "min_depth_m": "far"}},
                            "suite.json", "min_depth_m", "a finite number")

    def test_mesh_of_wrong_shape_or_type(self):
        suite = write_suite(self.dir, {
            "shape": {"python": os.path.join(HERE, "faulty.py") + ":MeshOfWrongShape"},
            "dtype": {"python": os.path.join(HERE, "faulty.py") + ":MeshOfWrongType"},
            "keeps": {"python": os.path.join(HERE, "faulty.py") + ":KeepsTheView"},
            "tsdf": {"voxel_size_m": 0.04, "extract_every": 2}})
        code, text = run(suite, os.path.join(self.dir, "out"))
        self.assertNotEqual(code, 0, text)
        with open(os.path.join(self.dir, "out", "static", "report.json")) as f:
            report = json.load(f)
        shape = method_of(report, "shape")
        self.assertEqual(shape["status"], "failed")
        self.assertIn("faulty.py", shape["error"])
        self.assertIn("mesh(): vertices (item 0) is a numpy array of dtype float32 and shape (4, 2)", shape["error"])
        self.assertIn("expected a tuple (vertices, triangles)", shape["error"])
        dtype = method_of(report, "dtype")
        self.assertEqual(dtype["status"], "failed")
        self.assertIn("mesh(): triangles (item 1) is a numpy array of dtype float64", dtype["error"])
        keeps = method_of(report, "keeps")
        self.assertEqual(keeps["status"], "failed")
        self.assertIn("kept a reference to frame.depth_m", keeps["error"])
        self.assertEqual(method_of(report, "tsdf")["status"], "ok")


if __name__ == "__main__":
    unittest.main(argv=sys.argv[:1], verbosity=2)
