# Workspace over the generated sample world. `tools/demo` generates the world into
# build/sample-world/ (giftprep-samples) and copies this file there as giftprep.yaml, so the paths
# below are relative to the generated folder.
#
# Source kind `sim_hdf5`: each demo inside the HDF5 files is one episode, id
# "<source>/<task>/<demo>". The LIBERO files embed their BDDL, which names the entities; the
# robomimic and robosuite layouts carry none, so their entities are listed (here for pick_place).
# The RGB-D episode folders under rgbd/ are the "real robot" path (source kind `rgbd_episode`:
# ingest, then object_poses estimates the object poses from masked depth); the demo uses the
# pick_place ones.
version: 1
output_dir: out
sources:
  - name: libero          # LIBERO released layout, images bottom-up ("opengl")
    kind: sim_hdf5
    path: libero
  - name: robomimic       # robomimic layout, images upright
    kind: sim_hdf5
    path: robomimic/pick_place.hdf5
    entities: [red_cube_1, basket_1]
  - name: robosuite       # robosuite raw collection layout: states, actions, model_file
    kind: sim_hdf5
    path: robosuite/pick_place
    entities: [red_cube_1, basket_1]
  - name: real            # RGB-D episode folders: D435-like depth noise, palette masks, meshes
    kind: rgbd_episode
    path: rgbd/pick_place
replay:
  cameras: [agentview, robot0_eye_in_hand]
  width: 128
  height: 128
affordance:
  slots: 5                # the bimanual task has 3 relevant entities and 2 grippers
teacher_features:
  # The cache's views. Every episode file in one cache has the same views (cache/index.json lists
  # an episode that differs as failed, naming both): the recordings have one camera, agentview,
  # so the simulation episodes' robot0_eye_in_hand view stays in their replay artifacts only.
  views: [agentview]
make:
  jobs: 0
