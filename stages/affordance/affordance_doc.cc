#include "stages/affordance/affordance_doc.h"

#include <iterator>
#include <set>
#include <utility>

#include "pipeline/json_file.h"
#include "stages/affordance/annotate.h"

namespace giftprep::affordance {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

AnchorRecord ReadAnchor(JsonFields f, int64_t frames) {
  AnchorRecord a{f.Get<std::string>("entity"), f.Get<int64_t>("frame"), f.Get<std::string>("from")};
  if (a.frame != -1 && (a.frame < 0 || a.frame >= frames)) {
    f.Fail("frame", std::to_string(a.frame) + " is neither -1 nor a kept frame");
  }
  return a;
}

std::vector<SlotRecord> ReadSlots(JsonFields& f, int64_t K) {
  std::vector<SlotRecord> slots;
  std::set<int64_t> seen;
  for (JsonFields& s : f.Objects("slot_assignment")) {
    SlotRecord r{s.Get<int64_t>("index"), s.Get<int>("role"), s.Get<std::string>("name"),
                 s.Get<std::string>("end_effector")};
    if (r.index < 0 || r.index >= K) {
      s.Fail("index",
             std::to_string(r.index) + " is outside [0, slots = " + std::to_string(K) + ")");
    } else if (!seen.insert(r.index).second) {
      s.Fail("index", std::to_string(r.index) + " is assigned twice");
    }
    if (r.role < kLeftEndEffector || r.role > kObject) {
      s.Fail("role", std::to_string(r.role) + " is not 1..4 (roles: " + kRolesConvention + ")");
    }
    slots.push_back(std::move(r));
  }
  return slots;
}

TranslationSums ReadSums(JsonFields f) {
  TranslationSums t{f.Get<std::vector<int>>("channels"), f.Get<std::vector<double>>("sum"),
                    f.Get<std::vector<double>>("sum_sq"), f.Get<int64_t>("count")};
  const size_t n = std::size(kStatChannels);
  if (t.sum.size() != n || t.sum_sq.size() != n) {
    f.Fail("sum", "sum and sum_sq need " + std::to_string(n) + " values each");
  }
  if (t.count < 0) f.Fail("count", "must be >= 0");
  return t;
}

}  // namespace

json ToJson(const std::vector<SlotRecord>& slots) {
  json out = json::array();
  for (const SlotRecord& s : slots) {
    out.push_back(
        {{"index", s.index}, {"role", s.role}, {"name", s.name}, {"end_effector", s.end_effector}});
  }
  return out;
}

json ToJson(const AnchorRecord& a) {
  return {{"entity", a.entity}, {"frame", a.frame}, {"from", a.from}};
}

int64_t AffordanceDoc::AnchorSlot() const {
  for (const SlotRecord& s : slot_assignment) {
    if (s.role == kAnchor) return s.index;
  }
  return -1;
}

json ToJson(const AffordanceDoc& d) {
  const TranslationSums& t = d.translation_sums;
  return {{"schema", kAffordanceSchema},
          {"schema_version", kAffordanceSchemaVersion},
          {"episode_id", d.episode_id},
          {"frames", d.frames},
          {"slots", d.slots},
          {"rotation_layout", Rot6dLayoutName(d.rotation_layout)},
          {"anchor", ToJson(d.anchor)},
          {"slot_assignment", ToJson(d.slot_assignment)},
          {"closure_from", d.closure_from},
          {"translation_sums",
           {{"channels", t.channels}, {"sum", t.sum}, {"sum_sq", t.sum_sq}, {"count", t.count}}},
          {"conventions",
           {{"token", kTokenConvention},
            {"roles", kRolesConvention},
            {"slot_order",
             "anchor, other relevant entities in instruction order, end effectors (left, "
             "right); unused slots are zero with valid 0"},
            {"units", "metres"}}}};
}

StatusOr<AffordanceDoc> ParseAffordanceDoc(const json& j, const std::string& where) {
  GP_RETURN_IF_ERROR(CheckSchema(j, where, kAffordanceSchema, kAffordanceSchemaVersion));
  JsonFields f(j, where);
  AffordanceDoc d;
  d.episode_id = f.Get<std::string>("episode_id");
  d.frames = f.Get<int64_t>("frames");
  if (d.frames < 0) f.Fail("frames", "must be >= 0");
  // Generous: a policy has a handful of slots; the bound keeps [T, K, 20] shapes from overflowing.
  d.slots = f.IntInRange("slots", 1, 1024);
  const auto layout = f.Get<std::string>("rotation_layout");
  if (f.status().ok()) {
    StatusOr<Rot6dLayout> parsed = ParseRot6dLayout(layout);
    if (parsed.ok()) {
      d.rotation_layout = *parsed;
    } else {
      f.Fail("rotation_layout", "'" + layout + "' is not columns, columns_interleaved or rows");
    }
  }
  d.anchor = ReadAnchor(f.Object("anchor"), d.frames);
  d.slot_assignment = ReadSlots(f, d.slots);
  d.closure_from = f.Get<std::vector<std::string>>("closure_from");
  d.translation_sums = ReadSums(f.Object("translation_sums"));
  GP_RETURN_IF_ERROR(f.status());
  return d;
}

StatusOr<AffordanceDoc> ReadAffordanceDoc(const fs::path& path) {
  GP_ASSIGN_OR_RETURN(const json j, ReadJsonFile(path));
  return ParseAffordanceDoc(j, path.string());
}

}  // namespace giftprep::affordance
