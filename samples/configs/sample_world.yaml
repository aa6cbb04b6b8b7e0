# Workspace over the generated sample world. `tools/demo` generates the world into
# build/sample-world/ (giftprep-samples) and copies this file there as giftprep.yaml, so the paths
# below are relative to the generated folder.
#
# Until the replay and ingest stages land (issues C and E) the sources are plain `files`: each
# HDF5 file is one item. Replay adds source kinds that list the demos inside each file
# (episode ids "<source>/<task>/<demo>"), and ingest one for the RGB-D folders under rgbd/.
version: 1
output_dir: out
sources:
  - name: libero          # LIBERO released layout, images bottom-up ("opengl")
    kind: files
    path: libero
    pattern: "*.hdf5"
  - name: robomimic       # robomimic layout, images upright
    kind: files
    path: robomimic
    pattern: "*.hdf5"
  - name: robosuite       # robosuite raw collection layout: states, actions, model_file
    kind: files
    path: robosuite
    pattern: "demo.hdf5"
    recursive: true
make:
  jobs: 0
