#include "tests/support/toy_workspace.h"

#include <cstdio>

#include "tests/support/process.h"

namespace giftprep::testing {

void SetToyConfig(const std::filesystem::path& dir, const std::string& extra_yaml) {
  WriteText(dir / "giftprep.yaml",
            "version: 1\n"
            "sources:\n"
            "  - name: demos\n"
            "    kind: files\n"
            "    path: data\n"
            "    pattern: \"*.txt\"\n" +
                extra_yaml);
}

void MakeToyWorkspace(const std::filesystem::path& dir, int n, const std::string& extra_yaml) {
  for (int i = 0; i < n; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "ep_%02d.txt", i);
    WriteText(dir / "data" / name, "toy episode " + std::to_string(i) + "\n");
  }
  SetToyConfig(dir, extra_yaml);
}

}  // namespace giftprep::testing
