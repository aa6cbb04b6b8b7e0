"""RoboCasa's two layouts, built with the real robosuite, replayed through every stage.

The demos come from samples/robocasa/make_robocasa_demos.py (ctest's samples/robocasa_demos
fixture): robosuite 1.5.2 composes a Panda and a GR1 with Fourier hands on robosuite's own table
with objects named as RoboCasa names them, scripted demos are recorded, and each task is written
as a RoboCasa v0.2 HDF5 file and as a RoboCasa365 folder (LeRobot v2.1: parquet, h264 mp4,
extras/ with ep_meta.json, model.xml.gz and states.npz). The truth files hold robosuite's own
instance segmentation of `obj` and the distance of the Fourier hand's thumb and index sites.

Runs in the project environment (.venv): h5py, numpy, pyarrow, safetensors.
Run: GIFTPREP_BINARY_DIR=build GIFTPREP_ROBOCASA_DEMOS=build/robocasa-demos \
     .venv/bin/python -m unittest discover -s tests/python -p test_robocasa.py -v
"""

from __future__ import annotations

import gzip
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import unittest
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pyarrow.parquet as pq
from safetensors.numpy import load_file

from giftprep_run import iou, run
from giftprep_run import robosuite_assets as shared_robosuite_assets

SOURCE_DIR = pathlib.Path(os.environ.get("GIFTPREP_SOURCE_DIR", pathlib.Path(__file__).parents[2]))
BINARY_DIR = pathlib.Path(os.environ.get("GIFTPREP_BINARY_DIR", SOURCE_DIR / "build"))
GIFTPREP = (BINARY_DIR / "giftprep").resolve()
DEMOS = pathlib.Path(os.environ.get("GIFTPREP_ROBOCASA_DEMOS", BINARY_DIR / "robocasa-demos")).resolve()
CAMERAS = ["robot0_agentview_left", "robot0_agentview_right", "robot0_eye_in_hand"]
DATE = "20261225"
MIN_IOU = 0.99
# The Fourier hand's thumb-distal and index-intermediate sites sit at those links' origins:
# about 0.12 m apart when the hand is open, under 0.05 m when it is closed.
HAND_CLOSED_BELOW_M = 0.07
HAND_OPEN_ABOVE_M = 0.09


def robosuite_assets() -> pathlib.Path:
    return shared_robosuite_assets(sys.prefix, "tools/bootstrap puts robosuite in the project "
                                   "environment")


def workspace_yaml(sources: str, cameras=CAMERAS) -> str:
    return ("version: 1\noutput_dir: out\nsources:\n" + sources +
            f"replay:\n  cameras: [{', '.join(cameras)}]\n  width: 128\n  height: 128\n"
            "affordance:\n  slots: 5\n  closure:\n"
            f"    hand_closed_below: {HAND_CLOSED_BELOW_M}\n"
            f"    hand_open_above: {HAND_OPEN_ABOVE_M}\n"
            f"teacher_features:\n  views: [{CAMERAS[0]}, {CAMERAS[2]}]\n")


def lerobot_source(name: str, path) -> str:
    return (f"  - name: {name}\n    kind: robocasa_lerobot\n    path: {path}\n"
            f"    asset_roots: [{robosuite_assets()}]\n")


class RoboCasaTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.summary = json.loads((DEMOS / "summary.json").read_text())
        cls.tasks = sorted(cls.summary["tasks"])
        cls.tmp = pathlib.Path(tempfile.mkdtemp(prefix="giftprep-robocasa-"))
        cls.world = cls.tmp / "world"
        cls.world.mkdir()
        sources = (f"  - name: rc_hdf5\n    kind: sim_hdf5\n    path: {DEMOS / 'hdf5'}\n"
                   f"    asset_roots: [{robosuite_assets()}]\n" +
                   # A trailing slash, as shells complete folder names.
                   lerobot_source("rc365", f"{DEMOS / 'lerobot'}/"))
        (cls.world / "giftprep.yaml").write_text(workspace_yaml(sources))
        cls.make = run([GIFTPREP, "-w", cls.world, "make", "-k"])
        cls.out = cls.world / "out"

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    # -- helpers ---------------------------------------------------------------------------------

    def episodes(self):
        """(task, demo number from 1, episode id) of every episode, both layouts."""
        for task in self.tasks:
            for i in range(self.summary["tasks"][task]["demos"]):
                yield task, i + 1, f"rc_hdf5/{task}/demo_{i + 1}"
                yield task, i + 1, f"rc365/{task}/{DATE}/episode_{i:06d}"

    def episode(self, episode_id):
        folder = self.out / "replay" / episode_id
        doc = json.loads((folder / "episode.json").read_text())
        return doc, load_file(str(folder / "frames.safetensors"))

    def truth(self, task):
        return np.load(DEMOS / "truth" / f"{task}.npz", allow_pickle=False)

    def dataset(self, task) -> pathlib.Path:
        return DEMOS / "lerobot" / task / DATE / "lerobot"

    # -- the inputs ------------------------------------------------------------------------------

    def test_generated_files_are_robocasas_layouts(self):
        recorder = "/home/recorder/"
        for task in self.tasks:
            with self.subTest(task=task):
                with h5py.File(DEMOS / "hdf5" / f"{task}.hdf5", "r") as f:
                    data = f["data"]
                    for key in ("env_args", "total", "robocasa_version", "mujoco_version"):
                        self.assertIn(key, data.attrs)
                    demo = data["demo_1"]
                    self.assertIn(recorder, demo.attrs["model_file"])
                    meta = json.loads(demo.attrs["ep_meta"])
                    # The world cameras stand elsewhere in model_file than cam_configs puts them:
                    # replay gets the recorded views only by placing the configs.
                    cam = ET.fromstring(demo.attrs["model_file"]).find(
                        ".//camera[@name='robot0_agentview_left']")
                    recorded = np.array([float(v) for v in cam.get("pos").split()])
                    wanted = np.array(meta["cam_configs"]["robot0_agentview_left"]["pos"])
                    self.assertGreater(np.linalg.norm(recorded - wanted), 0.3)
                    for key in ("object_cfgs", "fixtures", "lang", "fixture_refs", "cam_configs"):
                        self.assertIn(key, meta)
                    self.assertEqual(demo["states"].shape[0], demo["actions"].shape[0])
                root = self.dataset(task)
                info = json.loads((root / "meta" / "info.json").read_text())
                self.assertEqual(info["codebase_version"], "v2.1")
                table = pq.read_table(root / "data" / "chunk-000" / "episode_000000.parquet")
                self.assertIn("action", table.column_names)
                for cam in CAMERAS:
                    self.assertTrue((root / "videos" / "chunk-000" / f"observation.images.{cam}" /
                                     "episode_000000.mp4").is_file())
                extras = root / "extras" / "episode_000000"
                self.assertTrue(gzip.decompress((extras / "model.xml.gz").read_bytes())
                                .startswith(b"<?xml"))
                self.assertEqual(list(np.load(extras / "states.npz").files), ["states"])
        gr1 = self.summary["tasks"]["PickPlaceTableToPlateGR1"]
        self.assertIn("{obj_lang}", gr1["lang"])
        self.assertEqual(set(gr1["hands"]), {"right", "left"})

    # -- replay and the stages -------------------------------------------------------------------

    def test_both_layouts_go_through_every_stage(self):
        index = json.loads((self.out / "cache" / "index.json").read_text())
        cached = {e["episode_id"] for e in index["episodes"]}
        layouts = set()
        for task, _, episode_id in self.episodes():
            with self.subTest(episode=episode_id):
                doc, _ = self.episode(episode_id)
                layouts.add(doc["source"]["layout"])
                self.assertEqual(doc["instruction"],
                                 "pick the cube from the table and place it on the plate")
                self.assertEqual(doc.get("model", {}).get("dropped_geoms", []), [])
                self.assertEqual([c["name"] for c in doc["cameras"]], CAMERAS)
                for stage, name in (("goal_masks", "goal_masks.safetensors"),
                                    ("affordance", "affordance.safetensors"),
                                    ("teacher_features", "features.safetensors")):
                    self.assertTrue((self.out / stage / episode_id / name).is_file(), stage)
                self.assertIn(episode_id, cached)
        self.assertEqual(layouts, {"robocasa", "robocasa_lerobot"})

    def test_entities_follow_ep_meta(self):
        doc, _ = self.episode(f"rc365/{self.tasks[0]}/{DATE}/episode_000000")
        scene = [(e["name"], e["relevant"]) for e in doc["entities"] if e["kind"] != "end_effector"]
        self.assertEqual(scene, [("obj", True), ("obj_container", True), ("table", True),
                                 ("distr_table", False)])
        self.assertEqual(doc["entities"][0]["pose_body"], "obj_main")

    def test_stored_images_find_offset_zero(self):
        """RoboCasa renders frame t from states[t]. The HDF5 images are lossless, the mp4s not."""
        for _, _, episode_id in self.episodes():
            doc, _ = self.episode(episode_id)
            lossy = episode_id.startswith("rc365/")
            for cam in doc["cameras"]:
                with self.subTest(episode=episode_id, camera=cam["name"]):
                    check = cam["image_check"]
                    self.assertEqual(check["frame_offset"], 0, check)
                    self.assertLess(check["mean_psnr_db_other_offset"], check["mean_psnr_db"])
                    if lossy:
                        self.assertGreaterEqual(check["min_psnr_db"], 30.0, check)
                        self.assertLess(check["mean_psnr_db"], 60.0, check)  # h264 is lossy
                        self.assertTrue(check["stored_key"].startswith("observation.images."))
                    else:
                        self.assertGreaterEqual(check["min_psnr_db"], 60.0, check)

    def test_goal_masks_of_obj_equal_robosuites_segmentation(self):
        worst, compared, seen = 1.0, 0, 0
        for task, demo, episode_id in self.episodes():
            doc, frames = self.episode(episode_id)
            truth = self.truth(task)
            rows = list(truth[f"demo_{demo}/frames"])
            frame_index = list(frames["frame_index"])
            kept = [t for t, row in enumerate(frame_index) if row in rows]
            at = [rows.index(frame_index[t]) for t in kept]
            self.assertGreater(len(kept), 10)
            obj = next(e for e in doc["entities"] if e["name"] == "obj")
            views = load_file(str(self.out / "replay" / episode_id / "views.safetensors"))
            masks = load_file(str(self.out / "goal_masks" / episode_id / "goal_masks.safetensors"))
            for cam in CAMERAS:
                want = truth[f"demo_{demo}/mask_{cam}"][at]
                got = views[f"{cam}/instance"][kept] == obj["instance_id"]
                # The goal mask covers every relevant entity: obj's pixels are all in it.
                goal = masks[f"{cam}/full"][kept].astype(bool)
                with self.subTest(episode=episode_id, camera=cam):
                    score = iou(got, want)
                    worst, compared, seen = min(worst, score), compared + 1, seen + int(want.sum())
                    self.assertGreaterEqual(score, MIN_IOU)
                    self.assertFalse(np.any(want & ~goal))
        self.assertGreater(seen, 0)
        print(f"\nIoU of obj against robosuite's segmentation: worst {worst:.4f} over {compared} "
              f"(episode, camera) mask stacks")

    def test_the_anchor_is_the_target_object(self):
        checked = 0
        for _, _, episode_id in self.episodes():
            doc = json.loads((self.out / "affordance" / episode_id / "affordance.json").read_text())
            with self.subTest(episode=episode_id):
                self.assertEqual(doc["anchor"]["entity"], "obj", doc["anchor"])
                self.assertNotIn("none", doc["anchor"]["from"], doc["anchor"])
            checked += 1
        self.assertGreater(checked, 0)

    def test_gr1_hands_are_dexterous_and_closure_follows_the_hand(self):
        task = "PickPlaceTableToPlateGR1"
        truth = self.truth(task)
        for demo in range(1, self.summary["tasks"][task]["demos"] + 1):
            for episode_id in (f"rc_hdf5/{task}/demo_{demo}",
                               f"rc365/{task}/{DATE}/episode_{demo - 1:06d}"):
                with self.subTest(episode=episode_id):
                    doc, frames = self.episode(episode_id)
                    hands = {a["arm"]: a for a in doc["end_effectors"]}
                    self.assertEqual(set(hands), {"right", "left"})
                    for arm, side in (("right", "R"), ("left", "L")):
                        self.assertEqual(hands[arm]["gripper"], "dexterous")
                        self.assertEqual(hands[arm]["thumb_site"],
                                         f"gripper0_{arm}_site_{side}_thumb_distal_link")
                    order = [hands["right"]["entity_index"], hands["left"]["entity_index"]]
                    order = [sorted(order).index(i) for i in order]
                    rows = frames["frame_index"]
                    distance = frames["fingertip_distance"]
                    for a, arm in zip(order, ("right", "left")):
                        np.testing.assert_allclose(distance[:, a],
                                                   truth[f"demo_{demo}/{arm}_thumb_index_site"][rows],
                                                   atol=1e-5)
                    aff = load_file(str(self.out / "affordance" / episode_id /
                                        "affordance.safetensors"))
                    self.assertEqual(aff["tokens"].shape[1:], (5, 20))  # K = 5
                    closed = aff["closure_binary"]
                    right, left = closed[:, order[0]], closed[:, order[1]]
                    d = distance[:, order[0]]
                    # Closed where the hand is clearly closed, open where clearly open, and it
                    # opens again at the end; the idle left hand never closes.
                    self.assertTrue(np.all(right[d < HAND_CLOSED_BELOW_M - 0.005] == 1))
                    self.assertTrue(np.all(right[d > HAND_OPEN_ABOVE_M + 0.005] == 0))
                    self.assertGreater(right.sum(), 3)
                    self.assertEqual(right[-1], 0)
                    self.assertEqual(left.sum(), 0)

    # -- init and inspect ------------------------------------------------------------------------

    def test_init_recognises_both_layouts(self):
        for folder, kind in ((DEMOS / "lerobot", "robocasa_lerobot"), (DEMOS / "hdf5", "sim_hdf5")):
            with self.subTest(kind=kind):
                ws = self.tmp / f"init-{kind}"
                ws.mkdir()
                (ws / "data").symlink_to(folder)
                result = run([GIFTPREP, "init", ws])
                text = (ws / "giftprep.yaml").read_text()
                self.assertIn(f"kind: {kind}", text)
                self.assertIn(f"kind {kind}", result.stdout)

    def test_inspect_describes_both_layouts(self):
        task = "PickPlaceTableToPlateGR1"
        for target, layout in ((self.dataset(task), "robocasa_lerobot"),
                               (DEMOS / "hdf5" / f"{task}.hdf5", "robocasa")):
            with self.subTest(layout=layout):
                j = json.loads(run([GIFTPREP, "inspect", target, "--json"]).stdout)
                self.assertEqual(j["layout"], layout)
                self.assertEqual(j["instruction"],
                                 "pick the cube from the table and place it on the plate")
                self.assertEqual(len(j["demos"]), self.summary["tasks"][task]["demos"])
                self.assertEqual([d["frames"] for d in j["demos"]],
                                 self.summary["tasks"][task]["frames"])
                self.assertEqual(j["cameras"], CAMERAS)
                self.assertEqual([o["name"] for o in j["objects"]],
                                 ["obj", "obj_container", "distr_table"])
                self.assertEqual([f["name"] for f in j["fixtures"]], ["table"])

    # -- bad inputs ------------------------------------------------------------------------------

    def broken_copy(self, name: str) -> pathlib.Path:
        """A one-episode copy of the Panda dataset, whose episode_000000 a test then breaks."""
        root = self.tmp / "broken" / name / "lerobot"
        shutil.copytree(self.dataset(self.tasks[0]), root)
        for sub in ("extras", "data/chunk-000"):
            for extra in (root / sub).glob("episode_000001*"):
                shutil.rmtree(extra) if extra.is_dir() else extra.unlink()
        for video in root.glob("videos/chunk-000/*/episode_000001.mp4"):
            video.unlink()
        return root

    def replay_fails(self, root: pathlib.Path, parts, cameras=CAMERAS):
        world = root.parent / "world"
        world.mkdir()
        (world / "giftprep.yaml").write_text(
            workspace_yaml(lerobot_source("bad", root.parent), cameras))
        result = subprocess.run([str(GIFTPREP), "-w", str(world), "make", "-k", "replay"],
                                capture_output=True, text=True)
        self.assertNotEqual(result.returncode, 0, result.stdout)
        for part in parts:
            self.assertIn(part, result.stdout + result.stderr)
        self.assertEqual(list((world / "out").glob("replay/**/episode.json")), [])

    def test_bad_inputs_are_named(self):
        extras = pathlib.Path("extras") / "episode_000000"
        cases = {
            "missing_model": (lambda r: (r / extras / "model.xml.gz").unlink(),
                              [str(extras / "model.xml.gz"), "missing"]),
            "corrupt_model": (lambda r: (r / extras / "model.xml.gz").write_bytes(b"\x1f\x8bnot"),
                              [str(extras / "model.xml.gz")]),
            "no_states_array": (lambda r: np.savez(r / extras / "states.npz", qpos=np.zeros((3, 4))),
                                [str(extras / "states.npz"), "no array 'states'"]),
            "state_width": (lambda r: np.savez(
                r / extras / "states.npz",
                states=np.load(self.dataset(self.tasks[0]) / extras / "states.npz")["states"][:, :-1]),
                [str(extras / "states.npz"), "width"]),
        }
        for name, (damage, parts) in cases.items():
            with self.subTest(case=name):
                root = self.broken_copy(name)
                damage(root)
                self.replay_fails(root, parts)
        with self.subTest(case="lerobot_v3"):
            root = self.broken_copy("lerobot_v3")
            info = json.loads((root / "meta" / "info.json").read_text())
            (root / "meta" / "info.json").write_text(json.dumps(dict(info, codebase_version="v3.0")))
            self.replay_fails(root, [str(pathlib.Path("meta") / "info.json"), "codebase_version",
                                     "v3.0"])
        with self.subTest(case="no_extras"):
            root = self.broken_copy("no_extras")
            shutil.rmtree(root / "extras")
            world = root.parent / "world"
            world.mkdir()
            (world / "giftprep.yaml").write_text(workspace_yaml(lerobot_source("bad", root.parent)))
            result = run([GIFTPREP, "-w", world, "make", "-k", "replay"], expect=2)
            for part in ("holds no RoboCasa365 dataset folder", str(root / "meta" / "info.json"),
                         "without RoboCasa's extras/"):
                self.assertIn(part, result.stdout + result.stderr)
        with self.subTest(case="unknown_camera"):
            root = self.broken_copy("unknown_camera")
            self.replay_fails(root, ["robot0_nowhere"], cameras=["robot0_nowhere"])

    def test_only_the_rendered_cameras_videos_are_read(self):
        root = self.broken_copy("corrupt_unrendered_video")
        video = (pathlib.Path("videos") / "chunk-000" / f"observation.images.{CAMERAS[2]}" /
                 "episode_000000.mp4")
        (root / video).write_bytes(b"\x00\x00\x00\x18ftypisom" + b"\xff" * 64)
        world = root.parent / "world"
        world.mkdir()
        (world / "giftprep.yaml").write_text(
            workspace_yaml(lerobot_source("bad", root.parent), cameras=CAMERAS[:1]))
        run([GIFTPREP, "-w", world, "make", "replay"])
        [doc_path] = (world / "out").glob("replay/**/episode.json")
        [camera] = json.loads(doc_path.read_text())["cameras"]
        self.assertEqual(camera["image_check"]["frame_offset"], 0, camera)
        # Rendering the camera whose video is broken fails, naming the video.
        (world / "giftprep.yaml").write_text(
            workspace_yaml(lerobot_source("bad", root.parent), cameras=CAMERAS[1:]))
        result = subprocess.run([str(GIFTPREP), "-w", str(world), "make", "replay"],
                                capture_output=True, text=True)
        self.assertNotEqual(result.returncode, 0, result.stdout)
        self.assertIn(str(video), result.stdout + result.stderr)

    def test_a_bad_ep_meta_in_hdf5_is_named(self):
        source = DEMOS / "hdf5" / f"{self.tasks[0]}.hdf5"
        target = self.tmp / "bad-ep-meta" / "data" / source.name
        target.parent.mkdir(parents=True)
        shutil.copy(source, target)
        with h5py.File(target, "r+") as f:
            f["data/demo_1"].attrs["ep_meta"] = '{"cam_configs": {"c": {"pos": [1, 2]}}}'
        world = target.parent.parent / "world"
        world.mkdir()
        (world / "giftprep.yaml").write_text(workspace_yaml(
            f"  - name: bad\n    kind: sim_hdf5\n    path: {target.parent}\n"
            f"    asset_roots: [{robosuite_assets()}]\n"))
        result = subprocess.run([str(GIFTPREP), "-w", str(world), "make", "-k", "replay"],
                                capture_output=True, text=True)
        self.assertNotEqual(result.returncode, 0, result.stdout)
        self.assertIn(f"{target}: /data/demo_1 attribute ep_meta: cam_configs.c.pos: expected 3 "
                      f"numbers, found 2", result.stdout + result.stderr)
        # The other demo of the file is built; nothing of the bad one is written.
        built = [p.parent.name for p in (world / "out").glob("replay/**/episode.json")]
        self.assertEqual(built, ["demo_2"])


if __name__ == "__main__":
    unittest.main()
