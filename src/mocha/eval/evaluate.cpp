#include "mocha/eval/evaluate.h"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstring>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/core/motion_ops.h"
#include "mocha/data/progress.h"
#include "mocha/nn/generator.h"

namespace mocha::eval {

using json = nlohmann::json;

Motion motionFromClipFrames(const ClipFrames& c, const Skeleton& sk) {
  Motion m;
  m.skeleton = sk;
  m.frame_time = 1.0 / c.fps;
  m.resize(c.frames);
  for (int f = 0; f < c.frames; ++f) {
    const Quat rr = Quat(c.rot[c.at(f, 0)]);
    const Vec3 rp = Vec3(c.pos[c.at(f, 0)]);
    m.position(f, 0) = rr.rotate(Vec3(c.pos[c.at(f, 1)])) + rp;
    m.rotation(f, 0) = normalize(rr * Quat(c.rot[c.at(f, 1)]));
    for (int j = 1; j < sk.size(); ++j) {
      m.position(f, j) = Vec3(c.pos[c.at(f, j + 1)]);
      m.rotation(f, j) = Quat(c.rot[c.at(f, j + 1)]);
    }
  }
  return m;
}

namespace {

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

// One line on how a bundle was trained, from its metadata.
std::string trainingSummary(const std::string& name, const std::string& path, const ModelBundle& b) {
  std::ostringstream o;
  o << name << " (`" << path << "`): ";
  try {
    const json m = json::parse(b.metadata_json);
    if (m.contains("stage1")) {
      const json& s = m["stage1"];
      o << "stage 1 " << s.value("config", std::string("?")) << ", " << s.value("steps", 0) << " steps at batch " << s.value("batch", 0)
        << (s.value("adain", true) ? "" : ", without AdaIN") << (s.value("contrastive", true) ? "" : ", without the contrastive loss");
    } else {
      o << "stage 1 not recorded";
    }
    std::map<std::string, std::vector<std::string>> by_recipe;  // stage-2 recipe -> characters
    for (const auto& [character, meta] : b.characters) {
      const json c = json::parse(meta);
      std::ostringstream r;
      if (c.contains("training")) {
        const json& t = c["training"];
        r << t.value("steps", 0) << " steps at batch " << t.value("batch", 0) << (t.value("prior", true) ? "" : ", without the prior net")
          << (t.value("autoregressive", true) ? "" : ", without autoregression") << (t.value("paper", false) ? ", paper recipe" : "");
      } else {
        r << "not recorded";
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

}  // namespace

EvalReport evaluate(const DatasetCache& cache, Classifier& style, Classifier& content, const EvalOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  if (style.label != LabelKind::Style || content.label != LabelKind::Content) fail("evaluate: give a style and a content classifier");
  if (style.map.joints() != cache.map.joints() || style.net.window != cache.features.window)
    fail("evaluate: the classifiers were trained for another skeleton or window than the dataset cache's");
  torch::NoGradGuard ng;
  EvalReport rep;
  const int T = cache.features.window;
  // Sources: one unmirrored copy of each test-split clip of the source style.
  std::vector<int> sources;
  std::set<std::string> seen;
  for (int e = 0; e < int(cache.entries.size()); ++e) {
    const CacheEntry& en = cache.entries[e];
    if (en.mirrored || en.clip.split != Split::Test || en.clip.style != opt.source_style || en.frames.frames < T) continue;
    if (seen.insert(en.clip.path).second) sources.push_back(e);
  }
  if (sources.empty()) fail("evaluate: the cache has no test-split clips of style '" + opt.source_style + "'");
  if (int(sources.size()) > opt.max_clips) {
    std::vector<int> kept;
    for (int i = 0; i < opt.max_clips; ++i) kept.push_back(sources[size_t(i) * sources.size() / opt.max_clips]);
    sources = kept;
  }
  for (int e : sources) rep.source_clips.push_back(cache.entries[e].clip.path);
  std::map<std::string, std::string> char_style;
  for (const Character& c : cache.characters) char_style[c.name] = c.style;

  // Methods, each model's bundle read once.
  struct Run {
    std::string name, path;
    MatchMethod method;
  };
  std::vector<Run> runs;
  for (const EvalModel& m : opt.models) {
    // The ladder's order: the baseline, then the matcher.
    if (!opt.matching_rungs) {
      runs.push_back({m.name, m.path, MatchMethod::Oracle});  // read for the ladder's rungs (b) and (c) only
      break;
    }
    if (m.nearest_neighbour_row) runs.push_back({"Nearest neighbour" + (opt.models.size() > 1 ? " (" + m.name + ")" : std::string()), m.path, MatchMethod::NearestNeighbour});
    runs.push_back({m.name, m.path, MatchMethod::Ncm});
  }
  long long total_frames = 0;
  for (int e : sources) total_frames += cache.entries[e].frames.frames;
  std::map<std::string, ModelBundle> bundles;  // by path
  std::vector<std::pair<Run, const ModelBundle*>> loaded;
  for (const Run& r : runs) {
    if (!bundles.count(r.path)) bundles.emplace(r.path, readModelBundle(r.path));
    const ModelBundle& b = bundles.at(r.path);
    if (r.method != MatchMethod::NearestNeighbour) rep.model_training.push_back(trainingSummary(r.name, r.path, b));
    if (loaded.empty()) {
      try {
        const json m = json::parse(b.metadata_json);
        const json& snap = m.at("stage1").at("snapshot");
        rep.model_step = snap.at("step").get<double>();
        rep.model_hours = snap.at("hours").get<double>();
      } catch (const json::exception&) {
        // not a training snapshot
      }
    }
    loaded.emplace_back(r, &b);
  }
  // Targets: the ones asked for, else every character of the first model the cache knows; every
  // model must hold them all, so that the rows average over the same targets.
  if (!opt.characters.empty()) {
    for (const std::string& name : opt.characters) {
      if (!char_style.count(name)) fail("evaluate: character '" + name + "' is not in the dataset cache");
      if (std::find(rep.characters.begin(), rep.characters.end(), name) == rep.characters.end()) rep.characters.push_back(name);
    }
  } else if (!opt.matching_rungs) {
    for (const Character& c : cache.characters) rep.characters.push_back(c.name);
  } else if (!loaded.empty()) {
    if (loaded[0].second->characters.empty())
      fail("evaluate: model '" + loaded[0].first.name + "' (" + loaded[0].first.path +
           ") has no character; the matching rungs need one ('mocha train stage2'), or evaluate its reconstruction and oracle "
           "rungs alone (--rungs reconstruction,oracle)");
    for (const auto& [name, meta] : loaded[0].second->characters)
      if (char_style.count(name)) rep.characters.push_back(name);
  }
  if (rep.characters.empty()) fail("evaluate: no target character (the model's characters are not in the dataset cache)");
  for (const auto& [r, b] : loaded)
    for (const std::string& name : rep.characters)
      if (opt.matching_rungs && !b->characters.count(name))
        fail("evaluate: model '" + r.name + "' (" + r.path + ") has no character '" + name +
             "'; evaluate the characters every model has (--characters)");

  // The context plot's encoder and, per character, every how many real windows one is kept.
  std::unique_ptr<ContextEncoder> context;
  std::map<std::string, std::vector<torch::Tensor>> context_real;  // per character, (k, N C)
  std::map<std::string, long long> context_every, context_seen;
  if (opt.context_points > 0 && !loaded.empty()) {
    const ModelBundle& b = *loaded[0].second;
    if (b.skeleton.size() == cache.map.joints() && b.features.window == T) {
      context = std::make_unique<ContextEncoder>(b, opt.models[0].path);
      std::map<std::string, long long> windows;
      for (const CacheEntry& en : cache.entries)
        if (!en.mirrored && en.clip.split == Split::Test && en.frames.frames >= T && !en.character.empty())
          windows[en.character] += (en.frames.frames - T) / opt.window_stride + 1;
      for (const auto& [name, n] : windows) context_every[name] = std::max(1LL, (n + opt.context_points - 1) / opt.context_points);
    }
  }

  // Real test-split windows per character: the FMD references, the amplitude references and the
  // ground-truth row (each target's own clips; a clip two targets use counts for both).
  const std::set<std::string> targets(rep.characters.begin(), rep.characters.end());
  std::map<std::string, torch::Tensor> real_features;
  std::map<std::string, std::vector<int>> target_clips;  // test entries of each target, one per clip
  std::map<std::string, std::pair<double, long long>> real_spread;
  RowSums truth;
  for (int e = 0; e < int(cache.entries.size()); ++e) {
    const CacheEntry& en = cache.entries[e];
    if (en.mirrored || en.clip.split != Split::Test || en.frames.frames < T) continue;
    const Motion m = motionFromClipFrames(en.frames, cache.map.skeleton);
    auto x = windowsOf(m, cache.map, cache.features, opt.window_stride);
    auto sf = style.features(x);
    if (!en.character.empty()) {
      auto& r = real_features[en.character];
      r = r.defined() ? torch::cat({r, sf}) : sf;
      if (context) {
        std::vector<int64_t> keep;
        for (int64_t i = 0; i < x.size(0); ++i)
          if (context_seen[en.character]++ % context_every[en.character] == 0) keep.push_back(i);
        if (!keep.empty()) context_real[en.character].push_back((*context)(x.index_select(0, torch::tensor(keep))));
      }
    }
    if (!targets.count(en.character) || !seen.insert(en.clip.path + "#" + en.character).second) continue;
    target_clips[en.character].push_back(e);
    auto& spread = real_spread[en.character];
    spread.first += rotationSpread(m, T, opt.window_stride);
    ++spread.second;
    truth.add(style.model->head->forward(sf), classIndex(style, en.clip.style), content.logits(x), classIndex(content, en.clip.content), sf,
              en.character);
    const Plausibility p = plausibility(m, cache.map, opt.plausibility);
    truth.skate += p.skate_ratio;
    truth.jerk += p.jerk;
    ++truth.outputs;
  }
  // The amplitude of an output: its rotation spread over its target's real clips' mean spread.
  auto addAmplitude = [&](RowSums& s, const std::string& target, const Motion& m) {
    const auto it = real_spread.find(target);
    if (it == real_spread.end() || it->second.second == 0 || it->second.first <= 0) return;
    auto& a = s.amplitude[target];
    a.first += rotationSpread(m, T, opt.window_stride) / (it->second.first / double(it->second.second));
    ++a.second;
  };
  for (const auto& [target, clips] : target_clips)
    for (int e : clips) addAmplitude(truth, target, motionFromClipFrames(cache.entries[e].frames, cache.map.skeleton));

  auto finish = [&](const std::string& name, RowSums& s, bool with_fmd_against_real, bool plaus) {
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
      const auto counts = torch::bincount(pred, {}, int64_t(style.classes.size()));
      const int64_t mode = counts.argmax().item<int64_t>();
      TargetScore t;
      t.target = target;
      t.windows = pred.size(0);
      t.sra1 = pred.eq(labels).to(torch::kDouble).mean().item<double>();
      t.read_as = style.classes[size_t(mode)];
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
      auto it = real_features.find(target);
      if (it == real_features.end() || target.empty()) continue;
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
    rep.rows.push_back(row);
  };
  finish("Ground truth (real test windows)", truth, false, false);

  // The highlighted source window: the middle window of the first source clip; its target: the
  // first character of the first model other than the source style.
  torch::Tensor context_source, context_output;
  std::string context_target;
  int64_t context_window = 0;
  if (context && !loaded.empty()) {
    for (const std::string& name : rep.characters)
      if (name != opt.source_style && context_real.count(name)) {
        context_target = name;
        break;
      }
    const Motion src = motionFromClipFrames(cache.entries[sources[0]].frames, cache.map.skeleton);
    auto x = windowsOf(src, cache.map, cache.features, opt.window_stride);
    context_window = x.size(0) / 2;
    context_source = (*context)(x.narrow(0, context_window, 1));
  }
  // The ladder's rungs (b) and (c) on the first model: which real clip of each target plays the
  // character for each source.
  struct OracleRun {
    int source, character;  // cache entries
  };
  std::map<std::string, std::vector<OracleRun>> reconstruction, oracle;
  long long work = opt.matching_rungs ? total_frames * (long long)(rep.characters.size() * loaded.size()) : 0;
  for (const std::string& name : rep.characters) {
    const std::vector<int>& own = target_clips[name];
    const size_t n = opt.reconstruction_rung ? std::min(own.size(), size_t(opt.max_clips)) : 0;
    for (size_t i = 0; i < n; ++i) {
      const int e = own[i * own.size() / n];
      reconstruction[name].push_back({e, e});
      work += cache.entries[e].frames.frames;
    }
    for (int e : sources)
      for (int c : own)
        if (opt.oracle_rung && cache.entries[c].clip.content == cache.entries[e].clip.content) {
          oracle[name].push_back({e, c});
          work += cache.entries[e].frames.frames;
          break;
        }
  }
  ProgressBar bar("evaluate", work, opt.progress);
  // Sources are streamed at the cache's rate, whatever the model's (the characterizer adapts, as
  // for a live stream); an oracle motion is given at the model's.
  const double cache_fps = cache.features.fps;
  auto atRate = [](const Motion& m, double fps) { return std::abs(m.fps() - fps) < 1e-6 * fps ? m : resampleMotion(m, fps); };
  // One source characterized into one target: its windows classified, its plausibility and
  // amplitude measured, into `sums`.
  auto score = [&](RowSums& sums, Characterizer& ch, const Motion& src, const std::string& target, const std::string& source_content) {
    SkeletonMap out_map = cache.map;
    out_map.skeleton = ch.outputSkeleton();
    Motion out = ch.run(src, [&] { bar.add(1); });
    auto x = windowsOf(out, out_map, cache.features, opt.window_stride);
    auto sf = style.features(x);
    sums.add(style.model->head->forward(sf), classIndex(style, char_style[target]), content.logits(x), classIndex(content, source_content), sf, target);
    const Plausibility p = plausibility(out, out_map, opt.plausibility, &ch.outputSkeleton(), &src);
    sums.skate += p.skate_ratio;
    sums.jerk += p.jerk;
    sums.bone += p.bone_length_cm;
    sums.root += p.root_deviation_cm;
    ++sums.outputs;
    addAmplitude(sums, target, out);
    return x;
  };
  auto characterizerOptions = [&](const std::string& target, MatchMethod method) {
    CharacterizerOptions co;
    co.character = target;
    co.method = method;
    co.seed = opt.seed;
    co.deterministic = opt.deterministic;
    co.smoothing = opt.smoothing;
    co.stream_fps = cache_fps;
    return co;
  };
  if (!loaded.empty()) {
    const ModelBundle& first = *loaded[0].second;
    for (const auto& [rung, runs_of] : {std::make_pair(std::string("Reconstruction (the target's own clip as source and character)"), &reconstruction),
                                        std::make_pair(std::string("Oracle (a real same-content clip of the target as the character)"), &oracle)}) {
      if (runs_of->empty()) continue;
      RowSums sums;
      for (const auto& [target, list] : *runs_of)
        for (const OracleRun& o : list) {
          CharacterizerOptions co = characterizerOptions(target, MatchMethod::Oracle);
          co.oracle = std::make_shared<const Motion>(atRate(motionFromClipFrames(cache.entries[o.character].frames, cache.map.skeleton), first.features.fps));
          Characterizer ch(first, co);
          const CacheEntry& src = cache.entries[o.source];
          score(sums, ch, motionFromClipFrames(src.frames, cache.map.skeleton), target, src.clip.content);
        }
      finish(rung, sums, true, true);
    }
  }
  for (auto& [r, bundle] : loaded) {
    if (!opt.matching_rungs) break;
    const bool first_ncm = r.method == MatchMethod::Ncm && r.path == opt.models[0].path;  // MOCHA: its output in the plot
    RowSums sums;
    for (const std::string& name : rep.characters) {
      CharacterizerOptions co = characterizerOptions(name, r.method);
      if (r.method == MatchMethod::NearestNeighbour && opt.nn_training_set) {
        for (const CacheEntry& en : cache.entries)
          if (!en.mirrored && en.clip.split == Split::Train && en.character == name)
            co.database.push_back(std::make_shared<const Motion>(atRate(motionFromClipFrames(en.frames, cache.map.skeleton), bundle->features.fps)));
        if (co.database.empty()) fail("evaluate: the cache has no training clips of '" + name + "' for the nearest-neighbour baseline's database");
        co.database_stride = opt.nn_database_stride;
      }
      Characterizer ch(*bundle, co);
      for (int e : sources) {
        const CacheEntry& en = cache.entries[e];
        const auto x = score(sums, ch, motionFromClipFrames(en.frames, cache.map.skeleton), name, en.clip.content);
        if (first_ncm && !context_output.defined() && name == context_target && e == sources[0] && context_window < x.size(0))
          context_output = (*context)(x.narrow(0, context_window, 1));
      }
    }
    finish(r.name, sums, true, true);
  }
  bar.finish();

  if (context && !context_real.empty()) {
    ContextPlot& plot = rep.context;
    std::vector<torch::Tensor> rows;
    for (auto& [name, parts] : context_real) {
      auto all = torch::cat(parts);
      for (int64_t i = 0; i < all.size(0); ++i) plot.group.push_back(int(plot.groups.size()));
      plot.groups.push_back(name);
      rows.push_back(all);
    }
    if (context_source.defined() && context_output.defined()) {
      // The match: the target character's real window nearest to the source window in context space.
      auto target = torch::cat(context_real[context_target]);
      const int64_t nearest = (target - context_source).pow(2).sum(1).argmin().item<int64_t>();
      int64_t offset = 0;
      for (auto& [name, parts] : context_real) {
        if (name == context_target) break;
        for (auto& p : parts) offset += p.size(0);
      }
      const int n = int(plot.group.size());
      plot.highlights = {{n, "source (" + opt.source_style + ")"}, {int(offset + nearest), "matched (" + context_target + ")"},
                         {n + 1, "output (" + context_target + ")"}};
      plot.group.push_back(int(std::find(plot.groups.begin(), plot.groups.end(), opt.source_style) - plot.groups.begin()));
      plot.group.push_back(int(std::find(plot.groups.begin(), plot.groups.end(), context_target) - plot.groups.begin()));
      rows.push_back(context_source);
      rows.push_back(context_output);
    }
    auto all = torch::cat(rows).contiguous();
    if (all.size(0) >= 4) {
      const std::vector<float> points = toVector(all);
      plot.xy = tsne(points, int(all.size(1)));
    } else {
      rep.context = ContextPlot();
    }
  }
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return rep;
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
  md << "\nProtocol: sources are " << rep.source_clips.size() << " `" << opt.source_style
     << "`-style test-split takes (unmirrored); targets: " << (opt.characters.empty() ? "every character of the model" : "the characters named")
     << " (" << rep.characters.size() << ":" << [&] {
          std::string l;
          for (const auto& c : rep.characters) l += " " + c;
          return l;
        }() << ", the same for every row); windows every " << opt.window_stride << " frames"
     << (opt.smoothing.halflife > 0 ? "; output smoothing half-life " + num(opt.smoothing.halflife, 3) + " s" : "; no output smoothing")
     << (opt.deterministic ? "; the matcher decodes its prior's mean" : "; the matcher samples its prior (seed " + std::to_string(opt.seed) + ")") << ". SRA: style classifier against the target's style; CRA: content classifier "
     << "against the source's content; FMD: Frechet distance of the style classifier's features to the target character's real "
     << "test-split windows, averaged over targets. Skate: share of frames with a toe below " << num(100 * opt.plausibility.contact_height, 0)
     << " cm (above the clip's lowest) moving faster than " << num(opt.plausibility.skate_speed, 2) << " m/s. Amplitude: the output's "
     << "mean per-joint RMS rotation about each window's mean over that of the target's real test clips (1.00 = as lively as the target).\n\n"
     << "The ladder (where the style is lost): Ground truth = the targets' real test clips; Reconstruction = each target's own test "
     << "clips (at most " << opt.max_clips << ") through the stage-1 networks with themselves as the character, the decoder's ceiling; "
     << "Oracle = every source into every target with a real test clip of the target of the same content as the character, "
     << "the characterizer's ceiling without matching; then the nearest-neighbour baseline (searching "
     << (opt.nn_training_set ? "each target's whole training split, windows every " + std::to_string(opt.nn_database_stride) + " frames, as the paper's"
                             : std::string("the bundle's database of each target, as `mocha characterize --method nn`"))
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
