// BVH reading and writing.
//
// Reader: any hierarchy with one ROOT; per-joint CHANNELS of 3 (three rotations) or 6 (three
// positions and three rotations, in any order); any rotation order per joint; End Sites;
// `Frames:` and `Frame Time:`; tabs or spaces; CRLF line ends. Values are converted to metres with
// a scale (metres per file unit) that is given or detected from the skeleton's size.
// Rotations become quaternions q = q_a0(e0) * q_a1(e1) * q_a2(e2) for channels listed a0 a1 a2
// (see EulerOrder in math.h). Every problem throws mocha::Error naming the file and line.
//
// Writer: the inverse; with the layout read from a file it round-trips (rotations within 1e-4
// degrees, positions within 1e-6 m). Files are written atomically (temporary file, then rename).
#pragma once

#include <array>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "mocha/core/skeleton.h"

namespace mocha {

// Channel kinds: 0..2 = X/Y/Z position, 3..5 = X/Y/Z rotation.
struct BvhChannels {
  int count = 3;
  std::array<signed char, 6> kind{5, 4, 3, -1, -1, -1};  // default: Zrotation Yrotation Xrotation
  bool hasPosition() const;
  EulerOrder rotationOrder() const;
  static BvhChannels rotationOnly(const EulerOrder& order);
  static BvhChannels positionAndRotation(const EulerOrder& order);
  std::string describe() const;  // "Xposition Yposition Zposition Zrotation Xrotation Yrotation"
};

struct BvhUnits {
  double metres_per_unit = 0.01;
  std::string name = "cm";  // m, cm, mm, inch, cmu (CMU mocap units: 1/0.45 inch) or "custom"
};
// Parses "m", "cm", "mm", "inch", "cmu", "auto" or a number (metres per file unit).
// Returns false on anything else. "auto" gives metres_per_unit = 0.
// A number must be from 1e-6 to 1000 metres per unit.
bool parseUnits(const std::string& text, BvhUnits& out);

// What the reader accepts. Values outside are refused, naming the frame, joint and channel: finite
// but absurd numbers would overflow the networks' float32 arithmetic into NaN.
struct BvhLimits {
  static constexpr double kMaxLength = 1e7;        // |OFFSET| and |position| in file units (10 km in mm)
  static constexpr double kMaxAngle = 1e6;         // |rotation| in degrees
  static constexpr double kMinFrameTime = 1e-4;    // seconds: at most 10,000 frames per second
  static constexpr double kMaxFrameTime = 10.0;    // seconds: at least one frame per 10 s
  static constexpr int kMaxFrames = 100000000;     // `Frames:`
};

struct BvhReadOptions {
  // Metres per file unit; 0 detects it from the skeleton's height in the first frames
  // (a human stands about 1.5 m from the lowest to the highest joint).
  double metres_per_unit = 0.0;
};

struct BvhClip {
  std::string path;
  Motion motion;                       // metres, radians (as quaternions)
  std::vector<BvhChannels> channels;   // per joint, as in the file
  BvhUnits units;                      // what the file's units were taken to be
  bool units_detected = false;         // true when chosen automatically
};

BvhClip readBvh(const std::string& path, const BvhReadOptions& options = {});
BvhClip parseBvh(std::string_view text, const std::string& name, const BvhReadOptions& options = {});

struct BvhWriteOptions {
  double metres_per_unit = 0.01;  // output units (default centimetres, as most BVH files)
  int decimals = 6;               // digits after the point for angles (degrees) and positions
};

// Writes `motion` with the given per-joint layout (nullptr: the root gets 6 channels, the others
// 3, all in Z Y X order). Joints whose local translation moves away from the offset get position
// channels added so nothing is lost.
std::string formatBvh(const Motion& motion, const std::vector<BvhChannels>* layout, const BvhWriteOptions& options = {});
void writeBvh(const std::string& path, const Motion& motion, const std::vector<BvhChannels>* layout,
              const BvhWriteOptions& options = {});

// A BVH written frame by frame (the recordings of `mocha live --record`): the hierarchy at
// construction, one line per append(), the frame count filled in by close(). The file appears at
// `path` only when closed (until then it is written to a temporary beside it, which a crash
// leaves behind but never in place of a finished file); memory stays bounded however long it
// runs. The root has position and rotation channels, every other joint rotations (Z Y X).
class AtomicFile;

class BvhRecorder {
 public:
  // Throws mocha::Error naming the path (cannot write it, a bad skeleton or frame time).
  BvhRecorder(const std::string& path, const Skeleton& skeleton, double frame_time, const BvhWriteOptions& options = {});
  ~BvhRecorder();  // close()s, swallowing errors
  BvhRecorder(const BvhRecorder&) = delete;
  BvhRecorder& operator=(const BvhRecorder&) = delete;

  // One frame: skeleton.size() local rotations and translations (the root's: its world position).
  // Throws for a non-finite value, writing nothing of the frame.
  void append(const Quat* rot, const Vec3* pos);
  int frames() const { return frames_; }
  const Skeleton& skeleton() const { return skeleton_; }
  const std::string& path() const { return file_path_; }
  void close();  // writes the frame count and puts the file in place; again: nothing

 private:
  Skeleton skeleton_;
  std::vector<BvhChannels> layout_;
  std::unique_ptr<AtomicFile> file_;
  std::string file_path_, line_;
  size_t count_at_ = 0;  // where the frame count goes
  double upm_ = 100;
  int dec_ = 6;
  int frames_ = 0;
};

}  // namespace mocha
