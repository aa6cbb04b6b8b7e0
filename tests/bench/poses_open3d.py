#!/usr/bin/python3
"""Open3D point-to-plane ICP on the frames giftprep-poses-bench dumped, next to ours.

usage: poses_open3d.py DUMP_DIR

Each frame: the cleaned observed cloud (world frame) registered to the model cloud (object
frame, with the mesh's normals) from the same initial pose as ours (the previous frame's true
pose), with the same correspondence distance, iteration cap and robust kernel (Cauchy at the same
scale) -- o3d.pipelines.registration.registration_icp with TransformationEstimationPointToPlane.
Prints accuracy (median / p95 against the truth) and time per frame side by side, and the ratios.
The time of registration_icp includes Open3D's kd-tree of the model, which it builds per call.
"""
import json
import os
import sys
import time

import numpy as np
import open3d as o3d


def rotation_error(a, b, symmetry):
    """Angle between rotations a and b modulo the object's declared symmetry (radians)."""
    kind = symmetry["type"]
    axis = np.asarray(symmetry["axis"], dtype=float)
    axis /= np.linalg.norm(axis)
    if kind == "continuous":
        u, v = a @ axis, b @ axis
        return float(np.arctan2(np.linalg.norm(np.cross(u, v)), np.dot(u, v)))
    order = symmetry["order"] if kind == "discrete" else 1
    best = np.pi
    for k in range(max(1, order)):
        angle = 2 * np.pi * k / order
        c, s = np.cos(angle), np.sin(angle)
        x, y, z = axis
        rk = np.array([[c + x * x * (1 - c), x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
                       [y * x * (1 - c) + z * s, c + y * y * (1 - c), y * z * (1 - c) - x * s],
                       [z * x * (1 - c) - y * s, z * y * (1 - c) + x * s, c + z * z * (1 - c)]])
        d = a.T @ (b @ rk)
        best = min(best, float(np.arccos(np.clip((np.trace(d) - 1) / 2, -1, 1))))
    return best


def stats(values, scale=1.0):
    v = np.asarray(values) * scale
    return np.median(v), np.percentile(v, 95), np.mean(v)


def report(label, records):
    """Accuracy and time of each method over `records`, and the ratios Open3D / ours."""
    methods = {}
    for _, name, t, r, ms in records:
        m = methods.setdefault(name, {"t": [], "r": [], "ms": []})
        m["t"].append(t)
        m["r"].append(r)
        m["ms"].append(ms)
    print(f"{label}: {len(methods['ours']['t'])} object-frames")
    labels = {"ours": "ours (point-to-plane + silhouette)", "ours_plain": "ours (point-to-plane)",
              "open3d": "Open3D point-to-plane"}
    for name in ("ours", "ours_plain", "open3d"):
        m = methods[name]
        tm, tp, _ = stats(m["t"], 1e3)
        rm, rp, _ = stats(m["r"], 180 / np.pi)
        msm, msp, msa = stats(m["ms"])
        print(f"  {labels[name]:36s} t median {tm:5.2f} p95 {tp:5.2f} mm | r median {rm:5.2f} "
              f"p95 {rp:5.2f} deg | time median {msm:6.2f} p95 {msp:6.2f} mean {msa:6.2f} ms")
    o = methods["open3d"]
    for name, what in (("ours", "ours"), ("ours_plain", "ours point-to-plane only")):
        u = methods[name]
        print("  ratios Open3D / %s: translation p95 %.2f, rotation p95 %.2f, time median %.2f, "
              "time mean %.2f" % (what, np.percentile(o["t"], 95) / np.percentile(u["t"], 95),
                                  np.percentile(o["r"], 95) / np.percentile(u["r"], 95),
                                  np.median(o["ms"]) / np.median(u["ms"]),
                                  np.mean(o["ms"]) / np.mean(u["ms"])))


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    dump = sys.argv[1]
    index = json.load(open(os.path.join(dump, "index.json")))
    icp = index["icp"]
    reg = o3d.pipelines.registration
    kernel = reg.CauchyLoss(icp["loss_scale_m"]) if hasattr(reg, "CauchyLoss") else None
    estimation = (reg.TransformationEstimationPointToPlane(kernel) if kernel is not None
                  else reg.TransformationEstimationPointToPlane())
    criteria = reg.ICPConvergenceCriteria(max_iteration=icp["max_iterations"])
    models = {}
    for key, m in index["models"].items():
        data = np.load(os.path.join(dump, m["file"])).astype(np.float64)
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(data[:, :3]))
        cloud.normals = o3d.utility.Vector3dVector(data[:, 3:])
        models[key] = (cloud, m["symmetry"])

    records = []  # (task, method, translation error, rotation error, ms)
    for f in index["frames"]:
        target, symmetry = models[f["model"]]
        obs = np.load(os.path.join(dump, f["observed"])).astype(np.float64)
        source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(obs))
        truth = np.asarray(f["truth_world_from_object"]).reshape(4, 4)
        initial = np.asarray(f["initial_world_from_object"]).reshape(4, 4)
        start = time.perf_counter()
        result = reg.registration_icp(source, target, icp["max_correspondence_m"],
                                      np.linalg.inv(initial), estimation, criteria)
        ms = 1e3 * (time.perf_counter() - start)
        estimates = {
            "open3d": (np.linalg.inv(result.transformation), ms),
            "ours": (np.asarray(f["ours_world_from_object"]).reshape(4, 4), f["ours_ms"]),
            "ours_plain": (np.asarray(f["ours_plain_world_from_object"]).reshape(4, 4),
                           f["ours_plain_ms"]),
        }
        task = f["model"].split("/")[0]
        for name, (pose, t) in estimates.items():
            records.append((task, name, np.linalg.norm(pose[:3, 3] - truth[:3, 3]),
                            rotation_error(pose[:3, :3], truth[:3, :3], symmetry), t))

    threads = os.environ.get("OMP_NUM_THREADS", "all cores")
    print(f"warm start from the previous frame's true pose, Open3D {o3d.__version__} "
          f"(OpenMP threads: {threads}), kernel {'Cauchy' if kernel is not None else 'none'}")
    tasks = sorted({r[0] for r in records})
    groups = [("all tasks", tasks)] + ([(t, [t]) for t in tasks] if len(tasks) > 1 else [])
    for label, members in groups:
        report(label, [r for r in records if r[0] in members])
    return 0


if __name__ == "__main__":
    sys.exit(main())
