#include "pipeline/options.h"

#include <sstream>

namespace giftprep::options {

using nlohmann::json;

std::string FormatNumber(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

namespace {

json Bound(double v, bool integer) { return integer ? json(static_cast<int64_t>(v)) : json(v); }

std::string Shown(const json& v) {
  return v.is_number_float() ? FormatNumber(v.get<double>()) : v.dump();
}

}  // namespace

json BoundsSchema(const FieldSpec& spec, bool integer) {
  json s = json::object();
  if (spec.min) s["minimum"] = Bound(*spec.min, integer);
  if (spec.max) s["maximum"] = Bound(*spec.max, integer);
  if (spec.above) s["exclusiveMinimum"] = Bound(*spec.above, integer);
  return s;
}

Status CheckBounds(const json& v, const FieldSpec& spec, bool integer, const std::string& field) {
  const double x = v.get<double>();
  const bool below = spec.min && x < *spec.min;
  const bool above = spec.max && x > *spec.max;
  const auto bound = [integer](double b) { return Shown(Bound(b, integer)); };
  const std::string head = field + ": " + Shown(v);
  if ((below || above) && spec.min && spec.max) {
    return InvalidInput(head + " is not in [" + bound(*spec.min) + ", " + bound(*spec.max) + "]");
  }
  if (below) return InvalidInput(head + " is below the minimum " + bound(*spec.min));
  if (above) return InvalidInput(head + " is above the maximum " + bound(*spec.max));
  if (spec.above && !(x > *spec.above)) {
    return InvalidInput(head + " must be greater than " + bound(*spec.above));
  }
  return Status::Ok();
}

Status Codec<std::string>::Read(const json& j, const FieldSpec& spec, const std::string& field,
                                std::string& out) {
  if (!j.is_string()) return InvalidInput(field + ": expected a string, got " + j.dump());
  const std::string v = j.get<std::string>();
  if (!spec.one_of.empty()) {
    std::string all;
    for (const std::string& name : spec.one_of) {
      if (name == v) {
        out = v;
        return Status::Ok();
      }
      all += (all.empty() ? "" : ", ") + name;
    }
    return InvalidInput(field + ": '" + v + "' is not one of " + all);
  }
  out = v;
  return Status::Ok();
}

Status CheckAtMost(const std::string& low_field, double low, const std::string& high_field,
                   double high) {
  if (low <= high) return Status::Ok();
  return InvalidInput(low_field + ": " + FormatNumber(low) + " must be <= " + high_field + " (" +
                      FormatNumber(high) + ")");
}

Status CheckBelow(const std::string& low_field, double low, const std::string& high_field,
                  double high) {
  if (low < high) return Status::Ok();
  return InvalidInput(low_field + ": " + FormatNumber(low) + " must be < " + high_field + " (" +
                      FormatNumber(high) + ")");
}

}  // namespace giftprep::options
