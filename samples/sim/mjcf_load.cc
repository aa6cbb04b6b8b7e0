#include "samples/sim/mjcf_load.h"

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <mutex>
#include <sstream>
#include <vector>

namespace giftprep::samples {
namespace {

std::mutex& XmlMutex() {  // mj_loadXML / mj_saveLastXML share MuJoCo's global parser state
  static std::mutex* mu = new std::mutex();
  return *mu;
}

class TempDir {
 public:
  TempDir() {
    const char* base = std::getenv("TMPDIR");
    std::string tmpl = std::string(base ? base : "/tmp") + "/giftprep-sim-XXXXXX";
    std::vector<char> buf(tmpl.begin(), tmpl.end());
    buf.push_back('\0');
    if (mkdtemp(buf.data()) != nullptr) path_ = buf.data();
  }
  ~TempDir() {
    if (path_.empty()) return;
    std::remove((path_ + "/scene.xml").c_str());
    std::remove((path_ + "/saved.xml").c_str());
    rmdir(path_.c_str());
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

Status WriteText(const std::string& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary);
  f << text;
  f.close();
  if (!f) return IoError(path + ": cannot write");
  return Status::Ok();
}

StatusOr<std::string> ReadText(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return IoError(path + ": cannot read");
  std::ostringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

}  // namespace

StatusOr<ModelPtr> LoadMjcfText(const std::string& xml, const std::string& label,
                                std::string* saved_xml) {
  TempDir dir;
  if (dir.path().empty()) return IoError("cannot create a temporary directory");
  const std::string in = dir.path() + "/scene.xml", out = dir.path() + "/saved.xml";
  GP_RETURN_IF_ERROR(WriteText(in, xml));
  std::lock_guard<std::mutex> lock(XmlMutex());
  char err[1000] = "";
  ModelPtr m(mj_loadXML(in.c_str(), nullptr, err, sizeof(err)));
  if (!m) return InvalidInput(label + ": " + std::string(err));
  if (saved_xml != nullptr) {
    if (!mj_saveLastXML(out.c_str(), m.get(), err, sizeof(err))) {
      return Internal("mj_saveLastXML: " + std::string(err));
    }
    GP_ASSIGN_OR_RETURN(*saved_xml, ReadText(out));
  }
  return m;
}

}  // namespace giftprep::samples
