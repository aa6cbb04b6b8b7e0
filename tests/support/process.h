// Helpers for tests that drive the CLI as a user would: temp folders, running a command with
// captured output and extra environment, and hashing a tree.
#pragma once

#include <sys/types.h>

#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace giftprep::testing {

struct CommandResult {
  int exit_code = -1;  // -signal if killed
  std::string out;
  std::string err;
};

// Runs argv[0] with arguments; `env` entries are added to the environment.
CommandResult RunCommand(const std::vector<std::string>& argv,
                         const std::map<std::string, std::string>& env = {});

// Starts a process in the background (stdout/stderr to files under `log_prefix`). Returns pid.
pid_t SpawnCommand(const std::vector<std::string>& argv,
                   const std::map<std::string, std::string>& env, const std::string& log_prefix);
int WaitProcess(pid_t pid);  // exit code, or -signal
// Non-blocking: true if the process has exited (then reaped, `exit_code` = code or -signal).
bool TryWaitProcess(pid_t pid, int& exit_code);

// Runs `giftprep-testcli -w WS ARGS...` (the CLI over the test stages).
CommandResult RunTestCli(const std::filesystem::path& ws, const std::vector<std::string>& args,
                         const std::map<std::string, std::string>& env = {});

// A fresh folder under $TMPDIR, removed on destruction.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

std::string ReadText(const std::filesystem::path& p);
void WriteText(const std::filesystem::path& p, const std::string& text);

// relative path -> digest of every regular file under `root`, skipping names starting with '.'.
std::map<std::string, std::string> TreeDigests(const std::filesystem::path& root);

// Path of a built binary (GIFTPREP_BINARY_DIR is set by CTest).
std::filesystem::path BinaryPath(const std::string& name);

// The project environment's interpreter (.venv/bin/python, made by tools/bootstrap; CTest sets
// GIFTPREP_PYTHON): the pinned PyPI packages plus Debian's numpy and torch.
std::string ProjectPython();

}  // namespace giftprep::testing
