#!/usr/bin/env python3
"""Builds RoboCasa-style test data with the real robosuite (1.5.x from PyPI).

RoboCasa's kitchen assets cannot be downloaded, so the scenes are robosuite's own TableArena with
robosuite's own objects, named as RoboCasa names them (`obj`, `obj_container`, `distr_table`),
and cameras named as RoboCasa's (`robot0_agentview_left`, `robot0_agentview_right`,
`robot0_eye_in_hand`). Two tasks, one robot each, scripted demos:

  PickPlaceTableToPlate     Panda, BASIC composite controller (OSC_POSE arm + gripper): reach,
                            grasp and lift `obj` (2 demos, different placements).
  PickPlaceTableToPlateGR1  GR1ArmsOnly with Fourier hands, BASIC (no mink): the right hand,
                            rolled and pitched fingers-down, comes down over `obj` (placed near
                            the right shoulder), closes on it (first hand contact is `obj`), opens
                            and backs up; the cube stays on the table (2 demos, 60 frames). Its
                            ep_meta "lang" keeps the placeholder "{obj_lang}" unresolved.

Written under --out DIR, per task (facts followed: robocasa be22d659, lerobot 0.3.3):

  hdf5/<Task>.hdf5   RoboCasa HDF5 v0.2 (robomimic-like): /data attrs env_args (JSON with
                     env_name, env_version, type 1, env_kwargs), total, date, time,
                     robocasa_version, robosuite_version, mujoco_version, env, env_info;
                     /data/demo_<i> attrs model_file (env.sim.model.get_xml(), asset paths
                     re-rooted onto a recording machine), ep_meta (JSON), num_samples;
                     datasets states ([time, qpos, qvel] before each action), actions (env.step
                     order), rewards, dones, obs/<cam>_image (uint8, upright) and low-dim obs.
  lerobot/<Task>/20261225/lerobot/
                     RoboCasa365 = LeRobot v2.1: meta/{info.json, tasks.jsonl, episodes.jsonl,
                     episodes_stats.jsonl, modality.json}, data/chunk-000/episode_*.parquet
                     (observation.state / action as fixed-size list<double>), videos/chunk-000/
                     observation.images.<cam>/episode_*.mp4 (h264 yuv420p crf 23, 20 fps),
                     extras/dataset_meta.json, extras/episode_*/{ep_meta.json, model.xml.gz,
                     states.npz}.
  truth/<Task>.npz   per demo: instance mask of `obj` per camera on every 3rd frame (upright),
                     thumb-tip/index-tip distances per GR1 hand (bodies and sites), Panda
                     finger qpos, end-effector site positions.
  summary.json       the facts printed at the end.

Frame t of every layout is the observation before action t, rendered from states[t]: the env
runs mj_forward before it samples observations, so images and state agree exactly.
Speed on llvmpipe: the arena's materials get reflectance 0 (MuJoCo's reflection pass doubles the
render time); nothing else of robosuite's scene is changed.

Run:  MUJOCO_GL=egl .venv/bin/python samples/robocasa/make_robocasa_demos.py --out DIR
"""

import argparse
import datetime
import gzip
import json
import os
import re
import time
import xml.etree.ElementTree as ET
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import av  # noqa: E402
import h5py  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402
import robosuite  # noqa: E402
import robosuite.utils.transform_utils as T  # noqa: E402
from robosuite.utils.log_utils import ROBOSUITE_DEFAULT_LOGGER  # noqa: E402
from robosuite.controllers import load_composite_controller_config  # noqa: E402
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv  # noqa: E402
from robosuite.models.arenas import TableArena  # noqa: E402
from robosuite.models.objects import BoxObject, CanObject  # noqa: E402
from robosuite.models.tasks import ManipulationTask  # noqa: E402

ROBOSUITE_DEFAULT_LOGGER.setLevel("ERROR")
FPS = 20
IMG = 128
CAMERAS = ["robot0_agentview_left", "robot0_agentview_right", "robot0_eye_in_hand"]
TRUTH_EVERY = 3
DATE_DIR = "20261225"
RECORDER_ROBOSUITE = "/home/recorder/miniforge3/envs/robocasa/lib/python3.10/site-packages/robosuite/"
RECORDER_OBJECTS = "/home/recorder/robocasa/robocasa/models/assets/objects/objaverse"
TABLE_TOP = np.array([0.0, 0.0, 0.8])
# Fixed world cameras: (position, look-at point), front-left / front-right of the table.
FIXED_CAMS = {
    "robot0_agentview_left": ([0.55, 0.45, 1.35], [-0.15, 0.0, 0.85]),
    "robot0_agentview_right": ([0.55, -0.45, 1.35], [-0.15, 0.0, 0.85]),
}
FIXED_FOVY = "60"
# How far model_file's copies of the world cameras are moved from where cam_configs put them.
CAMERA_DISPLACEMENT_M = np.array([0.0, 0.0, 0.4])
# Object name -> (RoboCasa category, placement region centre (x, y) and size on the table top).
OBJECTS = {
    "obj": ("cube", [0.0, 0.0], [0.08, 0.08]),
    "obj_container": ("plate", [0.0, 0.2], [0.04, 0.04]),
    "distr_table": ("can", [0.05, -0.2], [0.04, 0.04]),
}
# GR1's right hand reaches the table top only near its shoulder (x -0.55, y -0.13, z 1.31), so
# its cube region sits in front of the right hand and the can is moved out of the hand's way.
GR1_OBJECTS = dict(OBJECTS, obj=("cube", [-0.22, -0.2], [0.03, 0.03]),
                   distr_table=("can", [0.1, -0.3], [0.04, 0.04]))
TASKS = [
    dict(name="PickPlaceTableToPlate", robot="Panda", seeds=[1, 2], policy="pick", objects=OBJECTS,
         lang="pick the cube from the table and place it on the plate"),
    dict(name="PickPlaceTableToPlateGR1", robot="GR1ArmsOnly", seeds=[3, 4], policy="squeeze",
         objects=GR1_OBJECTS, lang="pick the {obj_lang} from the table and place it on the plate"),
]


# ----------------------------------------------------------------------------------------------
# The environment
# ----------------------------------------------------------------------------------------------

def look_at_quat(pos, target):
    """MuJoCo camera quaternion (w, x, y, z): the camera looks along its -z, +y up."""
    fwd = np.asarray(target, float) - np.asarray(pos, float)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.stack([right, up, -fwd], axis=1).flatten())
    return quat


class TablePnPEnv(ManipulationEnv):
    """One robot at robosuite's TableArena with a cube `obj`, a flat plate `obj_container` and a
    can `distr_table`, placed from `self.placement` ({name: (x, y)} on the table top)."""

    def __init__(self, robots, **kwargs):
        self.placement = {name: cfg[1] for name, cfg in OBJECTS.items()}
        super().__init__(robots=robots, **kwargs)

    def _load_model(self):
        super()._load_model()
        robot_model = self.robots[0].robot_model
        robot_model.set_base_xpos(robot_model.base_xpos_offset["table"](0.8))
        self._name_hand_camera(robot_model)
        arena = TableArena(table_full_size=(0.8, 0.8, 0.05), table_offset=TABLE_TOP)
        arena.set_origin([0, 0, 0])
        for material in arena.asset.iter("material"):
            material.set("reflectance", "0")
        for cam, (pos, target) in FIXED_CAMS.items():
            arena.set_camera(cam, pos, look_at_quat(pos, target), camera_attribs={"fovy": FIXED_FOVY})
        self.objs = {
            "obj": BoxObject(name="obj", size=[0.021, 0.021, 0.021], rgba=[0.1, 0.7, 0.2, 1]),
            "obj_container": BoxObject(name="obj_container", size=[0.08, 0.08, 0.008],
                                       rgba=[0.95, 0.95, 0.9, 1]),
            "distr_table": CanObject(name="distr_table"),
        }
        self.model = ManipulationTask(mujoco_arena=arena, mujoco_robots=[robot_model],
                                      mujoco_objects=list(self.objs.values()))

    @staticmethod
    def _name_hand_camera(robot_model):
        """GR1's own right-hand camera becomes RoboCasa's robot0_eye_in_hand (Panda has one)."""
        for cam in robot_model.worldbody.iter("camera"):
            if cam.get("name") == "robot0_eye_in_right_hand":
                cam.set("name", "robot0_eye_in_hand")

    def _reset_internal(self):
        super()._reset_internal()
        for name, obj in self.objs.items():
            x, y = self.placement[name]
            z = TABLE_TOP[2] - obj.bottom_offset[2] + 0.002
            self.sim.data.set_joint_qpos(obj.joints[0], np.array([x, y, z, 1, 0, 0, 0]))
        self.sim.forward()

    def _update_observables(self, force=False):
        # robosuite samples observables on the first substep of a control step; here they are
        # computed only when forced, i.e. once at the end of each step (see _get_observations),
        # after mj_forward (mj_step2 leaves xpos one substep behind qpos), so an observation is
        # rendered from exactly sim.get_state().
        if force:
            self.sim.forward()
            super()._update_observables(force=True)

    def _get_observations(self, force_update=False):
        return super()._get_observations(force_update=True)

    def reward(self, action=None):
        return float(self._check_success())

    def _check_success(self):
        body = self.sim.model.body_name2id(self.objs["obj"].root_body)
        return bool(self.sim.data.body_xpos[body][2] > TABLE_TOP[2] + 0.06)


def env_kwargs(robot):
    """The keyword arguments the env is made with (also recorded as env_args.env_kwargs)."""
    return dict(
        robots=robot,
        controller_configs=load_composite_controller_config(controller="BASIC", robot=robot),
        has_renderer=False, has_offscreen_renderer=True, use_camera_obs=True,
        camera_names=list(CAMERAS), camera_heights=IMG, camera_widths=IMG, camera_depths=False,
        camera_segmentations="instance", control_freq=FPS, horizon=500, ignore_done=True,
        hard_reset=False, lite_physics=True, renderer="mjviewer",
    )


# ----------------------------------------------------------------------------------------------
# Names read from the composed model
# ----------------------------------------------------------------------------------------------

def model_names(env):
    """Names the truth needs, found in the composed model (prefixes not guessed)."""
    m = env.sim.model._model
    bodies = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) or "" for i in range(m.nbody)]
    sites = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) or "" for i in range(m.nsite)]
    robot = env.robots[0]
    names = {"grip_sites": {arm: robot.gripper[arm].important_sites["grip_site"] for arm in robot.arms},
             "eef_body": dict(robot.robot_model.eef_name),
             "finger_joints": {arm: list(robot.gripper[arm].joints) for arm in robot.arms},
             "object_root_bodies": {n: o.root_body for n, o in env.objs.items()},
             "hands": {}}
    for arm, gripper in robot.gripper.items():
        prefix, side = gripper.naming_prefix, "R" if arm == "right" else "L"
        thumb_b = find_name(bodies, prefix, f"{side}_thumb_distal_link")
        index_b = find_name(bodies, prefix, f"{side}_index_intermediate_link")
        if thumb_b and index_b:
            names["hands"][arm] = {"thumb_body": thumb_b, "index_body": index_b,
                                   "thumb_site": find_name(sites, prefix, f"{side}_thumb_distal_link"),
                                   "index_site": find_name(sites, prefix, f"{side}_index_intermediate_link")}
    return names


def find_name(names, prefix, suffix):
    """The first model name with the gripper's prefix and the given ending, or None."""
    return next((n for n in names if n.startswith(prefix) and n.endswith(suffix)), None)


def camera_configs(env):
    """RoboCasa-style cam_configs from the compiled model (pos/quat relative to the parent)."""
    m = env.sim.model._model
    out = {}
    for cam in CAMERAS:
        cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, cam)
        cfg = {"pos": m.cam_pos[cid].tolist(), "quat": m.cam_quat[cid].tolist()}
        if m.cam_bodyid[cid] != 0:
            cfg["parent_body"] = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.cam_bodyid[cid])
        cfg["camera_attribs"] = {"fovy": f"{m.cam_fovy[cid]:g}"}
        out[cam] = cfg
    return out


# ----------------------------------------------------------------------------------------------
# Scripted policies: action from the observation, laid out by the composite controller's split
# ----------------------------------------------------------------------------------------------

def arm_action(eef, target, gain=1.0 / 0.05):
    """OSC_POSE delta: position toward target (output_max 0.05 m), orientation held."""
    return np.concatenate([np.clip((target - eef) * gain, -1, 1), np.zeros(3)])


def compose_action(env, parts):
    """Fills env.robots[0].composite_controller._action_split_indexes with parts (name -> vec)."""
    split = env.robots[0].composite_controller._action_split_indexes
    action = np.zeros(env.action_dim)
    for name, (a, b) in split.items():
        if name in parts:
            action[a:b] = parts[name]
    return action


def obj_pos(env):
    return np.array(env.sim.data.get_body_xpos(env.objs["obj"].root_body))


def pick_policy(env, obs, t, mem):
    """Panda: above the cube, down, close, lift."""
    cube, eef = obj_pos(env), obs["robot0_eef_pos"]
    if t < 16:
        target, grip = cube + [0, 0, 0.10], -1
    elif t < 28:
        target, grip = cube + [0, 0, 0.0], -1
    elif t < 36:
        mem.setdefault("grasp", eef.copy())
        target, grip = mem["grasp"], 1
    else:
        target, grip = mem["grasp"] + [0, 0, 0.15], 1
    return compose_action(env, {"right": arm_action(eef, target), "right_gripper": [grip]})


# GR1 grasp, found by probing. The Fourier hand starts with fingers along +x, palm toward +y and
# thumb up; held level, the wrist hits its pitch limit (palm against the wrist link) before the
# hand gets near the table. So the hand is rolled palm-down-inward and pitched fingers-down.
GR1_ROLL, GR1_PITCH = -0.8, 0.9
# Eef target relative to the cube: 0.10 m back along the fingers, then 4 cm forward, 2 cm outward
# and 5 cm up: the fingertips stop just above the cube and close down over it (lower, they
# touch the table first).
GR1_REACH, GR1_GRASP_SHIFT = 0.10, np.array([0.04, -0.02, 0.05])
GR1_ABOVE = np.array([0.0, 0.0, 0.12])  # first waypoint: above the grasp, nothing touched
# Phase ends: above, descend, close (keeps descending), open in place, back up (so that the right
# agentview camera, which the hand blocks over the cube, sees the cube again) = frames.
GR1_PHASES = (14, 22, 34, 38, 60)
# Closed hand: all fingers and the thumb bent, thumb yaw at mid (at full yaw the thumb runs into
# the middle finger and the thumb-index gap stays ~0.055 m; at mid it closes to ~0.035 m).
GR1_CLOSED = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0])
GR1_POS_GAIN = 10.0  # proportional below 0.1 m error: saturating (20/m) overshoots and couples axes
GR1_ORI_GAIN = 2.0  # 1/rad, orientation output_max is 0.5 rad per step


def hand_rotation(roll, pitch):
    """World-frame rotation (quat x, y, z, w): roll about x, then pitch about y."""
    mat = T.quat2mat(T.axisangle2quat(np.array([0.0, pitch, 0.0]))) @ \
        T.quat2mat(T.axisangle2quat(np.array([roll, 0.0, 0.0])))
    return T.mat2quat(mat)


def pose_action(eef_pos, eef_quat, target_pos, target_quat):
    """OSC_POSE delta (base frame = world here): proportional toward a held target pose."""
    pos = np.clip((target_pos - eef_pos) * GR1_POS_GAIN, -1, 1)
    ori = np.clip(T.quat2axisangle(T.quat_distance(target_quat, eef_quat)) * GR1_ORI_GAIN, -1, 1)
    return np.concatenate([pos, ori])


def squeeze_policy(env, obs, t, mem):
    """GR1: right hand above the cube, down beside it, close the Fourier hand over it, open it."""
    if not mem:
        rot = hand_rotation(GR1_ROLL, GR1_PITCH)
        fingers = T.quat2mat(rot) @ np.array([1.0, 0.0, 0.0])  # initial finger axis is +x
        mem.update(left=obs["robot0_left_eef_pos"].copy(),
                   quat=T.quat_multiply(rot, obs["robot0_right_eef_quat"]),
                   grasp=obj_pos(env) - GR1_REACH * fingers + GR1_GRASP_SHIFT)
    above, descend, close, opened, _ = GR1_PHASES
    target = mem["grasp"] + (GR1_ABOVE if t < above or t >= opened else 0.0)
    dof = env.robots[0].gripper["right"].dof
    hand = GR1_CLOSED if descend <= t < close else np.full(dof, -1.0)
    right = pose_action(obs["robot0_right_eef_pos"], obs["robot0_right_eef_quat"], target, mem["quat"])
    return compose_action(env, {
        "right": right, "left": arm_action(obs["robot0_left_eef_pos"], mem["left"]),
        "right_gripper": hand, "left_gripper": np.full(dof, -1.0)})


POLICIES = {"pick": (pick_policy, 50), "squeeze": (squeeze_policy, GR1_PHASES[-1])}


# ----------------------------------------------------------------------------------------------
# Recording
# ----------------------------------------------------------------------------------------------

def state_keys(env):
    """robosuite observation keys that make observation.state (per arm: eef pos, quat, gripper)."""
    keys = []
    for pf in env._get_arm_prefixes(env.robots[0]):
        keys += [f"{pf}eef_pos", f"{pf}eef_quat", f"{pf}gripper_qpos"]
    return keys


def place_objects(env, objects, seed):
    """Samples each object's (x, y) in its region, like a RoboCasa placement config."""
    rng = np.random.default_rng(seed)
    env.placement = {n: (np.asarray(c) + rng.uniform(-0.5, 0.5, 2) * np.asarray(s)).tolist()
                     for n, (_, c, s) in objects.items()}


def enable_segmentation(env, on):
    """robosuite's instance segmentation is rendered only for the frames the truth keeps."""
    for cam in CAMERAS:
        env.modify_observable(f"{cam}_segmentation_instance", "enabled", on)


def frame_truth(env, names, obs, obj_seg_id):
    """Per-frame truth: masks of obj (truth frames only), hand distances, finger qpos, grip sites."""
    d = env.sim.data
    out = {"mask": {cam: obs[f"{cam}_segmentation_instance"][::-1, :, 0] == obj_seg_id
                    for cam in CAMERAS if f"{cam}_segmentation_instance" in obs},
           "finger_qpos": np.concatenate([[d.get_joint_qpos(j) for j in js]
                                          for js in names["finger_joints"].values()]),
           "grip_site_pos": np.concatenate([d.get_site_xpos(s) for s in names["grip_sites"].values()])}
    for arm, h in names["hands"].items():
        body_gap = d.get_body_xpos(h["thumb_body"]) - d.get_body_xpos(h["index_body"])
        out[f"{arm}_thumb_index_body"] = np.linalg.norm(body_gap)
        if h["thumb_site"] and h["index_site"]:
            site_gap = d.get_site_xpos(h["thumb_site"]) - d.get_site_xpos(h["index_site"])
            out[f"{arm}_thumb_index_site"] = np.linalg.norm(site_gap)
    return out


def contact_watch(env):
    """(right-hand geom ids, robot geom ids, geom id -> entity) for the contact summary: an object
    geom maps to its object name (`obj`, ...), any other scene geom to its body's name."""
    m = env.sim.model._model
    body = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g]) or "world"  # noqa: E731
    robot = env.robots[0]
    hand_prefix = robot.gripper["right"].naming_prefix
    robot_prefixes = (robot.robot_model.naming_prefix,) + tuple(gr.naming_prefix for gr in robot.gripper.values())
    roots = {o.root_body: n for n, o in env.objs.items()}
    hand = {g for g in range(m.ngeom) if body(g).startswith(hand_prefix)}
    robot_geoms = {g for g in range(m.ngeom) if body(g).startswith(robot_prefixes)}
    return hand, robot_geoms, {g: roots.get(body(g), body(g)) for g in range(m.ngeom)}


def hand_contact(env, watch):
    """Sorted scene entities the right hand touches in the current state (mj_forward done)."""
    hand, robot_geoms, entity = watch
    d = env.sim.data._data
    touched = set()
    for c in d.contact[:d.ncon]:
        pair = {int(c.geom1), int(c.geom2)}
        if pair & hand:
            touched |= {entity[g] for g in pair - robot_geoms}
    return sorted(touched)


def record_demo(env, task, seed):
    """Runs one scripted demo; returns its arrays, model_file and ep_meta."""
    place_objects(env, task["objects"], seed)
    enable_segmentation(env, True)
    obs = env.reset()
    model_file = displaced_world_cameras(rerooted_model_xml(env.sim.model.get_xml()))
    names = model_names(env)
    obj_seg_id = list(env.model.instances_to_ids.keys()).index("obj") + 1
    policy, steps = POLICIES[task["policy"]]
    keys, mem = state_keys(env), {}
    watch = contact_watch(env)
    rec = {k: [] for k in ("states", "actions", "rewards", "state_vec", "truth", "hand_contact")}
    rec["images"] = {cam: [] for cam in CAMERAS}
    rec["lowdim"] = {k: [] for k in keys}
    for t in range(steps):
        rec["states"].append(env.sim.get_state().flatten())
        for cam in CAMERAS:
            rec["images"][cam].append(obs[f"{cam}_image"][::-1])
        for k in keys:
            rec["lowdim"][k].append(np.asarray(obs[k], float))
        rec["state_vec"].append(np.concatenate([obs[k] for k in keys]).astype(np.float64))
        rec["truth"].append(frame_truth(env, names, obs, obj_seg_id))
        rec["hand_contact"].append(hand_contact(env, watch))
        action = policy(env, obs, t, mem)
        enable_segmentation(env, (t + 1) % TRUTH_EVERY == 0)
        obs, reward, _, _ = env.step(action)
        rec["actions"].append(action)
        rec["rewards"].append(reward)
    rec["success"] = bool(env._check_success())
    rec["final_obj_z"] = float(obj_pos(env)[2])
    rec["model_file"] = model_file
    rec["ep_meta"] = ep_meta(env, task)
    rec["names"] = names
    return rec


def rerooted_model_xml(xml):
    """Asset files re-rooted as on the recording machine: .../site-packages/robosuite/<rest>."""
    def sub(match):
        path = match.group(2)
        if "robosuite/" in path:
            path = RECORDER_ROBOSUITE + path.rsplit("robosuite/", 1)[1]
        return f'{match.group(1)}="{path}"'
    return re.sub(r'\b(file)="([^"]*)"', sub, xml)


def displaced_world_cameras(xml):
    """The world-fixed cameras written CAMERA_DISPLACEMENT_M off in model_file.

    RoboCasa's own files hold every camera where its cam_configs put it; here the two agentview
    cameras are moved, so that a reader gets the recorded views back only by placing the
    cam_configs into the model, as RoboCasa's playback (Kitchen.edit_model_xml) does."""
    root = ET.fromstring(xml)
    for cam in root.iter("camera"):
        if cam.get("name") in FIXED_CAMS:
            pos = np.array([float(v) for v in cam.get("pos").split()]) + CAMERA_DISPLACEMENT_M
            cam.set("pos", " ".join(f"{v:.6g}" for v in pos))
    return ET.tostring(root, encoding="unicode")


def ep_meta(env, task):
    """RoboCasa's ep_meta key layout for this scene."""
    cfgs = []
    for name, (cat, centre, size) in task["objects"].items():
        cfgs.append({"name": name, "type": "object",
                     "placement": {"fixture": "table", "size": list(size), "pos": list(centre)},
                     "info": {"cat": cat, "groups": ["all"],
                              "mjcf_path": f"{RECORDER_OBJECTS}/{cat}/{cat}_0/model.xml"}})
    base = env.sim.data.get_body_xpos(env.robots[0].robot_model.root_body)
    return {"layout_id": 0, "style_id": 0, "object_cfgs": cfgs,
            "fixtures": {"table": {"cls": "TableArena"}}, "gen_textures": {},
            "lang": task["lang"], "fixture_refs": {"counter": "table"},
            "cam_configs": camera_configs(env),
            "init_robot_base_pos": base.tolist(), "init_robot_base_ori": [0, 0, 0]}


# ----------------------------------------------------------------------------------------------
# HDF5 (RoboCasa v0.2, robomimic-like)
# ----------------------------------------------------------------------------------------------

def data_attrs(task, kwargs, total):
    """The /data attributes RoboCasa writes."""
    now = datetime.datetime.now()
    env_args = {"env_name": task["name"], "env_version": robosuite.__version__, "type": 1,
                "env_kwargs": kwargs}
    info = {"env_name": task["name"], "robots": kwargs["robots"],
            "controller_configs": kwargs["controller_configs"]}
    return {"env_args": json.dumps(env_args), "total": int(total),
            "date": f"{now.month}-{now.day}-{now.year}", "time": f"{now.hour}:{now.minute}:{now.second}",
            "robocasa_version": "0.2.0", "robosuite_version": robosuite.__version__,
            "mujoco_version": mujoco.__version__, "env": task["name"], "env_info": json.dumps(info)}


def write_hdf5(path, attrs, demos):
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        for k, v in attrs.items():
            data.attrs[k] = v
        for i, rec in enumerate(demos, start=1):
            g = data.create_group(f"demo_{i}")
            n = len(rec["actions"])
            g.attrs["model_file"] = rec["model_file"]
            g.attrs["ep_meta"] = json.dumps(rec["ep_meta"])
            g.attrs["num_samples"] = n
            g.create_dataset("states", data=np.asarray(rec["states"], np.float64))
            g.create_dataset("actions", data=np.asarray(rec["actions"], np.float64))
            g.create_dataset("rewards", data=np.asarray(rec["rewards"], np.float64))
            g.create_dataset("dones", data=(np.arange(n) == n - 1).astype(np.int64))
            for cam in CAMERAS:
                g.create_dataset(f"obs/{cam}_image", data=np.asarray(rec["images"][cam], np.uint8),
                                 compression="gzip", compression_opts=4)
            for k, v in rec["lowdim"].items():
                g.create_dataset(f"obs/{k}", data=np.asarray(v, np.float64))


# ----------------------------------------------------------------------------------------------
# LeRobot v2.1 (RoboCasa365)
# ----------------------------------------------------------------------------------------------

VIDEO_INFO = {"video.height": IMG, "video.width": IMG, "video.codec": "h264",
              "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": FPS,
              "video.channels": 3, "has_audio": False}


def lerobot_features(state_dim, action_dim, state_names):
    feats = {f"observation.images.{cam}": {"dtype": "video", "shape": [IMG, IMG, 3],
                                           "names": ["height", "width", "channel"], "info": VIDEO_INFO}
             for cam in CAMERAS}
    feats["observation.state"] = {"dtype": "float64", "shape": [state_dim], "names": state_names}
    feats["action"] = {"dtype": "float64", "shape": [action_dim], "names": None}
    feats["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    for k in ("frame_index", "episode_index", "index", "task_index"):
        feats[k] = {"dtype": "int64", "shape": [1], "names": None}
    return feats


def hf_features_meta(state_dim, action_dim):
    """The `huggingface` schema metadata HF datasets writes (Sequence with a length)."""
    def seq(n):
        return {"feature": {"dtype": "float64", "_type": "Value"}, "length": n, "_type": "Sequence"}
    feats = {"observation.state": seq(state_dim), "action": seq(action_dim),
             "timestamp": {"dtype": "float32", "_type": "Value"}}
    for k in ("frame_index", "episode_index", "index", "task_index"):
        feats[k] = {"dtype": "int64", "_type": "Value"}
    return json.dumps({"info": {"features": feats}})


def write_parquet(path, rec, ep, start, task_index):
    n = len(rec["actions"])
    state = np.asarray(rec["state_vec"], np.float64)
    action = np.asarray(rec["actions"], np.float64)
    fixed = lambda a: pa.FixedSizeListArray.from_arrays(pa.array(a.ravel()), a.shape[1])  # noqa: E731
    table = pa.table({
        "observation.state": fixed(state), "action": fixed(action),
        "timestamp": pa.array((np.arange(n) / FPS).astype(np.float32)),
        "frame_index": pa.array(np.arange(n, dtype=np.int64)),
        "episode_index": pa.array(np.full(n, ep, np.int64)),
        "index": pa.array(np.arange(start, start + n, dtype=np.int64)),
        "task_index": pa.array(np.full(n, task_index, np.int64)),
    })
    table = table.replace_schema_metadata({"huggingface": hf_features_meta(state.shape[1], action.shape[1])})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def write_video(path, frames):
    """h264 (libx264) yuv420p crf 23 at 20 fps through PyAV; frames upright RGB."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=FPS)
        stream.width, stream.height, stream.pix_fmt = IMG, IMG, "yuv420p"
        stream.options = {"crf": "23"}
        for frame in frames:
            image = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
            for packet in stream.encode(image):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def stats(x):
    """LeRobot per-episode stats of an (N, ...) array over axis 0 (images: per channel)."""
    x = np.asarray(x, np.float64)
    axes = (0, 1, 2) if x.ndim == 4 else (0,)
    keep = lambda a: a.reshape(-1, 1, 1).tolist() if x.ndim == 4 else np.atleast_1d(a).tolist()  # noqa: E731
    return {"min": keep(x.min(axes)), "max": keep(x.max(axes)), "mean": keep(x.mean(axes)),
            "std": keep(x.std(axes)), "count": [len(x)]}


def episode_stats(rec, ep, start):
    n = len(rec["actions"])
    out = {f"observation.images.{cam}": stats(np.asarray(rec["images"][cam][::5]) / 255.0) for cam in CAMERAS}
    out.update({"observation.state": stats(rec["state_vec"]), "action": stats(rec["actions"]),
                "timestamp": stats(np.arange(n) / FPS), "frame_index": stats(np.arange(n)),
                "episode_index": stats(np.full(n, ep)), "index": stats(np.arange(start, start + n)),
                "task_index": stats(np.zeros(n))})
    for k in ("frame_index", "episode_index", "index", "task_index", "timestamp"):
        out[k]["count"] = [n]
    return out


def write_jsonl(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def write_extras(root, attrs, demos):
    meta = dict(attrs, env_args=json.loads(attrs["env_args"]), total=int(attrs["total"]))
    (root / "extras").mkdir(parents=True, exist_ok=True)
    (root / "extras/dataset_meta.json").write_text(json.dumps(meta, indent=4))
    for ep, rec in enumerate(demos):
        d = root / f"extras/episode_{ep:06d}"
        d.mkdir(parents=True, exist_ok=True)
        (d / "ep_meta.json").write_text(json.dumps(rec["ep_meta"], indent=4))
        tree = ET.ElementTree(ET.fromstring(rec["model_file"]))
        ET.indent(tree, "  ")
        (d / "model.xml.gz").write_bytes(gzip.compress(ET.tostring(tree.getroot(), encoding="utf-8",
                                                                   xml_declaration=True)))
        np.savez_compressed(d / "states.npz", states=np.asarray(rec["states"], np.float64))


def modality(keys, dims, split):
    """GR00T-style modality.json: slices of observation.state and action."""
    state, pos = {}, 0
    for k, n in zip(keys, dims):
        state[k] = {"start": pos, "end": pos + n}
        pos += n
    action = {k: {"start": a, "end": b} for k, (a, b) in split.items()}
    return {"state": state, "action": action,
            "video": {cam: {"original_key": f"observation.images.{cam}"} for cam in CAMERAS},
            "annotation": {"human.task_description": {"original_key": "task_index"}}}


def write_lerobot(root, task, attrs, demos, env):
    langs = sorted({rec["ep_meta"]["lang"] for rec in demos})
    tasks = [{"task_index": i, "task": lang} for i, lang in enumerate(langs)]
    tasks.append({"task_index": len(langs), "task": task["name"]})
    (root / "meta").mkdir(parents=True, exist_ok=True)
    write_jsonl(root / "meta/tasks.jsonl", tasks)
    episodes, ep_stats, start = [], [], 0
    for ep, rec in enumerate(demos):
        n = len(rec["actions"])
        write_parquet(root / f"data/chunk-000/episode_{ep:06d}.parquet", rec, ep, start,
                      langs.index(rec["ep_meta"]["lang"]))
        for cam in CAMERAS:
            video = root / f"videos/chunk-000/observation.images.{cam}/episode_{ep:06d}.mp4"
            write_video(video, rec["images"][cam])
        episodes.append({"episode_index": ep, "tasks": [rec["ep_meta"]["lang"]], "length": n})
        ep_stats.append({"episode_index": ep, "stats": episode_stats(rec, ep, start)})
        start += n
    write_jsonl(root / "meta/episodes.jsonl", episodes)
    write_jsonl(root / "meta/episodes_stats.jsonl", ep_stats)
    keys = list(demos[0]["lowdim"])
    dims = [np.asarray(demos[0]["lowdim"][k]).shape[1] for k in keys]
    names = [f"{k}_{i}" for k, n in zip(keys, dims) for i in range(n)]
    split = env.robots[0].composite_controller._action_split_indexes
    (root / "meta/modality.json").write_text(json.dumps(modality(keys, dims, split), indent=4))
    info = {"codebase_version": "v2.1", "robot_type": task["robot"], "total_episodes": len(demos),
            "total_frames": start, "total_tasks": len(tasks), "total_videos": len(demos) * len(CAMERAS),
            "total_chunks": 1, "chunks_size": 1000, "fps": FPS, "splits": {"train": f"0:{len(demos)}"},
            "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
            "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
            "features": lerobot_features(sum(dims), env.action_dim, names)}
    (root / "meta/info.json").write_text(json.dumps(info, indent=4))
    write_extras(root, attrs, demos)


# ----------------------------------------------------------------------------------------------
# Truth and summary
# ----------------------------------------------------------------------------------------------

def write_truth(path, demos):
    """Per demo i (HDF5 demo_i): frames, mask_<cam> (F,128,128 bool), per-frame scalars."""
    arrays = {}
    for i, rec in enumerate(demos, start=1):
        frames = np.arange(0, len(rec["truth"]), TRUTH_EVERY)
        arrays[f"demo_{i}/frames"] = frames
        for cam in CAMERAS:
            arrays[f"demo_{i}/mask_{cam}"] = np.stack([rec["truth"][t]["mask"][cam] for t in frames])
        for k in rec["truth"][0]:
            if k != "mask":
                arrays[f"demo_{i}/{k}"] = np.stack([np.asarray(f[k], np.float64) for f in rec["truth"]])
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


def task_summary(task, env, demos):
    m = env.sim.model._model
    names = demos[0]["names"]
    split = env.robots[0].composite_controller._action_split_indexes
    out = {"robot": task["robot"], "demos": len(demos), "frames": [len(r["actions"]) for r in demos],
           "success": [r["success"] for r in demos], "action_dim": env.action_dim,
           "action_split": {k: list(v) for k, v in split.items()},
           "nq": m.nq, "nv": m.nv, "state_keys": list(demos[0]["lowdim"]), "lang": task["lang"],
           "cameras": {c: demos[0]["ep_meta"]["cam_configs"][c].get("parent_body", "world") for c in CAMERAS},
           "obj_pixels_first_frame": {c: int(demos[0]["truth"][0]["mask"][c].sum()) for c in CAMERAS},
           **names}
    for k in demos[0]["truth"][0]:
        if k.endswith("_site") or k.endswith("_body"):
            series = [[f[k] for f in r["truth"]] for r in demos]
            out[k + "_min_max"] = [[float(min(x)), float(max(x))] for x in series]
    if task["policy"] == "squeeze":
        out["grasp"] = [grasp_summary(r) for r in demos]
    return out


def grasp_summary(rec):
    """What the GR1 grasp did: first right-hand contact, thumb-index gap, where the cube ended."""
    first = next(((t, c) for t, c in enumerate(rec["hand_contact"]) if c), (None, []))
    gap = [float(f["right_thumb_index_site"]) for f in rec["truth"]]
    return {"first_contact_frame": first[0], "first_contact_with": first[1],
            "right_thumb_index_min": min(gap), "right_thumb_index_max": max(gap),
            "right_thumb_index_last": gap[-1], "final_obj_z": rec["final_obj_z"]}


def print_summary(name, s):
    print(f"{name}: robot {s['robot']}, {s['demos']} demos, frames {s['frames']}, success {s['success']}")
    print(f"  nq {s['nq']} nv {s['nv']}, action {s['action_dim']} split {s['action_split']}")
    print(f"  cameras (parent body) {s['cameras']}")
    print(f"  grip sites {s['grip_sites']}, eef bodies {s['eef_body']}, objects {s['object_root_bodies']}")
    for arm, h in s["hands"].items():
        print(f"  {arm} hand {h}, thumb-index min/max per demo {s[f'{arm}_thumb_index_site_min_max']}")
    for i, gr in enumerate(s.get("grasp", []), start=1):
        print(f"  demo_{i} grasp: first right-hand contact frame {gr['first_contact_frame']} with "
              f"{gr['first_contact_with']}, thumb-index min {gr['right_thumb_index_min']:.3f} "
              f"max {gr['right_thumb_index_max']:.3f} last {gr['right_thumb_index_last']:.3f}, "
              f"final obj z {gr['final_obj_z']:.3f}")


def run_task(task, out):
    kwargs = env_kwargs(task["robot"])
    env = TablePnPEnv(**kwargs)
    demos = [record_demo(env, task, seed) for seed in task["seeds"]]
    attrs = data_attrs(task, kwargs, sum(len(r["actions"]) for r in demos))
    write_hdf5(out / f"hdf5/{task['name']}.hdf5", attrs, demos)
    write_lerobot(out / f"lerobot/{task['name']}/{DATE_DIR}/lerobot", task, attrs, demos, env)
    write_truth(out / f"truth/{task['name']}.npz", demos)
    summary = task_summary(task, env, demos)
    env.close()
    return summary


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, type=Path)
    args = parser.parse_args()
    t0 = time.time()
    summary = {"robosuite_version": robosuite.__version__, "mujoco_version": mujoco.__version__,
               "tasks": {}}
    for task in TASKS:
        summary["tasks"][task["name"]] = run_task(task, args.out)
        print_summary(task["name"], summary["tasks"][task["name"]])
    summary["wall_time_s"] = round(time.time() - t0, 1)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"wrote {args.out} in {summary['wall_time_s']} s")


if __name__ == "__main__":
    main()
