// LIBERO task definitions (BDDL, a PDDL dialect): the parts giftprep needs to know which entities
// an instruction is about.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::replay {

// A parenthesised S-expression: an atom (`text`, no children) or a list.
struct SExpr {
  std::string text;
  std::vector<SExpr> children;
  int line = 0;
  bool is_list = false;
  std::string ToString() const;
};

// Lists nest at most this deep (LIBERO's tasks use 6); deeper input is refused, naming the line.
inline constexpr int kMaxBddlDepth = 64;

[[nodiscard]] StatusOr<SExpr> ParseSExpr(std::string_view text, const std::string& file_label);

struct BddlDeclaration {
  std::string name;  // e.g. moka_pot_1
  std::string type;  // e.g. moka_pot
};

struct BddlRegion {
  std::string name;       // as declared, e.g. cook_region
  std::string target;     // the fixture or object it is on, e.g. flat_stove_1
  std::string full_name;  // LIBERO's name for it: "<target>_<name>", e.g. flat_stove_1_cook_region
};

// What an `obj_of_interest` entry names, and the entity that carries it: an object, a fixture, or
// a region (whose entity is the region's target, e.g. wooden_cabinet_1 for
// wooden_cabinet_1_top_region).
struct BddlInterest {
  std::string name;
  std::string kind;    // "object" | "fixture" | "region"
  std::string entity;  // the object or fixture whose mask stands for it
};

struct BddlTask {
  std::string problem;
  std::string domain;
  std::string language;
  std::vector<BddlDeclaration> objects;
  std::vector<BddlDeclaration> fixtures;
  std::vector<BddlRegion> regions;
  std::vector<BddlInterest> objects_of_interest;
  std::vector<std::string> init;  // each atom as text, e.g. "(On moka_pot_1 kitchen_table_...)"
  std::string goal;               // the goal expression as text
};

// `file_label` names the file in errors ("task.bddl:12: ..."). A missing (:objects) or
// (:language) section, or an obj_of_interest that names nothing declared, is an error.
[[nodiscard]] StatusOr<BddlTask> ParseBddl(std::string_view text, const std::string& file_label);

}  // namespace giftprep::replay
