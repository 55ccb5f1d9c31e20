// File helpers shared by every reader and writer.
#pragma once

#include <string>
#include <string_view>

namespace mocha {

// Whole file as bytes; throws mocha::Error naming the path when it cannot be read.
std::string readFile(const std::string& path);

// Writes `data` to a temporary file beside `path`, flushes it, then renames it over `path`, so a
// reader never sees half a file and a failed write leaves no partial output. Throws mocha::Error.
void writeFileAtomic(const std::string& path, std::string_view data);

}  // namespace mocha
