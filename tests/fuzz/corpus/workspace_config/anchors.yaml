version: 1
sources:
  - &src {name: a, kind: rgbd_episode, path: x}
  - {name: b, kind: rgbd_episode, path: y, extra: [1, 2, {k: v}]}
teacher_features: {teacher: builtin}
