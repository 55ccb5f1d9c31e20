#include "mocha/eval/evaluate.h"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstring>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/core/motion_ops.h"
#include "mocha/data/progress.h"
#include "mocha/format/network_motion.h"
#include "mocha/nn/generator.h"
#include "mocha/nn/serialize.h"

namespace mocha::eval {

using json = nlohmann::json;

const char* nnDatabaseName(NnDatabase d) {
  switch (d) {
    case NnDatabase::Training: return "training";
    case NnDatabase::Bundle: return "bundle";
    case NnDatabase::Reference: return "reference";
  }
  return "?";
}

bool parseNnDatabase(const std::string& name, NnDatabase& out) {
  for (NnDatabase d : {NnDatabase::Training, NnDatabase::Bundle, NnDatabase::Reference})
    if (name == nnDatabaseName(d)) {
      out = d;
      return true;
    }
  return false;
}

namespace {

// A nearest-neighbour row's label when the report has several.
std::string nnDatabaseLabel(NnDatabase d) {
  switch (d) {
    case NnDatabase::Training: return "training split";
    case NnDatabase::Bundle: return "bundle database";
    case NnDatabase::Reference: return "same-content reference";
  }
  return "?";
}

// Raw X windows of a motion every `stride` frames (full windows only; at least one).
torch::Tensor windowsOf(const Motion& m, const SkeletonMap& map, const FeatureOptions& features, int stride) {
  const ClipFrames c = buildClipFrames(m, map, features);
  const int T = features.window, J = map.joints();
  std::vector<int> ends;
  for (int e = T - 1; e < c.frames; e += stride) ends.push_back(e);
  if (ends.empty()) ends.push_back(c.frames - 1);
  auto x = torch::empty({int64_t(ends.size()), T, J, kJointChannels});
  WindowFeatures w;
  for (size_t i = 0; i < ends.size(); ++i) {
    computeWindow(c, ends[i], T, w);
    std::memcpy(x[int64_t(i)].data_ptr<float>(), w.X.data(), w.X.size() * sizeof(float));
  }
  return x;
}

int classIndex(const Classifier& c, const std::string& name) {
  for (size_t i = 0; i < c.classes.size(); ++i)
    if (c.classes[i] == name) return int(i);
  return -1;
}

std::vector<float> toVector(const torch::Tensor& t) {
  auto c = t.contiguous().to(torch::kFloat32);
  return std::vector<float>(c.data_ptr<float>(), c.data_ptr<float>() + c.numel());
}

// Accumulates one row. Logits and labels are kept per batch and concatenated once at the end.
struct RowSums {
  struct Labelled {
    std::vector<torch::Tensor> logits, labels;  // per batch: (n, classes), (n)
    void add(const torch::Tensor& l, int label) {
      logits.push_back(l);
      labels.push_back(torch::full({l.size(0)}, int64_t(label), torch::kLong));
    }
  };
  Labelled content;
  std::map<std::string, Labelled> style_by_target;
  std::map<std::string, std::vector<torch::Tensor>> features;  // per target character
  std::map<std::string, std::pair<double, long long>> amplitude;  // per target: sum of ratios, count
  double skate = 0, jerk = 0, bone = 0, root = 0;
  long long outputs = 0;
  void add(const torch::Tensor& sl, int style, const torch::Tensor& cl, int content_label, const torch::Tensor& feat,
           const std::string& target) {
    if (style >= 0) style_by_target[target].add(sl, style);
    if (content_label >= 0) content.add(cl, content_label);
    features[target].push_back(feat);
  }
};

// Context features f(E(x)) of raw X windows with the first model's generator, flattened (B, N C).
struct ContextEncoder {
  nn::Generator generator{nullptr};
  torch::Tensor x_mean, x_std;
  ContextEncoder(const ModelBundle& b, const std::string& what) : generator(nn::loadGenerator(b, what)) {
    const int J = b.skeleton.size();
    x_mean = nn::jointStats(b.stats.x_mean, J);
    x_std = nn::jointStats(b.stats.x_std, J);
  }
  torch::Tensor operator()(const torch::Tensor& x) {
    std::vector<torch::Tensor> parts;
    for (int64_t i = 0; i < x.size(0); i += 64) {
      auto b = x.narrow(0, i, std::min<int64_t>(64, x.size(0) - i));
      parts.push_back(generator->context(generator->encode((b - x_mean) / x_std)).flatten(1));
    }
    return torch::cat(parts);
  }
};

}  // namespace

// The global batch of a training run's metadata ("batch" is per rank): "16", or "16 (2 ranks of 8)".
static std::string batchSummary(const json& t) {
  const int64_t batch = t.value("batch", int64_t(0)), ranks = std::max<int64_t>(1, t.value("ranks", int64_t(1)));
  if (ranks == 1) return std::to_string(batch);
  return std::to_string(batch * ranks) + " (" + std::to_string(ranks) + " ranks of " + std::to_string(batch) + ")";
}

// One line on how a bundle was trained, from its metadata.
std::string trainingSummary(const std::string& name, const std::string& path, const ModelBundle& b) {
  std::ostringstream o;
  o << name << " (`" << path << "`): ";
  try {
    const json m = json::parse(b.metadata_json);
    if (m.contains("stage1")) {
      const json& s = m["stage1"];
      // A snapshot taken while it trained: the steps it had then, of the run's planned steps.
      const int64_t planned = s.value("steps", int64_t(0));
      const bool snapshot = s.contains("snapshot") && s["snapshot"].contains("step");
      o << "stage 1 " << s.value("config", std::string("?")) << ", "
        << (snapshot ? std::to_string(s["snapshot"].value("step", int64_t(0))) + " of " + std::to_string(planned) : std::to_string(planned))
        << " steps at batch " << batchSummary(s) << (s.value("adain", true) ? "" : ", without AdaIN") << (s.value("contrastive", true) ? "" : ", without the contrastive loss");
    } else {
      o << "stage 1 not recorded";
    }
    std::map<std::string, std::vector<std::string>> by_recipe;  // stage-2 recipe -> characters
    for (const auto& [character, meta] : b.characters) {
      const json c = json::parse(meta);
      std::ostringstream r;
      if (c.contains("training")) {
        const json& t = c["training"];
        r << t.value("steps", 0) << " steps at batch " << batchSummary(t) << (t.value("prior", true) ? "" : ", without the prior net")
          << (t.value("autoregressive", true) ? "" : ", without autoregression") << (t.value("paper", false) ? ", paper recipe" : "");
      } else {
        r << "not recorded";
      }
      // What `--style-strength auto` takes (recorded by `mocha model calibrate`), where it is not 1.
      const double s_ncm = calibratedStyleStrength(meta, MatchMethod::Ncm), s_nn = calibratedStyleStrength(meta, MatchMethod::NearestNeighbour);
      if (s_ncm != 1 || s_nn != 1) {
        char strength[96];
        std::snprintf(strength, sizeof strength, ", style strength %.2f (ncm) %.2f (nn)", s_ncm, s_nn);
        r << strength;
      }
      by_recipe[r.str()].push_back(character);
    }
    for (const auto& [recipe, names] : by_recipe) {
      o << "; stage 2 " << recipe << ":";
      for (const auto& n : names) o << " " << n;
    }
  } catch (const json::exception& e) {
    o << "metadata unreadable (" << e.what() << ")";
  }
  return o.str();
}

namespace {

// One evaluation, step by step (evaluate() runs the steps in order): the sources, the models and
// targets, the real windows (the ground-truth row and the references), then the ladder's rungs
// and the matching rows, and the context plot.
class Evaluation {
 public:
  Evaluation(const DatasetCache& cache, Classifier& style, Classifier& content, const EvalOptions& opt)
      : cache_(cache), style_(style), content_(content), opt_(opt), T_(cache.features.window) {}

  EvalReport run() {
    const auto t0 = std::chrono::steady_clock::now();
    if (style_.label != LabelKind::Style || content_.label != LabelKind::Content) fail("evaluate: give a style and a content classifier");
    if (style_.map.joints() != cache_.map.joints() || style_.net.window != cache_.features.window)
      fail("evaluate: the classifiers were trained for another skeleton or window than the dataset cache's");
    torch::NoGradGuard ng;
    selectSources();
    loadModels();
    chooseTargets();
    prepareContextPlot();
    scoreRealWindows();
    finish("Ground truth (real test windows)", truth_, false, false);
    highlightContextSource();
    planLadder();
    bar_ = std::make_unique<ProgressBar>("evaluate", work_, opt_.progress);
    runLadderRungs();
    runMatchingRows();
    bar_->finish();
    buildContextPlot();
    rep_.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return std::move(rep_);
  }

 private:
  struct Run {
    std::string name, path;
    MatchMethod method;
    NnDatabase database = NnDatabase::Training;  // MatchMethod::NearestNeighbour: what it searches
  };
  // Which real clip of a target plays the character for which source (the ladder's rungs).
  struct OracleRun {
    int source, character;  // cache entries
  };

  const DatasetCache& cache_;
  Classifier &style_, &content_;
  const EvalOptions& opt_;
  const int T_;
  EvalReport rep_;
  // The sources: cache entries (one unmirrored test clip each), or BVH files (EvalOptions::source_files).
  struct Source {
    int entry = -1;       // the cache entry, or -1 for a file
    std::string content;  // "" when not known (a file without one: no CRA)
    Motion motion;        // a file's, on the network joints at the cache's rate
  };
  std::vector<Source> sources_;
  std::set<std::string> seen_;
  std::map<std::string, std::string> char_style_;
  long long total_frames_ = 0, work_ = 0;
  std::map<std::string, ModelBundle> bundles_;  // by path
  std::vector<std::pair<Run, const ModelBundle*>> loaded_;
  // The context plot: its encoder, per character the kept real windows, and every how many.
  std::unique_ptr<ContextEncoder> context_;
  std::map<std::string, std::vector<torch::Tensor>> context_real_;  // per character, (k, N C)
  std::map<std::string, long long> context_every_, context_seen_;
  torch::Tensor context_source_, context_output_;
  std::string context_target_;
  int64_t context_window_ = 0;
  // Real test-split windows per character: the FMD and amplitude references, the ground truth.
  std::map<std::string, torch::Tensor> real_features_;
  std::map<std::string, std::vector<int>> target_clips_;  // test entries of each target, one per clip
  std::map<std::string, std::pair<double, long long>> real_spread_;
  RowSums truth_;
  std::map<std::string, std::vector<OracleRun>> reconstruction_, oracle_;
  std::unique_ptr<ProgressBar> bar_;

  Motion clipMotion(int entry) const { return motionFromClipFrames(cache_.entries[entry].frames, cache_.map.skeleton); }

  Motion sourceMotion(const Source& s) const { return s.entry >= 0 ? clipMotion(s.entry) : s.motion; }

  // Sources: one unmirrored copy of each test-split clip of the source style, or the files.
  void selectSources() {
    for (const Character& c : cache_.characters) char_style_[c.name] = c.style;
    if (!opt_.source_files.empty()) {
      selectSourceFiles();
      return;
    }
    std::vector<int> found;
    for (int e = 0; e < int(cache_.entries.size()); ++e) {
      const CacheEntry& en = cache_.entries[e];
      if (en.mirrored || en.clip.split != Split::Test || en.clip.style != opt_.source_style || en.frames.frames < T_) continue;
      if (seen_.insert(en.clip.path).second) found.push_back(e);
    }
    if (found.empty()) fail("evaluate: the cache has no test-split clips of style '" + opt_.source_style + "'");
    if (int(found.size()) > opt_.max_clips) {
      std::vector<int> kept;
      for (int i = 0; i < opt_.max_clips; ++i) kept.push_back(found[size_t(i) * found.size() / opt_.max_clips]);
      found = kept;
    }
    for (int e : found) {
      sources_.push_back({e, cache_.entries[e].clip.content, {}});
      rep_.source_clips.push_back(cache_.entries[e].clip.path);
      total_frames_ += cache_.entries[e].frames.frames;
    }
  }

  // [CONTENT=]FILE: any humanoid BVH, onto the first model's network joints as `mocha characterize`
  // takes it (format/network_motion.h), at the cache's rate.
  void selectSourceFiles() {
    const std::string& first = opt_.models.at(0).path;
    if (!bundles_.count(first)) bundles_.emplace(first, readModelBundle(first));
    ModelInputOptions mo;
    mo.fps = cache_.features.fps;
    for (const std::string& spec : opt_.source_files) {
      const size_t eq = spec.find('=');
      Source s;
      std::string path = spec;
      if (eq != std::string::npos && eq > 0 && spec.find('/') > eq) {
        s.content = spec.substr(0, eq);
        path = spec.substr(eq + 1);
        if (classIndex(content_, s.content) < 0) {
          std::string known;
          for (const auto& c : content_.classes) known += (known.empty() ? "" : ", ") + c;
          fail("evaluate: source '" + spec + "': content '" + s.content + "' is not one the content classifier knows (" + known + ")");
        }
      }
      s.motion = loadModelInput(path, bundles_.at(first), mo).net;
      if (s.motion.frames < T_)
        fail("evaluate: source '" + path + "' has " + std::to_string(s.motion.frames) + " frames at " + std::to_string(cache_.features.fps) +
             " fps, fewer than a window (" + std::to_string(T_) + ")");
      total_frames_ += s.motion.frames;
      rep_.source_clips.push_back(path);
      sources_.push_back(std::move(s));
    }
  }

  // The methods (the ladder's order: the baseline, then the matcher), each model's bundle read once.
  void loadModels() {
    std::vector<Run> runs;
    for (const EvalModel& m : opt_.models) {
      if (!opt_.matching_rungs) {
        runs.push_back({m.name, m.path, MatchMethod::Oracle});  // read for the ladder's rungs (b) and (c) only
        break;
      }
      if (m.nearest_neighbour_row)
        for (NnDatabase db : opt_.nn_databases) {
          std::string label;
          if (opt_.nn_databases.size() > 1) label = nnDatabaseLabel(db);
          if (opt_.models.size() > 1) label += (label.empty() ? "" : ", ") + m.name;
          runs.push_back({"Nearest neighbour" + (label.empty() ? "" : " (" + label + ")"), m.path, MatchMethod::NearestNeighbour, db});
          if (db == NnDatabase::Reference)
            for (size_t i = 0; i < sources_.size(); ++i)
              if (sources_[i].content.empty())
                fail("evaluate: the nearest-neighbour baseline with a same-content reference (--nn-database reference) needs each source's "
                     "content; source '" + rep_.source_clips[i] + "' has none (give it as CONTENT=FILE)");
        }
      runs.push_back({m.name, m.path, MatchMethod::Ncm});
    }
    for (const Run& r : runs) {
      if (!bundles_.count(r.path)) bundles_.emplace(r.path, readModelBundle(r.path));
      const ModelBundle& b = bundles_.at(r.path);
      if (r.method != MatchMethod::NearestNeighbour) rep_.model_training.push_back(trainingSummary(r.name, r.path, b));
      if (loaded_.empty()) {
        try {
          const json m = json::parse(b.metadata_json);
          const json& snap = m.at("stage1").at("snapshot");
          rep_.model_step = snap.at("step").get<double>();
          rep_.model_hours = snap.at("hours").get<double>();
        } catch (const json::exception&) {
          // not a training snapshot
        }
      }
      loaded_.emplace_back(r, &b);
    }
  }

  // Targets: the ones asked for, else every character of the first model the cache knows; every
  // model must hold them all, so that the rows average over the same targets.
  void chooseTargets() {
    if (!opt_.characters.empty()) {
      for (const std::string& name : opt_.characters) {
        if (!char_style_.count(name)) fail("evaluate: character '" + name + "' is not in the dataset cache");
        if (std::find(rep_.characters.begin(), rep_.characters.end(), name) == rep_.characters.end()) rep_.characters.push_back(name);
      }
    } else if (!opt_.matching_rungs) {
      for (const Character& c : cache_.characters) rep_.characters.push_back(c.name);
    } else if (!loaded_.empty()) {
      if (loaded_[0].second->characters.empty())
        fail("evaluate: model '" + loaded_[0].first.name + "' (" + loaded_[0].first.path +
             ") has no character; the matching rungs need one ('mocha train stage2'), or evaluate its reconstruction and oracle "
             "rungs alone (--rungs reconstruction,oracle)");
      for (const auto& [name, meta] : loaded_[0].second->characters)
        if (char_style_.count(name)) rep_.characters.push_back(name);
    }
    if (rep_.characters.empty()) fail("evaluate: no target character (the model's characters are not in the dataset cache)");
    for (const auto& [r, b] : loaded_)
      for (const std::string& name : rep_.characters)
        if (opt_.matching_rungs && !b->characters.count(name))
          fail("evaluate: model '" + r.name + "' (" + r.path + ") has no character '" + name +
               "'; evaluate the characters every model has (--characters)");
  }

  // The context plot's encoder and, per character, every how many real windows one is kept.
  void prepareContextPlot() {
    if (opt_.context_points <= 0 || loaded_.empty()) return;
    const ModelBundle& b = *loaded_[0].second;
    if (b.skeleton.size() != cache_.map.joints() || b.features.window != T_) return;
    context_ = std::make_unique<ContextEncoder>(b, opt_.models[0].path);
    std::map<std::string, long long> windows;
    for (const CacheEntry& en : cache_.entries)
      if (!en.mirrored && en.clip.split == Split::Test && en.frames.frames >= T_ && !en.character.empty())
        windows[en.character] += (en.frames.frames - T_) / opt_.window_stride + 1;
    for (const auto& [name, n] : windows) context_every_[name] = std::max(1LL, (n + opt_.context_points - 1) / opt_.context_points);
  }

  // Real test-split windows per character (a clip two targets use counts for both).
  void scoreRealWindows() {
    const std::set<std::string> targets(rep_.characters.begin(), rep_.characters.end());
    for (int e = 0; e < int(cache_.entries.size()); ++e) {
      const CacheEntry& en = cache_.entries[e];
      if (en.mirrored || en.clip.split != Split::Test || en.frames.frames < T_) continue;
      const Motion m = clipMotion(e);
      auto x = windowsOf(m, cache_.map, cache_.features, opt_.window_stride);
      auto sf = style_.features(x);
      if (!en.character.empty()) {
        auto& r = real_features_[en.character];
        r = r.defined() ? torch::cat({r, sf}) : sf;
        if (context_) {
          std::vector<int64_t> keep;
          for (int64_t i = 0; i < x.size(0); ++i)
            if (context_seen_[en.character]++ % context_every_[en.character] == 0) keep.push_back(i);
          if (!keep.empty()) context_real_[en.character].push_back((*context_)(x.index_select(0, torch::tensor(keep))));
        }
      }
      if (!targets.count(en.character) || !seen_.insert(en.clip.path + "#" + en.character).second) continue;
      target_clips_[en.character].push_back(e);
      auto& spread = real_spread_[en.character];
      spread.first += rotationSpread(m, T_, opt_.window_stride);
      ++spread.second;
      truth_.add(style_.model->head->forward(sf), classIndex(style_, en.clip.style), content_.logits(x),
                 classIndex(content_, en.clip.content), sf, en.character);
      const Plausibility p = plausibility(m, cache_.map, opt_.plausibility);
      truth_.skate += p.skate_ratio;
      truth_.jerk += p.jerk;
      ++truth_.outputs;
    }
    for (const auto& [target, clips] : target_clips_)
      for (int e : clips) addAmplitude(truth_, target, clipMotion(e));
  }

  // The amplitude of an output: its rotation spread over its target's real clips' mean spread.
  void addAmplitude(RowSums& s, const std::string& target, const Motion& m) const {
    const auto it = real_spread_.find(target);
    if (it == real_spread_.end() || it->second.second == 0 || it->second.first <= 0) return;
    auto& a = s.amplitude[target];
    a.first += rotationSpread(m, T_, opt_.window_stride) / (it->second.first / double(it->second.second));
    ++a.second;
  }

  // One row of the table from its sums.
  void finish(const std::string& name, RowSums& s, bool with_fmd_against_real, bool plaus) {
    EvalRow row;
    row.method = name;
    // Per target: SRA top-1 and the style its windows are read as most often; the row's SRA over
    // every target's windows.
    std::vector<torch::Tensor> all_logits, all_labels;
    for (const auto& [target, l] : s.style_by_target) {
      const auto logits = torch::cat(l.logits), labels = torch::cat(l.labels);
      all_logits.push_back(logits);
      all_labels.push_back(labels);
      const auto pred = logits.argmax(1);
      const auto counts = torch::bincount(pred, {}, int64_t(style_.classes.size()));
      const int64_t mode = counts.argmax().item<int64_t>();
      TargetScore t;
      t.target = target;
      t.windows = pred.size(0);
      t.sra1 = pred.eq(labels).to(torch::kDouble).mean().item<double>();
      t.read_as = style_.classes[size_t(mode)];
      t.read_as_share = counts[mode].item<double>() / double(t.windows);
      const auto a = s.amplitude.find(target);
      t.amplitude = a != s.amplitude.end() && a->second.second ? a->second.first / double(a->second.second) : std::nan("");
      row.per_target.push_back(t);
    }
    double amplitude_sum = 0;
    long long amplitude_count = 0;
    for (const auto& [target, a] : s.amplitude) {
      amplitude_sum += a.first;
      amplitude_count += a.second;
    }
    row.amplitude = amplitude_count ? amplitude_sum / double(amplitude_count) : std::nan("");
    if (!all_logits.empty()) {
      const auto logits = torch::cat(all_logits), labels = torch::cat(all_labels);
      row.sra1 = topKAccuracy(logits, labels, 1);
      row.sra5 = topKAccuracy(logits, labels, 5);
      row.windows = logits.size(0);
    }
    if (!s.content.logits.empty()) {
      const auto logits = torch::cat(s.content.logits), labels = torch::cat(s.content.labels);
      row.cra1 = topKAccuracy(logits, labels, 1);
      row.cra5 = topKAccuracy(logits, labels, 5);
    }
    double fmd = 0;
    int n = 0;
    for (auto& [target, parts] : s.features) {
      auto it = real_features_.find(target);
      if (it == real_features_.end() || target.empty()) continue;
      auto gen = torch::cat(parts);
      if (gen.size(0) < 2 || it->second.size(0) < 2) continue;
      if (!with_fmd_against_real) continue;
      fmd += frechetDistance(toVector(gen), toVector(it->second), int(gen.size(1)));
      ++n;
    }
    row.fmd = n ? fmd / n : std::nan("");
    row.outputs = s.outputs;
    if (s.outputs) {
      row.skate = s.skate / s.outputs;
      row.jerk = s.jerk / s.outputs;
      row.bone_cm = s.bone / s.outputs;
      row.root_cm = s.root / s.outputs;
    }
    row.plausibility = plaus;
    rep_.rows.push_back(row);
  }

  // The highlighted source window: the middle window of the first source clip; its target: the
  // first character of the first model other than the source style.
  void highlightContextSource() {
    if (!context_ || loaded_.empty()) return;
    for (const std::string& name : rep_.characters)
      if (name != opt_.source_style && context_real_.count(name)) {
        context_target_ = name;
        break;
      }
    auto x = windowsOf(sourceMotion(sources_[0]), cache_.map, cache_.features, opt_.window_stride);
    context_window_ = x.size(0) / 2;
    context_source_ = (*context_)(x.narrow(0, context_window_, 1));
  }

  // The ladder's rungs (b) and (c) on the first model: which real clip of each target plays the
  // character for each source; and the frames to characterize in all (the progress bar).
  void planLadder() {
    work_ = opt_.matching_rungs ? total_frames_ * (long long)(rep_.characters.size() * loaded_.size()) : 0;
    for (const std::string& name : rep_.characters) {
      const std::vector<int>& own = target_clips_[name];
      const size_t n = opt_.reconstruction_rung ? std::min(own.size(), size_t(opt_.max_clips)) : 0;
      for (size_t i = 0; i < n; ++i) {
        const int e = own[i * own.size() / n];
        reconstruction_[name].push_back({e, e});
        work_ += cache_.entries[e].frames.frames;
      }
      for (const Source& s : sources_)
        for (int c : own)
          if (opt_.oracle_rung && s.entry >= 0 && cache_.entries[c].clip.content == s.content) {
            oracle_[name].push_back({s.entry, c});
            work_ += cache_.entries[s.entry].frames.frames;
            break;
          }
    }
  }

  // Sources are streamed at the cache's rate, whatever the model's (the characterizer adapts, as
  // for a live stream); an oracle or database motion is given at the model's.
  static Motion atRate(const Motion& m, double fps) { return std::abs(m.fps() - fps) < 1e-6 * fps ? m : resampleMotion(m, fps); }

  CharacterizerOptions characterizerOptions(const std::string& target, MatchMethod method) const {
    CharacterizerOptions co;
    co.character = target;
    co.method = method;
    co.seed = opt_.seed;
    co.deterministic = opt_.deterministic;
    co.smoothing = opt_.smoothing;
    co.root = opt_.root;
    co.foot_ik = opt_.foot_ik;
    co.foot = opt_.foot;
    co.amplitude_gain = method == MatchMethod::Oracle ? 1.0 : opt_.amplitude_gain;
    co.stride_gain = method == MatchMethod::Oracle ? 1.0 : opt_.stride_gain;
    co.style_strength = method == MatchMethod::Oracle ? 1.0 : opt_.style_strength;
    co.stream_fps = cache_.features.fps;
    return co;
  }

  // One source characterized into one target: its windows classified, its plausibility and
  // amplitude measured, into `sums`. Returns the output's windows.
  torch::Tensor score(RowSums& sums, Characterizer& ch, const Motion& src, const std::string& target, const std::string& source_content) {
    SkeletonMap out_map = cache_.map;
    out_map.skeleton = ch.outputSkeleton();
    Motion out = ch.run(src, [&] { bar_->add(1); });
    auto x = windowsOf(out, out_map, cache_.features, opt_.window_stride);
    auto sf = style_.features(x);
    sums.add(style_.model->head->forward(sf), classIndex(style_, char_style_[target]), content_.logits(x), classIndex(content_, source_content), sf,
             target);
    const Plausibility p = plausibility(out, out_map, opt_.plausibility, &ch.outputSkeleton(), &src);
    sums.skate += p.skate_ratio;
    sums.jerk += p.jerk;
    sums.bone += p.bone_length_cm;
    sums.root += p.root_deviation_cm;
    ++sums.outputs;
    addAmplitude(sums, target, out);
    return x;
  }

  // Rungs (b) reconstruction and (c) oracle, on the first model.
  void runLadderRungs() {
    if (loaded_.empty()) return;
    const ModelBundle& first = *loaded_[0].second;
    for (const auto& [rung, runs_of] : {std::make_pair(std::string("Reconstruction (the target's own clip as source and character)"), &reconstruction_),
                                        std::make_pair(std::string("Oracle (a real same-content clip of the target as the character)"), &oracle_)}) {
      if (runs_of->empty()) continue;
      RowSums sums;
      for (const auto& [target, list] : *runs_of)
        for (const OracleRun& o : list) {
          CharacterizerOptions co = characterizerOptions(target, MatchMethod::Oracle);
          co.oracle = std::make_shared<const Motion>(atRate(clipMotion(o.character), first.features.fps));
          Characterizer ch(first, co);
          score(sums, ch, clipMotion(o.source), target, cache_.entries[o.source].clip.content);
        }
      finish(rung, sums, true, true);
    }
  }

  // Rungs (d) nearest neighbour and (e) the matcher, for every model.
  void runMatchingRows() {
    if (!opt_.matching_rungs) return;
    for (auto& [r, bundle] : loaded_) {
      const bool first_ncm = r.method == MatchMethod::Ncm && r.path == opt_.models[0].path;  // MOCHA: its output in the plot
      RowSums sums;
      for (const std::string& name : rep_.characters) {
        const bool nn = r.method == MatchMethod::NearestNeighbour;
        // The sources in groups that share one characterizer: all of them, or (a same-content
        // reference) those of each content.
        std::map<std::string, std::vector<size_t>> groups;
        for (size_t i = 0; i < sources_.size(); ++i)
          groups[nn && r.database == NnDatabase::Reference ? sources_[i].content : std::string()].push_back(i);
        for (const auto& [content, members] : groups) {
          CharacterizerOptions co = characterizerOptions(name, r.method);
          if (nn && r.database != NnDatabase::Bundle) {
            for (int e = 0; e < int(cache_.entries.size()); ++e) {
              const CacheEntry& en = cache_.entries[e];
              if (!en.mirrored && en.clip.split == Split::Train && en.character == name && (content.empty() || en.clip.content == content))
                co.database.push_back(std::make_shared<const Motion>(atRate(clipMotion(e), bundle->features.fps)));
            }
            if (co.database.empty())
              fail("evaluate: the cache has no training clips of '" + name + "'" + (content.empty() ? "" : " of content '" + content + "'") +
                   " for the nearest-neighbour baseline's database");
            co.database_stride = opt_.nn_database_stride;
          }
          Characterizer ch(*bundle, co);
          for (size_t i : members) {
            const auto x = score(sums, ch, sourceMotion(sources_[i]), name, sources_[i].content);
            if (first_ncm && !context_output_.defined() && name == context_target_ && i == 0 && context_window_ < x.size(0))
              context_output_ = (*context_)(x.narrow(0, context_window_, 1));
          }
        }
      }
      finish(r.name, sums, true, true);
    }
  }

  // The t-SNE of the real windows' contexts, with the source, its match and MOCHA's output.
  void buildContextPlot() {
    if (!context_ || context_real_.empty()) return;
    ContextPlot& plot = rep_.context;
    std::vector<torch::Tensor> rows;
    for (auto& [name, parts] : context_real_) {
      auto all = torch::cat(parts);
      for (int64_t i = 0; i < all.size(0); ++i) plot.group.push_back(int(plot.groups.size()));
      plot.groups.push_back(name);
      rows.push_back(all);
    }
    if (context_source_.defined() && context_output_.defined()) {
      // The match: the target character's real window nearest to the source window in context space.
      auto target = torch::cat(context_real_[context_target_]);
      const int64_t nearest = (target - context_source_).pow(2).sum(1).argmin().item<int64_t>();
      int64_t offset = 0;
      for (auto& [name, parts] : context_real_) {
        if (name == context_target_) break;
        for (auto& p : parts) offset += p.size(0);
      }
      const int n = int(plot.group.size());
      plot.highlights = {{n, "source (" + opt_.source_style + ")"}, {int(offset + nearest), "matched (" + context_target_ + ")"},
                         {n + 1, "output (" + context_target_ + ")"}};
      plot.group.push_back(int(std::find(plot.groups.begin(), plot.groups.end(), opt_.source_style) - plot.groups.begin()));
      plot.group.push_back(int(std::find(plot.groups.begin(), plot.groups.end(), context_target_) - plot.groups.begin()));
      rows.push_back(context_source_);
      rows.push_back(context_output_);
    }
    auto all = torch::cat(rows).contiguous();
    if (all.size(0) >= 4) {
      const std::vector<float> points = toVector(all);
      plot.xy = tsne(points, int(all.size(1)));
    } else {
      rep_.context = ContextPlot();
    }
  }
};

}  // namespace

EvalReport evaluate(const DatasetCache& cache, Classifier& style, Classifier& content, const EvalOptions& opt) {
  return Evaluation(cache, style, content, opt).run();
}

void writeReport(const std::string& dir, const EvalReport& rep, const EvalOptions& opt, const std::string& command) {
  std::ostringstream md;
  auto num = [](double v, int digits) {
    if (std::isnan(v)) return std::string("-");
    char b[32];
    std::snprintf(b, sizeof b, "%.*f", digits, v);
    return std::string(b);
  };
  md << "# Evaluation report\n\n";
  md << "Command: `" << command << "` (" << num(rep.seconds / 60.0, 1) << " min)\n\n";
  md << "| method | FMD | SRA top-1 | SRA top-5 | CRA top-1 | CRA top-5 | amplitude | skate | jerk (m/s^3) | bone error (cm) | root deviation (cm) | windows |\n";
  md << "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
  for (const EvalRow& r : rep.rows)
    md << "| " << r.method << " | " << num(r.fmd, 2) << " | " << num(100 * r.sra1, 1) << " | " << num(100 * r.sra5, 1) << " | "
       << num(100 * r.cra1, 1) << " | " << num(100 * r.cra5, 1) << " | " << num(r.amplitude, 2) << " | " << num(r.skate, 3) << " | " << num(r.jerk, 0) << " | "
       << (r.plausibility ? num(r.bone_cm, 2) : "-") << " | " << (r.plausibility ? num(r.root_cm, 1) : "-") << " | " << r.windows << " |\n";
  // Per target: each method's style recognition and what its output is read as.
  std::vector<std::string> targets;
  for (const EvalRow& r : rep.rows)
    for (const TargetScore& t : r.per_target)
      if (std::find(targets.begin(), targets.end(), t.target) == targets.end()) targets.push_back(t.target);
  if (!targets.empty()) {
    md << "\nStyle recognition per target: SRA top-1 % (the style the classifier reads most often, its share %; amplitude)\n\n| target |";
    for (const EvalRow& r : rep.rows) md << " " << r.method << " |";
    md << "\n| --- |";
    for (size_t i = 0; i < rep.rows.size(); ++i) md << " --- |";
    md << "\n";
    for (const std::string& target : targets) {
      md << "| " << target << " |";
      for (const EvalRow& r : rep.rows) {
        auto it = std::find_if(r.per_target.begin(), r.per_target.end(), [&](const TargetScore& t) { return t.target == target; });
        if (it == r.per_target.end()) md << " - |";
        else md << " " << num(100 * it->sra1, 1) << " (" << it->read_as << " " << num(100 * it->read_as_share, 0) << "; " << num(it->amplitude, 2) << ") |";
      }
      md << "\n";
    }
  }
  if (!rep.model_training.empty()) {
    md << "\nModels:\n\n";
    for (const std::string& line : rep.model_training) md << "- " << line << "\n";
  }
  md << "\nProtocol: sources are " << rep.source_clips.size()
     << (opt.source_files.empty() ? " `" + opt.source_style + "`-style test-split takes (unmirrored)"
                                  : std::string(" BVH files (on the model's network joints as `mocha characterize` takes them; no oracle rung)"))
     << "; targets: " << (opt.characters.empty() ? "every character of the model" : "the characters named")
     << " (" << rep.characters.size() << ":" << [&] {
          std::string l;
          for (const auto& c : rep.characters) l += " " + c;
          return l;
        }() << ", the same for every row); windows every " << opt.window_stride << " frames"
     << (opt.smoothing.halflife > 0 ? "; output smoothing half-life " + num(opt.smoothing.halflife, 3) + " s" : "; no output smoothing")
     << "; root motion " << rootScalingName(opt.root)
     << (opt.foot_ik ? std::string("; foot IK on (the feet locked while in contact: ") + footContactsName(opt.foot.contacts) + " contacts)" : "")
     << (opt.amplitude_gain == 0 ? "; each character's calibrated amplitude gain for the matcher and the baseline, where the model has one"
         : opt.amplitude_gain == 1 ? "; no amplitude gain"
                                   : "; amplitude gain " + num(opt.amplitude_gain, 2) + " on the matching rows")
     << (opt.stride_gain == 0 ? "; each character's calibrated stride gain for the matcher and the baseline, where the model has one"
         : opt.stride_gain == 1 ? "; no stride gain"
                                : "; stride gain " + num(opt.stride_gain, 2) + " on the matching rows")
     << (opt.style_strength == kStyleStrengthAuto
             ? std::string("; each character's own style strength for the matcher and the baseline (the models' lines)")
             : "; style strength " + num(opt.style_strength, 2) + " on the matching rows")
     << (opt.deterministic ? "; the matcher decodes its prior's mean" : "; the matcher samples its prior (seed " + std::to_string(opt.seed) + ")") << ". SRA: style classifier against the target's style; CRA: content classifier "
     << "against the source's content; FMD: Frechet distance of the style classifier's features to the target character's real "
     << "test-split windows, averaged over targets. Skate: share of frames with a toe below " << num(100 * opt.plausibility.contact_height, 0)
     << " cm (above the clip's floor, the median of the lower toe's height) moving faster than " << num(opt.plausibility.skate_speed, 2) << " m/s. Amplitude: the output's "
     << "mean per-joint RMS rotation about each window's mean over that of the target's real test clips (1.00 = as lively as the target).\n\n"
     << "The ladder (where the style is lost): Ground truth = the targets' real test clips; Reconstruction = each target's own test "
     << "clips (at most " << opt.max_clips << ") through the stage-1 networks with themselves as the character, the decoder's ceiling; "
     << "Oracle = every source into every target with a real test clip of the target of the same content as the character, "
     << "the characterizer's ceiling without matching; then the nearest-neighbour baseline (searching " << [&] {
          std::string l;
          for (size_t i = 0; i < opt.nn_databases.size(); ++i) {
            if (i > 0) l += i + 1 == opt.nn_databases.size() ? "; or " : "; ";
            if (opt.nn_databases.size() > 1) l += nnDatabaseLabel(opt.nn_databases[i]) + ": ";
            switch (opt.nn_databases[i]) {
              case NnDatabase::Training: l += "each target's whole training split, windows every " + std::to_string(opt.nn_database_stride) + " frames"; break;
              case NnDatabase::Bundle: l += "the bundle's database of each target, as `mocha characterize --method nn`"; break;
              case NnDatabase::Reference:
                l += "for each source only the target's training clips of the source's content, windows every " + std::to_string(opt.nn_database_stride) +
                     " frames: the paper's comparison, which gives the baseline a reference of the target performing the most similar action";
                break;
            }
          }
          return l;
        }()
     << ") and the Neural Context Matcher (its first frame from the bundle's database). Every row "
     << "runs through the streaming characterizer at the dataset's rate: each output frame is the newest frame of its window, as a user gets it.\n";
  json j;
  j["command"] = command;
  j["seconds"] = rep.seconds;
  j["sources"] = rep.source_clips;
  j["characters"] = rep.characters;
  j["models"] = rep.model_training;
  if (!rep.context.xy.empty()) j["context_plot"] = "context.svg";
  for (const EvalRow& r : rep.rows)
    j["rows"].push_back({{"method", r.method}, {"fmd", std::isnan(r.fmd) ? json(nullptr) : json(r.fmd)}, {"sra_top1", r.sra1},
                         {"sra_top5", r.sra5}, {"cra_top1", r.cra1}, {"cra_top5", r.cra5},
                         {"amplitude", std::isnan(r.amplitude) ? json(nullptr) : json(r.amplitude)}, {"skate", r.skate}, {"jerk", r.jerk},
                         {"bone_cm", r.bone_cm}, {"root_cm", r.root_cm}, {"windows", r.windows}, {"outputs", r.outputs},
                         {"per_target", [&] {
                            json t = json::array();
                            for (const TargetScore& s : r.per_target)
                              t.push_back({{"target", s.target}, {"sra_top1", s.sra1}, {"read_as", s.read_as}, {"read_as_share", s.read_as_share},
                                           {"amplitude", std::isnan(s.amplitude) ? json(nullptr) : json(s.amplitude)}, {"windows", s.windows}});
                            return t;
                          }()}});
  if (!rep.context.xy.empty()) {
    writeScatterSvg(dir + "/context.svg", rep.context.xy, rep.context.group, rep.context.groups, rep.context.highlights,
                    "Context features f(E(x)) of real test windows by character (t-SNE)");
    md << "\n![Context space](context.svg)\n\nContext space (paper Figure 8 b): t-SNE of the first model's context features of up to "
       << opt.context_points << " real test-split windows per character";
    if (!rep.context.highlights.empty())
      md << ", with one source window, its nearest real window of the target character in context space (the match) and "
            "MOCHA's output window for that source and target";
    md << ".\n";
  }
  writeFileAtomic(dir + "/report.md", md.str());
  writeFileAtomic(dir + "/report.json", j.dump(2) + "\n");
}

void appendQualityCurve(const std::string& csv_path, const EvalReport& rep) {
  auto key = [](const std::string& method) -> std::string {
    if (method.rfind("Ground truth", 0) == 0) return "truth";
    if (method.rfind("Reconstruction", 0) == 0) return "reconstruction";
    if (method.rfind("Oracle", 0) == 0) return "oracle";
    if (method == "Nearest neighbour") return "nn";
    if (method == "MOCHA") return "mocha";
    std::string k;
    for (char c : method) k += std::isalnum(static_cast<unsigned char>(c)) ? char(std::tolower(static_cast<unsigned char>(c))) : '_';
    return k;
  };
  std::ostringstream header, row;
  header << "step,hours";
  row << rep.model_step << "," << rep.model_hours;
  for (const EvalRow& r : rep.rows) {
    const std::string k = key(r.method);
    for (const char* m : {"sra1", "cra1", "amplitude", "skate", "jerk", "fmd"}) header << "," << k << "_" << m;
    row << "," << r.sra1 << "," << r.cra1 << "," << r.amplitude << "," << r.skate << "," << r.jerk << "," << r.fmd;
  }
  std::string text;
  if (pathKind(csv_path) != PathKind::Missing) {
    text = readFile(csv_path);
    const std::string first = text.substr(0, text.find('\n'));
    if (first != header.str())
      fail(csv_path + ": this quality curve has other columns (" + first.substr(0, 200) + "); write this evaluation's rows (" +
           header.str().substr(0, 200) + ") to another file");
    if (!text.empty() && text.back() != '\n') text += '\n';
  } else {
    text = header.str() + "\n";
  }
  writeFileAtomic(csv_path, text + row.str() + "\n");
}

}  // namespace mocha::eval
