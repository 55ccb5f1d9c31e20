#include "mocha/train/stage2.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/data/progress.h"
#include "mocha/format/container.h"
#include "mocha/nn/serialize.h"

namespace mocha::train {

using torch::indexing::Slice;
using json = nlohmann::json;

namespace {

// Encoded feature set file: a container (format/container.h), JSON header {"windows": M}, body M x N x C floats.
const char kFeatureMagic[8] = {'M', 'O', 'C', 'H', 'A', 'F', 'T', 'S'};
constexpr uint32_t kFeatureVersion = 1;

// Sums of f(z) (or of z) over a set, in chunks.
FeatureSums setSums(const torch::Tensor& z, nn::Generator& g, bool context) {
  torch::NoGradGuard ng;
  FeatureSums s{torch::zeros(z.sizes().slice(1), torch::kFloat64), torch::zeros(z.sizes().slice(1), torch::kFloat64), double(z.size(0))};
  for (int64_t i = 0; i < z.size(0); i += 1024) {
    auto part = z.index({Slice(i, std::min(z.size(0), i + 1024))});
    if (context) part = g->context(part);
    auto d = part.to(torch::kFloat64);
    s.sum += d.sum(0);
    s.sq += d.pow(2).sum(0);
  }
  return s;
}

// Mean and unbiased std (+ 1e-5) from sums.
void meanStd(const FeatureSums& s, torch::Tensor& mean, torch::Tensor& std) {
  auto m = s.sum / s.n;
  mean = m.to(torch::kFloat32);
  std = ((s.sq / s.n - m.pow(2)).clamp_min(0) * (s.n / std::max(1.0, s.n - 1))).sqrt().to(torch::kFloat32) + 1e-5f;
}

}  // namespace

namespace {

// One window: the cache entry and the frame it ends at.
struct WindowRef {
  int entry, end;
};
// A cache entry and the set it feeds.
struct Pick {
  int entry;
  FeatureSet* set;
};

// The cache's character `name`; the cache and the stage-1 model must describe the same joints and
// features.
const Character& checkStage2Inputs(const DatasetCache& cache, const ModelBundle& b, const Stage2Options& opt) {
  const Character* def = nullptr;
  for (const Character& c : cache.characters)
    if (c.name == opt.character) def = &c;
  if (!def) {
    std::string names;
    for (const Character& c : cache.characters) names += (names.empty() ? "" : ", ") + c.name;
    fail("stage 2: the dataset cache has no character '" + opt.character + "' (it has: " + names + ")");
  }
  if (cache.map.profile.name != b.profile.name || cache.map.joints() != b.skeleton.size())
    fail("stage 2: the dataset cache uses profile '" + cache.map.profile.name + "', the stage-1 model '" + b.profile.name + "'");
  if (cache.features.window != b.features.window || std::abs(cache.features.fps - b.features.fps) > 1e-9 ||
      cache.features.reference.mode != b.features.reference.mode)
    fail("stage 2: the dataset cache's features (window, frame rate, reference frame) differ from the stage-1 model's");
  if (opt.rollout < 2) fail("stage 2: --rollout must be at least 2");
  return *def;
}

// Sequences: `rollout` consecutive full windows, starts every `sequence_stride` frames, per set;
// the sets' actions; validation thinned to an evenly spread subset of the test-split sequences.
std::map<FeatureSet*, std::vector<WindowRef>> planSequences(const DatasetCache& cache, const std::vector<Pick>& picks,
                                                            const std::map<std::string, int>& action_index, int T,
                                                            const Stage2Options& opt, FeatureSet& validation) {
  const int R = opt.rollout;
  std::map<FeatureSet*, std::vector<WindowRef>> refs;
  for (const Pick& p : picks) {
    const CacheEntry& en = cache.entries[p.entry];
    const int frames = en.frames.frames;
    for (int first = T - 1; first + R - 1 <= frames - 1; first += std::max(1, opt.sequence_stride)) {
      p.set->seq_start.push_back(int(refs[p.set].size()));
      for (int k = 0; k < R; ++k) {
        refs[p.set].push_back({p.entry, first + k});
        p.set->action.push_back(action_index.at(en.clip.content));
      }
    }
  }
  if (int(validation.sequences()) > opt.validation_sequences) {
    std::vector<WindowRef> kept;
    std::vector<int> starts, act;
    for (int i = 0; i < opt.validation_sequences; ++i) {
      const int s = validation.seq_start[size_t(i) * validation.sequences() / opt.validation_sequences];
      starts.push_back(int(kept.size()));
      for (int k = 0; k < R; ++k) {
        kept.push_back(refs[&validation][s + k]);
        act.push_back(validation.action[s + k]);
      }
    }
    refs[&validation] = kept;
    validation.seq_start = starts;
    validation.action = act;
  }
  return refs;
}

// Where a set's encoded windows are kept between runs: a file named by everything that decides
// them (the generator's weights and options, the statistics, the features, the windows).
std::string featureCachePath(const ModelBundle& b, const DatasetCache& cache, const std::vector<WindowRef>& refs, const std::string& name,
                             const Stage2Options& opt) {
  const auto& gw = b.sections.at("generator");
  std::ostringstream model;  // in hexadecimal, the windows below in decimal (as files already made are named)
  model << std::hex << fnv1a(gw.data(), gw.size()) << b.generator_json << fnv1a(b.stats.x_mean.data(), b.stats.x_mean.size() * 4)
        << fnv1a(b.stats.x_std.data(), b.stats.x_std.size() * 4) << b.features.window << ' ' << b.features.fps << ' '
        << int(b.features.reference.mode);
  std::ostringstream k;
  k << model.str();
  for (const WindowRef& r : refs) {
    const CacheEntry& en = cache.entries[r.entry];
    k << '|' << en.clip.path << ' ' << en.character << ' ' << en.frames.frames << ' ' << r.end;
  }
  const std::string text = k.str();
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", (unsigned long long)fnv1a(text.data(), text.size()));
  return opt.feature_cache_dir + "/encoded-" + name + "-" + hex + ".mft";
}

// A set's windows through the frozen generator's encoder, or read back from `cached`; written
// there when it is named and missing.
void encodeSet(FeatureSet& set, const std::vector<WindowRef>& refs, const DatasetCache& cache, const ModelBundle& b, nn::Generator& g,
               const std::string& cached, const Stage2Options& opt, ProgressBar& bar) {
  const int T = b.features.window, J = b.skeleton.size();
  const int64_t N = g->options.tokens(), C = g->options.channels;
  set.rollout = opt.rollout;
  if (!cached.empty() && std::filesystem::exists(cached)) {
    const Container c = readContainer(cached, kFeatureMagic, kFeatureVersion, "encoded feature set");
    if (c.body.size() != size_t(refs.size()) * N * C * sizeof(float)) fail(cached + ": the encoded feature set has the wrong size (delete it)");
    set.z = torch::empty({int64_t(refs.size()), N, C});
    std::memcpy(set.z.data_ptr<float>(), c.body.data(), c.body.size());
    return;
  }
  const auto x_mean = nn::jointStats(b.stats.x_mean, J), x_std = nn::jointStats(b.stats.x_std, J);
  WindowFeatures w;
  const size_t n = size_t(T) * J * kJointChannels;
  set.z = torch::empty({int64_t(refs.size()), N, C});
  for (size_t i = 0; i < refs.size(); i += size_t(opt.encode_batch)) {
    const size_t m = std::min(refs.size() - i, size_t(opt.encode_batch));
    auto x = torch::empty({int64_t(m), T, J, kJointChannels});
    for (size_t k = 0; k < m; ++k) {
      computeWindow(cache.entries[refs[i + k].entry].frames, refs[i + k].end, T, w);
      std::memcpy(x[int64_t(k)].data_ptr<float>(), w.X.data(), n * sizeof(float));
    }
    set.z.index_put_({Slice(int64_t(i), int64_t(i + m))}, g->encode((x - x_mean) / x_std).to(torch::kCPU));
    bar.add((long long)m);
  }
  if (!cached.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(opt.feature_cache_dir, ec);
    const auto z = set.z.contiguous();
    writeContainer(cached, kFeatureMagic, kFeatureVersion, "{\"windows\": " + std::to_string(refs.size()) + "}",
                   std::string(reinterpret_cast<const char*>(z.data_ptr<float>()), z.numel() * sizeof(float)));
  }
}

// The character's skeleton: the bone lengths of its (proportion-changed) clips, the hips at their
// mean height.
Skeleton characterSkeleton(const DatasetCache& cache, const std::vector<Pick>& picks, const FeatureSet* character) {
  Skeleton sk = cache.map.skeleton;
  const int J = sk.size();
  std::vector<Vec3> sum(static_cast<size_t>(J));
  double hips_y = 0;
  long long hips_n = 0;
  int count = 0;
  for (const Pick& p : picks) {
    if (p.set != character) continue;
    const ClipFrames& f = cache.entries[p.entry].frames;
    for (int j = 1; j < J; ++j) sum[j] = sum[j] + Vec3(f.pos[f.at(0, j + 1)]);
    for (int fr = 0; fr < f.frames; ++fr, ++hips_n) hips_y += f.pos[f.at(fr, 1)].y;
    ++count;
  }
  for (int j = 1; j < J; ++j) sk.offsets[j] = sum[j] * (1.0 / count);
  sk.offsets[0] = Vec3{0, hips_y / double(std::max(1LL, hips_n)), 0};
  return sk;
}

}  // namespace

Stage2Data::Stage2Data(const DatasetCache& cache, const ModelBundle& b, nn::Generator& g, const Stage2Options& opt,
                       const Stage2Data* shared) {
  if (shared && (shared->source_style != opt.source_style || shared->source.rollout != opt.rollout)) shared = nullptr;
  source_style = opt.source_style;
  character_def = &checkStage2Inputs(cache, b, opt);
  const int T = b.features.window, R = opt.rollout;

  // Entries of each set (one unmirrored copy of each source clip; none of a proportion-changed
  // character's), and the actions (content labels).
  std::map<std::string, int> action_index;
  std::set<std::string> proportioned;
  for (const Character& c : cache.characters)
    if (c.hasProportions()) proportioned.insert(c.name);
  std::vector<Pick> picks;
  std::set<std::string> source_clips;
  for (int e = 0; e < int(cache.entries.size()); ++e) {
    const CacheEntry& en = cache.entries[e];
    if (en.mirrored) continue;
    if (en.character == opt.character && en.clip.split == Split::Train) picks.push_back({e, &character});
    if (!shared && en.clip.style == opt.source_style && !proportioned.count(en.character) && source_clips.insert(en.clip.path).second)
      picks.push_back({e, en.clip.split == Split::Train ? &source : &validation});
    if (!action_index.count(en.clip.content)) action_index.emplace(en.clip.content, 0);
  }
  for (auto& [name, index] : action_index) {
    index = int(actions.size());
    actions.push_back(name);
  }
  std::map<FeatureSet*, std::vector<WindowRef>> refs = planSequences(cache, picks, action_index, T, opt, validation);
  if (shared) {
    source = shared->source;
    validation = shared->validation;
  }
  if (character.sequences() == 0) fail("stage 2: character '" + opt.character + "' has no training clips of " + std::to_string(T + R - 1) + " frames or more");
  if (source.sequences() == 0) fail("stage 2: no training clips of style '" + opt.source_style + "' (the source motions); see --source-style");

  // Encode every window with the frozen generator, or read the set back from the feature cache.
  std::vector<FeatureSet*> to_encode = {&source, &character, &validation};
  if (shared) to_encode = {&character};
  std::map<FeatureSet*, std::string> cached;
  if (!opt.feature_cache_dir.empty())
    for (FeatureSet* set : to_encode) {
      const std::string name = set == &character ? "character-" + opt.character : set == &source ? "source-" + opt.source_style : "validation-" + opt.source_style;
      cached[set] = featureCachePath(b, cache, refs[set], name, opt);
    }
  long long total = 0;
  for (FeatureSet* set : to_encode)
    if (!(cached.count(set) && std::filesystem::exists(cached[set]))) total += (long long)refs[set].size();
  ProgressBar bar("encode", total, opt.progress && total > 0);
  torch::NoGradGuard ng;
  g->eval();
  for (FeatureSet* set : to_encode) encodeSet(*set, refs[set], cache, b, g, cached.count(set) ? cached[set] : "", opt, bar);
  bar.finish();

  // Statistics.
  norm.weight = nn::temporalWeight(g->options.tokens(), 6, opt.temporal_weight_max);
  src_cnt_sums_ = shared ? shared->src_cnt_sums_ : setSums(source.z, g, true);
  meanStd(src_cnt_sums_, norm.src_cnt_mean, norm.src_cnt_std);
  meanStd(setSums(character.z, g, false), norm.z_mean, norm.z_std);
  const FeatureSums cha_cnt = setSums(character.z, g, true);
  meanStd({src_cnt_sums_.sum + cha_cnt.sum, src_cnt_sums_.sq + cha_cnt.sq, src_cnt_sums_.n + cha_cnt.n}, norm.search_mean, norm.search_std);
  character_skeleton = characterSkeleton(cache, picks, &character);
}

Stage2Task::Stage2Task(const Stage2Data& data, nn::Generator& generator, const Stage2Options& opt, int64_t total_steps)
    : data_(data), generator_(generator), opt_(opt) {
  nn::NcmOptions o = nn::NcmOptions::forGenerator(generator->options);
  o.prior = opt.prior;
  o.autoregressive = opt.autoregressive;
  ncm_ = nn::NeuralContextMatcher(o);
  ema_ = nn::NeuralContextMatcher(o);
  iterations_ = std::max<int64_t>(1, total_steps / (opt.rollout - 1));
  norm_ = data.norm;
  torch::NoGradGuard ng;
  std::vector<int64_t> firsts;
  for (int s : data.character.seq_start) firsts.push_back(s);
  auto first_z = data.character.z.index_select(0, torch::tensor(firsts));
  char_keys_ = norm_.normSearch(generator_->context(first_z)).reshape({int64_t(firsts.size()), -1});
  src_by_action_.resize(data.actions.size());
  char_by_action_.resize(data.actions.size());
  for (size_t s = 0; s < data.source.sequences(); ++s) src_by_action_[data.source.action[data.source.seq_start[s]]].push_back(int(s));
  for (size_t s = 0; s < data.character.sequences(); ++s)
    char_by_action_[data.character.action[data.character.seq_start[s]]].push_back(int(s));
  for (size_t a = 0; a < data.actions.size(); ++a)
    if (!src_by_action_[a].empty() && !char_by_action_[a].empty()) usable_actions_.push_back(int(a));
  if (usable_actions_.empty()) fail("stage 2: the source motions and character '" + opt.character + "' share no action label");
}

void Stage2Task::initFrom(const nn::CharacterModel& trained, const std::string& what) {
  if (!trained.ncm) fail(what + ": the character has no matcher");
  if (trained.ncm_options.toJson() != ncm_->options.toJson())
    fail(what + ": its matcher's configuration differs from this run's (" + trained.ncm_options.toJson() + " against " +
         ncm_->options.toJson() + ")");
  torch::NoGradGuard ng;
  auto src = trained.ncm->named_parameters();
  for (auto& kv : ncm_->named_parameters()) {
    const torch::Tensor* from = src.find(kv.key());
    if (!from || !from->sizes().equals(kv.value().sizes())) fail(what + ": its matcher has no tensor " + kv.key() + " of this shape");
    kv.value().copy_(from->to(kv.value().dtype()));
  }
  init_ = what;
}

void Stage2Task::to(const torch::Device& device) {
  device_ = device;
  ncm_->to(device);
  ema_->to(device);
  generator_->to(device);
  norm_ = data_.norm.to(device);
  char_keys_ = char_keys_.to(device);
}

double Stage2Task::studentProbability(int64_t it) const {
  const double teacher = opt_.teacher_fraction * double(iterations_), ramp = opt_.ramp_fraction * double(iterations_);
  if (double(it) < teacher) return 0.0;
  if (ramp <= 0 || double(it) >= teacher + ramp) return 1.0;
  return (double(it) - teacher) / ramp;
}

double Stage2Task::klWeight(int64_t it) const {
  const double warm = opt_.kl_warmup * double(iterations_);
  return warm <= 0 ? 1.0 : std::min(1.0, double(it) / warm);
}

torch::Tensor Stage2Task::dropoutCondition(const torch::Tensor& z) const {
  if (opt_.condition_dropout <= 0) return z;
  return torch::nn::functional::dropout(z, torch::nn::functional::DropoutFuncOptions().p(opt_.condition_dropout).training(true));
}

void Stage2Task::drawBatch(std::mt19937_64& rng) {
  torch::NoGradGuard ng;
  const int B = opt_.batch, R = opt_.rollout;
  const int a = usable_actions_[std::uniform_int_distribution<size_t>(0, usable_actions_.size() - 1)(rng)];
  const auto& pool = src_by_action_[a];
  // Every rank draws the global batch (B per rank) and keeps its slice.
  const int ranks = group_ ? group_->size() : 1, rank = group_ ? group_->rank() : 0;
  std::vector<int64_t> idx;
  for (int b = 0; b < B * ranks; ++b) {
    const int s = pool[std::uniform_int_distribution<size_t>(0, pool.size() - 1)(rng)];
    if (b / B != rank) continue;
    for (int k = 0; k < R; ++k) idx.push_back(data_.source.seq_start[s] + k);
  }
  const int64_t N = generator_->options.tokens(), C = generator_->options.channels;
  auto z_src = data_.source.z.index_select(0, torch::tensor(idx)).to(device_);
  auto cnt = generator_->context(z_src).view({B, R, N, C});
  auto c_hat = cnt;
  if (opt_.context_noise > 0) {
    auto u = torch::rand({B, 1, 1, 1}, cnt.options());
    c_hat = cnt + opt_.context_noise * (norm_.search_std / norm_.weight + 1.0) * u * torch::randn_like(cnt);
  }
  c_hat_s_ = norm_.normSearch(c_hat);
  src_cn_ = norm_.normSource(c_hat);
  // Nearest character sequence of the same action by the first step's context.
  const auto& cpool = char_by_action_[a];
  std::vector<int64_t> cp(cpool.begin(), cpool.end());
  auto ci = torch::tensor(cp).to(device_);
  auto best = nn::nearestRows(char_keys_.index_select(0, ci), c_hat_s_.select(1, 0).reshape({B, -1})).to(torch::kCPU);
  std::vector<int64_t> cidx;
  for (int b = 0; b < B; ++b) {
    const int s = cpool[size_t(best[b].item<int64_t>())];
    for (int k = 0; k < R; ++k) cidx.push_back(data_.character.seq_start[s] + k);
  }
  auto z_cha = data_.character.z.index_select(0, torch::tensor(cidx)).to(device_);
  c_gt_s_ = norm_.normSearch(generator_->context(z_cha)).view({B, R, N, C});
  z_gt_ = norm_.normZ(z_cha).view({B, R, N, C});
  prev_ = dropoutCondition(z_gt_.select(1, 0));
}

std::map<std::string, torch::Tensor> Stage2Task::step(std::mt19937_64& rng, int64_t step) {
  const int R = opt_.rollout;
  const int64_t it = step / (R - 1);
  const int k = int(step % (R - 1)) + 1;
  if (k == 1 || !z_gt_.defined()) drawBatch(rng);
  auto c = opt_.autoregressive ? torch::cat({src_cn_.select(1, k), prev_}, 1) : src_cn_.select(1, k);
  auto target = z_gt_.select(1, k);
  auto [pr_mu, pr_lv] = ncm_->prior(c);
  auto [po_mu, po_lv] = ncm_->posterior(c, target);
  auto& mu = opt_.decode_posterior ? po_mu : pr_mu;
  auto& lv = opt_.decode_posterior ? po_lv : pr_lv;
  auto s = mu + (0.5 * lv).exp() * torch::randn_like(mu);
  auto out = ncm_->decode(s, c);
  auto l_z = (out - target).abs().mean();
  auto l_kl = nn::gaussianKl(po_mu, po_lv, pr_mu, pr_lv).clamp_min(0).mean();
  auto total = l_z + klWeight(it) * opt_.lambda_kl * l_kl;
  std::map<std::string, torch::Tensor> losses;
  if (opt_.lambda_dist > 0) {
    auto c_pred = norm_.normSearch(context(norm_.denormZ(out)));
    auto ref = c_hat_s_.select(1, k);
    auto d_pred = (c_pred - ref).norm(2, -1), d_gt = (c_gt_s_.select(1, k) - ref).norm(2, -1);
    auto l_dist = (d_pred - d_gt).abs().mean();
    total = total + opt_.lambda_dist * l_dist;
    losses["dist"] = l_dist.detach();
  }
  losses["zval"] = l_z.detach();
  losses["kl"] = l_kl.detach();
  losses["total"] = total;
  // The next condition: own prediction (student) or the target (teacher).
  const bool student = std::uniform_real_distribution<double>(0, 1)(rng) < studentProbability(it);
  {
    torch::NoGradGuard ng;
    prev_ = dropoutCondition(student ? out.detach() : target);
  }
  return losses;
}

std::map<std::string, double> Stage2Task::validate() {
  torch::NoGradGuard ng;
  ema_->eval();
  const FeatureSet& v = data_.validation;
  std::map<std::string, double> out;
  if (v.sequences() == 0) return out;
  const int R = opt_.rollout;
  const int64_t S = int64_t(v.sequences()), N = generator_->options.tokens(), C = generator_->options.channels;
  auto z = v.z.to(device_).view({S, R, N, C});
  auto cnt = generator_->context(z.view({S * R, N, C})).view({S, R, N, C});
  auto cs = norm_.normSearch(cnt);
  auto cn = norm_.normSource(cnt);
  // Nearest-neighbour targets (same action, first step) and per-frame nearest features.
  std::vector<int64_t> tgt;
  for (int64_t s = 0; s < S; ++s) {
    // Among the same action's sequences; all of them when the character lacks the action.
    const auto& cpool = char_by_action_[v.action[v.seq_start[s]]];
    auto q = cs[s][0].reshape({1, -1});
    int best;
    if (!cpool.empty()) {
      std::vector<int64_t> cp(cpool.begin(), cpool.end());
      best = cpool[size_t(nn::nearestRows(char_keys_.index_select(0, torch::tensor(cp).to(device_)), q)[0].item<int64_t>())];
    } else {
      best = int(nn::nearestRows(char_keys_, q)[0].item<int64_t>());
    }
    for (int k = 0; k < R; ++k) tgt.push_back(data_.character.seq_start[best] + k);
  }
  auto z_gt = norm_.normZ(data_.character.z.index_select(0, torch::tensor(tgt)).to(device_)).view({S, R, N, C});
  auto prev = z_gt.select(1, 0);
  double l1 = 0, dist = 0, nn_dist = 0;
  for (int k = 1; k < R; ++k) {
    auto c = opt_.autoregressive ? torch::cat({cn.select(1, k), prev}, 1) : cn.select(1, k);
    auto pred = ema_->sample(c, true);
    l1 += (pred - z_gt.select(1, k)).abs().mean().item<double>();
    auto c_pred = norm_.normSearch(context(norm_.denormZ(pred)));
    dist += (c_pred - cs.select(1, k)).norm(2, -1).mean().item<double>();
    auto nn_c = char_keys_.index_select(0, nn::nearestRows(char_keys_, cs.select(1, k).reshape({S, -1}))).view({S, N, C});
    nn_dist += (nn_c - cs.select(1, k)).norm(2, -1).mean().item<double>();
    prev = pred;
  }
  out["rollout_l1"] = l1 / (R - 1);
  out["context_distance"] = dist / (R - 1);
  out["nn_context_distance"] = nn_dist / (R - 1);
  return out;
}

std::string Stage2Task::fingerprint() const {
  std::ostringstream f;
  f << identity() << " batch " << opt_.batch << " rollout " << opt_.rollout << " stride " << opt_.sequence_stride << " noise "
    << opt_.context_noise << " dropout " << opt_.condition_dropout << " kl " << opt_.lambda_kl << ' ' << opt_.kl_warmup << " dist "
    << opt_.lambda_dist << " teacher " << opt_.teacher_fraction << ' ' << opt_.ramp_fraction << " prior " << opt_.prior << " ar "
    << opt_.autoregressive << " posterior " << opt_.decode_posterior << " data: " << data_.source.sequences() << " source, "
    << data_.character.sequences() << " character, " << data_.validation.sequences() << " validation sequences";
  if (!init_.empty()) f << "; from " << init_;
  return f.str();
}

// The rollout in progress, of the global batch: with several ranks each one's slice gathered.
void Stage2Task::saveState(torch::serialize::OutputArchive& ar) {
  const bool have = z_gt_.defined();
  ar.write("have_rollout", torch::tensor(int64_t(have)));
  if (!have) return;
  auto whole = [&](const torch::Tensor& t) { return group_ ? group_->allGather(t.cpu(), "saving the rollout in progress") : t.cpu(); };
  ar.write("src_cn", whole(src_cn_));
  ar.write("z_gt", whole(z_gt_));
  ar.write("c_hat_s", whole(c_hat_s_));
  ar.write("c_gt_s", whole(c_gt_s_));
  ar.write("prev", whole(prev_));
}

void Stage2Task::loadState(torch::serialize::InputArchive& ar) {
  torch::Tensor have;
  ar.read("have_rollout", have);
  if (have.item<int64_t>() == 0) return;
  const int ranks = group_ ? group_->size() : 1, rank = group_ ? group_->rank() : 0;
  for (auto [name, t] : std::vector<std::pair<const char*, torch::Tensor*>>{
           {"src_cn", &src_cn_}, {"z_gt", &z_gt_}, {"c_hat_s", &c_hat_s_}, {"c_gt_s", &c_gt_s_}, {"prev", &prev_}}) {
    ar.read(name, *t);
    *t = t->to(device_);
  }
  // This rank's slice; a global batch of another size (other --batch or ranks) is dropped, and
  // the next step draws a new one.
  if (z_gt_.size(0) != int64_t(opt_.batch) * ranks) {
    for (torch::Tensor* t : {&src_cn_, &z_gt_, &c_hat_s_, &c_gt_s_, &prev_}) *t = torch::Tensor();
    return;
  }
  for (torch::Tensor* t : {&src_cn_, &z_gt_, &c_hat_s_, &c_gt_s_, &prev_}) *t = t->narrow(0, int64_t(rank) * opt_.batch, opt_.batch).contiguous();
}

nn::CharacterModel makeCharacterModel(Stage2Task& task, const Stage2Data& data, const Stage2Options& opt, const std::string& training_json) {
  nn::CharacterModel m;
  m.name = opt.character;
  m.description = data.character_def->description;
  m.ncm_options = task.ema()->options;
  task.ema()->to(torch::kCPU);
  m.ncm = task.ema();
  m.temporal_weight_max = opt.temporal_weight_max;
  m.norm = data.norm;
  // The database: evenly spread character features.
  const int64_t M = data.character.z.size(0), K = std::min<int64_t>(M, std::max(1, opt.database_windows));
  std::vector<int64_t> idx, act;
  for (int64_t i = 0; i < K; ++i) {
    idx.push_back(i * M / K);
    act.push_back(data.character.action[size_t(i * M / K)]);
  }
  m.database_z = data.character.z.index_select(0, torch::tensor(idx)).clone();
  m.database_action = torch::tensor(act);
  m.skeleton = data.character_skeleton;
  const Character& c = *data.character_def;
  json meta = {{"clips", {{"dataset", c.dataset}, {"style", c.style}, {"contents", c.contents}}},
               {"proportions", {{"global", c.global_scale}, {"joints", c.joint_scale}}},
               {"actions", data.actions},
               {"source_style", opt.source_style},
               {"training", json::parse(training_json)}};
  m.metadata_json = meta.dump();
  return m;
}

void addCharacterToBundle(const std::string& path, const ModelBundle& stage1, nn::CharacterModel& character) {
  addCharacterToBundle(path, stage1, character.name, character.headerJson(), character.sectionBytes());
}

void addCharacterToBundle(const std::string& path, const ModelBundle& stage1, const std::string& name, const std::string& header_json,
                          const std::string& section) {
  ModelBundle b;
  if (std::filesystem::exists(path)) {
    b = readModelBundle(path);
    if (b.sections.at("generator") != stage1.sections.at("generator") || b.generator_json != stage1.generator_json)
      fail(path + ": this bundle holds another stage-1 model; its characters cannot be mixed with this one");
  } else {
    b = stage1;
  }
  b.sections["character/" + name] = section;
  b.characters[name] = header_json;
  writeModelBundle(path, b);
}

}  // namespace mocha::train
