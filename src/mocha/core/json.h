// mocha's one JSON convention, and the helpers its implementations share.
//
// Every type stored as JSON (settings structs, skeletons, profiles, characters, file headers)
// has the same pair of members:
//   std::string toJson() const;                                          a compact object
//   static T fromJson(const std::string& text, const std::string& source);
// fromJson checks every field and throws mocha::Error naming `source` (a file, or a file and the
// part of it: "model.mocha (generator)") and what is wrong. A document that holds several of them
// (a model bundle's header, a dataset cache's) nests their objects and hands each its own text
// back. The types' headers never include nlohmann/json; only their .cpp files include this one.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "mocha/core/error.h"

namespace mocha {

// Parses `text`; throws mocha::Error "<source>: not valid JSON (...)".
nlohmann::json parseJson(const std::string& text, const std::string& source);

// Runs `read` (which takes fields with nlohmann's at() and get()); nlohmann's errors (a missing
// field, a wrong type) become mocha::Error "<source>: bad <what> (...)".
template <class F>
auto readJsonFields(const std::string& source, const char* what, F&& read) -> decltype(read()) {
  try {
    return read();
  } catch (const nlohmann::json::exception& e) {
    fail(source + ": bad " + what + " (" + e.what() + ")");
  }
}

// Runs `options.validate()` on what fromJson read, so that a setting out of range names the file:
// "<source>: <validate's message>".
template <class T>
void validateRead(const T& options, const std::string& source) {
  try {
    options.validate();
  } catch (const Error& e) {
    fail(source + ": " + e.what());
  }
}

}  // namespace mocha
