#include "mocha/format/json_io.h"

namespace mocha {

using json = nlohmann::json;

json skeletonToJson(const Skeleton& s) {
  json j = json::array();
  for (int i = 0; i < s.size(); ++i)
    j.push_back({{"name", s.names[i]},
                 {"parent", s.parents[i]},
                 {"offset", {s.offsets[i].x, s.offsets[i].y, s.offsets[i].z}},
                 {"end_site", s.has_end_site[i] ? json{s.end_sites[i].x, s.end_sites[i].y, s.end_sites[i].z} : json()}});
  return j;
}

Skeleton skeletonFromJson(const json& j) {
  Skeleton s;
  for (const auto& b : j) {
    s.addJoint(b.at("name"), b.at("parent"), {b.at("offset").at(0), b.at("offset").at(1), b.at("offset").at(2)});
    if (!b.at("end_site").is_null()) {
      s.has_end_site.back() = 1;
      s.end_sites.back() = {b["end_site"].at(0), b["end_site"].at(1), b["end_site"].at(2)};
    }
  }
  return s;
}

json featureOptionsToJson(const FeatureOptions& f) {
  return {{"fps", f.fps},
          {"window", f.window},
          {"reference", f.reference.mode == ReferenceMode::Pelvis ? "pelvis" : "smoothed"},
          {"position_window_s", f.reference.position_window_s},
          {"facing_window_s", f.reference.facing_window_s},
          {"order", f.reference.order},
          {"causal", f.reference.causal},
          {"contact_speed", f.contact_speed},
          {"contact_filter", f.contact_filter}};
}

FeatureOptions featureOptionsFromJson(const json& j) {
  FeatureOptions f;
  f.fps = j.at("fps");
  f.window = j.at("window");
  f.reference.mode = j.at("reference") == "pelvis" ? ReferenceMode::Pelvis : ReferenceMode::Smoothed;
  f.reference.position_window_s = j.at("position_window_s");
  f.reference.facing_window_s = j.at("facing_window_s");
  f.reference.order = j.at("order");
  f.reference.causal = j.value("causal", false);
  f.contact_speed = j.at("contact_speed");
  f.contact_filter = j.at("contact_filter");
  return f;
}

}  // namespace mocha
