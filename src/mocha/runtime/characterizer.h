// The online characterizer (paper 4.3 and Algorithm 1's runtime; reference spec 10): one source
// pose in, one characterized pose out.
//
// Per push, for the newest source frame i:
//   1. forward kinematics -> the reference frame root^i (computed causally, CausalReferenceFrame)
//   2. the last T frames (padded with the first frame until T have arrived) -> X -> normalised
//      -> bodypart encoder -> z_src, context f(z_src)
//   3. character feature z_cha: the Neural Context Matcher's decoder, sampling its learned prior,
//      conditioned on f(z_src) and its own previous output (the first frame starts from the
//      nearest database feature, as the reference); or, with Method::NearestNeighbour, the
//      database feature nearest in context (the paper's baseline)
//   4. characterizer D_c(z_src, z_cha) -> output head -> Y~ (T frames); frame T-1 is the pose
//   5. root motion: the source root's rotation is kept and its per-frame displacement is scaled by
//      the ratio of the mean hip speeds of Y~ and the source's Y over the window
//   6. smoothing (CharacterizerOptions::smoothing, a complementary filter with the
//      network's velocity outputs), the amplitude gain (CharacterizerOptions::amplitude_gain) and
//      foot IK (CharacterizerOptions::foot_ik). RootScaling::Feet moves the root of step 5 once
//      the rotations are smoothed and gained, so that the planted foot of the pose as shown stays,
//      and the hips are smoothed after that; foot IK's source contacts and the planted root's gate
//      take the source's toe speeds from their path over the last model frame
// Velocities of the newest frame are extrapolated (central differences need frame i+1); every
// earlier frame of the window has the same features as in training.
//
// Poses are on the model's network joints (its profile's joint order, see inputSkeleton()):
// local rotations (w x y z) and local translations in metres; joint 0 (the hips) carries its
// world position and rotation. Output poses use the character's skeleton (its bone lengths);
// their joint-0 translation is the world hips position, the others are the skeleton's offsets.
//
// A stream at another rate than the model's (CharacterizerOptions::stream_fps: a 60 Hz suit into
// a 30 fps model) still gets one output pose per pushed pose, computed for that pose's instant:
// the window's T frames are taken at the model's spacing back from the newest pose (interpolated
// between the stream's poses where they fall between them), so the networks see the rate they
// were trained at; the character feature advances once per model frame (step 3 runs at the
// model's rate, the others at the stream's), and the root, the smoothing and the foot IK run on
// the stream's own frames. At the model's rate this is the plain per-frame path above.
//
// A whole clip goes through the same push() (run()), so offline and streaming output are equal.
// The implementation uses libtorch (library mocha_nn); this header does not.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "mocha/core/foot_ik.h"
#include "mocha/core/pose_filter.h"
#include "mocha/format/model_bundle.h"

namespace mocha {

enum class MatchMethod {
  Ncm,               // the Neural Context Matcher (MOCHA)
  NearestNeighbour,  // the paper's nearest-neighbour baseline (search in the character's database)
  Oracle,            // no matching: the character feature of frame t is encoded from the window of
                     // CharacterizerOptions::oracle ending at frame t (cycled when it is shorter);
                     // a real motion of the character there gives the characterizer's ceiling
                     // (the evaluation's ladder)
};

// Names on the command line: "ncm", "nn", "oracle". parse* returns false for any other name.
const char* matchMethodName(MatchMethod m);
bool parseMatchMethod(const std::string& name, MatchMethod& out);

// The amplitude gain a character's metadata JSON (ModelBundle::characters) holds for `method`
// ("amplitude_gain": {"ncm": g, "nn": g}, written by `mocha model calibrate`); 1 where it holds
// none. Throws mocha::Error on a gain outside 0.25-4.
double calibratedAmplitudeGain(const std::string& character_json, MatchMethod method);
// The stride gain it holds for `method` ("stride_gain": {"ncm": g, "nn": g}, fitted with the
// amplitude gains by `mocha model calibrate`); 1 where it holds none. Throws on a gain outside 0.25-4.
double calibratedStrideGain(const std::string& character_json, MatchMethod method);

// CharacterizerOptions::style_strength's "the character's own" (the default).
inline constexpr double kStyleStrengthAuto = -1;
// The style strength a character's metadata JSON holds for `method` ("style_strength": {"ncm":
// s, "nn": s}, written by `mocha model calibrate --style-strength`, which fits the amplitude gains
// at it); 1 where it holds none. The shipped model's matchers record 1.3 for the matcher and 1
// for the nearest-neighbour baseline (docs/eval/README.md: the sweep). Throws mocha::Error on a
// strength outside 0-3.
double calibratedStyleStrength(const std::string& character_json, MatchMethod method);

enum class RootScaling {
  Ratio,         // the paper: displacement x (output hip speed / source hip speed); 1 when the source stands still
  ClampedRatio,  // the reference: as Ratio, but a ratio outside [0.33, 3] becomes 1
  None,          // the source's root motion unchanged
  Feet,          // the output's planted foot carries the body (core/foot_ik.h: PlantedRoot); Ratio in the air
};
const char* rootScalingName(RootScaling r);  // "ratio", "clamped", "none", "feet"
bool parseRootScaling(const std::string& name, RootScaling& out);

// Number format of the networks' weights and activations (features, normalisation, root motion
// and the output pose are float32 either way).
enum class Precision {
  Float32,   // the trained weights as they are: the port's exact output (parity tests)
  BFloat16Products,  // float32 networks whose dense layers' matrix products take bfloat16
                     // inputs and weights with float32 sums (oneDNN; Float32 without it)
  BFloat16,  // bfloat16 (8-bit mantissa) everywhere: matrix products on CPUs with AMX or
             // AVX512-BF16 run several times faster, libtorch's other bfloat16 operations slower;
             // either bfloat16 form moves the output by a fraction of a degree per joint
             // (characterizer_latency_bench --precision all measures all three)
};
const char* precisionName(Precision p);  // "fp32", "bf16-products", "bf16"
bool parsePrecision(const std::string& name, Precision& out);
// How this CPU runs `p`: "" for fp32 and where bfloat16 products are native (AMX, AVX512-BF16);
// a sentence where they are emulated (AVX-512 without them: slower than fp32). A CPU without
// AVX-512 cannot run them: the Characterizer refuses both bfloat16 precisions there, saying why.
std::string precisionNote(Precision p);

struct CharacterizerOptions {
  std::string character;            // must be in the bundle
  MatchMethod method = MatchMethod::Ncm;
  uint64_t seed = 1777;             // the prior's samples (reproducible for a given seed)
  bool deterministic = false;       // decode the prior's mean instead of a sample
  // How the root moves. Feet, the default (ours): the output's legs carry it, so a planted foot
  // stays put and the knees bend as the network bends them; on the shipped model's evaluation the
  // skate goes from 1.12x real motion's to 1.04x, the jerk from 672 to 651 m/s^3, the SRA from
  // 73.8 to 73.3 %; the price is pace, the body going at the pace its legs stride (a Xia walk
  // 15-33 % slower: docs/eval/README.md). Where the source does not stand on a foot (it glides or
  // flies) the root moves as Ratio's. Ratio is the paper's.
  RootScaling root = RootScaling::Feet;
  PlantedRootOptions planted;       // RootScaling::Feet's (its floor: foot.foot_height's, resolved)
  // Lock the feet in contact (two-bone leg IK; which feet: `foot.contacts`). On by default: on
  // the shipped model's evaluation it takes the skate from 1.63x real motion's to 1.04x (docs/eval/).
  bool foot_ik = true;
  // A jump (ours): the network, which has seen none (dataset 2 has no jump), keeps the feet on the
  // floor while the source flies, and the body goes on with the source's path, so the feet drag.
  // Where the source's lower toe has been more than flight_height above the lowest its toes have
  // been for flight_time, the body is lifted so that the output's lower toe is as high (less
  // flight_height, on the character's legs; the lift eased over flight_halflife). The Xia jumps'
  // skate at 30 fps: `feminine` 0.64 -> 0.43, `elderly` 0.43 -> 0.25 (the sources 0.10); the
  // runs' short flights stay below flight_time, and the evaluation does not move. Negative: off
  // (flight_takeoff too).
  double flight_height = 0.05;  // m
  double flight_time = 0.15;    // s
  double flight_halflife = 0.03;  // s
  // A flight that leaves from both feet is a jump (a run's leaves from one): where both the
  // source's toes stood (slower than the model's contact speed) within flight_takeoff before its
  // lower toe rose flight_height, the lift begins at once, the output's lower toe as high as the
  // source's, until a source toe stands again. With the retarget that keeps the source's planted
  // feet (core/retarget.h: ContactRetarget), the Xia jumps' skate: `feminine` 0.43 -> 0.17,
  // `elderly` 0.25 -> 0.12. Negative: only the sustained flights above.
  double flight_takeoff = 0.15;  // s
  FootIkOptions foot;               // which feet are in contact, the lock's limits (core/foot_ik.h)
  // The output's amplitude gain (core/pose_filter.h: AmplitudeGain), applied after smoothing and
  // before foot IK. 0: the character's gain calibrated for `method` in the bundle (`mocha model
  // calibrate`; 1 where it has none, and for the oracle); 1: off; otherwise 0.25 to 4.
  double amplitude_gain = 0;
  // The legs' amplitude gain (ours; `--stride-gain`): the upper and lower legs', feet's and toes'
  // rotations scaled about their running mean, as amplitude_gain scales the rest (which leaves the
  // legs). With the root on the planted feet (RootScaling::Feet) a longer swing is a longer
  // stride, so the body goes further per step: the network's legs stride short (a slow Xia walk
  // into `feminine` went 0.90 m/s, its real walks 1.23; 1.07 at its calibrated 1.18). 0: the character's gain
  // calibrated for `method` in the bundle (`mocha model calibrate`: the legs move as much as the
  // character's real ones; 1 where it has none, for the oracle, and for the roots other than
  // RootScaling::Feet, under which a longer stride slides); 1: off; otherwise 0.25 to 4.
  double stride_gain = 0;
  // Style strength (ours, not the paper's): the characterizer decodes z_src + s (z_cha - z_src),
  // the character feature moved away from the source's own feature by s. 1: the character
  // feature as the matcher (or the database, the oracle) gives it, as the paper; above 1 the
  // difference between the target and the neutral source is exaggerated. 0 to 3, or
  // kStyleStrengthAuto (the default): the character's calibrated one for `method`
  // (calibratedStyleStrength; 1 for the oracle and where none is recorded). The matcher's own condition
  // keeps the unscaled feature.
  double style_strength = kStyleStrengthAuto;
  double min_hip_speed = 0.05;      // m/s: below this mean source hip speed the ratio is 1
  // Output smoothing (runtime/pose_filter.h; not in the paper or the reference): each frame is
  // predicted from the previous output moved by the network's own velocities for it, then blended
  // toward the network's pose; it damps the jitter between consecutive windows' newest frames
  // without delaying the motion. halflife = 0: the network's output as it is (the paper).
  PoseFilterOptions smoothing;
  Precision precision = Precision::Float32;
  // MatchMethod::Oracle: a motion of the character on the model's network joints (the character's
  // skeleton) at the model's frame rate. The model need not hold `character` then (a stage-1
  // model): the output takes this motion's skeleton.
  std::shared_ptr<const Motion> oracle;
  // The dense layers' products packed for oneDNN (nn/packed.h; 1.4-3x libtorch's on this
  // CPU) where built with it; false: libtorch's float32 ones (the bench's side-by-side
  // comparison; BFloat16Products then runs as Float32).
  bool packed_products = true;
  // The rate poses are pushed at, in Hz (1 to 1000); 0 = the model's (Characterizer::fps()).
  double stream_fps = 0;
  // A stream faster than the model: false, the networks run at every pose (each computed for its
  // own instant); true, only when a model frame begins, and the poses between are the last
  // network pose turned on by the network's own angular velocities and carried by the source's
  // root (extrapolated: no delay). The networks then cost the model's rate, not the stream's
  // (a 60 Hz stream into a 30 fps model: half; 120 Hz: a quarter).
  bool networks_at_model_rate = false;
  // The nearest-neighbour search (MatchMethod::NearestNeighbour and the matcher's first frame)
  // goes over the bundle's database, a few hundred of the character's training windows, unless
  // motions are given here: the character's own motion (network joints, the character's
  // skeleton, the model's rate), whose windows ending every `database_stride` frames are encoded
  // when the characterizer is made (the evaluation's baseline searches the character's whole
  // training set this way, as the paper's does).
  std::vector<std::shared_ptr<const Motion>> database;
  int database_stride = 10;
};

struct Pose {
  std::vector<Quat> rotations;  // per joint, local
  std::vector<Vec3> positions;  // per joint, local translation (joint 0: world)
};

// The CPU threads the networks use (libtorch's pool; process-wide, for every Characterizer);
// n < 1: one per core.
void setRuntimeThreads(int n);

// The character names of a bundle with their descriptions.
struct CharacterInfo {
  std::string name, description, metadata_json;
  Skeleton skeleton;
  std::string source_clips;  // "bandai-namco-2 / feminine (10 contents)"; "" when not recorded
  std::string proportions;   // "global x1.30, LowerArm_L x2.00"; "" for the data's own
};
std::vector<CharacterInfo> listCharacters(const ModelBundle& bundle);

class Characterizer {
 public:
  // Throws mocha::Error for an unknown character (the message lists the bundle's characters) or
  // weights that do not fit.
  Characterizer(const ModelBundle& bundle, const CharacterizerOptions& options);
  ~Characterizer();
  Characterizer(Characterizer&&) noexcept;
  Characterizer& operator=(Characterizer&&) noexcept;

  const Skeleton& inputSkeleton() const;   // the model's network joints (names, parents)
  const Skeleton& outputSkeleton() const;  // the character's proportions
  double fps() const;                      // the model's rate (its networks' frame spacing)
  double amplitudeGain() const;            // the gain applied (CharacterizerOptions::amplitude_gain)
  double strideGain() const;               // the legs' gain applied (CharacterizerOptions::stride_gain)
  double streamFps() const;                // poses are pushed and returned at this rate
  int window() const;                      // T

  void reset();                            // forget the stream (next push is a first frame)
  // Another stream rate (CharacterizerOptions::stream_fps; 0: the model's), without loading the
  // networks again (a live stream's rate, once measured); resets the stream. Throws mocha::Error
  // outside 1-1000 Hz.
  void setStreamFps(double fps);
  // Throws mocha::Error when the pose has the wrong number of joints or non-finite values.
  Pose push(const Pose& source);
  // push() on each characterizer with its pose, the networks they share running once for the
  // whole batch (several performers: N streams cost far less than N times one). They must be of
  // one model with one precision (batchesWith), each at most once; each keeps its own stream,
  // matcher and random state, and gets what push() would give it, within float rounding (a
  // batch's matrix products sum in another order). Throws mocha::Error as push() does; a
  // failure part-way leaves the batch's streams advanced, as a failed push() would not: reset()
  // them.
  static std::vector<Pose> pushBatch(const std::vector<Characterizer*>& characterizers, const std::vector<Pose>& sources);
  bool batchesWith(const Characterizer& other) const;
  // Every frame of `source` (network joints at streamFps(), e.g. from loadNetworkMotion) through
  // push(); the result is on outputSkeleton() with as many frames, at the same rate. Throws
  // mocha::Error for a motion at another rate. Calls reset() first; `on_frame` (if given) is
  // called after each frame (progress).
  Motion run(const Motion& source, const std::function<void()>& on_frame = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mocha
