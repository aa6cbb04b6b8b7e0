// Bad input through the real CLI: one clear line naming the file and the key, exit code 2, and
// nothing written to the workspace.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <set>

#include "pipeline/hash.h"
#include "tests/support/process.h"
#include "tests/support/toy_workspace.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;

// Every path under root (dot-names included) with its content digest ("dir" for folders).
std::map<std::string, std::string> Snapshot(const fs::path& root) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    const std::string rel = fs::relative(e.path(), root).generic_string();
    out[rel] = e.is_directory() ? "dir" : HashBytes(ReadText(e.path()));
  }
  return out;
}

class BadInputTest : public ::testing::Test {
 protected:
  void SetUp() override { MakeToyWorkspace(ws_.path(), 3); }

  // Runs the command, expects exit 2 with a single stderr line containing every `needles` entry,
  // and an unchanged workspace.
  void ExpectRejected(const std::vector<std::string>& args,
                      const std::vector<std::string>& needles) {
    const auto before = Snapshot(ws_.path());
    std::vector<std::string> argv = {BinaryPath("giftprep-testcli").string(), "-w",
                                     ws_.path().string()};
    argv.insert(argv.end(), args.begin(), args.end());
    CommandResult r = RunCommand(argv);
    EXPECT_EQ(r.exit_code, 2) << r.out << r.err;
    ASSERT_FALSE(r.err.empty());
    EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "expected one line, got:\n" << r.err;
    for (const auto& n : needles)
      EXPECT_NE(r.err.find(n), std::string::npos) << "missing '" << n << "' in " << r.err;
    EXPECT_EQ(Snapshot(ws_.path()), before) << "the workspace changed";
  }

  void Config(const std::string& text) { WriteText(ws_.path() / "giftprep.yaml", text); }
  std::string ConfigPath() const { return (ws_.path() / "giftprep.yaml").string(); }

  TempDir ws_;
};

const char kSource[] = "version: 1\nsources:\n  - name: demos\n    kind: files\n    path: data\n";

// An empty or null document, a scalar or list at the top, and a source without `kind:` each exit
// 2 naming the file (they aborted the process once).
TEST_F(BadInputTest, EmptyNullOrNonMappingDocumentsAndASourceWithoutKind) {
  for (const char* text : {"", "null\n", "~\n", "# only a comment\n"}) {
    SCOPED_TRACE(text);
    Config(text);
    ExpectRejected({"status"}, {ConfigPath() + ": is empty"});
  }
  for (const char* text : {"42\n", "[a, b]\n", "just text\n"}) {
    SCOPED_TRACE(text);
    Config(text);
    ExpectRejected({"make"}, {ConfigPath() + ": is not a mapping"});
  }
  Config("version: 1\nsources:\n  - {name: x, path: data}\n");
  ExpectRejected({"status"}, {ConfigPath() + ":3:", "sources[0].kind: required key is missing"});
}

TEST_F(BadInputTest, MalformedYaml) {
  Config(std::string(kSource) + "alpha:\n  factor: [3\n");
  ExpectRejected({"make"}, {ConfigPath() + ":", "malformed YAML"});
  ExpectRejected({"status"}, {ConfigPath() + ":", "malformed YAML"});
}

TEST_F(BadInputTest, UnknownKeyWithSuggestion) {
  Config(std::string(kSource) + "alpha:\n  factr: 3\n");
  ExpectRejected({"make"},
                 {ConfigPath() + ":7: alpha.factr: unknown key (did you mean 'factor'?)"});
  Config(std::string(kSource) + "alpah:\n  factor: 3\n");
  ExpectRejected({"make"}, {ConfigPath() + ":6: alpah: unknown key (did you mean 'alpha'?)"});
  Config(std::string(kSource) + "    patern: '*.txt'\n");
  ExpectRejected({"make"}, {"sources[0].patern: unknown key (did you mean 'pattern'?)"});
}

TEST_F(BadInputTest, WrongTypeAndRange) {
  Config(std::string(kSource) + "alpha:\n  factor: three\n");
  ExpectRejected({"make"}, {ConfigPath() + ":7: alpha.factor: expected an integer, got \"three\""});
  Config(std::string(kSource) + "alpha:\n  factor: 101\n");
  ExpectRejected({"make"}, {ConfigPath() + ":7: alpha.factor: 101 is not in [0, 100]"});
  Config("version: 1\nsources: data\n");
  ExpectRejected({"make"}, {ConfigPath() + ":2: sources: expected a list"});
}

TEST_F(BadInputTest, UnknownSourceKind) {
  Config("version: 1\nsources:\n  - name: demos\n    kind: file\n    path: data\n");
  ExpectRejected({"make"}, {ConfigPath() + ":4: sources[0].kind: 'file' is not a known source kind",
                            "did you mean 'files'"});
}

TEST_F(BadInputTest, MissingSourceFolder) {
  Config("version: 1\nsources:\n  - name: demos\n    kind: files\n    path: no_such_folder\n");
  ExpectRejected({"make"}, {ConfigPath() + ": sources[0].path:", "no_such_folder does not exist"});
}

TEST_F(BadInputTest, MissingWorkspaceFile) {
  fs::remove(ws_.path() / "giftprep.yaml");
  ExpectRejected({"make"}, {ConfigPath() + ": no workspace file here"});
}

TEST_F(BadInputTest, UnwritableWorkspace) {
  // Root ignores permission bits, so block the state folder with a file of the same name: the
  // engine must refuse before it writes anything.
  WriteText(ws_.path() / ".giftprep", "not a folder\n");
  ExpectRejected({"make"}, {"workspace " + ws_.path().string() + " is not writable", ".giftprep"});
  fs::remove(ws_.path() / ".giftprep");
  if (::geteuid() != 0) {
    fs::permissions(ws_.path(), fs::perms::owner_write, fs::perm_options::remove);
    ExpectRejected({"make"}, {"is not writable"});
    fs::permissions(ws_.path(), fs::perms::owner_write, fs::perm_options::add);
  }
}

TEST_F(BadInputTest, BadCommandLineValues) {
  ExpectRejected({"make", "-e", "demos/ep_9"}, {"-e demos/ep_9: matches no episode"});
  ExpectRejected({"make", "--shard", "4/4"}, {"--shard 4/4"});
  ExpectRejected({"make", "gama"}, {"unknown target 'gama' (did you mean 'gamma'?)"});
  ExpectRejected({"make", "--force=delta"}, {"--force=delta: no such stage"});
  ExpectRejected({"make", "--no-such-flag"}, {"giftprep: error:"});
}

// -e takes one value (repeat it, or use a comma list): a stage name after it is a target, not
// an episode pattern that matches nothing.
TEST_F(BadInputTest, AStageNameAfterAnEpisodeIsATarget) {
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"make", "-n", "-e", "demos/ep_01", "alpha"},
        std::vector<std::string>{"make", "-n", "-e", "demos/ep_01", "-e", "demos/ep_02", "alpha"},
        std::vector<std::string>{"status", "-e", "demos/ep_01,demos/ep_02", "alpha"}}) {
    std::vector<std::string> argv = {BinaryPath("giftprep-testcli").string(), "-w",
                                     ws_.path().string()};
    argv.insert(argv.end(), args.begin(), args.end());
    CommandResult r = RunCommand(argv);
    EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
    EXPECT_EQ(r.err.find("matches no episode"), std::string::npos) << r.err;
  }
}

// A bare clean outside a terminal removes nothing and says what to pass; --all removes it all.
TEST_F(BadInputTest, BareCleanNeedsAll) {
  ASSERT_EQ(RunCommand({BinaryPath("giftprep-testcli").string(), "-w", ws_.path().string(), "make"})
                .exit_code,
            0);
  ExpectRejected({"clean"},
                 {"clean: with no stage and no -e it removes every output", "pass --all for that"});
  // -n lists every file it would remove and removes none of them.
  const auto before = Snapshot(ws_.path());
  size_t outputs = 0;
  CommandResult dry = RunCommand(
      {BinaryPath("giftprep-testcli").string(), "-w", ws_.path().string(), "clean", "-n", "--all"});
  EXPECT_EQ(dry.exit_code, 0) << dry.err;
  for (const auto& [rel, digest] : before) {
    if (!rel.starts_with("out/") || digest == "dir") continue;
    ++outputs;
    EXPECT_NE(dry.out.find("would remove " + (ws_.path() / rel).string() + "\n"), std::string::npos)
        << rel << " not listed in:\n"
        << dry.out;
  }
  EXPECT_GT(outputs, 0u);
  EXPECT_NE(dry.out.find("clean -n: would remove " + std::to_string(outputs) +
                         " output file(s) and the state folder"),
            std::string::npos)
      << dry.out;
  EXPECT_EQ(Snapshot(ws_.path()), before);
  CommandResult all = RunCommand(
      {BinaryPath("giftprep-testcli").string(), "-w", ws_.path().string(), "clean", "--all"});
  EXPECT_EQ(all.exit_code, 0) << all.err;
  EXPECT_FALSE(fs::exists(ws_.path() / ".giftprep"));
}

// The top-level help lists every exit code the commands use.
TEST(CliHelp, ListsEveryExitCode) {
  CommandResult r = RunCommand({BinaryPath("giftprep-testcli").string(), "--help"});
  EXPECT_EQ(r.exit_code, 0) << r.err;
  for (const char* code :
       {"0 ok", "1 an item failed", "2 bad input or usage", "3 workspace locked", "4 a report"}) {
    EXPECT_NE(r.out.find(code), std::string::npos) << code << " missing in:\n" << r.out;
  }
}

}  // namespace
}  // namespace giftprep::testing
