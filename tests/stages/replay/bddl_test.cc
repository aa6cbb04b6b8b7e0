#include "stages/replay/bddl.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <regex>
#include <set>
#include <sstream>

#include "tests/support/process.h"

namespace giftprep::replay {
namespace {

namespace fs = std::filesystem;

fs::path LiberoBddlDir() {
  const char* src = std::getenv("GIFTPREP_SOURCE_DIR");
  return fs::path(src ? src : ".") / ".." / "shared" / "datasets" / "libero-bddl";
}

// The names inside (:obj_of_interest ...), found independently of the parser.
std::vector<std::string> InterestByRegex(const std::string& text) {
  static const std::regex kSection(R"(\(:obj_of_interest([^)]*)\))");
  std::smatch m;
  std::vector<std::string> out;
  if (!std::regex_search(text, m, kSection)) return out;
  std::istringstream words(m[1].str());
  for (std::string w; words >> w;) out.push_back(w);
  return out;
}

TEST(Bddl, ReadsEveryLiberoTaskAndItsObjectsOfInterest) {
  const fs::path dir = LiberoBddlDir();
  ASSERT_TRUE(fs::is_directory(dir)) << dir << " (../shared/datasets) is missing";
  int files = 0;
  std::set<std::string> kinds;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.path().extension() != ".bddl") continue;
    ++files;
    const std::string text = testing::ReadText(e.path());
    auto task = ParseBddl(text, e.path().string());
    ASSERT_TRUE(task.ok()) << task.status().message();
    EXPECT_FALSE(task->language.empty()) << e.path();
    EXPECT_FALSE(task->objects.empty()) << e.path();
    std::vector<std::string> names;
    for (const auto& i : task->objects_of_interest) {
      names.push_back(i.name);
      kinds.insert(i.kind);
      EXPECT_FALSE(i.entity.empty()) << e.path() << " " << i.name;
    }
    EXPECT_EQ(names, InterestByRegex(text)) << e.path();
    EXPECT_FALSE(names.empty()) << e.path();
  }
  EXPECT_EQ(files, 40);
  EXPECT_EQ(kinds, (std::set<std::string>{"object", "fixture", "region"}));
}

TEST(Bddl, KnownTaskInDetail) {
  const fs::path f = LiberoBddlDir() / "libero_10" /
                     "KITCHEN_SCENE3_turn_on_the_stove_and_put_the_moka_pot_on_it.bddl";
  auto task = ParseBddl(testing::ReadText(f), f.string());
  ASSERT_TRUE(task.ok()) << task.status().message();
  EXPECT_EQ(task->problem, "LIBERO_Kitchen_Tabletop_Manipulation");
  EXPECT_EQ(task->domain, "robosuite");
  EXPECT_EQ(task->language, "turn on the stove and put the moka pot on it");
  ASSERT_EQ(task->objects.size(), 2u);
  EXPECT_EQ(task->objects[1].name, "moka_pot_1");
  EXPECT_EQ(task->objects[1].type, "moka_pot");
  ASSERT_EQ(task->objects_of_interest.size(), 2u);
  EXPECT_EQ(task->objects_of_interest[0].kind, "object");
  EXPECT_EQ(task->objects_of_interest[1].name, "flat_stove_1");
  EXPECT_EQ(task->objects_of_interest[1].kind, "fixture");
  EXPECT_EQ(task->regions.back().full_name, "flat_stove_1_cook_region");
  EXPECT_EQ(task->init.size(), 3u);
  EXPECT_EQ(task->goal, "(And (Turnon flat_stove_1) (On moka_pot_1 flat_stove_1_cook_region))");
}

TEST(Bddl, RegionOfInterestResolvesToItsFixture) {
  const fs::path f = LiberoBddlDir() / "libero_goal" / "open_the_middle_drawer_of_the_cabinet.bddl";
  auto task = ParseBddl(testing::ReadText(f), f.string());
  ASSERT_TRUE(task.ok()) << task.status().message();
  ASSERT_EQ(task->objects_of_interest.size(), 1u);
  EXPECT_EQ(task->objects_of_interest[0].name, "wooden_cabinet_1_middle_region");
  EXPECT_EQ(task->objects_of_interest[0].kind, "region");
  EXPECT_EQ(task->objects_of_interest[0].entity, "wooden_cabinet_1");
}

TEST(Bddl, SeveralNamesShareOneType) {
  auto task = ParseBddl(
      "(define (problem p) (:language pick a bowl) (:objects bowl_1 bowl_2 - bowl plate_1 - "
      "plate))",
      "t.bddl");
  ASSERT_TRUE(task.ok()) << task.status().message();
  ASSERT_EQ(task->objects.size(), 3u);
  EXPECT_EQ(task->objects[1].name, "bowl_2");
  EXPECT_EQ(task->objects[1].type, "bowl");
  EXPECT_EQ(task->objects[2].type, "plate");
}

// 20,000 nested lists (40 KB) once overflowed the stack of the recursive parser.
TEST(Bddl, DeepNestingIsRefusedNotAStackOverflow) {
  const std::string deep = std::string(20000, '(') + std::string(20000, ')');
  auto r = ParseSExpr(deep, "deep.bddl");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("deep.bddl:1: lists nested deeper than 64 levels"),
            std::string::npos)
      << r.status().message();
  const std::string ok = std::string(kMaxBddlDepth, '(') + "x" + std::string(kMaxBddlDepth, ')');
  EXPECT_TRUE(ParseSExpr(ok, "ok.bddl").ok());
  EXPECT_FALSE(ParseBddl(deep, "deep.bddl").ok());
}

TEST(Bddl, BadInputsNameTheFileAndLine) {
  auto unclosed = ParseBddl("(define (problem p)\n  (:objects a - b\n", "t.bddl");
  ASSERT_FALSE(unclosed.ok());
  EXPECT_EQ(unclosed.status().message(), "t.bddl:2: '(' is never closed");  // the innermost
  auto no_objects = ParseBddl("(define (problem p) (:language do it))", "t.bddl");
  ASSERT_FALSE(no_objects.ok());
  EXPECT_EQ(no_objects.status().message(), "t.bddl: (:objects ...) is missing");
  auto no_language = ParseBddl("(define (problem p) (:objects a - b))", "t.bddl");
  EXPECT_FALSE(no_language.ok());
  auto bad_interest =
      ParseBddl("(define (problem p) (:language x)\n(:objects a_1 - a)\n(:obj_of_interest\n  b_1))",
                "t.bddl");
  ASSERT_FALSE(bad_interest.ok());
  EXPECT_EQ(
      bad_interest.status().message(),
      "t.bddl:4: obj_of_interest 'b_1' is neither a declared object, a fixture, nor a region");
  auto untyped = ParseBddl("(define (problem p) (:language x) (:objects a_1 a_2))", "t.bddl");
  EXPECT_FALSE(untyped.ok());
  EXPECT_FALSE(ParseBddl("(define) extra", "t.bddl").ok());
  EXPECT_FALSE(ParseBddl("(problem)", "t.bddl").ok());
}

}  // namespace
}  // namespace giftprep::replay
