// The validation report's checks (schemas/report): their names, severities and what they test, and
// the evaluation of one episode's measurements (measure.h) against the thresholds.
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <vector>

#include "stages/report/report_options.h"

namespace giftprep::report {

enum class Severity { kError, kWarning };
const char* SeverityName(Severity s);

struct CheckDef {
  const char* name;
  const char* title;
  Severity severity;
  const char* tests;  // one line: what a failure means
};
// In report order.
const std::vector<CheckDef>& Checks();
const CheckDef* FindCheck(const std::string& name);

struct Finding {
  std::string check;
  std::string message;
};

// What the report knows of one episode.
struct EpisodeResult {
  std::string id;
  // checked | failed (an upstream stage failed) | excluded (by the replay filters) |
  // no_artifact (no root stage produced an episode artifact for it)
  std::string status = "checked";
  std::string error;
  std::string instruction;
  int64_t frames = 0;
  nlohmann::json measurements;  // null unless measured
  std::vector<Finding> findings;
  std::set<std::string> ran;                          // checks evaluated on it
  std::map<std::string, std::string> not_applicable;  // check -> why it did not run

  void Add(const std::string& check, std::string message) {
    ran.insert(check);
    findings.push_back({check, std::move(message)});
  }
  void Ran(const std::string& check) { ran.insert(check); }
  void NotApplicable(const std::string& check, std::string reason) {
    if (!ran.contains(check)) not_applicable[check] = std::move(reason);
  }
  std::set<std::string> FailingChecks() const;
};

// Applies the thresholds to an episode's measurements (status "checked").
void EvaluateMeasurements(const ReportOptions& options, EpisodeResult& result);

// An episode whose upstream failed: the failure belongs to the check it is about (a teacher that
// produced NaN is a features_finite failure), else to build_failures.
void EvaluateFailure(EpisodeResult& result);

}  // namespace giftprep::report
