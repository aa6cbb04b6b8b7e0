#!/usr/bin/env python3
"""Builds small LIBERO demo files in the released layout, with segmentation truth.

What it builds, per task (default: two libero_spatial and two libero_goal tasks):
  OUT/<suite>/<task>_demo.hdf5  a demo file in the layout of LIBERO's released datasets, written
                                by LIBERO's own scripts/create_dataset.py;
  OUT/<suite>/<task>_truth.npz  robosuite's own `instance` and `element` segmentation of every
                                stored state, per demo and camera;
  OUT/manifest.json             what each file holds.

Why: giftprep replays LIBERO's released HDF5 files. Those are large and cannot ship with the
tests, so this script makes small ones the way LIBERO made its own, from the LIBERO sources in
../shared/datasets/libero-src, and records the truth the tests compare against.

How, per task (LIBERO's and robosuite's code runs unchanged unless said otherwise):
  1. Scripted demos in the env that LIBERO's scripts/collect_demonstration.py builds
     (TASK_MAPPING[problem], robots ["Panda"], OSC_POSE, 20 Hz, robosuite's VisualizationWrapper;
     no on-screen viewer). Demo i starts from init state i of the benchmark's <task>.pruned_init.
     Demo 0 reaches above, descends onto, grasps and lifts the first object of interest; the last
     demo of the first task closes the gripper in the air beside it and lifts nothing. States are
     recorded as robosuite's DataCollectionWrapper records them (with its reset-from-XML trick)
     and written as collect_demonstration's gather_demonstrations_as_hdf5 writes them; both are
     re-implemented here in a few lines because the originals start from a random reset, take
     episodes in os.listdir order and read a module global.
  2. LIBERO's scripts/create_dataset.py, unchanged, runs on that raw file in a subprocess
     (--use-camera-obs). At the LIBERO commit in libero-src it stops at its line 68 with
     `TypeError: can only concatenate list (not "str") to list` whatever the input. Unless
     --no-create-dataset-shim is given, it is then rerun through a launcher that leaves the file
     as it is and only makes os.path.dirname() of the .bddl path return a str whose split()
     result accepts `+ "bddl_files"`. The script then writes <datasets>/<suite> (a file named
     after the suite: line 70 uses the BDDL's folder, not its name).
  3. The asset paths in each demo's model_file become those of a collector's machine, as in
     released files: robosuite's assets under /home/<user>/miniconda3/envs/libero/lib/python3.8/
     site-packages/robosuite/models/assets, LIBERO's under /home/<user>/LIBERO/libero/libero/assets
     (libero_spatial) or the old package name /home/<user>/code/chiliocosm/chiliocosm/assets
     (libero_goal). Only file= attribute values change; the file is copied, then the attribute
     is replaced (a variable-length UTF-8 string, as h5py writes str).

Truth (.npz keys): "<demo>/<camera>/instance" and "<demo>/<camera>/element", int32 [R, H, W], one
image per row k listed in "<demo>/rows" (every --truth-every-th row of the released `states`,
from 0: segmentation is the slow part of this script), rendered after setting states[k] (the state BEFORE
actions[k]; obs/*[k] of the released file were recorded after that action, at states[k+1]). The
images are exactly as robosuite returns them; "image_convention" is robosuite's
macros.IMAGE_CONVENTION ("opengl": row 0 is the bottom, like the released RGB). An `instance`
value v names instance_names[v]: robosuite numbers its instances from 1 in
env.model.instances_to_ids order and uses 0 for pixels of no instance (background, arena), so
instance_names[0] is "". `element` is the MuJoCo geom id (-1: background); "geom_names" and
"geom_body_names" are indexed by it. For each obj_of_interest region whose site robosuite's model
has: "region/<name>/site_body" (the body the site is on) and "region/<name>/geoms" (the geoms of
that body and of its descendants fixed to it, with no joint between: the part the region names).

Usage (from /work/main):
  .venv-libero/bin/python samples/libero/make_libero_demos.py \
      --libero-src ../shared/datasets/libero-src --out OUT [--tasks SUITE/TASK,...] [--demos N]
"""

import argparse
import contextlib
import datetime
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import zlib

import numpy as np

DEFAULT_TASKS = (
    "libero_spatial/pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_"
    "the_plate",
    "libero_spatial/pick_up_the_black_bowl_next_to_the_ramekin_and_place_it_on_the_plate",
    "libero_goal/open_the_top_drawer_and_put_the_bowl_inside",
    "libero_goal/put_the_cream_cheese_in_the_bowl",
    "libero_goal/put_the_bowl_on_the_stove",
)
CAMERAS = ("agentview", "robot0_eye_in_hand")
SEGMENTATIONS = ("instance", "element")
IMAGE_SIZE = 128
CONTROL_FREQ = 20
SEED = 20240611
CAP_INDEX = 5  # create_dataset.py drops the first 5 steps.

# Scripted motion (20 Hz control steps, metres). The eef moves at 0.2 m/s at most, so that a
# frame recorded after an action (rendered one 2 ms physics substep before the state stored
# next) stays close to a render of that state.
SETTLE_STEPS = 8  # the objects of the init states drop onto the table first.
APPROACH_STEPS = (45, 0.025)  # at most this many steps, fewer once within this distance.
DESCEND_STEPS = (24, 0.006)
CLOSE_STEPS = 10
LIFT_STEPS = 16
APPROACH_HEIGHT = 0.06
LIFT_HEIGHT = 0.10
POSITION_GAIN = 10.0  # OSC_POSE delta action per metre of position error,
MAX_ACTION = 0.75  # its length capped to this (1.0 is OSC_POSE's full 5 cm step).
MIN_LIFT = 0.03  # a successful demo lifts the object at least this much.
MAX_FAILED_LIFT = 0.01  # a failing one moves it less than this.

# Grip-site target relative to the object's body position, as (sideways along world y, up): the
# fingers close along world y, so a bowl is pinched at its rim wall, other objects at the centre.
# The side (+y or -y) is the one farther from the other objects.
GRASPS = {"akita_black_bowl": (0.047, 0.035)}
DEFAULT_GRASP = (0.0, 0.002)
FAIL_OFFSET = (0.13, 0.07)  # beside the object and above it: closes in the air.

# Asset path styles of released files (made-up user names).
PATH_STYLES = {
    "libero": {"user": "mira", "libero_assets": "/home/mira/LIBERO/libero/libero/assets/"},
    "chiliocosm": {"user": "tkato",
                   "libero_assets": "/home/tkato/code/chiliocosm/chiliocosm/assets/"},
}
SUITE_PATH_STYLE = {"libero_spatial": "libero", "libero_goal": "chiliocosm"}
ROBOSUITE_ASSETS = ("/home/{user}/miniconda3/envs/libero/lib/python3.8/site-packages/robosuite/"
                    "models/assets/")
FILE_ATTR = re.compile(r'(\sfile(?:right|left|up|down|front|back)?=")([^"]*)(")')

CREATE_DATASET_BUG = 'can only concatenate list (not "str") to list'
SHIM = r'''"""Runs LIBERO's create_dataset.py unchanged, getting it past its line 68 only."""
import os
import runpy
import sys

_dirname = os.path.dirname


class _Parts(list):
    def __getitem__(self, item):
        got = list.__getitem__(self, item)
        return _Parts(got) if isinstance(item, slice) else got

    def __add__(self, other):
        return _Parts(list(self) + ([other] if isinstance(other, str) else list(other)))


class _Dir(str):
    def split(self, *args, **kwargs):
        return _Parts(str.split(self, *args, **kwargs))


def _dirname_of_bddl(path):
    parent = _dirname(path)
    return _Dir(parent) if isinstance(path, str) and path.endswith(".bddl") else parent


os.path.dirname = _dirname_of_bddl
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
'''


class DemoError(Exception):
    """A step failed; the message says which and why."""


_STARTED = time.time()


def log(message):
    """Prints a progress message to stderr (stdout lists the written files)."""
    print(f"[{time.time() - _STARTED:5.0f} s] {message}", file=sys.stderr, flush=True)


def parse_args(argv):
    """Parses the command line."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--libero-src", required=True,
                        help="LIBERO source folder (../shared/datasets/libero-src)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--tasks", default=",".join(DEFAULT_TASKS),
                        help="comma-separated SUITE/TASK list")
    parser.add_argument("--demos", type=int, default=1,
                        help="successful demos per task; the first task has one more, which fails")
    parser.add_argument("--truth-every", type=int, default=3,
                        help="truth for every N-th stored row (rows 0, N, 2N, ...; 1: all)")
    parser.add_argument("--check-frames", type=int, default=12,
                        help="frames per demo and camera of the obs-timing check (0: all)")
    parser.add_argument("--keep-temp", action="store_true",
                        help="keep the temp folder (raw files, create_dataset logs)")
    parser.add_argument("--no-create-dataset-shim", action="store_true",
                        help="fail if create_dataset.py fails unchanged, instead of the launcher")
    args = parser.parse_args(argv)
    if args.demos < 1:
        parser.error("--demos must be at least 1")
    if args.truth_every < 1:
        parser.error("--truth-every must be at least 1")
    args.libero_src = os.path.abspath(args.libero_src)
    args.out = os.path.abspath(args.out)
    args.tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    return args


def task_paths(libero_src, suite_task):
    """Returns (suite, task, BDDL path, init-state path) of SUITE/TASK."""
    if suite_task.count("/") != 1:
        raise DemoError(f"task {suite_task!r} is not SUITE/TASK")
    suite, task = suite_task.split("/")
    root = os.path.join(libero_src, "libero", "libero")
    bddl = os.path.join(root, "bddl_files", suite, task + ".bddl")
    init = os.path.join(root, "init_files", suite, task + ".pruned_init")
    for path in (bddl, init):
        if not os.path.isfile(path):
            raise DemoError(f"missing {path}")
    return suite, task, bddl, init


def write_libero_config(config_dir, libero_src, datasets_dir):
    """Writes LIBERO's config.yaml (the keys of get_default_path_dict)."""
    import yaml  # pylint: disable=import-outside-toplevel
    root = os.path.join(libero_src, "libero", "libero")
    config = {
        "benchmark_root": root,
        "bddl_files": os.path.join(root, "bddl_files"),
        "init_states": os.path.join(root, "init_files"),
        "datasets": datasets_dir,
        "assets": os.path.join(root, "assets"),
    }
    os.makedirs(config_dir, exist_ok=True)
    os.makedirs(datasets_dir, exist_ok=True)
    with open(os.path.join(config_dir, "config.yaml"), "w") as f:
        yaml.dump(config, f)


def import_libero(libero_src, config_dir):
    """Imports LIBERO once its config exists; returns the modules used."""
    os.environ["LIBERO_CONFIG_PATH"] = config_dir
    os.environ["MUJOCO_GL"] = "egl"
    sys.path.insert(0, libero_src)
    # pylint: disable=import-outside-toplevel
    with contextlib.redirect_stdout(sys.stderr):
        import robosuite
        from robosuite import load_controller_config
        from robosuite.wrappers import VisualizationWrapper
        import robosuite.macros as macros
        import libero.libero.envs.bddl_utils as bddl_utils
        from libero.libero.envs import TASK_MAPPING
        from robosuite.utils.mjcf_utils import IMAGE_CONVENTION_MAPPING
    return {
        "convention": IMAGE_CONVENTION_MAPPING[macros.IMAGE_CONVENTION],
        "robosuite": robosuite,
        "load_controller_config": load_controller_config,
        "VisualizationWrapper": VisualizationWrapper,
        "macros": macros,
        "bddl_utils": bddl_utils,
        "TASK_MAPPING": TASK_MAPPING,
    }


def load_init_states(path):
    """Loads a .pruned_init file (torch.save of a float64 numpy array), as the benchmark does."""
    import torch  # pylint: disable=import-outside-toplevel
    states = np.asarray(torch.load(path), dtype=np.float64)
    if states.ndim != 2:
        raise DemoError(f"{path}: expected a 2-D array, got shape {states.shape}")
    return states


def make_collection_env(lib, bddl):
    """Builds the env as collect_demonstration.py does, without its on-screen viewer.

    Returns:
        (env, env_info JSON, problem_info dict).
    """
    controller_config = lib["load_controller_config"](default_controller="OSC_POSE")
    # collect_demonstration.py's --robots has nargs="+", so a given value is a list; its default
    # "Panda" (a str) would be split into letters by LIBERO ("MountedP", ...).
    config = {"robots": ["Panda"], "controller_configs": controller_config}
    problem_info = lib["bddl_utils"].get_problem_info(bddl)
    env = lib["TASK_MAPPING"][problem_info["problem_name"]](
        bddl_file_name=bddl,
        **config,
        has_renderer=False,
        has_offscreen_renderer=False,
        render_camera="agentview",
        ignore_done=True,
        use_camera_obs=False,
        reward_shaping=True,
        control_freq=CONTROL_FREQ,
    )
    return lib["VisualizationWrapper"](env), json.dumps(config), problem_info


def start_episode(env, init_state, seed):
    """Resets, sets the init state, then does DataCollectionWrapper's reset-from-XML trick.

    Returns:
        (model XML, flattened start state, observations).
    """
    np.random.seed(seed)
    env.reset()
    env.sim.set_state_from_flattened(init_state)
    env.sim.forward()
    xml = env.sim.model.get_xml()
    state = np.array(env.sim.get_state().flatten())
    env.reset_from_xml_string(xml)
    env.sim.reset()
    env.sim.set_state_from_flattened(state)
    env.sim.forward()
    obs = env.unwrapped._get_observations(force_update=True)  # pylint: disable=protected-access
    return xml, state, obs


def first_object_of_interest(env):
    """Returns the first obj_of_interest that is a movable object (not a fixture or region)."""
    for name in env.unwrapped.obj_of_interest:
        if name in env.unwrapped.objects_dict:
            return name
    raise DemoError(f"no movable object in obj_of_interest {env.unwrapped.obj_of_interest}")


def clearance(obs, env, name, point):
    """Distance in xy from point to the nearest other movable object."""
    others = [n for n in env.unwrapped.objects_dict if n != name]
    return min((np.linalg.norm(obs[n + "_pos"][:2] - point[:2]) for n in others),
               default=np.inf)


def grasp_point(obs, env, name, succeed):
    """Where the grip site goes to close the gripper: on the object, or beside it."""
    category = env.unwrapped.objects_dict[name].category_name
    sideways, up = GRASPS.get(category, DEFAULT_GRASP) if succeed else FAIL_OFFSET
    base = np.array(obs[name + "_pos"], dtype=np.float64)
    candidates = [base + np.array([0.0, s * sideways, up]) for s in (1.0, -1.0)]
    return max(candidates, key=lambda c: clearance(obs, env, name, c))


def action_towards(obs, target, grip):
    """OSC_POSE delta action moving the eef towards target; orientation held, grip -1 open."""
    action = np.zeros(7)
    move = POSITION_GAIN * (np.asarray(target) - obs["robot0_eef_pos"])
    action[:3] = move * min(1.0, MAX_ACTION / max(np.linalg.norm(move), 1e-9))
    action[6] = grip
    return action


class Recorder:
    """Records states and actions as robosuite's DataCollectionWrapper does."""

    def __init__(self, env, xml, start_state, obs):
        self.env = env
        self.xml = xml
        self.states = [start_state]
        self.actions = []
        self.obs = obs

    def step(self, action):
        """Steps the env; records the action and the state after it."""
        self.obs, _, _, _ = self.env.step(action)
        self.states.append(np.array(self.env.sim.get_state().flatten()))
        self.actions.append(np.array(action))

    def hold(self, target, grip, steps, tolerance=0.0):
        """Steps towards target: `steps` times, or until the eef is within tolerance of it."""
        for _ in range(steps):
            if np.linalg.norm(np.asarray(target) - self.obs["robot0_eef_pos"]) < tolerance:
                break
            self.step(action_towards(self.obs, target, grip))


def run_scripted_demo(env, init_state, seed, succeed):
    """Runs one scripted grasp and lift (or a failing close in the air).

    Returns:
        (Recorder, info dict: target object, lift height, success flag).
    """
    rec = Recorder(env, *start_episode(env, init_state, seed))
    name = first_object_of_interest(env)
    rec.hold(np.array(rec.obs["robot0_eef_pos"]), -1.0, SETTLE_STEPS)
    start = np.array(rec.obs[name + "_pos"])
    point = grasp_point(rec.obs, env, name, succeed)
    rec.hold(point + [0.0, 0.0, APPROACH_HEIGHT], -1.0, *APPROACH_STEPS)
    rec.hold(point, -1.0, *DESCEND_STEPS)
    rec.hold(point, 1.0, CLOSE_STEPS)
    rec.hold(point + [0.0, 0.0, LIFT_HEIGHT], 1.0, LIFT_STEPS)
    lift = float(rec.obs[name + "_pos"][2] - start[2])
    return rec, {"object": name, "lift_m": lift, "succeed": succeed}


def check_lift(task, index, info):
    """Fails if a successful demo did not lift its object, or a failing one did."""
    lift = info["lift_m"]
    if info["succeed"] and lift < MIN_LIFT:
        raise DemoError(f"{task} demo {index}: {info['object']} lifted only {lift * 100:.1f} cm "
                        f"(need {MIN_LIFT * 100:.0f} cm)")
    if not info["succeed"] and abs(lift) > MAX_FAILED_LIFT:
        raise DemoError(f"{task} demo {index}: the failing demo moved {info['object']} by "
                        f"{lift * 100:.1f} cm")


def write_raw_file(path, recorders, lib, env, env_info, problem_info, bddl):
    """Writes the raw demo.hdf5 as gather_demonstrations_as_hdf5 does."""
    import h5py  # pylint: disable=import-outside-toplevel
    with h5py.File(path, "w") as f:
        grp = f.create_group("data")
        for num, rec in enumerate(recorders, start=1):
            states = list(rec.states)
            del states[-1]  # the state after the last action, as collect_demonstration.py does.
            assert len(states) == len(rec.actions)
            ep = grp.create_group(f"demo_{num}")
            ep.attrs["model_file"] = rec.xml
            ep.create_dataset("states", data=np.array(states))
            ep.create_dataset("actions", data=np.array(rec.actions))
        now = datetime.datetime.now()
        grp.attrs["date"] = f"{now.month}-{now.day}-{now.year}"
        grp.attrs["time"] = f"{now.hour}:{now.minute}:{now.second}"
        grp.attrs["repository_version"] = lib["robosuite"].__version__
        grp.attrs["env"] = env.unwrapped.__class__.__name__
        grp.attrs["env_info"] = env_info
        grp.attrs["problem_info"] = json.dumps(problem_info)
        grp.attrs["bddl_file_name"] = bddl
        # collect_demonstration.py stores str() of the open file object, not the text.
        with open(bddl, "r", encoding="utf-8") as bddl_file:
            grp.attrs["bddl_file_content"] = str(bddl_file)


def demo_seed(suite, task, index):
    """numpy's seed before a demo's reset (it places the fixtures): fixed per task and demo."""
    return (SEED + zlib.crc32(f"{suite}/{task}".encode()) + index) % 2**32


def record_task(lib, spec, args, task_index, raw_path):
    """Step 1: the scripted demos of one task, into a raw demo.hdf5.

    Returns:
        A list of per-demo info dicts.
    """
    suite, task, bddl, init_path = spec
    init_states = load_init_states(init_path)
    demos = args.demos + (1 if task_index == 0 else 0)
    if demos > len(init_states):
        raise DemoError(f"{task}: only {len(init_states)} init states")
    recorders, infos = [], []
    with contextlib.redirect_stdout(sys.stderr):
        env, env_info, problem_info = make_collection_env(lib, bddl)
        for i in range(demos):
            succeed = not (task_index == 0 and i == demos - 1)
            rec, info = run_scripted_demo(env, init_states[i], demo_seed(suite, task, i), succeed)
            info["init_index"] = i
            check_lift(task, i, info)
            log(f"  demo {i} ({'success' if succeed else 'failure'}): {info['object']} lifted "
                f"{info['lift_m'] * 100:.2f} cm, {len(rec.actions)} steps")
            recorders.append(rec)
            infos.append(info)
        write_raw_file(raw_path, recorders, lib, env, env_info, problem_info, bddl)
        env.close()
    return infos


def subprocess_env(libero_src, config_dir):
    """Environment of the create_dataset.py subprocess."""
    env = dict(os.environ)
    paths = [libero_src, os.path.join(libero_src, "scripts")]
    env["PYTHONPATH"] = os.pathsep.join(paths + ([env["PYTHONPATH"]] if env.get("PYTHONPATH")
                                                 else []))
    env["MUJOCO_GL"] = "egl"
    env["LIBERO_CONFIG_PATH"] = config_dir
    return env


def run_logged(cmd, env, cwd, log_path):
    """Runs cmd with its output in log_path; returns (exit code, output)."""
    with open(log_path, "w") as f:
        code = subprocess.run(cmd, env=env, cwd=cwd, stdout=f, stderr=subprocess.STDOUT,
                              check=False).returncode
    with open(log_path, errors="replace") as f:
        return code, f.read()


def tail_text(text, lines=25):
    """The last lines of a log."""
    return "\n".join(text.strip().splitlines()[-lines:])


def created_path(output):
    """The path that create_dataset.py prints after its last message."""
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    marker = "The created dataset is saved in the following path:"
    found = [lines[i + 1] for i in range(len(lines) - 1) if lines[i].startswith(marker)]
    return found[-1] if found else None


def run_create_dataset(args, raw_path, work_dir, state):
    """Step 2: LIBERO's scripts/create_dataset.py on the raw file.

    Args:
        args: the parsed command line.
        raw_path: the raw demo.hdf5.
        work_dir: a fresh folder of this task (config, datasets, log).
        state: shared across tasks; "shim" is set once the unchanged run failed.

    Returns:
        (path of the released-layout file, number of playback warnings).
    """
    config_dir = os.path.join(work_dir, "libero_config")
    write_libero_config(config_dir, args.libero_src, os.path.join(work_dir, "datasets"))
    script = [os.path.join(args.libero_src, "scripts", "create_dataset.py"),
              "--demo-file", raw_path, "--use-camera-obs"]
    env = subprocess_env(args.libero_src, config_dir)
    log_path = os.path.join(work_dir, "create_dataset.log")
    if not state.get("shim"):
        code, output = run_logged([sys.executable] + script, env, work_dir, log_path)
        if code != 0 and CREATE_DATASET_BUG in output:
            state["shim"] = True
            state["plain_error"] = tail_text(output, 3)
            if args.no_create_dataset_shim:
                raise DemoError("create_dataset.py failed unchanged:\n" + tail_text(output))
            log("  create_dataset.py failed unchanged (TypeError at its line 68); running it "
                "again through the launcher")
    if state.get("shim"):
        shim = os.path.join(work_dir, "create_dataset_launcher.py")
        with open(shim, "w") as f:
            f.write(SHIM)
        code, output = run_logged([sys.executable, shim] + script, env, work_dir, log_path)
    if code != 0:
        raise DemoError(f"create_dataset.py exited with {code}:\n" + tail_text(output))
    path = created_path(output)
    if not path or not os.path.isfile(path):
        raise DemoError("create_dataset.py wrote no file:\n" + tail_text(output))
    return path, output.count("[warning] playback diverged")


def path_rewriter(libero_src, robosuite_dir, style):
    """Returns a function mapping this machine's asset paths to those of a path style."""
    robot_old = os.path.join(robosuite_dir, "models", "assets") + "/"
    robot_new = ROBOSUITE_ASSETS.format(user=PATH_STYLES[style]["user"])
    assets = os.path.join("libero", "libero", "assets")
    libero_old = sorted({os.path.join(os.path.abspath(libero_src), assets) + "/",
                         os.path.join(os.path.realpath(libero_src), assets) + "/"})
    libero_new = PATH_STYLES[style]["libero_assets"]

    def rewrite(path):
        if path.startswith(robot_old):
            return robot_new + path[len(robot_old):]
        for old in libero_old:
            if path.startswith(old):
                return libero_new + path[len(old):]
        raise DemoError(f"unexpected asset path in model_file: {path}")

    return rewrite


def rewrite_model_xml(xml, rewrite):
    """Rewrites every file= (and texture cube-face file*=) value of an MJCF text."""
    new = FILE_ATTR.sub(lambda m: m.group(1) + rewrite(m.group(2)) + m.group(3), xml)
    if FILE_ATTR.sub(r"\1\3", new) != FILE_ATTR.sub(r"\1\3", xml):
        raise DemoError("the path rewrite changed more than file attributes")
    return new


def write_released(created, out_path, rewrite):
    """Step 3: copies the file, then replaces each demo's model_file attribute."""
    import h5py  # pylint: disable=import-outside-toplevel
    os.makedirs(os.path.dirname(out_path), exist_ok=True)
    shutil.copyfile(created, out_path)
    with h5py.File(out_path, "r+") as f:
        for demo in f["data"]:
            attrs = f["data"][demo].attrs
            attrs["model_file"] = rewrite_model_xml(attrs["model_file"], rewrite)


def truth_env(lib, created):
    """The released file's env (its env_args) with instance and element segmentation on.

    Its RGB observables are switched off (the LIBERO scene renders RGB about five times slower
    than segmentation here); the timing check renders the RGB it needs itself.
    """
    import h5py  # pylint: disable=import-outside-toplevel
    with h5py.File(created, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
    kwargs = dict(env_args["env_kwargs"])
    kwargs.update(has_renderer=False, has_offscreen_renderer=True, use_camera_obs=True,
                  camera_names=list(CAMERAS), camera_heights=IMAGE_SIZE,
                  camera_widths=IMAGE_SIZE, camera_segmentations=list(SEGMENTATIONS))
    env = lib["TASK_MAPPING"][env_args["problem_name"]](**kwargs)
    for cam in CAMERAS:
        env.modify_observable(observable_name=cam + "_image", attribute="enabled", modifier=False)
    return env


def render_rgb(lib, env, cam):
    """An RGB image as robosuite's camera observable renders it (same convention)."""
    image = env.sim.render(camera_name=cam, width=IMAGE_SIZE, height=IMAGE_SIZE, depth=False)
    return image[::lib["convention"]]


def render_demo(lib, env, xml, states, seg_rows, rgb_rows):
    """Renders the segmentations of seg_rows of states as replay sets them, RGB of rgb_rows.

    Returns:
        ({camera: {"instance" | "element": [T, H, W] int32}}, {camera: {row: RGB image}}).
    """
    env.reset()
    env.reset_from_xml_string(xml)
    env.sim.reset()
    segs = {cam: {kind: [] for kind in SEGMENTATIONS} for cam in CAMERAS}
    rgbs = {cam: {} for cam in CAMERAS}
    for row in sorted(set(seg_rows) | set(rgb_rows)):
        env.sim.set_state_from_flattened(states[row])
        env.sim.forward()
        obs = env._get_observations(force_update=True)  # pylint: disable=protected-access
        for cam in CAMERAS:
            for kind in SEGMENTATIONS:
                if row in seg_rows:
                    segs[cam][kind].append(
                        obs[f"{cam}_segmentation_{kind}"][..., 0].astype(np.int32))
            if row in rgb_rows:
                rgbs[cam][row] = render_rgb(lib, env, cam)
    return {cam: {kind: np.stack(v) for kind, v in d.items()} for cam, d in segs.items()}, rgbs


def check_rows(frames, count):
    """Rows k checked by timing_check: `count` spread over 0..frames-2 (0: all)."""
    last = frames - 2
    if count <= 0 or count > last:
        return list(range(last + 1))
    return sorted({int(round(x)) for x in np.linspace(0, last, count)})


def psnr(a, b):
    """PSNR in dB of two uint8 images, capped at 99 (equal images)."""
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return 99.0 if mse == 0 else min(99.0, 10.0 * np.log10(255.0 ** 2 / mse))


def timing_check(demo, camera, released_rgb, rendered, rows):
    """Compares obs[k] with the renders at states[k] and at states[k+1], for k in rows.

    Returns:
        Mean and minimum PSNRs at both offsets.
    """
    at0 = [psnr(released_rgb[k], rendered[k]) for k in rows]
    at1 = [psnr(released_rgb[k], rendered[k + 1]) for k in rows]
    picks = sorted({0, len(rows) // 2, len(rows) - 1})
    detail = ", ".join(f"k={rows[i]}: {at0[i]:.1f}/{at1[i]:.1f}" for i in picks)
    log(f"    {demo} {camera}, {len(rows)} frames: PSNR dB against states[k] / states[k+1]: "
        f"mean {np.mean(at0):.1f} / {np.mean(at1):.1f}, min {min(at0):.1f} / {min(at1):.1f} "
        f"({detail})")
    if np.mean(at1) <= np.mean(at0):
        raise DemoError(f"{demo} {camera}: obs[k] does not match states[k+1] better than states[k]")
    return {"frames_checked": len(rows),
            "offset0_mean_db": round(float(np.mean(at0)), 2),
            "offset1_mean_db": round(float(np.mean(at1)), 2),
            "offset1_min_db": round(float(min(at1)), 2)}


def model_names(env):
    """Returns (geom id -> name, geom id -> body name, instance value -> name)."""
    model = env.sim.model
    geoms = [model.geom_id2name(i) or "" for i in range(model.ngeom)]
    bodies = [model.body_id2name(model.geom_bodyid[i]) or "" for i in range(model.ngeom)]
    return geoms, bodies, [""] + list(env.model.instances_to_ids.keys())


def region_truth(env, regions):
    """Per obj_of_interest region whose site the model has: its site's body, and the geoms of that
    body and of the bodies fixed to it (no joint between), from robosuite's own model."""
    model, out = env.sim.model, {}
    for region in regions:
        try:
            site = model.site_name2id(region)
        except (KeyError, ValueError):
            continue
        body = int(model.site_bodyid[site])
        fixed = {body}
        for b in range(body + 1, model.nbody):
            if int(model.body_parentid[b]) in fixed and int(model.body_jntnum[b]) == 0:
                fixed.add(b)
        out[f"region/{region}/site_body"] = np.array(model.body_id2name(body) or "")
        out[f"region/{region}/geoms"] = np.array(
            [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in fixed], dtype=np.int64)
    return out


def write_truth(lib, created, truth_path, wanted, regions, check_count, truth_every):
    """Renders the segmentation truth of a released-layout file into an .npz.

    Returns:
        (demo -> camera -> timing-check numbers, instance names).
    """
    import h5py  # pylint: disable=import-outside-toplevel
    arrays, checks = {}, {}
    with contextlib.redirect_stdout(sys.stderr):
        env = truth_env(lib, created)
        with h5py.File(created, "r") as f:
            for demo in sorted(f["data"], key=lambda d: int(d.split("_")[1])):
                grp = f["data"][demo]
                states = grp["states"][()]
                rows = check_rows(len(states), check_count)
                seg_rows = list(range(0, len(states), truth_every))
                segs, rgbs = render_demo(lib, env, grp.attrs["model_file"], states, seg_rows,
                                         set(rows) | {k + 1 for k in rows})
                arrays[f"{demo}/rows"] = np.array(seg_rows, dtype=np.int64)
                checks[demo] = {}
                for cam, key in zip(CAMERAS, ("agentview_rgb", "eye_in_hand_rgb")):
                    for kind in SEGMENTATIONS:
                        arrays[f"{demo}/{cam}/{kind}"] = segs[cam][kind]
                    checks[demo][cam] = timing_check(demo, cam, grp["obs"][key][()], rgbs[cam],
                                                     rows)
        geoms, bodies, instances = model_names(env)
        arrays.update(region_truth(env, regions))
        env.close()
    missing = [name for name in wanted if name not in instances]
    if missing:
        raise DemoError(f"robosuite's instance map lacks {missing}: {instances}")
    arrays.update(instance_names=np.array(instances), geom_names=np.array(geoms),
                  geom_body_names=np.array(bodies),
                  image_convention=np.array(lib["macros"].IMAGE_CONVENTION),
                  cameras=np.array(CAMERAS))
    np.savez_compressed(truth_path, **arrays)
    return checks, instances


def print_written(path, out_root):
    """One stdout line per written file."""
    print(f"wrote {os.path.relpath(path, out_root)} ({os.path.getsize(path)} bytes)", flush=True)


def demo_entries(infos, created, checks):
    """Manifest entries of the demos in a released-layout file."""
    import h5py  # pylint: disable=import-outside-toplevel
    entries = []
    # create_dataset.py numbers its demos in the order h5py lists the raw file's demo_1..demo_N:
    # by name, so demo_10 comes before demo_2.
    raw_order = sorted(f"demo_{num}" for num in range(1, len(infos) + 1))
    with h5py.File(created, "r") as f:
        for i, raw_name in enumerate(raw_order):
            info = infos[int(raw_name.split("_")[1]) - 1]
            name = f"demo_{i}"
            entries.append({
                "name": name,
                "frames": int(f["data"][name]["actions"].shape[0]),
                "raw_steps": int(f["data"][name]["actions"].shape[0]) + CAP_INDEX,
                "init_index": info["init_index"],
                "success": info["succeed"],
                "scripted": "grasp_and_lift" if info["succeed"] else "close_in_air_beside",
                "grasped": info["object"] if info["succeed"] else None,
                "target_object": info["object"],
                "lift_m": round(info["lift_m"], 4),
                "image_check": checks[name],
            })
    return entries


def objects_of_interest(lib, bddl):
    """The obj_of_interest names of a BDDL file: (objects or fixtures, the rest: regions)."""
    parsed = lib["bddl_utils"].robosuite_parse_problem(bddl)
    known = {n for group in ("objects", "fixtures") for names in parsed[group].values()
             for n in names}
    interest = parsed["obj_of_interest"]
    return [n for n in interest if n in known], [n for n in interest if n not in known]


def build_task(lib, args, spec, task_index, temp, state):
    """Runs every step for one task; returns its manifest entry."""
    suite, task, bddl, _ = spec
    log(f"{suite}/{task}")
    work_dir = os.path.join(temp, f"task{task_index}")
    os.makedirs(work_dir)
    raw_path = os.path.join(work_dir, "demo.hdf5")
    infos = record_task(lib, spec, args, task_index, raw_path)
    created, warnings = run_create_dataset(args, raw_path, work_dir, state)
    log(f"  create_dataset.py wrote {created} ({warnings} playback divergence warnings)")
    style = SUITE_PATH_STYLE.get(suite, "libero")
    rewrite = path_rewriter(args.libero_src, os.path.dirname(lib["robosuite"].__file__), style)
    out_path = os.path.join(args.out, suite, task + "_demo.hdf5")
    write_released(created, out_path, rewrite)
    print_written(out_path, args.out)
    truth_path = os.path.join(args.out, suite, task + "_truth.npz")
    wanted, regions = objects_of_interest(lib, bddl)
    checks, instances = write_truth(lib, created, truth_path, wanted, regions, args.check_frames,
                                    args.truth_every)
    print_written(truth_path, args.out)
    return {
        "suite": suite,
        "task": task,
        "file": os.path.basename(out_path),
        "truth": os.path.basename(truth_path),
        "bddl": os.path.basename(bddl),
        "path_style": style,
        "path_user": PATH_STYLES[style]["user"],
        "playback_warnings": warnings,
        "instance_names": instances,
        "demos": demo_entries(infos, created, checks),
    }


def write_manifest(args, entries, state):
    """Writes OUT/manifest.json ("file" and "truth" are relative to OUT/<suite>)."""
    manifest = {
        "generator": "samples/libero/make_libero_demos.py",
        "seed": SEED,
        "cameras": list(CAMERAS),
        "image_size": IMAGE_SIZE,
        "create_dataset_launcher": bool(state.get("shim")),
        "create_dataset_unchanged_error": state.get("plain_error"),
        "files": entries,
    }
    path = os.path.join(args.out, "manifest.json")
    with open(path, "w") as f:
        json.dump(manifest, f, indent=2)
        f.write("\n")
    print_written(path, args.out)


def main(argv):
    """Builds every requested task, then the manifest."""
    args = parse_args(argv)
    specs = [task_paths(args.libero_src, t) for t in args.tasks]
    temp = tempfile.mkdtemp(prefix="make_libero_demos_")
    try:
        config_dir = os.path.join(temp, "libero_config")
        write_libero_config(config_dir, args.libero_src, os.path.join(temp, "datasets"))
        lib = import_libero(args.libero_src, config_dir)
        state = {}
        entries = [build_task(lib, args, spec, i, temp, state) for i, spec in enumerate(specs)]
        write_manifest(args, entries, state)
    finally:
        if args.keep_temp:
            log(f"temp folder kept: {temp}")
        else:
            shutil.rmtree(temp, ignore_errors=True)
    log("done")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except DemoError as error:
        print(f"make_libero_demos: error: {error}", file=sys.stderr)
        sys.exit(1)
