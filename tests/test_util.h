// Helpers shared by the tests: synthetic skeletons and motions, temporary folders, dataset paths.
#pragma once

#include <random>
#include <string>

#include "mocha/core/skeleton.h"

namespace mocha::test {

// A 24-joint humanoid with the MOCHA joint names and parents (reference spec section 2), Y up,
// T-pose at rest, metres.
Skeleton mochaSkeleton();

// A smooth, deterministic pseudo-walk on `sk`: the root moves forward and turns, every joint
// rotates with its own sine waves. `frames` at `fps`.
Motion syntheticMotion(const Skeleton& sk, int frames, double fps, unsigned seed = 1);

// A fresh empty folder under the system temp dir, removed at process exit.
std::string tempDir(const std::string& tag);

// ../shared/datasets or "" when it is not there (tests on real data skip then).
std::string datasetsDir();

// Container files (format/container.h) taken apart and put back together, for tests that damage
// a field and keep the checksum right: the header and body of `bytes`, and a file of the same
// magic and version with `header` and `body` (checksummed). legacyFraming() writes the framing of
// files from before the container (no body length; `pad`: a u32 of padding after the version).
struct ContainerParts {
  std::string prefix;  // magic and version (12 bytes)
  std::string header, body;
};
ContainerParts containerParts(const std::string& bytes);
std::string containerBytes(const ContainerParts& parts);
std::string legacyFraming(const ContainerParts& parts, bool pad);

Quat randomQuat(std::mt19937& rng);

// The lines of a text file (e.g. a loss CSV); empty when it does not exist.
std::vector<std::string> csvRows(const std::string& path);

// Two loss logs (CSV rows) agree: the same header and steps, and every number within `rel` of the
// other (relative, with an absolute floor of `rel`). Training runs compared this way may differ in
// the last bits: kernels chosen at run time need not sum in the same order for every allocation.
void expectCsvRowsNear(const std::vector<std::string>& a, const std::vector<std::string>& b, double rel = 1e-4);

// Runs a shell command; returns its exit code (-1 if it did not exit normally) and its output
// (stdout and stderr together).
struct CommandResult {
  int code;
  std::string output;
};
CommandResult runCommand(const std::string& command);

}  // namespace mocha::test
