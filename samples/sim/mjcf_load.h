// Loading MJCF text in MuJoCo, shared by the demo simulator and the RGB-D export. Internal to
// the sim library (it includes MuJoCo); public headers only forward-declare MuJoCo types.
#pragma once

#include <mujoco/mujoco.h>

#include <memory>
#include <string>

#include "pipeline/status.h"

namespace giftprep::samples {

struct ModelDeleter {
  void operator()(mjModel* m) const { mj_deleteModel(m); }
};
struct DataDeleter {
  void operator()(mjData* d) const { mj_deleteData(d); }
};
using ModelPtr = std::unique_ptr<mjModel, ModelDeleter>;
using DataPtr = std::unique_ptr<mjData, DataDeleter>;

// Loads `xml` through a private temporary file (mj_loadXML reads files). With `saved_xml`, also
// returns mj_saveLastXML's text for it. One process-wide lock covers both calls: MuJoCo's XML
// parser keeps global state. `label` names the XML in errors.
[[nodiscard]] StatusOr<ModelPtr> LoadMjcfText(const std::string& xml, const std::string& label,
                                              std::string* saved_xml = nullptr);

}  // namespace giftprep::samples
