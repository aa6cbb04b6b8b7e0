#include "stages/replay/bddl.h"

#include <algorithm>
#include <cctype>

namespace giftprep::replay {

std::string SExpr::ToString() const {
  if (!is_list) return text;
  std::string out = "(";
  for (size_t i = 0; i < children.size(); ++i) out += (i ? " " : "") + children[i].ToString();
  return out + ")";
}

namespace {

class Reader {
 public:
  Reader(std::string_view text, std::string file) : text_(text), file_(std::move(file)) {}

  StatusOr<SExpr> Document() {
    SkipSpace();
    if (pos_ >= text_.size()) return InvalidInput(file_ + ": empty file");
    GP_ASSIGN_OR_RETURN(SExpr root, Expr(0));
    SkipSpace();
    if (pos_ < text_.size()) return Error("unexpected text after the closing ')'");
    return root;
  }

 private:
  Status Error(const std::string& what) const {
    return InvalidInput(file_ + ":" + std::to_string(line_) + ": " + what);
  }

  void SkipSpace() {
    while (pos_ < text_.size()) {
      const char c = text_[pos_];
      if (c == ';') {  // comment to end of line
        while (pos_ < text_.size() && text_[pos_] != '\n') ++pos_;
      } else if (std::isspace(static_cast<unsigned char>(c))) {
        if (c == '\n') ++line_;
        ++pos_;
      } else {
        break;
      }
    }
  }

  StatusOr<SExpr> Expr(int depth) {
    SkipSpace();
    if (pos_ >= text_.size()) return Error("unexpected end of file (a '(' is not closed)");
    // The parser recurses per level: a bound keeps hostile input from overflowing the stack.
    if (depth > kMaxBddlDepth) {
      return Error("lists nested deeper than " + std::to_string(kMaxBddlDepth) + " levels");
    }
    SExpr e;
    e.line = line_;
    if (text_[pos_] == ')') return Error("unexpected ')'");
    if (text_[pos_] != '(') {
      const size_t start = pos_;
      while (pos_ < text_.size() && !std::isspace(static_cast<unsigned char>(text_[pos_])) &&
             text_[pos_] != '(' && text_[pos_] != ')') {
        ++pos_;
      }
      e.text = std::string(text_.substr(start, pos_ - start));
      return e;
    }
    e.is_list = true;
    ++pos_;
    while (true) {
      SkipSpace();
      if (pos_ >= text_.size()) {
        return InvalidInput(file_ + ":" + std::to_string(e.line) + ": '(' is never closed");
      }
      if (text_[pos_] == ')') {
        ++pos_;
        return e;
      }
      GP_ASSIGN_OR_RETURN(SExpr child, Expr(depth + 1));
      e.children.push_back(std::move(child));
    }
  }

  std::string_view text_;
  std::string file_;
  size_t pos_ = 0;
  int line_ = 1;
};

const SExpr* Section(const SExpr& root, const std::string& key) {
  for (const auto& c : root.children) {
    if (c.is_list && !c.children.empty() && !c.children[0].is_list && c.children[0].text == key) {
      return &c;
    }
  }
  return nullptr;
}

// "a_1 a_2 - type b_1 - other" -> (a_1, type), (a_2, type), (b_1, other)
StatusOr<std::vector<BddlDeclaration>> Declarations(const SExpr& section, const std::string& file) {
  std::vector<BddlDeclaration> out;
  std::vector<std::string> pending;
  for (size_t i = 1; i < section.children.size(); ++i) {
    const SExpr& c = section.children[i];
    if (c.is_list) {
      return InvalidInput(file + ":" + std::to_string(c.line) + ": " + section.children[0].text +
                          ": expected 'name - type', got a list");
    }
    if (c.text == "-") {
      if (pending.empty() || i + 1 >= section.children.size() || section.children[i + 1].is_list) {
        return InvalidInput(file + ":" + std::to_string(c.line) + ": " + section.children[0].text +
                            ": '-' must sit between names and a type");
      }
      for (auto& n : pending) out.push_back({std::move(n), section.children[i + 1].text});
      pending.clear();
      ++i;
    } else {
      pending.push_back(c.text);
    }
  }
  if (!pending.empty()) {
    return InvalidInput(file + ":" + std::to_string(section.line) + ": " +
                        section.children[0].text + ": '" + pending.front() +
                        "' has no type ('name - type')");
  }
  return out;
}

}  // namespace

StatusOr<SExpr> ParseSExpr(std::string_view text, const std::string& file_label) {
  return Reader(text, file_label).Document();
}

StatusOr<BddlTask> ParseBddl(std::string_view text, const std::string& file_label) {
  GP_ASSIGN_OR_RETURN(SExpr root, ParseSExpr(text, file_label));
  if (!root.is_list || root.children.empty() || root.children[0].text != "define") {
    return InvalidInput(file_label + ": not a BDDL file (expected '(define (problem ...) ...)')");
  }
  BddlTask task;
  for (const auto& c : root.children) {
    if (c.is_list && c.children.size() >= 2 && c.children[0].text == "problem") {
      task.problem = c.children[1].text;
    }
  }
  if (const SExpr* d = Section(root, ":domain"); d && d->children.size() >= 2) {
    task.domain = d->children[1].text;
  }
  const SExpr* language = Section(root, ":language");
  if (!language || language->children.size() < 2) {
    return InvalidInput(file_label + ": (:language ...) is missing or empty");
  }
  for (size_t i = 1; i < language->children.size(); ++i) {
    task.language += (i > 1 ? " " : "") + language->children[i].ToString();
  }
  const SExpr* objects = Section(root, ":objects");
  if (!objects) return InvalidInput(file_label + ": (:objects ...) is missing");
  GP_ASSIGN_OR_RETURN(task.objects, Declarations(*objects, file_label));
  if (const SExpr* fixtures = Section(root, ":fixtures")) {
    GP_ASSIGN_OR_RETURN(task.fixtures, Declarations(*fixtures, file_label));
  }
  if (const SExpr* regions = Section(root, ":regions")) {
    for (size_t i = 1; i < regions->children.size(); ++i) {
      const SExpr& r = regions->children[i];
      if (!r.is_list || r.children.empty() || r.children[0].is_list) continue;
      BddlRegion region{r.children[0].text, "", ""};
      for (const auto& field : r.children) {
        if (field.is_list && field.children.size() >= 2 && field.children[0].text == ":target") {
          region.target = field.children[1].text;
        }
      }
      region.full_name = region.target.empty() ? region.name : region.target + "_" + region.name;
      task.regions.push_back(std::move(region));
    }
  }
  auto declared = [](const std::vector<BddlDeclaration>& list, const std::string& name) {
    return std::any_of(list.begin(), list.end(), [&](const auto& d) { return d.name == name; });
  };
  if (const SExpr* interest = Section(root, ":obj_of_interest")) {
    for (size_t i = 1; i < interest->children.size(); ++i) {
      const std::string name = interest->children[i].ToString();
      BddlInterest it{name, "", ""};
      if (declared(task.objects, name)) {
        it.kind = "object";
        it.entity = name;
      } else if (declared(task.fixtures, name)) {
        it.kind = "fixture";
        it.entity = name;
      } else {
        for (const auto& r : task.regions) {
          if (r.full_name == name) {
            it.kind = "region";
            it.entity = r.target;
          }
        }
      }
      if (it.kind.empty()) {
        return InvalidInput(file_label + ":" + std::to_string(interest->children[i].line) +
                            ": obj_of_interest '" + name +
                            "' is neither a declared object, a fixture, nor a region");
      }
      task.objects_of_interest.push_back(std::move(it));
    }
  }
  if (const SExpr* init = Section(root, ":init")) {
    for (size_t i = 1; i < init->children.size(); ++i)
      task.init.push_back(init->children[i].ToString());
  }
  if (const SExpr* goal = Section(root, ":goal"); goal && goal->children.size() >= 2) {
    task.goal = goal->children[1].ToString();
  }
  return task;
}

}  // namespace giftprep::replay
