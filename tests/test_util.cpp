#include "test_util.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <vector>

#include "mocha/core/file.h"

namespace fs = std::filesystem;

namespace mocha::test {

Skeleton mochaSkeleton() {
  struct J { const char* name; int parent; Vec3 off; };
  const std::vector<J> joints = {
      {"Hips", -1, {0, 0.95, 0}},       {"LeftUpLeg", 0, {0.09, -0.05, 0}}, {"LeftLeg", 1, {0, -0.42, 0}},
      {"LeftFoot", 2, {0, -0.42, 0}},   {"LeftToeBase", 3, {0, -0.06, 0.12}}, {"Spine", 0, {0, 0.1, 0}},
      {"Spine1", 5, {0, 0.12, 0}},      {"Spine2", 6, {0, 0.12, 0}},       {"Spine3", 7, {0, 0.12, 0}},
      {"LeftShoulder", 8, {0.04, 0.1, 0}}, {"LeftArm", 9, {0.14, 0, 0}},   {"LeftForeArm", 10, {0.28, 0, 0}},
      {"LeftHand", 11, {0.25, 0, 0}},   {"Neck", 8, {0, 0.14, 0}},         {"Neck1", 13, {0, 0.05, 0}},
      {"Head", 14, {0, 0.08, 0}},       {"RightShoulder", 8, {-0.04, 0.1, 0}}, {"RightArm", 16, {-0.14, 0, 0}},
      {"RightForeArm", 17, {-0.28, 0, 0}}, {"RightHand", 18, {-0.25, 0, 0}}, {"RightUpLeg", 0, {-0.09, -0.05, 0}},
      {"RightLeg", 20, {0, -0.42, 0}},  {"RightFoot", 21, {0, -0.42, 0}},  {"RightToeBase", 22, {0, -0.06, 0.12}},
  };
  Skeleton sk;
  for (const auto& j : joints) sk.addJoint(j.name, j.parent, j.off);
  for (int j : {4, 12, 15, 19, 23}) {
    sk.has_end_site[j] = 1;
    sk.end_sites[j] = {0, 0.05, 0.05};
  }
  return sk;
}

Motion syntheticMotion(const Skeleton& sk, int frames, double fps, unsigned seed) {
  Motion m;
  m.skeleton = sk;
  m.frame_time = 1.0 / fps;
  m.resize(frames);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(-1, 1);
  const int J = sk.size();
  std::vector<Vec3> amp(J), freq(J), phase(J);
  for (int j = 0; j < J; ++j)
    for (int a = 0; a < 3; ++a) {
      amp[j][a] = 0.35 * U(rng);
      freq[j][a] = 0.5 + 1.5 * std::abs(U(rng));
      phase[j][a] = 3.0 * U(rng);
    }
  double heading = 0;
  Vec3 root = sk.offsets[0];
  for (int f = 0; f < frames; ++f) {
    double t = f / fps;
    heading = 0.4 * std::sin(0.3 * t);
    Quat yaw = quatFromAxisAngle({0, 1, 0}, heading);
    root += yaw.rotate(Vec3{0, 0, 1.2 / fps});
    for (int j = 0; j < J; ++j) {
      Vec3 e;
      for (int a = 0; a < 3; ++a) e[a] = amp[j][a] * std::sin(2 * kPi * freq[j][a] * t + phase[j][a]);
      Quat q = quatFromEuler(e, EulerOrder{});
      if (j == 0) {
        q = yaw * q;
        m.position(f, j) = root + Vec3{0, 0.03 * std::sin(4 * kPi * t), 0};
      }
      m.rotation(f, j) = q;
    }
  }
  return m;
}

namespace {
struct TempDirs {
  std::vector<fs::path> paths;
  ~TempDirs() {
    std::error_code ec;
    for (const auto& p : paths) fs::remove_all(p, ec);
  }
};
TempDirs temp_dirs;
}  // namespace

std::string tempDir(const std::string& tag) {
  static int counter = 0;
  fs::path p = fs::temp_directory_path() /
               ("mocha-test-" + std::to_string(::getpid()) + "-" + tag + "-" + std::to_string(counter++));
  fs::remove_all(p);
  fs::create_directories(p);
  temp_dirs.paths.push_back(p);
  return p.string();
}

std::string datasetsDir() {
  fs::path p = fs::path(MOCHA_SHARED_DIR) / "datasets";
  std::error_code ec;
  return fs::is_directory(p, ec) ? p.string() : std::string();
}

CommandResult runCommand(const std::string& command) {
  std::FILE* p = popen((command + " 2>&1").c_str(), "r");
  if (!p) return {-1, "popen failed"};
  std::string out;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  const int status = pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

Quat randomQuat(std::mt19937& rng) {
  std::normal_distribution<double> N(0, 1);
  return normalize(Quat{N(rng), N(rng), N(rng), N(rng)});
}

std::vector<std::string> csvRows(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> rows;
  std::string line;
  while (std::getline(in, line)) rows.push_back(line);
  return rows;
}

void expectCsvRowsNear(const std::vector<std::string>& a, const std::vector<std::string>& b, double rel) {
  ASSERT_EQ(a.size(), b.size());
  auto split = [](const std::string& row) {
    std::vector<std::string> v;
    std::stringstream ss(row);
    std::string c;
    while (std::getline(ss, c, ',')) v.push_back(c);
    return v;
  };
  for (size_t i = 0; i < a.size(); ++i) {
    const auto x = split(a[i]), y = split(b[i]);
    ASSERT_EQ(x.size(), y.size()) << "row " << i;
    for (size_t k = 0; k < x.size(); ++k) {
      if (i == 0 || k == 0) {
        EXPECT_EQ(x[k], y[k]) << "row " << i << " column " << k;  // the header; the step
        continue;
      }
      char* ex = nullptr;
      char* ey = nullptr;
      const double u = std::strtod(x[k].c_str(), &ex), w = std::strtod(y[k].c_str(), &ey);
      if (*ex || *ey) {
        EXPECT_EQ(x[k], y[k]) << "row " << i << " column " << k;
        continue;
      }
      EXPECT_NEAR(u, w, rel * std::max(1.0, std::abs(u))) << "row " << i << " column " << k;
    }
  }
}

ContainerParts containerParts(const std::string& bytes) {
  ContainerParts p;
  uint64_t hl, bl;
  std::memcpy(&hl, bytes.data() + 12, 8);
  std::memcpy(&bl, bytes.data() + 20 + hl, 8);
  p.prefix = bytes.substr(0, 12);
  p.header = bytes.substr(20, hl);
  p.body = bytes.substr(28 + hl, bl);
  return p;
}

namespace {
std::string sealed(std::string head, const std::string& body) {
  const uint64_t sum = fnv1a(body.data(), body.size(), fnv1a(head.data(), head.size()));
  head += body;
  head.append(reinterpret_cast<const char*>(&sum), 8);
  return head + "MOCHAEND";
}
}  // namespace

std::string containerBytes(const ContainerParts& p) {
  const uint64_t hl = p.header.size(), bl = p.body.size();
  std::string head = p.prefix;
  head.append(reinterpret_cast<const char*>(&hl), 8);
  head += p.header;
  head.append(reinterpret_cast<const char*>(&bl), 8);
  return sealed(head, p.body);
}

std::string legacyFraming(const ContainerParts& p, bool pad) {
  const uint64_t hl = p.header.size();
  std::string head = p.prefix.substr(0, 8);
  const uint32_t version = 1, zero = 0;
  head.append(reinterpret_cast<const char*>(&version), 4);
  if (pad) head.append(reinterpret_cast<const char*>(&zero), 4);
  head.append(reinterpret_cast<const char*>(&hl), 8);
  head += p.header;
  return sealed(head, p.body);
}

}  // namespace mocha::test
