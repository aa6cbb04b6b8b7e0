version: 1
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
