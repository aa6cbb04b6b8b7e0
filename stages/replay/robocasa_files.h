// Readers for the per-episode files of RoboCasa365 datasets (LeRobot v2.1 folders whose
// `extras/episode_XXXXXX/` holds `model.xml.gz`, the MJCF, and `states.npz`, the MuJoCo states):
// a gzip file read whole, and one 2-D float array of an .npz as a Matrix.
//
// zlib and minizip stay inside robocasa_files.cc. Every error is InvalidInput and names the file
// (the path as given) and, for .npz, the member it is about, e.g.
//   "states.npz: states.npy: dtype '<i8', expected float64 ('<f8')".
//
// Decisions:
// - Every size a file claims is checked against the caller's bound before anything of that size
//   is allocated, and data is read in bounded chunks: a corrupt or hostile file costs an error,
//   never a crash, an endless loop or an allocation the caller did not allow.
// - The .npy header dict is parsed here (a small parser for the Python literals np.save writes)
//   rather than trusting a fixed layout: numpy's own writers have varied its spacing, quoting
//   and key order across versions.
// - An .npz member must hold exactly the bytes its header's shape needs: more or fewer means the
//   file is not what numpy wrote.
#pragma once

#include <cstddef>
#include <string>

#include "pipeline/status.h"
#include "stages/replay/hdf5_source.h"  // Matrix

namespace giftprep::replay {

// A gzip file's whole content, decompressed (model.xml.gz). Concatenated gzip members are read
// one after the other, as gunzip does. InvalidInput naming the path when it is missing, not
// gzip, truncated, corrupt, or would exceed `max_bytes` when decompressed.
[[nodiscard]] StatusOr<std::string> ReadGzipFile(const std::string& path, size_t max_bytes);

// The array `name` of an .npz (a zip written by np.savez or np.savez_compressed: stored or
// deflated members named "<name>.npy") as a 2-D float64 Matrix. Accepts .npy format versions
// 1, 2 and 3, dtype '<f8' (and '<f4', converted to double), fortran_order False and a 2-D shape
// whose product is at most `max_values`. Errors name the file and the member, e.g.
//   "states.npz: no array 'states' (holds: a, b)",
//   "states.npz: states.npy: shape (3,), expected 2-D".
[[nodiscard]] StatusOr<Matrix> ReadNpzMatrix(const std::string& path, const std::string& name,
                                             size_t max_values);

}  // namespace giftprep::replay
