#include "tests/support/process.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>

#include "pipeline/hash.h"

namespace giftprep::testing {

namespace fs = std::filesystem;

namespace {
std::vector<std::string> BuildEnv(const std::map<std::string, std::string>& extra) {
  std::map<std::string, std::string> all;
  for (char** e = environ; *e; ++e) {
    std::string s = *e;
    const size_t eq = s.find('=');
    if (eq != std::string::npos) all[s.substr(0, eq)] = s.substr(eq + 1);
  }
  for (const auto& [k, v] : extra) all[k] = v;
  std::vector<std::string> out;
  for (const auto& [k, v] : all) out.push_back(k + "=" + v);
  return out;
}

pid_t Spawn(const std::vector<std::string>& argv, const std::map<std::string, std::string>& env,
            const std::string& out_path, const std::string& err_path) {
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 1, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&fa, 2, err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const std::vector<std::string> envs = BuildEnv(env);
  std::vector<char*> envp;
  for (const auto& e : envs) envp.push_back(const_cast<char*>(e.c_str()));
  envp.push_back(nullptr);
  pid_t pid = -1;
  if (posix_spawnp(&pid, args[0], &fa, nullptr, args.data(), envp.data()) != 0) pid = -1;
  posix_spawn_file_actions_destroy(&fa);
  return pid;
}
}  // namespace

int WaitProcess(pid_t pid) {
  int status = 0;
  while (waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) return -1000;
  }
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return -WTERMSIG(status);
  return -1000;
}

bool TryWaitProcess(pid_t pid, int& exit_code) {
  int status = 0;
  if (waitpid(pid, &status, WNOHANG) != pid) return false;
  exit_code = WIFEXITED(status)     ? WEXITSTATUS(status)
              : WIFSIGNALED(status) ? -WTERMSIG(status)
                                    : -1000;
  return true;
}

CommandResult RunTestCli(const fs::path& ws, const std::vector<std::string>& args,
                         const std::map<std::string, std::string>& env) {
  std::vector<std::string> argv = {BinaryPath("giftprep-testcli").string(), "-w", ws.string()};
  argv.insert(argv.end(), args.begin(), args.end());
  return RunCommand(argv, env);
}

pid_t SpawnCommand(const std::vector<std::string>& argv,
                   const std::map<std::string, std::string>& env, const std::string& log_prefix) {
  return Spawn(argv, env, log_prefix + ".out", log_prefix + ".err");
}

CommandResult RunCommand(const std::vector<std::string>& argv,
                         const std::map<std::string, std::string>& env) {
  TempDir logs;
  const std::string out = (logs.path() / "out").string();
  const std::string err = (logs.path() / "err").string();
  CommandResult r;
  const pid_t pid = Spawn(argv, env, out, err);
  if (pid < 0) throw std::runtime_error("cannot start " + argv[0]);
  r.exit_code = WaitProcess(pid);
  r.out = ReadText(out);
  r.err = ReadText(err);
  return r;
}

TempDir::TempDir() {
  const char* base = std::getenv("TMPDIR");
  std::random_device rd;
  path_ = fs::path(base ? base : "/tmp") /
          ("giftprep-test-" + std::to_string(::getpid()) + "-" + std::to_string(rd()));
  fs::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  fs::permissions(path_, fs::perms::owner_all, fs::perm_options::add, ec);
  fs::remove_all(path_, ec);
}

std::string ReadText(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

void WriteText(const fs::path& p, const std::string& text) {
  fs::create_directories(p.parent_path());
  std::ofstream f(p, std::ios::binary);
  f << text;
}

std::map<std::string, std::string> TreeDigests(const fs::path& root) {
  std::map<std::string, std::string> out;
  if (!fs::exists(root)) return out;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    if (!e.is_regular_file()) continue;
    const std::string rel = fs::relative(e.path(), root).generic_string();
    if (rel.starts_with(".") || rel.find("/.") != std::string::npos) continue;
    auto d = HashFile(e.path());
    out[rel] = d.ok() ? *d : "unreadable";
  }
  return out;
}

fs::path BinaryPath(const std::string& name) {
  const char* dir = std::getenv("GIFTPREP_BINARY_DIR");
  return fs::path(dir ? dir : "build") / name;
}

std::string ProjectPython() {
  if (const char* python = std::getenv("GIFTPREP_PYTHON")) return python;
  const char* src = std::getenv("GIFTPREP_SOURCE_DIR");
  return (fs::path(src ? src : ".") / ".venv" / "bin" / "python").string();
}

}  // namespace giftprep::testing
