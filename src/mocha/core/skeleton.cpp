#include "mocha/core/skeleton.h"

#include <set>

#include "mocha/core/error.h"
#include "mocha/core/json.h"

namespace mocha {

int Skeleton::find(const std::string& name) const {
  for (int j = 0; j < size(); ++j)
    if (names[j] == name) return j;
  return -1;
}

void Skeleton::addJoint(const std::string& name, int parent, const Vec3& offset) {
  names.push_back(name);
  parents.push_back(parent);
  offsets.push_back(offset);
  end_sites.push_back({});
  has_end_site.push_back(0);
}

std::vector<std::vector<int>> Skeleton::children() const {
  std::vector<std::vector<int>> c(size());
  for (int j = 1; j < size(); ++j) c[parents[j]].push_back(j);
  return c;
}

void Skeleton::validate(const std::string& context) const {
  const size_t n = names.size();
  if (n == 0) fail(context + ": skeleton has no joints");
  if (parents.size() != n || offsets.size() != n || end_sites.size() != n || has_end_site.size() != n)
    fail(context + ": skeleton arrays disagree in size");
  std::set<std::string> seen;
  for (size_t j = 0; j < n; ++j) {
    if (!seen.insert(names[j]).second) fail(context + ": duplicate joint name '" + names[j] + "'");
    if (j == 0 ? parents[j] != -1 : (parents[j] < 0 || parents[j] >= int(j)))
      fail(context + ": joint '" + names[j] + "' has an invalid parent index");
  }
}

void Motion::resize(int frame_count) {
  frames = frame_count;
  const int J = joints();
  rotations.assign(size_t(frames) * J, Quat{});
  positions.resize(size_t(frames) * J);
  for (int f = 0; f < frames; ++f)
    for (int j = 0; j < J; ++j) position(f, j) = skeleton.offsets[j];
}

std::vector<Vec3> restPositions(const Skeleton& s) {
  std::vector<Vec3> p(size_t(s.size()));
  for (int j = 0; j < s.size(); ++j) p[size_t(j)] = s.parents[j] < 0 ? s.offsets[j] : p[size_t(s.parents[j])] + s.offsets[j];
  return p;
}

void poseTransforms(const Skeleton& s, const std::vector<Quat>& local, std::vector<Vec3>& p, std::vector<Quat>& g) {
  p.resize(size_t(s.size()));
  g.resize(size_t(s.size()));
  for (int j = 0; j < s.size(); ++j) {
    const int q = s.parents[j];
    g[size_t(j)] = q < 0 ? local[size_t(j)] : g[size_t(q)] * local[size_t(j)];
    p[size_t(j)] = q < 0 ? s.offsets[j] : g[size_t(q)].rotate(s.offsets[j]) + p[size_t(q)];
  }
}

std::vector<Vec3> posePositions(const Skeleton& s, const std::vector<Quat>& local) {
  std::vector<Vec3> p;
  std::vector<Quat> g;
  poseTransforms(s, local, p, g);
  return p;
}

std::vector<Quat> meanPose(const Motion& m) {
  const int J = m.joints();
  std::vector<Quat> out(static_cast<size_t>(J));
  if (m.frames < 1) return out;
  for (int j = 0; j < J; ++j) {
    const Quat first = m.rotation(0, j);
    if (m.skeleton.parents[j] < 0) {
      out[size_t(j)] = first;
      continue;
    }
    Quat sum{0, 0, 0, 0};
    for (int f = 0; f < m.frames; ++f) {
      Quat q = m.rotation(f, j);
      if (dot(q, first) < 0) q = -q;  // one hemisphere
      sum = {sum.w + q.w, sum.x + q.x, sum.y + q.y, sum.z + q.z};
    }
    out[size_t(j)] = normalize(sum);
  }
  return out;
}

void forwardKinematics(const Motion& m, int frame, std::vector<Vec3>& gpos, std::vector<Quat>& grot) {
  forwardKinematics(m.skeleton.parents, &m.rotation(frame, 0), &m.position(frame, 0), gpos, grot);
}

void forwardKinematics(const std::vector<int>& parents, const Quat* lrot, const Vec3* lpos, std::vector<Vec3>& gpos,
                       std::vector<Quat>& grot) {
  const int J = int(parents.size());
  gpos.resize(J);
  grot.resize(J);
  for (int j = 0; j < J; ++j) {
    const int p = parents[j];
    if (p < 0) {
      gpos[j] = lpos[j];
      grot[j] = lrot[j];
    } else {
      gpos[j] = grot[p].rotate(lpos[j]) + gpos[p];
      grot[j] = grot[p] * lrot[j];
    }
  }
}

std::string Skeleton::toJson() const {
  nlohmann::json j = nlohmann::json::array();
  for (int i = 0; i < size(); ++i)
    j.push_back({{"name", names[i]},
                 {"parent", parents[i]},
                 {"offset", {offsets[i].x, offsets[i].y, offsets[i].z}},
                 {"end_site", has_end_site[i] ? nlohmann::json{end_sites[i].x, end_sites[i].y, end_sites[i].z} : nlohmann::json()}});
  return j.dump();
}

Skeleton Skeleton::fromJson(const std::string& text, const std::string& source) {
  const nlohmann::json j = parseJson(text, source);
  Skeleton s = readJsonFields(source, "skeleton", [&] {
    Skeleton s;
    for (const auto& b : j) {
      s.addJoint(b.at("name"), b.at("parent"), {b.at("offset").at(0), b.at("offset").at(1), b.at("offset").at(2)});
      if (!b.at("end_site").is_null()) {
        s.has_end_site.back() = 1;
        s.end_sites.back() = {b["end_site"].at(0), b["end_site"].at(1), b["end_site"].at(2)};
      }
    }
    return s;
  });
  s.validate(source);
  return s;
}

}  // namespace mocha
