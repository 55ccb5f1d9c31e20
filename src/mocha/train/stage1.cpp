#include "mocha/train/stage1.h"

#include <map>
#include <sstream>

#include "mocha/core/error.h"
#include "mocha/format/network_motion.h"
#include "mocha/nn/serialize.h"
#include "mocha/train/autocast.h"

namespace mocha::train {

using torch::indexing::Slice;

Stage1Data::Stage1Data(const DatasetCache& cache, const Stage1Options& opt) : cache_(&cache), opt_(opt) {
  const int T = opt.generator.window;
  if (T != cache.features.window)
    fail("stage 1: the model's window (" + std::to_string(T) + " frames) differs from the dataset cache's (" +
         std::to_string(cache.features.window) + "); rebuild the cache with --window " + std::to_string(T));
  const int J = cache.map.joints();
  x_mean = nn::jointStats(cache.stats.x_mean, J);
  x_std = nn::jointStats(cache.stats.x_std, J);
  y_mean = nn::jointStats(cache.stats.y_mean, J);
  y_std = nn::jointStats(cache.stats.y_std, J);
  parents25.push_back(-1);
  for (int p : cache.map.skeleton.parents) parents25.push_back(p + 1);
  std::map<std::string, int> char_index;
  for (int e = 0; e < int(cache.entries.size()); ++e) {
    const CacheEntry& entry = cache.entries[e];
    const auto starts = windowStarts(entry.frames.frames, T, opt.window_stride);
    if (entry.clip.split == Split::Train) {
      auto [it, fresh] = char_index.emplace(entry.character, int(by_character_.size()));
      if (fresh) by_character_.emplace_back();
      for (int s : starts) {
        by_character_[it->second].push_back(int(train_.size()));
        by_character_content_[{it->second, entry.clip.content}].push_back(int(train_.size()));
        character_of_.push_back(it->second);
        train_.push_back({e, s + T - 1});
      }
    } else if (!entry.mirrored) {
      for (int s : starts) validation_.push_back({e, s + T - 1});
    }
  }
  character_index_ = char_index;
  if (train_.empty()) fail("stage 1: the dataset cache has no training windows of " + std::to_string(T) + " frames");
  if (opt.sampling != PairSampling::Independent && by_character_.size() < 2)
    fail("stage 1: source and character windows must come from different characters, but the cache has only one; "
         "use --pairs independent or add characters");
  // Validation: an evenly spread, fixed subset.
  if (int(validation_.size()) > opt.validation_windows) {
    std::vector<WindowRef> v;
    for (int i = 0; i < opt.validation_windows; ++i) v.push_back(validation_[size_t(i) * validation_.size() / opt.validation_windows]);
    validation_ = v;
  }
}

void Stage1Data::samplePairs(std::mt19937_64& rng, int batch, std::vector<WindowRef>& src, std::vector<WindowRef>& cha) const {
  src.clear();
  cha.clear();
  std::uniform_int_distribution<size_t> any(0, train_.size() - 1);
  for (int b = 0; b < batch; ++b) {
    const WindowRef& s = train_[any(rng)];
    src.push_back(s);
    if (opt_.sampling == PairSampling::Independent) {
      cha.push_back(train_[any(rng)]);
      continue;
    }
    // A different character: pick among the others uniformly, then a window of it.
    const int own_index = character_of_[size_t(&s - train_.data())];
    const std::vector<int>* pool = nullptr;
    if (opt_.sampling == PairSampling::SameContent) {
      // Among the other characters that have windows of this content.
      const std::string& content = cache_->entries[s.entry].clip.content;
      std::vector<const std::vector<int>*> pools;
      for (int c = 0; c < int(by_character_.size()); ++c) {
        if (c == own_index) continue;
        auto it = by_character_content_.find({c, content});
        if (it != by_character_content_.end()) pools.push_back(&it->second);
      }
      if (!pools.empty()) pool = pools[std::uniform_int_distribution<size_t>(0, pools.size() - 1)(rng)];
    }
    if (!pool) {
      std::uniform_int_distribution<int> other(0, int(by_character_.size()) - 2);
      int c = other(rng);
      if (c >= own_index) ++c;
      pool = &by_character_[c];
    }
    std::uniform_int_distribution<size_t> pick(0, pool->size() - 1);
    cha.push_back(train_[(*pool)[pick(rng)]]);
  }
}

void Stage1Data::sampleStyleTargets(std::mt19937_64& rng, const std::vector<WindowRef>& src, const std::vector<WindowRef>& cha,
                                    std::vector<WindowRef>& out) const {
  out.clear();
  for (size_t b = 0; b < src.size(); ++b) {
    const auto c = character_index_.find(cache_->entries[cha[b].entry].character);
    const auto pool = c == character_index_.end() ? by_character_content_.end()
                                                  : by_character_content_.find({c->second, cache_->entries[src[b].entry].clip.content});
    if (pool == by_character_content_.end()) {
      out.push_back({-1, 0});
      continue;
    }
    out.push_back(train_[pool->second[std::uniform_int_distribution<size_t>(0, pool->second.size() - 1)(rng)]]);
  }
}

void Stage1Data::batch(const std::vector<WindowRef>& refs, torch::Tensor& x_norm, torch::Tensor& y25, const torch::Device& device) const {
  const int B = int(refs.size()), T = opt_.generator.window, J = cache_->map.joints();
  auto x = torch::empty({B, T, J, kJointChannels});
  y25 = torch::zeros({B, T, J + 1, kJointChannels});
  // The root bone of Y is the reference frame itself: identity rotation (6D 1 0 0 1 0 0).
  y25.index_put_({Slice(), Slice(), 0, 3}, 1.0);
  y25.index_put_({Slice(), Slice(), 0, 6}, 1.0);
  WindowFeatures w;
  const size_t n = size_t(T) * J * kJointChannels;
  for (int b = 0; b < B; ++b) {
    computeWindow(cache_->entries[refs[b].entry].frames, refs[b].end, T, w);
    std::memcpy(x[b].data_ptr<float>(), w.X.data(), n * sizeof(float));
    auto yb = torch::from_blob(w.Y.data(), {T, J, kJointChannels}, torch::kFloat32);
    y25[b].index_put_({Slice(), Slice(1, J + 1)}, yb);
  }
  x_norm = ((x - x_mean) / x_std).to(device);
  y25 = y25.to(device);
}

Stage1Task::Stage1Task(const Stage1Data& data, const Stage1Options& opt) : data_(data), opt_(opt) {
  generator_ = nn::Generator(opt.generator, data.cache().map);
  ema_ = nn::Generator(opt.generator, data.cache().map);
  projector_ = Projector(opt.generator.channels, opt.projector_hidden, opt.projector_dim);
  x_mean_ = data.x_mean;
  x_std_ = data.x_std;
  y_mean_ = data.y_mean;
  y_std_ = data.y_std;
  if (opt.freeze_encoder)
    for (auto& p : generator_->named_parameters())
      if (nn::feedsTheMatchers(p.key())) p.value().requires_grad_(false);
}

std::vector<torch::Tensor> Stage1Task::clippedParameters() {
  std::vector<torch::Tensor> p;
  for (auto& t : generator_->parameters())
    if (t.requires_grad()) p.push_back(t);
  return p;
}

std::vector<torch::Tensor> Stage1Task::parameters() {
  auto p = clippedParameters();
  for (auto& t : projector_->parameters()) p.push_back(t);
  return p;
}

void Stage1Task::initFrom(const ModelBundle& b, const std::string& what) {
  const nn::GeneratorOptions theirs = nn::GeneratorOptions::fromJson(b.generator_json, what);
  if (theirs.toJson() != opt_.generator.toJson())
    fail(what + ": its generator's configuration differs from this run's (" + theirs.toJson() + " against " + opt_.generator.toJson() + ")");
  const FeatureStats& mine = data_.cache().stats;
  if (!nearlyEqual(b.stats, {mine.x_mean, mine.x_std, mine.y_mean, mine.y_std, mine.root_mean, mine.root_std}))
    fail(what + ": its normalisation statistics differ from the dataset cache's; build the cache with the options of the model's own");
  auto it = b.sections.find("generator");
  if (it == b.sections.end()) fail(what + ": no generator weights");
  torch::NoGradGuard ng;
  // Loading replaces the tensors' values, not their requires-grad flags (the frozen parts stay frozen).
  nn::moduleFromBytes(*generator_, it->second, what + " (generator)");
  init_ = what;
}

void Stage1Task::to(const torch::Device& device) {
  device_ = device;
  generator_->to(device);
  ema_->to(device);
  projector_->to(device);
  x_mean_ = data_.x_mean.to(device);
  x_std_ = data_.x_std.to(device);
  y_mean_ = data_.y_mean.to(device);
  y_std_ = data_.y_std.to(device);
}

torch::Tensor Stage1Task::denormY(const torch::Tensor& y) const { return y * y_std_ + y_mean_; }
torch::Tensor Stage1Task::normaliseX(const torch::Tensor& x) const { return (x - x_mean_) / x_std_; }

torch::Tensor Stage1Task::toX(const torch::Tensor& y_denorm, const torch::Tensor& y25_like) const {
  auto y25 = torch::cat({y25_like.index({Slice(), Slice(), Slice(0, 1)}), y_denorm}, 2);
  auto x25 = xFromY(y25, data_.parents25, opt_.normalize_6d);
  return normaliseX(x25.index({Slice(), Slice(), Slice(1, torch::indexing::None)}));
}

std::string Stage1Task::fingerprint() const {
  const DatasetCache& c = data_.cache();
  long long frames = 0;
  for (const CacheEntry& e : c.entries) frames += e.frames.frames;
  std::ostringstream f;
  f << identity() << " generator " << opt_.generator.toJson() << " batch " << opt_.batch << " lambdas " << opt_.lambda_id << ' '
    << opt_.lambda_cyc << ' ' << opt_.lambda_ctr << " negatives " << int(opt_.negatives) << " pairs " << int(opt_.sampling)
    << " autocast " << opt_.autocast;
  if (opt_.lambda_style > 0) f << " style " << opt_.lambda_style << " target " << int(opt_.style_target);
  if (opt_.freeze_encoder) f << " frozen encoder";
  if (!init_.empty()) f << " init " << init_;
  f << " data: " << c.entries.size() << " entries, " << frames << " frames, " << data_.train().size()
    << " training windows, " << data_.validation().size() << " validation windows";
  return f.str();
}

std::map<std::string, torch::Tensor> Stage1Task::step(std::mt19937_64& rng, int64_t) {
  std::vector<WindowRef> src, cha;
  // Every rank draws the global batch and keeps its slice.
  const int ranks = group_ ? group_->size() : 1, rank = group_ ? group_->rank() : 0;
  data_.samplePairs(rng, opt_.batch * ranks, src, cha);
  std::vector<WindowRef> style;  // (drawn for the global batch too, so the ranks' generators agree)
  if (opt_.lambda_style > 0 && opt_.style_target == StyleTarget::SourceContent) data_.sampleStyleTargets(rng, src, cha, style);
  auto slice = [&](std::vector<WindowRef>& v) {
    if (ranks > 1 && !v.empty()) v = std::vector<WindowRef>(v.begin() + rank * opt_.batch, v.begin() + (rank + 1) * opt_.batch);
  };
  slice(src);
  slice(cha);
  slice(style);
  torch::Tensor xs, ys, xc, yc;
  data_.batch(src, xs, ys, device_);
  data_.batch(cha, xc, yc, device_);
  auto& G = generator_;
  const double fps = data_.cache().features.fps;
  // With autocast the networks run in bfloat16; the losses and their kinematics in float32.
  AutocastScope autocast(opt_.autocast, device_);
  auto f32 = [](const torch::Tensor& t) { return t.scalar_type() == torch::kFloat32 ? t : t.to(torch::kFloat32); };
  auto rec = [&](const torch::Tensor& y_norm, const torch::Tensor& y25) {
    return withoutAutocast([&] { return reconstructionLoss(denormY(f32(y_norm)), y25, data_.parents25, fps, {}, opt_.normalize_6d); });
  };
  const double pair = opt_.average_pairs ? 0.5 : 1.0;

  auto z_s = G->encode(xs), z_c = G->encode(xc);
  auto y_tra = f32(G->head(G->decode(z_s, z_c)));
  auto l_id = pair * (rec(G->head(G->decode(z_s, z_s)), ys) + rec(G->head(G->decode(z_c, z_c)), yc));
  auto x_tra = withoutAutocast([&] { return toX(denormY(y_tra), ys); });
  auto z_t = G->encode(x_tra);
  auto l_cyc = pair * (rec(G->head(G->decode(z_t, z_s)), ys) + rec(G->head(G->decode(z_c, z_t)), yc));
  std::map<std::string, torch::Tensor> out;
  auto total = opt_.lambda_id * l_id + opt_.lambda_cyc * l_cyc;
  if (opt_.lambda_style > 0) {
    torch::Tensor pred = y_tra, target_y25 = yc;
    if (opt_.style_target == StyleTarget::SourceContent) {
      std::vector<WindowRef> refs;
      std::vector<int64_t> rows;
      for (size_t b = 0; b < style.size(); ++b)
        if (style[b].entry >= 0) {
          refs.push_back(style[b]);
          rows.push_back(int64_t(b));
        }
      if (refs.empty()) {
        pred = torch::Tensor();
      } else {
        torch::Tensor xr;
        data_.batch(refs, xr, target_y25, device_);
        pred = y_tra.index_select(0, torch::tensor(rows, torch::TensorOptions().dtype(torch::kLong).device(device_)));
      }
    }
    // A batch without a target keeps the term at zero (its log stays comparable).
    torch::Tensor l_style = torch::zeros({}, y_tra.options());
    if (pred.defined()) {
      auto target = (target_y25.index({Slice(), Slice(), Slice(1, torch::indexing::None)}) - y_mean_) / y_std_;
      l_style = withoutAutocast([&] { return momentsLoss(pred, target); });
    }
    total = total + opt_.lambda_style * l_style;
    out["style"] = l_style.detach();
  }
  if (opt_.lambda_ctr > 0) {
    auto ids = torch::arange(z_s.size(1), torch::TensorOptions().dtype(torch::kLong).device(device_));
    auto q = f32(projector_->forward(G->context(z_s), ids));
    auto k = f32(projector_->forward(G->context(z_t), ids));
    torch::Tensor all_keys;
    if (ranks > 1 && opt_.negatives == NceNegatives::Minibatch) all_keys = group_->allGather(k.detach(), "gathering the contrastive keys");
    auto l_nce = withoutAutocast(
        [&] { return patchNceLoss(q, k, opt_.temperature, opt_.negatives, int(z_s.size(1)), all_keys, int64_t(rank) * k.size(0)); });
    total = total + opt_.lambda_ctr * l_nce;
    out["nce"] = l_nce.detach();
  }
  out["identity"] = l_id.detach();
  out["cycle"] = l_cyc.detach();
  out["total"] = total;
  return out;
}

std::map<std::string, double> Stage1Task::validate() {
  torch::NoGradGuard ng;
  ema_->eval();
  const auto& refs = data_.validation();
  std::map<std::string, double> out;
  if (refs.empty()) return out;
  double id_err = 0, cyc_err = 0, style_err = 0;
  long long id_n = 0, cyc_n = 0, style_n = 0;
  const auto& entries = data_.cache().entries;
  auto mpjpeCm = [&](const torch::Tensor& x_pred_norm, const torch::Tensor& x_true_norm) {
    auto a = x_pred_norm * x_std_ + x_mean_, b = x_true_norm * x_std_ + x_mean_;
    auto d = (a.index({"...", Slice(0, 3)}) - b.index({"...", Slice(0, 3)})).norm(2, -1);
    return d.mean().item<double>() * 100.0;
  };
  for (size_t i = 0; i < refs.size(); i += size_t(opt_.batch)) {
    std::vector<WindowRef> part(refs.begin() + i, refs.begin() + std::min(refs.size(), i + size_t(opt_.batch)));
    torch::Tensor xs, ys;
    data_.batch(part, xs, ys, device_);
    auto z_s = ema_->encode(xs);
    auto x_id = toX(denormY(ema_->head(ema_->decode(z_s, z_s))), ys);
    id_err += mpjpeCm(x_id, xs) * double(part.size());
    id_n += (long long)part.size();
    // Each 'normal' window of the part with a fixed other window of another character (of its
    // content, with same_content).
    std::vector<WindowRef> src, cha;
    auto pairNormal = [&](bool same_content) {
      src.clear();
      cha.clear();
      for (size_t k = 0; k < part.size(); ++k) {
        const CacheEntry& e = entries[part[k].entry];
        if (e.clip.style != "normal") continue;
        for (size_t o = 1; o < refs.size(); ++o) {
          const WindowRef& c = refs[(i + k + o * 7) % refs.size()];
          if (entries[c.entry].character != e.character && (!same_content || entries[c.entry].clip.content == e.clip.content)) {
            src.push_back(part[k]);
            cha.push_back(c);
            break;
          }
        }
      }
    };
    // Cycle: 'normal' windows translated to another character's window and back.
    pairNormal(false);
    if (!src.empty()) {
      torch::Tensor xs2, ys2, xc, yc;
      data_.batch(src, xs2, ys2, device_);
      data_.batch(cha, xc, yc, device_);
      auto zs = ema_->encode(xs2), zc = ema_->encode(xc);
      auto x_tra = toX(denormY(ema_->head(ema_->decode(zs, zc))), ys2);
      auto x_back = toX(denormY(ema_->head(ema_->decode(ema_->encode(x_tra), zs))), ys2);
      cyc_err += mpjpeCm(x_back, xs2) * double(src.size());
      cyc_n += (long long)src.size();
    }
    // Style: 'normal' windows translated with another character's window of the same content,
    // the translation's moments against that window's (the style loss, on held-out windows).
    pairNormal(true);
    if (!src.empty()) {
      torch::Tensor xs3, ys3, xc3, yc3;
      data_.batch(src, xs3, ys3, device_);
      data_.batch(cha, xc3, yc3, device_);
      auto y_tra = ema_->head(ema_->decode(ema_->encode(xs3), ema_->encode(xc3)));
      auto y_cha = (yc3.index({Slice(), Slice(), Slice(1, torch::indexing::None)}) - y_mean_) / y_std_;
      style_err += momentsLoss(y_tra, y_cha).item<double>() * double(src.size());
      style_n += (long long)src.size();
    }
  }
  out["identity_mpjpe_cm"] = id_err / double(id_n);
  if (cyc_n) out["cycle_mpjpe_cm"] = cyc_err / double(cyc_n);
  if (style_n) out["style_moments"] = style_err / double(style_n);
  return out;
}

void exportStage1Bundle(const std::string& path, Stage1Task& task, const DatasetCache& cache, const Stage1Options& options,
                        const std::string& metadata_json) {
  ModelBundle b;
  b.generator_json = options.generator.toJson();
  b.features = cache.features;
  b.profile = cache.map.profile;
  b.skeleton = cache.map.skeleton;
  b.stats = {cache.stats.x_mean, cache.stats.x_std, cache.stats.y_mean, cache.stats.y_std, cache.stats.root_mean, cache.stats.root_std};
  b.metadata_json = metadata_json;
  if (cache.map.left_toe >= 0 && cache.map.right_toe >= 0) setModelFloor(b, trainingFloor(cache));  // where retargeted inputs' feet go
  task.ema()->to(torch::kCPU);
  b.sections["generator"] = nn::moduleToBytes(*task.ema());
  writeModelBundle(path, b);
}

}  // namespace mocha::train
