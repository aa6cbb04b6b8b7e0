"""`giftprep export lerobot` read back by the real LeRobot (lerobot 0.4.4, offline).

Runs in the LeRobot test environment (.venv-lerobot, tools/requirements-lerobot.txt), never in the
project's. Builds a small sample world, exports two kinds of episodes (simulation, and RGB-D
recordings whose masks are then re-annotated), and checks what LeRobotDataset gives against the
workspace's own artifacts, read with Hugging Face's safetensors.

Run: GIFTPREP_BINARY_DIR=build .venv-lerobot/bin/python -m unittest tests/python/test_lerobot_export.py -v
"""

from __future__ import annotations

import json
import os
import pathlib
import resource
import shutil
import signal
import sys
import tempfile
import unittest

os.environ["HF_HUB_OFFLINE"] = "1"  # before lerobot / huggingface_hub read it

import av
import numpy as np
import pyarrow.parquet as pq
import torch
import torchvision.io
from PIL import Image
from safetensors.numpy import load_file

from lerobot.datasets.lerobot_dataset import LeRobotDataset

from giftprep_run import run

# Debian's torchvision 0.14 decodes video with its own FFmpeg-based reader, which has no
# `container` attribute; lerobot 0.4.4 (written against torchvision >= 0.21) closes
# `reader.container` after reading with its "pyav" backend. This stand-in lets lerobot's own
# decoding path (seek, timestamps, tolerance) run on torchvision 0.14; nothing else is changed.
if not hasattr(torchvision.io.VideoReader, "container"):
    class _NoContainer:
        def close(self):
            pass

    torchvision.io.VideoReader.container = _NoContainer()

SOURCE_DIR = pathlib.Path(os.environ.get("GIFTPREP_SOURCE_DIR", pathlib.Path(__file__).parents[2]))
BINARY_DIR = pathlib.Path(os.environ.get("GIFTPREP_BINARY_DIR", SOURCE_DIR / "build"))
GIFTPREP = BINARY_DIR / "giftprep"

SIM_EPISODES = "libero/pick_place/*,libero/open_drawer/*"
REAL_EPISODES = "real/*"
GIFT_FEATURES = {
    # feature: (cache tensor, dtype stored)
    "observation.gift.goal_mask": ("goal/mask", "uint8"),
    "observation.gift.affordance_tokens": ("affordance/tokens", "float32"),
    "observation.gift.affordance_valid": ("affordance/valid", "bool"),
    "observation.gift.geometry_features": ("geometry/features", "float16"),
    "observation.gift.geometry_valid": ("geometry/valid", "bool"),
}
STATS = ["min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"]


def tree(root: pathlib.Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def safe_open_metadata(path: pathlib.Path) -> dict[str, str]:
    from safetensors import safe_open
    with safe_open(str(path), "np") as f:
        return f.metadata()


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)


def load(root: pathlib.Path, **kwargs) -> LeRobotDataset:
    return LeRobotDataset("giftprep/export", root=root, **kwargs)


class WorkspaceExport(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = pathlib.Path(tempfile.mkdtemp(prefix="giftprep-lerobot-"))
        os.environ["HF_HOME"] = str(cls.tmp / "hf")  # nothing of the user's cache is read
        cls.world = cls.tmp / "world"
        run([BINARY_DIR / "giftprep-samples", cls.world, "--tasks", "pick_place,open_drawer",
             "--demos", "2", "--rgbd-demos", "2"])
        shutil.copy(SOURCE_DIR / "samples" / "configs" / "sample_world.yaml",
                    cls.world / "giftprep.yaml")
        cls.sim = cls.tmp / "sim"
        cls.real = cls.tmp / "real"
        run([GIFTPREP, "-w", cls.world, "export", "lerobot", cls.sim, "-e", SIM_EPISODES,
             "--progress", "plain"])
        cls.real_export = run([GIFTPREP, "-w", cls.world, "export", "lerobot", cls.real, "-e",
                               REAL_EPISODES, "--progress", "plain"])
        cls.index = json.loads((cls.world / "out" / "cache" / "index.json").read_text())

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def cached(self, pattern_prefixes):
        return [e for e in self.index["episodes"]
                if any(e["episode_id"].startswith(p) for p in pattern_prefixes)]

    def cache_file(self, entry):
        return load_file(str(self.world / "out" / "cache" / entry["path"]))

    def artifact(self, episode_id, tensors="frames"):
        for stage in ("replay", "ingest"):
            folder = self.world / "out" / stage / episode_id
            if folder.is_dir():
                return (json.loads((folder / "episode.json").read_text()),
                        load_file(str(folder / f"{tensors}.safetensors")))
        raise AssertionError(f"no episode artifact for {episode_id}")

    # ------------------------------------------------------------------ what LeRobot loads

    def test_length_keys_dtypes_and_shapes_are_as_declared(self):
        ds = load(self.sim)
        entries = self.cached(["libero/pick_place/", "libero/open_drawer/"])
        self.assertEqual(ds.num_episodes, len(entries))
        self.assertEqual(len(ds), sum(e["frames"] for e in entries))
        info = json.loads((self.sim / "meta" / "info.json").read_text())
        self.assertEqual(info["codebase_version"], "v3.0")
        item = ds[len(ds) // 2]
        expected_keys = set(info["features"]) | {"task"}
        self.assertEqual(set(item), expected_keys)
        for name, feature in info["features"].items():
            if feature["dtype"] == "video":
                continue  # in videos/, not in the data files
            # The stored type is the declared one; Hugging Face's torch formatting widens
            # integers to int64 and floats to float32 on the way to a tensor.
            stored = ds.hf_dataset.features[name]
            dtype = getattr(stored, "dtype", None) or stored.feature.dtype
            self.assertEqual(dtype, feature["dtype"], name)
            shape = tuple(feature["shape"])
            self.assertEqual(tuple(item[name].shape), () if shape == (1,) else shape, name)
        tokens = info["features"]["observation.gift.affordance_tokens"]
        self.assertEqual(tokens["info"]["rotation_layout"], "columns")
        self.assertEqual(len(tokens["names"]), 20)

    def test_an_items_gift_targets_equal_the_workspace_artifacts(self):
        ds = load(self.sim)
        entries = self.cached(["libero/pick_place/", "libero/open_drawer/"])
        episode = 2
        entry = entries[episode]
        cache = self.cache_file(entry)
        doc, frames = self.artifact(entry["episode_id"])
        start = sum(e["frames"] for e in entries[:episode])
        for k in (0, entry["frames"] // 2, entry["frames"] - 1):
            item = ds[start + k]
            self.assertEqual(item["episode_index"].item(), episode)
            self.assertEqual(item["frame_index"].item(), k)
            self.assertEqual(item["task"], doc["instruction"])
            for feature, (tensor, _) in GIFT_FEATURES.items():
                want = cache[tensor][k]
                got = item[feature].numpy()
                np.testing.assert_array_equal(got, want.astype(got.dtype), err_msg=feature)
            state = item["observation.state"].numpy()
            pose = frames["world_from_ee"][k].astype(np.float32)
            np.testing.assert_array_equal(state[:7], pose[0])
            self.assertEqual(state[7], frames["closure"][k][0])
            np.testing.assert_array_equal(item["action"].numpy(), frames["action"][k])

    def test_delta_timestamps_on_a_gift_feature(self):
        dt = 1.0 / 20
        ds = load(self.sim, delta_timestamps={
            "observation.gift.affordance_tokens": [-dt, 0.0, dt]})
        first = ds[0]
        self.assertEqual(tuple(first["observation.gift.affordance_tokens"].shape), (3, 5, 20))
        self.assertEqual(first["observation.gift.affordance_tokens_is_pad"].tolist(),
                         [True, False, False])
        middle = ds[5]
        plain = load(self.sim)
        for offset, row in zip((-1, 0, 1), middle["observation.gift.affordance_tokens"]):
            torch.testing.assert_close(row,
                                       plain[5 + offset]["observation.gift.affordance_tokens"])

    def test_stats_cover_every_feature_as_lerobot_aggregates_them(self):
        ds = load(self.sim)
        info = json.loads((self.sim / "meta" / "info.json").read_text())
        self.assertEqual(set(ds.meta.stats), set(info["features"]))
        table = pq.read_table(self.sim / "data" / "chunk-000" / "file-000.parquet")
        episode_of = np.array(table.column("episode_index").to_pylist())
        for name in ("observation.gift.affordance_tokens", "observation.state", "frame_index"):
            values = np.array(table.column(name).to_pylist(), dtype=np.float64)
            width = values.shape[-1] if values.ndim > 1 else 1
            stats = ds.meta.stats[name]
            rows = values.reshape(-1, width)
            # min, max, mean and std are exact over all frames
            np.testing.assert_allclose(stats["mean"], rows.mean(axis=0), rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(stats["std"], rows.std(axis=0), rtol=1e-9, atol=1e-9)
            np.testing.assert_array_equal(stats["min"], rows.min(axis=0))
            np.testing.assert_array_equal(stats["max"], rows.max(axis=0))
            self.assertEqual(stats["count"].tolist(), [len(ds)])
            # each episode's quantiles are exact; the dataset's are their frame-weighted mean,
            # as LeRobot's aggregate_stats combines them
            weighted, frames = 0.0, 0
            for e in np.unique(episode_of):
                mine = values[episode_of == e].reshape(-1, width)
                count = int((episode_of == e).sum())
                weighted = weighted + count * np.quantile(mine, 0.9, axis=0)
                frames += count
            np.testing.assert_allclose(stats["q90"], weighted / frames, rtol=1e-9, atol=1e-12)
        episodes = pq.read_table(self.sim / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
        for stat in STATS:
            self.assertIn(f"stats/observation.gift.goal_mask/{stat}", episodes.column_names)
        first = episodes.column("stats/frame_index/max").to_pylist()[0]
        self.assertEqual(first, [episodes.column("length").to_pylist()[0] - 1])

    def test_a_dataset_split_into_many_data_and_video_files_loads_the_same(self):
        split = self.tmp / "split"
        run([GIFTPREP, "-w", self.world, "export", "lerobot", split, "-e", SIM_EPISODES,
             "--data-file-size-mb", "0", "--video-file-size-mb", "0"])
        videos = sorted((split / "videos" / "observation.images.agentview" / "chunk-000").glob("*"))
        files = sorted((split / "data" / "chunk-000").glob("*.parquet"))
        one, many = load(self.sim), load(split)
        self.assertEqual(len(files), one.num_episodes)  # 0: one file per episode
        episodes = pq.read_table(split / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
        self.assertEqual(episodes.column("data/file_index").to_pylist(),
                         list(range(one.num_episodes)))
        self.assertEqual(len(videos), one.num_episodes)
        self.assertEqual(len(many), len(one))
        for index in (0, len(one) // 3, len(one) - 1):
            for key in ("observation.gift.affordance_tokens", "observation.gift.goal_mask",
                        "episode_index", "frame_index"):
                torch.testing.assert_close(many[index][key], one[index][key])
            # The same frame, encoded again in another file: equal up to the codec's loss.
            image = many[index]["observation.images.agentview"]
            self.assertLess((image - one[index]["observation.images.agentview"]).abs().mean(),
                            0.01)

    def test_videos_hold_every_cameras_frames_where_lerobot_looks_for_them(self):
        info = json.loads((self.sim / "meta" / "info.json").read_text())
        cameras = ["agentview", "robot0_eye_in_hand"]
        for camera in cameras:
            feature = info["features"][f"observation.images.{camera}"]
            self.assertEqual(feature["dtype"], "video")
            self.assertEqual(feature["shape"], [128, 128, 3])
            self.assertEqual(feature["info"]["video.codec"], "h264")
        ds = load(self.sim)
        entries = self.cached(["libero/pick_place/", "libero/open_drawer/"])
        episode = 3
        start = sum(e["frames"] for e in entries[:episode])
        _, views = self.artifact(entries[episode]["episode_id"], "views")
        for k in (0, 7, entries[episode]["frames"] - 1):
            item = ds[start + k]
            for camera in cameras:
                frame = item[f"observation.images.{camera}"]
                self.assertEqual(tuple(frame.shape), (3, 128, 128))
                decoded = (frame.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
                self.assertGreater(psnr(decoded, views[f"{camera}/rgb"][k]), 30.0,
                                   f"{camera} frame {k}")
        stats = ds.meta.stats["observation.images.agentview"]
        self.assertEqual(stats["mean"].shape, (3, 1, 1))
        self.assertEqual(stats["count"].tolist(), [len(ds)])

    def test_a_video_file_decodes_to_every_frame_in_order(self):
        # PyAV (FFmpeg) on its own: one file, every episode's frames, pts k / fps.
        path = self.sim / "videos" / "observation.images.agentview" / "chunk-000" / "file-000.mp4"
        with av.open(str(path)) as container:
            frames = [(f.pts * f.time_base, f.to_ndarray(format="rgb24"))
                      for f in container.decode(video=0)]
        entries = self.cached(["libero/pick_place/", "libero/open_drawer/"])
        self.assertEqual(len(frames), sum(e["frames"] for e in entries))
        self.assertEqual([float(t) for t, _ in frames[:3]], [0.0, 0.05, 0.1])
        worst = float("inf")
        start = 0
        for entry in entries:
            _, views = self.artifact(entry["episode_id"], "views")
            rgb = views["agentview/rgb"]
            for k in range(entry["frames"]):
                worst = min(worst, psnr(frames[start + k][1], rgb[k]))
            start += entry["frames"]
        print(f"\nagentview H.264: worst frame PSNR {worst:.1f} dB over {start} frames",
              file=sys.stderr)
        self.assertGreater(worst, 30.0)  # yuv420p halves colour resolution
        self.assertTrue(np.isfinite(worst))  # lossy, as LeRobot's videos are

    def test_object_poses_per_slot_from_the_simulator_or_the_estimate(self):
        for root, prefixes in ((self.sim, ["libero/pick_place/", "libero/open_drawer/"]),
                               (self.real, ["real/"])):
            ds = load(root)
            entry = self.cached(prefixes)[1]
            start = self.cached(prefixes)[0]["frames"]
            doc, frames = self.artifact(entry["episode_id"])
            meta = json.loads(
                safe_open_metadata(self.world / "out" / "cache" / entry["path"])["metadata"])
            if doc["poses_from"] == "object_poses":
                poses = load_file(str(self.world / "out" / "object_poses" / entry["episode_id"] /
                                      "poses.safetensors"))["world_from_entity"]
            else:
                poses = frames["world_from_entity"]
            names = [e["name"] for e in doc["entities"]]
            k = entry["frames"] // 2
            item = ds[start + k]
            got = item["observation.gift.world_from_object"].numpy()
            valid = item["observation.gift.world_from_object_valid"].numpy()
            objects = 0
            for slot in meta["affordance"]["slot_assignment"]:
                if slot["role"] not in (3, 4):
                    self.assertFalse(valid[slot["index"]])
                    continue
                objects += 1
                want = poses[k, names.index(slot["name"])].astype(np.float32)
                self.assertTrue(valid[slot["index"]], root)
                np.testing.assert_array_equal(got[slot["index"]], want)
            self.assertGreaterEqual(objects, 1)

    def test_actions_only_where_every_episode_has_them(self):
        sim = json.loads((self.sim / "meta" / "info.json").read_text())["features"]
        self.assertEqual(sim["action"]["shape"], [7])  # robosuite's OSC: 6 + gripper
        real = json.loads((self.real / "meta" / "info.json").read_text())["features"]
        self.assertNotIn("action", real)
        self.assertIn("action: not exported, real/demo_0 has no actions", self.real_export.stderr)

    # ------------------------------------------------------------------ re-annotation

    def test_reexport_after_reannotating_one_episode_changes_only_its_rows_and_the_stats(self):
        before = pq.read_table(self.real / "data" / "chunk-000" / "file-000.parquet")
        stats_before = json.loads((self.real / "meta" / "stats.json").read_text())
        # The fix a user makes: the object's mask was wrong in frames 5..14 of demo_1.
        masks = self.world / "rgbd" / "pick_place" / "demo_1" / "masks"
        for path in sorted(masks.glob("*.png"))[5:15]:
            image = Image.open(path)
            cleared = Image.fromarray(np.zeros_like(np.asarray(image)), mode=image.mode)
            if image.mode == "P":
                cleared.putpalette(image.getpalette())
            cleared.save(path)
        run([GIFTPREP, "-w", self.world, "export", "lerobot", self.real, "-e", REAL_EPISODES,
             "--replace", "--progress", "plain"])
        after = pq.read_table(self.real / "data" / "chunk-000" / "file-000.parquet")
        self.assertEqual(after.num_rows, before.num_rows)
        episode_of = np.array(after.column("episode_index").to_pylist())
        changed = set()
        for name in after.column_names:
            old = before.column(name).to_pylist()
            new = after.column(name).to_pylist()
            for row in range(after.num_rows):
                if old[row] != new[row]:
                    changed.add(int(episode_of[row]))
        self.assertEqual(changed, {1})  # real/demo_1, the second episode
        self.assertNotEqual(json.loads((self.real / "meta" / "stats.json").read_text())
                            ["observation.gift.goal_mask"]["mean"],
                            stats_before["observation.gift.goal_mask"]["mean"])
        self.assertEqual(len(load(self.real)), after.num_rows)

    # ------------------------------------------------------------------ bad inputs

    def test_episodes_of_different_shapes_are_refused_and_nothing_is_written(self):
        target = self.tmp / "mixed"
        result = run([GIFTPREP, "-w", self.world, "export", "lerobot", target, "-e",
                      "libero/pick_place/*,real/*"], expect=2)
        self.assertIn("differs from episode", result.stderr)
        self.assertIn("-e", result.stderr)
        self.assertFalse(target.exists())
        self.assertEqual([p for p in self.tmp.iterdir() if p.name.startswith("mixed.tmp")], [])

    def test_an_existing_folder_is_left_as_it_was(self):
        target = self.tmp / "not-a-dataset"
        target.mkdir()
        (target / "notes.txt").write_text("mine")
        for extra in ([], ["--replace"]):
            result = run([GIFTPREP, "-w", self.world, "export", "lerobot", target, "-e",
                          SIM_EPISODES] + extra, expect=2)
            self.assertIn(str(target), result.stderr)
            self.assertEqual(tree(target), {"notes.txt": b"mine"})

    def test_a_full_disk_leaves_the_dataset_as_it_was(self):
        # No tmpfs can be mounted here: a file-size limit makes the writes fail as a full disk
        # does (EFBIG), with SIGXFSZ ignored so that the process sees the error.
        original = tree(self.sim)

        def small_disk():
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))

        result = run([GIFTPREP, "-w", self.world, "export", "lerobot", self.sim, "-e",
                      SIM_EPISODES, "--replace"], expect=1, preexec_fn=small_disk)
        self.assertIn("giftprep: error:", result.stderr)
        self.assertIn(str(self.sim), result.stderr)
        self.assertEqual(tree(self.sim), original)
        self.assertEqual([p for p in self.tmp.iterdir() if p.name.startswith("sim.tmp")], [])


class IntoExistingDataset(unittest.TestCase):
    """--into: a dataset LeRobot itself wrote (lerobot_make_base.py) from the same demos, every
    source frame, and a workspace that drops their leading no-ops (replay.drop_noops)."""

    @classmethod
    def setUpClass(cls):
        cls.tmp = pathlib.Path(tempfile.mkdtemp(prefix="giftprep-lerobot-into-"))
        os.environ["HF_HOME"] = str(cls.tmp / "hf")
        cls.world = cls.tmp / "world"
        run([BINARY_DIR / "giftprep-samples", cls.world, "--tasks", "pick_place", "--demos", "2",
             "--rgbd-demos", "1"])
        config = (SOURCE_DIR / "samples" / "configs" / "sample_world.yaml").read_text()
        (cls.world / "giftprep.yaml").write_text(config)
        source = cls.tmp / "source"
        run([GIFTPREP, "-w", cls.world, "export", "lerobot", source, "-e", "libero/pick_place/*",
             "--no-videos"])
        cls.base = cls.tmp / "base"
        run([sys.executable, SOURCE_DIR / "tests" / "python" / "lerobot_make_base.py", source,
             cls.base])
        (cls.world / "giftprep.yaml").write_text(
            config.replace("replay:\n", "replay:\n  drop_noops: true\n", 1))

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def copy_of_base(self, name):
        target = self.tmp / name
        shutil.copytree(self.base, target)
        return target

    def into(self, target, expect=0, episodes="libero/pick_place/*", **kwargs):
        return run([GIFTPREP, "-w", self.world, "export", "lerobot", "--into", target, "-e",
                    episodes], expect=expect, **kwargs)

    def test_lerobot_loads_the_gift_targets_beside_the_datasets_own_features(self):
        target = self.copy_of_base("augmented")
        before = load(target)
        result = self.into(target)
        self.assertIn("episode 0 = libero/pick_place/demo_0", result.stdout)
        self.assertIn("dropped (observation.gift.valid 0); actions agree", result.stdout)
        ds = load(target)
        self.assertEqual(len(ds), len(before))
        info = json.loads((target / "meta" / "info.json").read_text())
        for name in list(GIFT_FEATURES) + ["observation.gift.valid"]:
            self.assertIn(name, info["features"])
            self.assertIn(name, ds.meta.stats)
        # The GIFT features' stats cover the kept frames; the validity's every frame.
        kept = sum(e["frames"] for e in json.loads(
            (self.world / "out" / "cache" / "index.json").read_text())["episodes"]
            if e["episode_id"].startswith("libero/pick_place/"))
        self.assertEqual(ds.meta.stats["observation.gift.affordance_tokens"]["count"].tolist(),
                         [kept])
        self.assertEqual(ds.meta.stats["observation.gift.valid"]["count"].tolist(), [len(ds)])
        index = json.loads((self.world / "out" / "cache" / "index.json").read_text())
        entry = next(e for e in index["episodes"] if e["episode_id"] == "libero/pick_place/demo_1")
        cache = load_file(str(self.world / "out" / "cache" / entry["path"]))
        kept_rows = list(cache["frame_index"])
        start = before.meta.episodes[1]["dataset_from_index"]
        dropped = [f for f in range(before.meta.episodes[1]["length"]) if f not in kept_rows]
        self.assertGreater(len(dropped), 0)  # the leading no-ops
        for f in (dropped[0], kept_rows[0], kept_rows[len(kept_rows) // 2]):
            item = ds[start + f]
            old = before[start + f]
            torch.testing.assert_close(item["action"], old["action"])  # the dataset's own
            self.assertEqual(item["frame_index"].item(), f)
            if f in kept_rows:
                k = kept_rows.index(f)
                self.assertTrue(item["observation.gift.valid"].item())
                for feature, (tensor, _) in GIFT_FEATURES.items():
                    want = cache[tensor][k]
                    np.testing.assert_array_equal(item[feature].numpy(),
                                                  want.astype(item[feature].numpy().dtype))
            else:
                self.assertFalse(item["observation.gift.valid"].item())
                self.assertEqual(item["observation.gift.affordance_tokens"].abs().sum().item(), 0)
        dt = 1.0 / ds.fps
        delta = load(target, delta_timestamps={
            "observation.gift.affordance_tokens": [-dt, 0.0]})
        self.assertEqual(tuple(delta[start]["observation.gift.affordance_tokens"].shape),
                         (2, 5, 20))

    def test_a_dataset_of_other_episodes_is_refused_and_left_as_it_was(self):
        target = self.copy_of_base("other")
        original = tree(target)
        result = self.into(target, expect=2, episodes="libero/pick_place/demo_1")
        self.assertIn("2 episodes, the workspace's selection 1", result.stderr)
        # The right count, but another demo's actions in episode 0's place.
        table = pq.read_table(target / "data" / "chunk-000" / "file-000.parquet")
        actions = np.array(table.column("action").to_pylist(), dtype=np.float32)
        actions[40] += 0.5
        import pyarrow as pa
        column = pa.array(list(actions), type=table.schema.field("action").type)
        pq.write_table(table.set_column(table.schema.get_field_index("action"), "action", column),
                       target / "data" / "chunk-000" / "file-000.parquet")
        spoiled = tree(target)
        result = self.into(target, expect=2)
        self.assertIn("frame 40: its action differs from libero/pick_place/demo_0", result.stderr)
        self.assertEqual(tree(target), spoiled)
        self.assertNotEqual(spoiled, original)

    def test_frames_out_of_order_a_link_and_odd_metadata_are_refused(self):
        target = self.copy_of_base("renumbered")
        path = target / "data" / "chunk-000" / "file-000.parquet"
        table = pq.read_table(path)
        frames = table.column("frame_index").to_pylist()
        frames[5] = 4  # a frame twice, another missing
        import pyarrow as pa
        pq.write_table(table.set_column(table.schema.get_field_index("frame_index"),
                                        "frame_index", pa.array(frames, pa.int64())), path)
        original = tree(target)
        result = self.into(target, expect=2)
        self.assertIn("row 5 has frame_index 4", result.stderr)
        self.assertEqual(tree(target), original)
        link = self.tmp / "link"
        link.symlink_to(self.copy_of_base("linked"))
        result = self.into(link, expect=2)
        self.assertIn("a symbolic link", result.stderr)
        self.assertTrue(link.is_symlink())
        odd = self.copy_of_base("odd")
        info = json.loads((odd / "meta" / "info.json").read_text())
        info["codebase_version"] = 3
        (odd / "meta" / "info.json").write_text(json.dumps(info))
        result = self.into(odd, expect=2)
        self.assertIn("codebase_version is missing or not a string", result.stderr)

    def test_a_v21_dataset_is_refused_and_left_as_it_was(self):
        target = self.copy_of_base("v21")
        info = json.loads((target / "meta" / "info.json").read_text())
        info["codebase_version"] = "v2.1"
        (target / "meta" / "info.json").write_text(json.dumps(info, indent=4))
        original = tree(target)
        result = self.into(target, expect=2)
        self.assertIn("codebase_version is 'v2.1'", result.stderr)
        self.assertIn("convert_dataset_v21_to_v30", result.stderr)
        self.assertEqual(tree(target), original)

    def test_a_full_disk_leaves_the_dataset_as_it_was(self):
        target = self.copy_of_base("full")
        self.into(self.copy_of_base("warm"))  # builds the workspace, so only the export writes
        original = tree(target)

        def small_disk():
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))

        result = self.into(target, expect=1, preexec_fn=small_disk)
        self.assertIn(str(target), result.stderr)
        self.assertEqual(tree(target), original)
        self.assertEqual([p for p in self.tmp.iterdir() if p.name.startswith("full.tmp")], [])


if __name__ == "__main__":
    unittest.main()
