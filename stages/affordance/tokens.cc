#include "stages/affordance/tokens.h"

namespace giftprep::affordance {

StatusOr<Rot6dLayout> ParseRot6dLayout(const std::string& name) {
  if (name == "columns") return Rot6dLayout::kColumns;
  if (name == "columns_interleaved") return Rot6dLayout::kColumnsInterleaved;
  if (name == "rows") return Rot6dLayout::kRows;
  return InvalidInput("affordance.rotation_layout: \"" + name +
                      "\" is not one of columns | columns_interleaved | rows");
}

const char* Rot6dLayoutName(Rot6dLayout layout) {
  switch (layout) {
    case Rot6dLayout::kColumns:
      return "columns";
    case Rot6dLayout::kColumnsInterleaved:
      return "columns_interleaved";
    case Rot6dLayout::kRows:
      return "rows";
  }
  return "?";
}

std::array<double, 6> EncodeRot6d(const Eigen::Matrix3d& r, Rot6dLayout layout) {
  switch (layout) {
    case Rot6dLayout::kColumns:
      return {r(0, 0), r(1, 0), r(2, 0), r(0, 1), r(1, 1), r(2, 1)};
    case Rot6dLayout::kColumnsInterleaved:
      return {r(0, 0), r(0, 1), r(1, 0), r(1, 1), r(2, 0), r(2, 1)};
    case Rot6dLayout::kRows:
      return {r(0, 0), r(0, 1), r(0, 2), r(1, 0), r(1, 1), r(1, 2)};
  }
  return {};
}

Eigen::Matrix3d DecodeRot6d(const std::array<double, 6>& v, Rot6dLayout layout) {
  Eigen::Vector3d a;
  Eigen::Vector3d b;
  switch (layout) {
    case Rot6dLayout::kColumns:
    case Rot6dLayout::kRows:
      a = {v[0], v[1], v[2]};
      b = {v[3], v[4], v[5]};
      break;
    case Rot6dLayout::kColumnsInterleaved:
      a = {v[0], v[2], v[4]};
      b = {v[1], v[3], v[5]};
      break;
  }
  const Eigen::Vector3d e1 = a.normalized();
  const Eigen::Vector3d e2 = (b - e1.dot(b) * e1).normalized();
  const Eigen::Vector3d e3 = e1.cross(e2);
  Eigen::Matrix3d r;
  if (layout == Rot6dLayout::kRows) {
    r.row(0) = e1;
    r.row(1) = e2;
    r.row(2) = e3;
  } else {
    r.col(0) = e1;
    r.col(1) = e2;
    r.col(2) = e3;
  }
  return r;
}

namespace {

void Put(Token& t, size_t at, const Eigen::Isometry3d& pose, Rot6dLayout layout) {
  for (int i = 0; i < 3; ++i) t[at + i] = static_cast<float>(pose.translation()[i]);
  const auto r6 = EncodeRot6d(pose.rotation(), layout);
  for (int i = 0; i < 6; ++i) t[at + 3 + i] = static_cast<float>(r6[i]);
}

}  // namespace

Token ObjectToken(int role, const Eigen::Isometry3d& world_from_anchor,
                  const Eigen::Isometry3d& world_from_object,
                  const Eigen::Isometry3d& world_from_ee, Rot6dLayout layout) {
  Token t{};
  t[0] = static_cast<float>(role);
  Put(t, 1, world_from_anchor.inverse() * world_from_object, layout);
  Put(t, 10, world_from_object.inverse() * world_from_ee, layout);
  t[19] = -1.0f;
  return t;
}

Token EndEffectorToken(int role, const Eigen::Isometry3d& world_from_anchor,
                       const Eigen::Isometry3d& world_from_ee, double closure, Rot6dLayout layout) {
  Token t{};
  t[0] = static_cast<float>(role);
  Put(t, 1, world_from_anchor.inverse() * world_from_ee, layout);
  Put(t, 10, Eigen::Isometry3d::Identity(), layout);
  t[19] = static_cast<float>(closure);
  return t;
}

}  // namespace giftprep::affordance
