#include "mocha/core/error.h"

namespace mocha {

void fail(const std::string& file, int line, const std::string& message) {
  std::string m = file;
  if (line > 0) m += ":" + std::to_string(line);
  throw Error(m + ": " + message);
}

}  // namespace mocha
