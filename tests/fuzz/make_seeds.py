#!/usr/bin/env python3
"""Writes the hand-made seed inputs of the fuzz targets into tests/fuzz/corpus/<target>/.

The seeds are small valid (and a few nearly valid) inputs of each format, so that the fuzzers
start past the first checks. Run it again after changing it; the files it writes are committed.
Only the standard library: no numpy, no third-party data.
"""
import json
import os
import struct
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
CORPUS = os.path.join(HERE, "corpus")


def put(target, name, data):
    d = os.path.join(CORPUS, target)
    os.makedirs(d, exist_ok=True)
    if isinstance(data, str):
        data = data.encode()
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def safetensors(tensors, metadata=None):
    """tensors: list of (name, dtype, shape, bytes), laid out in the given order."""
    header, offset, payload = {}, 0, b""
    if metadata:
        header["__metadata__"] = metadata
    for name, dtype, shape, data in tensors:
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [offset, offset + len(data)]}
        offset += len(data)
        payload += data
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * ((8 - len(text) % 8) % 8)
    return struct.pack("<Q", len(text)) + text + payload


def f32(values):
    return struct.pack("<%df" % len(values), *values)


def png(width, height, rows, color_type, bit_depth=8, palette=None):
    def chunk(kind, body):
        return (struct.pack(">I", len(body)) + kind + body +
                struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))
    raw = b"".join(b"\0" + bytes(r) for r in rows)
    out = b"\x89PNG\r\n\x1a\n"
    out += chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, bit_depth, color_type, 0, 0, 0))
    if palette:
        out += chunk(b"PLTE", b"".join(bytes(c) for c in palette))
    out += chunk(b"IDAT", zlib.compress(raw))
    return out + chunk(b"IEND", b"")


def npy_u2(height, width, values):
    header = "{'descr': '<u2', 'fortran_order': False, 'shape': (%d, %d), }" % (height, width)
    header += " " * ((64 - (10 + len(header) + 1) % 64) % 64) + "\n"
    return (b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() +
            struct.pack("<%dH" % len(values), *values))


def pack(files):
    """The multi-file container of tests/fuzz/fuzz_support.h: the first file has no name line."""
    (first_name, first), rest = files[0], files[1:]
    out = first if isinstance(first, bytes) else first.encode()
    for name, body in rest:
        out += b"\n=== " + name.encode() + b"\n" + (body if isinstance(body, bytes) else body.encode())
    return out


def safetensors_seeds():
    put("safetensors", "two_tensors.safetensors", safetensors(
        [("frame_index", "I64", [2], struct.pack("<2q", 0, 1)),
         ("features", "F32", [2, 2], f32([1, 2, 3, 4])),
         ("mask", "U8", [2, 3], bytes(range(6)))],
        {"schema": "giftprep.test", "schema_version": "1"}))
    put("safetensors", "half_and_scalar.safetensors", safetensors(
        [("x", "F16", [3], b"\x00\x3c\x00\x40\x00\xc0"), ("s", "I32", [], struct.pack("<i", 7)),
         ("empty", "BF16", [0, 4], b"")]))
    put("safetensors", "empty_header.safetensors", safetensors([]))


def precomputed_seeds():
    put("precomputed_teacher", "f32_one_view.safetensors", safetensors(
        [("features", "F32", [2, 1, 2, 2, 3], f32([0.5 * i for i in range(24)])),
         ("frame_index", "I64", [2], struct.pack("<2q", 0, 1)),
         ("valid", "U8", [2, 1, 2, 2], bytes([1, 1, 0, 1, 1, 1, 1, 0]))],
        {"views": '["view0"]', "teacher_id": "fuzz-seed"}))
    put("precomputed_teacher", "f16_two_views.safetensors", safetensors(
        [("features", "F16", [1, 2, 1, 2, 2], b"\x00\x3c" * 8),
         ("frame_index", "I64", [1], struct.pack("<q", 5))],
        {"views": '["view0", "view1"]'}))
    put("precomputed_teacher", "bf16.safetensors", safetensors(
        [("features", "BF16", [3, 1, 1, 1, 2], b"\x80\x3f" * 6),
         ("frame_index", "I64", [3], struct.pack("<3q", 2, 0, 1))]))


BDDL = """(define (problem LIBERO_Kitchen_Tabletop_Manipulation)
  (:domain robosuite)
  (:language put the red mug on the plate)
  (:regions
    (plate_init_region
        (:target kitchen_table)
        (:ranges ((-0.1 -0.1 0.1 0.1)))
        (:yaw_rotation ((0.0 0.0)))
    )
    (top_region
        (:target wooden_cabinet_1)
    )
  )
  (:fixtures
    kitchen_table - kitchen_table
    wooden_cabinet_1 - wooden_cabinet
  )
  (:objects
    red_mug_1 - red_coffee_mug
    plate_1 plate_2 - plate
  )
  (:obj_of_interest
    red_mug_1
    plate_1
    wooden_cabinet_1_top_region
  )
  (:init
    (On red_mug_1 kitchen_table_plate_init_region) ; a comment
    (Open wooden_cabinet_1_top_region)
  )
  (:goal
    (And (On red_mug_1 plate_1) (Not (Open wooden_cabinet_1_top_region)))
  )
)
"""


def bddl_seeds():
    put("bddl", "mug_on_plate.bddl", BDDL)
    put("bddl", "minimal.bddl", "(define (problem p) (:language go) (:objects a - b))\n")


def workspace_seeds():
    with open(os.path.join(ROOT, "samples", "configs", "sample_world.yaml")) as f:
        put("workspace_config", "sample_world.yaml", f.read())
    put("workspace_config", "rgbd_external_teacher.yaml", """version: 1
output_dir: out
sources:
  - name: lab
    kind: rgbd_episode
    path: recordings
    depth_scale: 0.001
    instruction: "put the cup on the plate"
ingest: {}
teacher_features:
  teacher: external
  views: [agentview]
  grid: [8, 8]
  external:
    command: [python3, tools/teachers/numpy_teacher.py]
    startup_timeout_s: 60
  precomputed:
    path: "features/{episode}.safetensors"
""")
    put("workspace_config", "anchors.yaml", """version: 1
sources:
  - &src {name: a, kind: rgbd_episode, path: x}
  - {name: b, kind: rgbd_episode, path: y, extra: [1, 2, {k: v}]}
teacher_features: {teacher: builtin}
""")


def identity(t=(0.0, 0.0, 0.0)):
    return {"translation_m": list(t), "rotation_wxyz": [1.0, 0.0, 0.0, 0.0]}


def episode_json(masks, frames=2, **extra):
    e = {
        "schema": "giftprep.rgbd_episode", "schema_version": 1, "episode_name": "seed",
        "instruction": "put the cup on the plate", "fps": 10, "num_frames": frames,
        "frame_name_format": "%06d.png", "camera": "camera.json",
        "rgb": {"dir": "rgb", "format": "png"},
        "depth": {"dir": "depth", "depth_scale": 0.001, "invalid_value": 0},
        "masks": masks, "robot": "robot.jsonl",
        "objects": [
            {"name": "cup", "id": 1, "kind": "object", "role_hints": ["anchor"],
             "symmetry": {"type": "continuous", "axis": [0, 0, 1]}},
            {"name": "plate", "id": 2, "kind": "object", "role_hints": ["target"], "arm": None},
            {"name": "table", "id": 3, "kind": "fixture"},
        ],
        "end_effectors": [{"name": "right", "arm": "right", "gripper": "parallel"}],
    }
    e.update(extra)
    return json.dumps(e, indent=1)


def camera_json(w=4, h=3, per_frame=False):
    ext = ({"mode": "per_frame", "file": "extrinsics.jsonl"} if per_frame else
           {"mode": "static", "world_from_cam": identity((0, 0, 1))})
    return json.dumps({"schema": "giftprep.rgbd_episode.camera", "schema_version": 1,
                       "name": "agentview", "width": w, "height": h,
                       "intrinsics": {"model": "pinhole", "fx": 4.0, "fy": 4.0, "cx": 1.5,
                                      "cy": 1.0},
                       "distortion": {"model": "opencv", "coeffs": [0, 0, 0, 0, 0]},
                       "extrinsics": ext}, indent=1)


def robot_jsonl(frames=2):
    return "\n".join(json.dumps({"frame": f, "timestamp_s": f * 0.1, "end_effectors": {
        "right": {"world_from_ee": identity((0.1 * f, 0, 0.5)), "gripper_closure": 0.5 * f}}})
        for f in range(frames)) + "\n"


def coco_masks():
    # 4x3 image, column-major runs starting with background.
    return json.dumps({"frames": [
        {"frame": 0, "objects": [
            {"id": 1, "segmentation": {"size": [3, 4], "counts": [2, 3, 7]}},
            {"id": 2, "segmentation": {"size": [3, 4], "counts": "534"}}]},
        {"frame": 1, "objects": []}]})


def rgbd_seeds():
    palette = [(0, 0, 0), (255, 0, 0), (0, 255, 0), (0, 0, 255)]
    mask_png = png(4, 3, [[0, 1, 1, 0], [2, 2, 0, 3], [0, 0, 0, 0]], 3, palette=palette)
    put("rgbd_episode", "palette_png", pack([
        ("episode.json", episode_json({"format": "palette_png", "dir": "masks",
                                       "labels": "masks/labels.json"})),
        ("camera.json", camera_json()), ("robot.jsonl", robot_jsonl()),
        ("masks/labels.json", json.dumps({"labels": {"1": "cup", "2": "plate", "3": "table"}})),
        ("masks/000000.png", mask_png), ("masks/000001.png", mask_png)]))
    put("rgbd_episode", "npy_per_frame_camera", pack([
        ("episode.json", episode_json({"format": "npy", "dir": "masks"}, frames=1)),
        ("camera.json", camera_json(per_frame=True)), ("robot.jsonl", robot_jsonl(1)),
        ("extrinsics.jsonl", json.dumps({"frame": 0, "world_from_cam": identity()}) + "\n"),
        ("masks/000000.npy", npy_u2(3, 4, [0, 1, 1, 0, 2, 2, 0, 3, 0, 0, 0, 0]))]))
    put("rgbd_episode", "coco_rle", pack([
        ("episode.json", episode_json({"format": "coco_rle", "file": "masks/masks.json"})),
        ("camera.json", camera_json()), ("robot.jsonl", robot_jsonl()),
        ("masks/masks.json", coco_masks())]))
    grey = png(4, 3, [[0, 255, 255, 0], [0, 0, 0, 0], [0, 0, 0, 0]], 0)
    put("rgbd_episode", "per_object_png", pack([
        ("episode.json", episode_json({"format": "per_object_png", "dir": "masks"}, frames=1,
                                      frame_name_format="frame_%04d.png")),
        ("camera.json", camera_json()), ("robot.jsonl", robot_jsonl(1)),
        ("masks/cup/000000.png", grey), ("masks/plate/000000.png", grey),
        ("masks/table/000000.png", grey)]))


def masks_seeds():
    palette = [(0, 0, 0), (9, 9, 9), (99, 99, 99)]
    put("masks", "palette_labels", pack([
        ("spec.json", json.dumps({"masks": {"format": "palette_png", "labels": "masks/labels.json"},
                                  "width": 4, "height": 3, "frames": 1})),
        ("masks/labels.json", json.dumps({"labels": {"1": "cup", "2": "plate"}})),
        ("masks/000000.png", png(4, 3, [[0, 1, 1, 0], [2, 2, 0, 0], [0, 0, 0, 1]], 3,
                                 palette=palette))]))
    put("masks", "grey_4bit", pack([
        ("spec.json", json.dumps({"masks": {}, "width": 4, "height": 1, "frames": 1})),
        ("masks/000000.png", png(4, 1, [[0x12, 0x00]], 0, bit_depth=4))]))
    put("masks", "npy", pack([
        ("spec.json", json.dumps({"masks": {"format": "npy"}, "width": 2, "height": 2,
                                  "frames": 2})),
        ("masks/000000.npy", npy_u2(2, 2, [0, 1, 300, 2])),
        ("masks/000001.npy", npy_u2(2, 2, [0, 0, 0, 0]))]))
    put("masks", "coco_rle", pack([
        ("spec.json", json.dumps({"masks": {"format": "coco_rle"}, "width": 4, "height": 3,
                                  "frames": 2})),
        ("masks/masks.json", coco_masks())]))
    grey = png(2, 2, [[0, 1], [1, 0]], 0)
    put("masks", "per_object", pack([
        ("spec.json", json.dumps({"masks": {"format": "per_object_png", "dir": "m"}, "width": 2,
                                  "height": 2, "frames": 1})),
        ("m/cup/000000.png", grey), ("m/plate/000000.png", grey), ("m/lid/.keep", "")]))


def frame_name_seeds():
    for i, s in enumerate(["%06d.png", "frame_%4d.jpg", "rgb_%%_%05d.png", "%d", "%012d.npy"]):
        put("frame_names", "format_%d" % i, s)


def teacher_seeds():
    hello = {"type": "hello", "protocol": "giftprep-teacher/1", "teacher_id": "fuzz-seed",
             "grid": [2, 2], "dim": 3, "inputs": ["rgb", "depth"]}

    def features(frame, dtype, with_valid=True):
        item = 4 if dtype == "F32" else 2
        tensors = [{"name": "features", "dtype": dtype, "shape": [1, 2, 2, 3],
                    "bytes": 12 * item}]
        body = f32([0.25 * i for i in range(12)]) if dtype == "F32" else b"\x00\x3c" * 12
        if with_valid:
            tensors.append({"name": "valid", "dtype": "U8", "shape": [1, 2, 2], "bytes": 4})
            body += bytes([1, 0, 1, 1])
        return (json.dumps({"type": "features", "frame": frame, "tensors": tensors}) +
                "\n").encode() + body

    line = (json.dumps(hello) + "\n").encode()
    put("teacher_protocol", "two_frames", line + features(0, "F32") + features(1, "F16", False))
    err = json.dumps({"type": "error", "frame": 0, "message": "out of memory"}) + "\n"
    put("teacher_protocol", "error_then_frame", line + err.encode() + features(1, "F32"))
    rgb_only = dict(hello, inputs=["rgb"], grid=[1, 1], dim=1)
    put("teacher_protocol", "hello_only", json.dumps(rgb_only) + "\n")


def npy(shape, descr="<f8", values=None):
    """An .npy v1 file of float64 values 0, 1, 2, ... (what np.save writes)."""
    header = "{'descr': '%s', 'fortran_order': False, 'shape': %s, }" % (descr, repr(tuple(shape)))
    header += " " * ((64 - (10 + len(header) + 1) % 64) % 64) + "\n"
    count = 1
    for n in shape:
        count *= n
    data = struct.pack("<%dd" % count, *(values or range(count)))
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + data


def npz(members, compression):
    import io
    import zipfile
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression) as z:
        for name, data in members.items():
            # A fixed date, so that the seeds come out the same on every run.
            z.writestr(zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)), data, compression)
    return buf.getvalue()


def robocasa_seeds():
    import gzip
    import zipfile
    put("robocasa_files", "states_stored.npz", npz({"states.npy": npy((3, 4))}, zipfile.ZIP_STORED))
    put("robocasa_files", "states_deflated.npz",
        npz({"states.npy": npy((5, 3))}, zipfile.ZIP_DEFLATED))
    put("robocasa_files", "two_arrays.npz",
        npz({"qpos.npy": npy((2,)), "states.npy": npy((1, 2))}, zipfile.ZIP_DEFLATED))
    put("robocasa_files", "model.xml.gz",
        gzip.compress(b"<?xml version='1.0' encoding='utf-8'?>\n<mujoco><worldbody/></mujoco>",
                      mtime=0))
    put("robocasa_files", "ep_meta.json", json.dumps({
        "layout_id": 0, "style_id": 0,
        "object_cfgs": [{"name": "obj", "type": "object", "info": {"cat": "kettle_electric"}},
                        {"name": "obj_container", "info": {"cat": "plate"}},
                        {"name": "distr_counter", "info": {"cat": "can"}}],
        "fixtures": {"counter_main": {"cls": "Counter"}, "sink_main": {"cls": "Sink"}},
        "lang": "put the {obj_lang} on the {obj_container}",
        "fixture_refs": {"counter": "counter_main"},
        "cam_configs": {"robot0_eye_in_hand": {"pos": [0, 0, 0.1], "quat": [1, 0, 0, 0],
                                               "parent_body": "robot0_right_hand",
                                               "camera_attribs": {"fovy": "75"}},
                        "robot0_agentview_left": {"pos": [1, 2, 3], "quat": [0, 1, 0, 0]}}}))


if __name__ == "__main__":
    safetensors_seeds()
    precomputed_seeds()
    bddl_seeds()
    workspace_seeds()
    rgbd_seeds()
    masks_seeds()
    frame_name_seeds()
    teacher_seeds()
    robocasa_seeds()
