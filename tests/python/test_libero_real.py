"""Real LIBERO scenes, built by LIBERO's own code, replayed through every stage.

The demos come from samples/libero/make_libero_demos.py (ctest's samples/libero_demos fixture):
LIBERO's environment classes build the scenes of libero_spatial and libero_goal from the shared
BDDL files, a scripted policy grasps and lifts the first object of interest (one demo fails on
purpose), and LIBERO's scripts/create_dataset.py writes the released layout. The model_file paths
are those of a collector's machine (`.../libero/libero/assets/...` for libero_spatial, the old
`.../chiliocosm/chiliocosm/assets/...` for libero_goal); the truth files hold robosuite's own
`instance` and `element` segmentation of each stored state, rendered by the same environment.

Runs in the project environment (.venv): h5py, numpy, safetensors.
Run: GIFTPREP_BINARY_DIR=build GIFTPREP_LIBERO_DEMOS=build/libero-demos \
     GIFTPREP_LIBERO_VENV=.venv-libero .venv/bin/python -m unittest discover -s tests/python \
     -p test_libero_real.py -v
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import tempfile
import unittest

import h5py
import numpy as np
from safetensors.numpy import load_file

from giftprep_run import iou, run
from giftprep_run import robosuite_assets as shared_robosuite_assets

SOURCE_DIR = pathlib.Path(os.environ.get("GIFTPREP_SOURCE_DIR", pathlib.Path(__file__).parents[2]))
BINARY_DIR = pathlib.Path(os.environ.get("GIFTPREP_BINARY_DIR", SOURCE_DIR / "build"))
GIFTPREP = BINARY_DIR / "giftprep"
DEMOS = pathlib.Path(os.environ.get("GIFTPREP_LIBERO_DEMOS", BINARY_DIR / "libero-demos"))
LIBERO_VENV = pathlib.Path(os.environ.get("GIFTPREP_LIBERO_VENV", SOURCE_DIR / ".venv-libero"))
LIBERO_PACKAGE = SOURCE_DIR.parent / "shared" / "datasets" / "libero-src" / "libero" / "libero"
CAMERAS = ["agentview", "robot0_eye_in_hand"]
MIN_PSNR_DB = 35.0
MIN_IOU = 0.99


def robosuite_assets() -> pathlib.Path:
    return shared_robosuite_assets(LIBERO_VENV, "tools/bootstrap makes that environment")


class LiberoRealTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.manifest = json.loads((DEMOS / "manifest.json").read_text())
        cls.tmp = pathlib.Path(tempfile.mkdtemp(prefix="giftprep-libero-"))
        cls.world = cls.tmp / "world"
        cls.world.mkdir()
        roots = f"[{LIBERO_PACKAGE}, {robosuite_assets()}]"
        sources = "".join(
            f"  - name: {suite}\n    kind: sim_hdf5\n    path: {DEMOS / suite}\n"
            f"    asset_roots: {roots}\n"
            for suite in ("libero_spatial", "libero_goal"))
        (cls.world / "giftprep.yaml").write_text(
            "version: 1\noutput_dir: out\nsources:\n" + sources +
            "replay:\n  cameras: [agentview, robot0_eye_in_hand]\n  width: 128\n  height: 128\n"
            "affordance:\n  slots: 5\n"
            "teacher_features:\n  views: [agentview, robot0_eye_in_hand]\n")
        cls.make = run([GIFTPREP, "-w", cls.world, "make", "-k"])
        cls.out = cls.world / "out"

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    # -- helpers ---------------------------------------------------------------------------------

    def demos(self):
        """(file entry, demo entry, episode id) of every generated demo."""
        for entry in self.manifest["files"]:
            for demo in entry["demos"]:
                yield entry, demo, f"{entry['suite']}/{entry['task']}/{demo['name']}"

    def episode(self, episode_id):
        folder = self.out / "replay" / episode_id
        doc = json.loads((folder / "episode.json").read_text())
        return doc, load_file(str(folder / "frames.safetensors")), load_file(
            str(folder / "views.safetensors"))

    def truth(self, entry):
        return np.load(DEMOS / entry["suite"] / entry["truth"], allow_pickle=False)

    # -- tests -----------------------------------------------------------------------------------

    def test_generated_files_are_what_libero_releases(self):
        """The inputs are real: LIBERO's layout, collector paths of both styles, .msh meshes."""
        styles = set()
        for entry in self.manifest["files"]:
            with h5py.File(DEMOS / entry["suite"] / entry["file"], "r") as f:
                data = f["data"]
                for key in ("problem_info", "env_args", "bddl_file_name", "bddl_file_content",
                            "macros_image_convention"):
                    self.assertIn(key, data.attrs, entry["file"])
                self.assertEqual(data.attrs["macros_image_convention"], "opengl")
                for demo in entry["demos"]:
                    group = data[demo["name"]]
                    self.assertIn("init_state", group.attrs)
                    model = group.attrs["model_file"]
                    self.assertNotIn(str(LIBERO_VENV), model)
                    self.assertIn(".msh", model)
                    if "/chiliocosm/assets/" in model:
                        styles.add("chiliocosm")
                    if "/libero/libero/assets/" in model:
                        styles.add("libero")
                    self.assertEqual(group["obs/agentview_rgb"].shape[1:], (128, 128, 3))
        self.assertEqual(styles, {"chiliocosm", "libero"})
        suites = {entry["suite"] for entry in self.manifest["files"]}
        self.assertEqual(suites, {"libero_spatial", "libero_goal"})
        self.assertGreaterEqual(len(self.manifest["files"]), 4)

    def test_every_demo_goes_through_every_stage(self):
        index = json.loads((self.out / "cache" / "index.json").read_text())
        cached = {e["episode_id"] for e in index["episodes"]}
        for _, _, episode_id in self.demos():
            with self.subTest(episode=episode_id):
                doc, _, _ = self.episode(episode_id)
                self.assertEqual(doc["source"]["layout"], "libero")
                self.assertEqual(doc.get("model", {}).get("dropped_geoms", []), [])
                for stage, name in (("goal_masks", "goal_masks.safetensors"),
                                    ("affordance", "affordance.safetensors"),
                                    ("teacher_features", "features.safetensors")):
                    self.assertTrue((self.out / stage / episode_id / name).is_file(), stage)
                self.assertIn(episode_id, cached)

    def test_stored_images_match_the_replay_one_step_later(self):
        """obs[k] is recorded after action k: the check finds offset +1 and records it."""
        for _, _, episode_id in self.demos():
            doc, frames, _ = self.episode(episode_id)
            for cam in doc["cameras"]:
                with self.subTest(episode=episode_id, camera=cam["name"]):
                    check = cam["image_check"]
                    self.assertEqual(check["frame_offset"], 1, check)
                    self.assertGreaterEqual(check["mean_psnr_db"], MIN_PSNR_DB, check)
                    self.assertGreaterEqual(check["min_psnr_db"], MIN_PSNR_DB, check)
                    self.assertLess(check["mean_psnr_db_other_offset"], check["mean_psnr_db"])
            self.assertEqual(frames["psnr"].shape[1], len(doc["cameras"]))

    def test_instance_masks_equal_robosuites_segmentation(self):
        """Objects of interest by robosuite's `instance` ids; fixture parts by `element` geoms."""
        worst, compared, seen_pixels = 1.0, 0, {}
        for entry, demo, episode_id in self.demos():
            doc, frames, views = self.episode(episode_id)
            truth = self.truth(entry)
            names = [str(n) for n in truth["instance_names"]]
            # The truth covers every few source rows; compare the kept frames among them.
            truth_rows = list(truth[f"{demo['name']}/rows"])
            frame_index = list(frames["frame_index"])
            kept = [t for t, row in enumerate(frame_index) if row in truth_rows]
            at = [truth_rows.index(frame_index[t]) for t in kept]
            self.assertGreater(len(kept), 10)
            relevant = [e for e in doc["entities"] if e["relevant"] and e["kind"] != "end_effector"]
            self.assertTrue(relevant)
            for cam in CAMERAS:
                ours = views[f"{cam}/instance"][kept]
                for kind in ("instance", "element"):
                    stored = truth[f"{demo['name']}/{cam}/{kind}"][at]
                    # robosuite returns images in its IMAGE_CONVENTION (opengl: bottom-up); the
                    # artifact's are upright.
                    if str(truth["image_convention"]) == "opengl":
                        stored = stored[:, ::-1]
                    if kind == "instance":
                        instance_truth = stored
                    else:
                        element_truth = stored
                for e in relevant:
                    if e.get("part_of"):
                        # The part LIBERO's own model puts the region's site on.
                        want = np.isin(element_truth, truth[f"region/{e['name']}/geoms"])
                    else:
                        want = instance_truth == names.index(e["name"])
                    got = ours == e["instance_id"]
                    seen_pixels[e["name"]] = seen_pixels.get(e["name"], 0) + int(want.sum())
                    with self.subTest(episode=episode_id, camera=cam, entity=e["name"]):
                        score = iou(got, want)  # 1 where neither shows it (the wrist camera)
                        worst = min(worst, score)
                        compared += 1
                        self.assertGreaterEqual(score, MIN_IOU)
        # Every relevant entity was in view somewhere: the IoUs are not of empty masks.
        self.assertEqual([n for n, pixels in seen_pixels.items() if pixels == 0], [])
        print(f"\nIoU against robosuite's segmentation: worst {worst:.4f} over {compared} "
              f"(episode, camera, entity) masks of {sorted(seen_pixels)}")

    def test_a_fixture_region_is_the_fixture_part_it_names(self):
        """Regions of interest (the drawer's, the stove's) are entities on the body LIBERO's model
        puts their site on."""
        seen = set()
        for entry, _, episode_id in self.demos():
            doc, _, _ = self.episode(episode_id)
            truth = self.truth(entry)
            truth_regions = sorted(k.split("/")[1] for k in truth.files
                                   if k.startswith("region/") and k.endswith("/site_body"))
            regions = [e for e in doc["entities"] if e.get("part_of")]
            with self.subTest(episode=episode_id):
                self.assertEqual(sorted(e["name"] for e in regions), truth_regions)
                masks = json.loads(
                    (self.out / "goal_masks" / episode_id / "goal_masks.json").read_text())
                for region in regions:
                    site_body = str(truth[f"region/{region['name']}/site_body"])
                    self.assertTrue(region["relevant"])
                    self.assertTrue(region["name"].startswith(region["part_of"] + "_"))
                    self.assertTrue(region["mask_rule"].startswith(
                        f"site_body: site '{region['name']}' is on body '{site_body}'"),
                        region["mask_rule"])
                    self.assertEqual(region["pose_body"], site_body)
                    self.assertIn(region["name"], [r["name"] for r in masks["relevant_entities"]])
                    seen.add((region["name"], site_body))
        self.assertEqual(sorted(seen), [("flat_stove_1_cook_region", "flat_stove_1_burner"),
                                        ("wooden_cabinet_1_top_region",
                                         "wooden_cabinet_1_cabinet_top")])

    def test_the_anchor_is_the_grasped_object(self):
        checked = 0
        for _, demo, episode_id in self.demos():
            if not demo["success"]:
                continue
            doc = json.loads((self.out / "affordance" / episode_id / "affordance.json").read_text())
            with self.subTest(episode=episode_id):
                self.assertEqual(doc["anchor"]["entity"], demo["grasped"], doc["anchor"])
            checked += 1
        self.assertGreater(checked, 0)

    def test_a_file_regenerated_by_openvla_is_refused(self):
        """OpenVLA's regenerate_libero_dataset.py keeps no model_file and no init_state."""
        entry = self.manifest["files"][0]
        source = DEMOS / entry["suite"] / entry["file"]
        target = self.tmp / "openvla" / entry["file"]
        target.parent.mkdir()
        with h5py.File(source, "r") as f, h5py.File(target, "w") as g:
            data = g.create_group("data")
            for name in f["data"]:
                demo = data.create_group(name)
                for key in ("actions", "states", "robot_states", "rewards", "dones"):
                    demo.create_dataset(key, data=f["data"][name][key][()])
                obs = demo.create_group("obs")
                for key in f["data"][name]["obs"]:
                    obs.create_dataset(key, data=f["data"][name]["obs"][key][()])
        parts = ("regenerated by OpenVLA", "model_file", "init_state", "where the fixtures stand",
                 "original LIBERO release file")
        result = run([GIFTPREP, "inspect", target], expect=2)
        for part in (str(target),) + parts:
            self.assertIn(part, result.stdout + result.stderr)
        # In a workspace: the episode fails with that message, nothing of it is written.
        world = self.tmp / "openvla-world"
        world.mkdir()
        (world / "giftprep.yaml").write_text(
            f"version: 1\noutput_dir: out\nsources:\n  - name: openvla\n    kind: sim_hdf5\n"
            f"    path: {target.parent}\n    asset_roots: [{LIBERO_PACKAGE}]\n")
        result = subprocess.run([str(GIFTPREP), "-w", str(world), "make", "-k", "replay"],
                                capture_output=True, text=True)
        self.assertNotEqual(result.returncode, 0, result.stdout)
        for part in parts:
            self.assertIn(part, result.stdout + result.stderr)
        self.assertEqual(list((world / "out").glob("replay/**/episode.json")), [])


if __name__ == "__main__":
    unittest.main()
