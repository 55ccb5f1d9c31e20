#include "mocha/core/json.h"

namespace mocha {

nlohmann::json parseJson(const std::string& text, const std::string& source) {
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    fail(source + ": not valid JSON (" + e.what() + ")");
  }
}

}  // namespace mocha
