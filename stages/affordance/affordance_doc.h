// affordance.json (schemas/affordance): what the affordance stage decided for one episode. The
// stage fills an AffordanceDoc and writes it with ToJson; the dataset statistics, the cache and
// the report read it with ParseAffordanceDoc, which checks every field and names the file and
// the key of the first bad one. The tensors beside it are named here too.
#pragma once

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/affordance/tokens.h"

namespace giftprep::affordance {

inline constexpr char kAffordanceSchema[] = "giftprep.affordance";
inline constexpr int kAffordanceSchemaVersion = 1;
inline constexpr char kAffordanceDocFile[] = "affordance.json";
inline constexpr char kAffordanceTensorFile[] = "affordance.safetensors";
// Tensors of affordance.safetensors: tokens [T,K,kTokenWidth] f32, valid [T,K] u8 and
// closure_binary [T,A] u8.
inline constexpr char kTokensTensor[] = "tokens";
inline constexpr char kValidTensor[] = "valid";
inline constexpr char kClosureTensor[] = "closure_binary";

// What the token's channels mean, and the slot roles; copied into the cache's metadata.
inline constexpr char kTokenConvention[] =
    "[role, p(k|a) 3, r6(k|a) 6, p(e(k)|k) 3, r6(e(k)|k) 6, f]; object slot: pose in the anchor "
    "frame, its end effector in the object frame, f = -1; end-effector slot: pose in the anchor "
    "frame, identity, f = binary closure";
inline constexpr char kRolesConvention[] =
    "0 padding, 1 left end effector, 2 right end effector, 3 anchor, 4 other object";

struct AnchorRecord {
  std::string entity;  // scene entity name
  int64_t frame = -1;  // the grasp or first contact; -1 when none
  std::string from;    // the rule that chose it
};

struct SlotRecord {
  int64_t index = 0;  // slot k
  int role = 0;       // kLeftEndEffector .. kOtherObject (tokens.h)
  std::string name;
  std::string end_effector;  // e(k) of an object slot, or the slot's own end effector
};

// Sums of the translation channels (kStatChannels) over every valid slot of the episode.
struct TranslationSums {
  std::vector<int> channels;
  std::vector<double> sum;     // one per channel
  std::vector<double> sum_sq;  // one per channel
  int64_t count = 0;
};

struct AffordanceDoc {
  std::string episode_id;
  int64_t frames = 0;
  int64_t slots = 0;  // K
  Rot6dLayout rotation_layout = Rot6dLayout::kColumns;
  AnchorRecord anchor;
  std::vector<SlotRecord> slot_assignment;  // the slots in use, by index
  std::vector<std::string> closure_from;    // per end effector
  TranslationSums translation_sums;

  // The slot with the anchor role; -1 when none.
  [[nodiscard]] int64_t AnchorSlot() const;
};

nlohmann::json ToJson(const AffordanceDoc& doc);
// The parts the cache copies into its metadata, as affordance.json has them.
nlohmann::json ToJson(const AnchorRecord& anchor);
nlohmann::json ToJson(const std::vector<SlotRecord>& slots);
// `where` names the document in errors (its path).
[[nodiscard]] StatusOr<AffordanceDoc> ParseAffordanceDoc(const nlohmann::json& j,
                                                         const std::string& where);
[[nodiscard]] StatusOr<AffordanceDoc> ReadAffordanceDoc(const std::filesystem::path& path);

}  // namespace giftprep::affordance
