#include "mocha/format/checkpoint.h"

#include <nlohmann/json.hpp>
#include <sstream>

#include "mocha/core/error.h"

namespace mocha::train {

using json = nlohmann::json;

const char kCheckpointMagic[8] = {'M', 'O', 'C', 'H', 'A', 'C', 'K', 'P'};

std::string CheckpointHeader::toJson() const {
  std::ostringstream r;
  r << rng;
  const json h = {{"format", "mocha-checkpoint"}, {"task", task}, {"identity", identity}, {"step", step},
                  {"rng", r.str()},              {"steps", steps}, {"seed", seed}, {"seconds", seconds}};
  return h.dump();
}

CheckpointHeader CheckpointHeader::fromJson(const std::string& text, const std::string& path) {
  json h;
  try {
    h = json::parse(text);
  } catch (const json::exception& e) {
    fail(path + ": corrupt checkpoint header (" + e.what() + ")");
  }
  auto bad = [&](const char* field, const char* rule) { fail(path + ": corrupt checkpoint header: '" + field + "' " + rule); };
  if (!h.is_object()) fail(path + ": corrupt checkpoint header (not a JSON object)");
  if (h.value("format", json()) != "mocha-checkpoint") bad("format", "must be \"mocha-checkpoint\"");
  CheckpointHeader c;
  const auto text_field = [&](const char* field, bool required) -> std::string {
    if (!h.contains(field)) {
      if (required) bad(field, "is missing");
      return "";
    }
    if (!h[field].is_string()) bad(field, "must be a string");
    return h[field].get<std::string>();
  };
  c.task = text_field("task", true);
  c.identity = text_field("identity", false);
  for (const char* field : {"step", "steps"})
    if (!h.contains(field) || !h[field].is_number_integer() || h[field].get<int64_t>() < 0) bad(field, "must be a whole number >= 0");
  c.step = h["step"].get<int64_t>();
  c.steps = h["steps"].get<int64_t>();
  if (!h.contains("seed") || !h["seed"].is_number_unsigned()) bad("seed", "must be a whole number >= 0");
  c.seed = h["seed"].get<uint64_t>();
  if (h.contains("seconds")) {
    if (!h["seconds"].is_number() || !(h["seconds"].get<double>() >= 0) || !(h["seconds"].get<double>() < 1e9))
      bad("seconds", "must be a number of seconds between 0 and 1e9");
    c.seconds = h["seconds"].get<double>();
  }
  std::istringstream r(text_field("rng", true));
  r >> c.rng;
  if (r.fail()) bad("rng", "is not a random generator's state");
  r >> std::ws;
  if (!r.eof()) bad("rng", "has text after the random generator's state");
  return c;
}

}  // namespace mocha::train
