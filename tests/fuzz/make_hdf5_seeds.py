#!/usr/bin/env python3
"""Writes the seeds of the hdf5_source fuzz target into tests/fuzz/corpus/hdf5_source/.

One small file (about 10 KB) per layout the reader detects: LIBERO (embedded BDDL, agentview_rgb
images), robomimic (env_args, agentview_image images) and robosuite's raw collection. Unlike
make_seeds.py it needs h5py, which the project does not use: run it from a scratch environment
(python3 -m venv --system-site-packages /tmp/h5 && /tmp/h5/bin/pip install h5py) and commit what
it writes.
"""
import json
import os

import h5py
import numpy as np

out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "corpus", "hdf5_source")
os.makedirs(out, exist_ok=True)
bddl = """(define (problem mug_on_plate)
  (:domain robosuite)
  (:language put the mug on the plate)
  (:objects mug_1 - mug plate_1 - plate)
  (:obj_of_interest mug_1 plate_1)
  (:init (On mug_1 table))
  (:goal (On mug_1 plate_1)))"""
xml = '<mujoco model="m"><worldbody><body name="b"><geom size="0.1"/></body></worldbody></mujoco>'
str_t = h5py.string_dtype("utf-8")
def demo(g, name, frames, nq=3, images=None):
    d = g.create_group(name)
    d.attrs["model_file"] = xml
    d.attrs["num_samples"] = frames
    d.create_dataset("states", data=np.arange(frames * (1 + 2 * nq), dtype=np.float64).reshape(frames, -1))
    d.create_dataset("actions", data=np.zeros((frames, 7), np.float32))
    d.create_dataset("rewards", data=np.zeros(frames, np.float64))
    d.create_dataset("dones", data=np.eye(1, frames, frames - 1, dtype=np.uint8)[0])
    if images:
        for key in images:
            d.create_dataset("obs/" + key, data=np.full((frames, 4, 4, 3), 7, np.uint8))
def write(path, attrs, images=None, demos=2):
    with h5py.File(path, "w", libver="latest") as f:
        g = f.create_group("data")
        for k, v in attrs.items():
            g.attrs[k] = v
        for i in range(demos):
            demo(g, "demo_%d" % (i + 1), 2 + i, images=images)
write(os.path.join(out, "libero.hdf5"), {
    "problem_info": json.dumps({"language_instruction": "put the mug on the plate"}),
    "bddl_file_name": "mug.bddl", "bddl_file_content": bddl,
    "env_name": "Libero_Tabletop_Manipulation", "macros_image_convention": "opengl"},
    images=["agentview_rgb"])
write(os.path.join(out, "robomimic.hdf5"), {
    "env_args": json.dumps({"env_name": "Lift", "env_version": "1.4.1", "type": 1,
                            "env_kwargs": {"camera_names": ["agentview"]}})},
    images=["agentview_image"])
write(os.path.join(out, "robosuite_raw.hdf5"), {
    "env": "Lift", "repository_version": "1.5.1", "date": "12-17-2026"}, demos=1)
