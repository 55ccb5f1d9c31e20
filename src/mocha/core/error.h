// Error reporting for bad input.
//
// Functions that read user data (BVH files, profiles, characters, caches, model files) throw
// mocha::Error with a message that names the file and, where there is one, the line, joint or field.
// The command-line tools and the runtime's public entry points catch it (and libtorch's c10::Error)
// and turn it into a message and a non-zero exit. Internal invariants are asserts, not Errors.
#pragma once

#include <stdexcept>
#include <string>

namespace mocha {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

// "file:line: message" (line omitted when 0).
[[noreturn]] void fail(const std::string& file, int line, const std::string& message);
[[noreturn]] inline void fail(const std::string& message) { throw Error(message); }

}  // namespace mocha
