// giftprep.yaml (pipeline/workspace.h): YAML parse, schema validation with defaults, the source
// entries per kind, and the stages' own option rules. The registry holds the real rgbd_episode
// source kind and the ingest and teacher_features stages (their options are the richest); a
// stand-in for replay satisfies teacher_features' upstream without linking MuJoCo.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>

#include "pipeline/registry.h"
#include "pipeline/workspace.h"
#include "stages/ingest/ingest_stage.h"
#include "stages/teacher_features/teacher_features_stage.h"

namespace {

class StandInReplay : public giftprep::Stage {
 public:
  StandInReplay() {
    info_.name = "replay";
    info_.source_kinds = {"files"};
    info_.reads_source = true;
    info_.provides_episode = true;
  }
  const giftprep::StageInfo& Info() const override { return info_; }

 private:
  giftprep::StageInfo info_;
};

const giftprep::Registry& TheRegistry() {
  static const giftprep::Registry* registry = [] {
    auto* r = new giftprep::Registry();
    r->AddSourceAdapter(giftprep::ingest::MakeRgbdSourceAdapter());
    giftprep::Status s = r->AddStage(std::make_unique<StandInReplay>());
    if (s.ok()) s = r->AddStage(giftprep::ingest::MakeIngestStage());
    if (s.ok()) s = r->AddStage(giftprep::teacher_features::MakeTeacherFeaturesStage());
    if (s.ok()) s = r->Finalize();
    if (!s.ok()) {
      std::fprintf(stderr, "fuzz harness: registry: %s\n", s.message().c_str());
      std::abort();
    }
    return r;
  }();
  return *registry;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  auto config = giftprep::ValidateConfigText(text, "giftprep.yaml", TheRegistry());
  if (config.ok()) {
    // What OpenWorkspace reads from a config that validated.
    if (!(*config)["output_dir"].is_string() || !(*config)["sources"].is_array()) std::abort();
    for (const auto& source : (*config)["sources"]) {
      if (!source["kind"].is_string() || !source["path"].is_string() ||
          TheRegistry().FindSourceAdapter(source["kind"].get<std::string>()) == nullptr) {
        std::abort();
      }
    }
  }
  return 0;
}
