#include "mocha/train/distributed.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <mutex>

#include "mocha/core/error.h"

namespace mocha::train {

namespace {

std::chrono::milliseconds millis(double seconds) { return std::chrono::milliseconds(int64_t(std::max(0.001, seconds) * 1000.0)); }

// The first line of an exception's text, without libtorch's backtrace.
std::string firstLine(const std::exception& e) {
  const c10::Error* ce = dynamic_cast<const c10::Error*>(&e);
  std::string s = ce ? ce->what_without_backtrace() : e.what();
  s = s.substr(0, s.find('\n'));
  if (s.size() > 300) s = s.substr(0, 300) + "...";
  return s;
}

bool isLoopback(const std::string& host) { return host == "localhost" || host == "::1" || host.rfind("127.", 0) == 0; }

// The local address this machine reaches host:port from (a UDP socket connected there sends
// nothing; the kernel only picks the route and the source address).
std::string localAddressTowards(const std::string& host, int port) {
  if (isLoopback(host)) return "127.0.0.1";
  addrinfo hints{}, *res = nullptr;
  hints.ai_socktype = SOCK_DGRAM;
  if (getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &res) != 0 || !res)
    fail("--master: cannot resolve host '" + host + "'");
  std::string out;
  const int fd = socket(res->ai_family, SOCK_DGRAM, 0);
  if (fd >= 0 && connect(fd, res->ai_addr, res->ai_addrlen) == 0) {
    sockaddr_storage local{};
    socklen_t len = sizeof local;
    char text[INET6_ADDRSTRLEN] = {};
    if (getsockname(fd, reinterpret_cast<sockaddr*>(&local), &len) == 0) {
      if (local.ss_family == AF_INET)
        inet_ntop(AF_INET, &reinterpret_cast<sockaddr_in*>(&local)->sin_addr, text, sizeof text);
      else
        inet_ntop(AF_INET6, &reinterpret_cast<sockaddr_in6*>(&local)->sin6_addr, text, sizeof text);
      out = text;
    }
  }
  if (fd >= 0) close(fd);
  freeaddrinfo(res);
  if (out.empty()) fail("--master " + host + ": no route from this machine (give --address)");
  return out;
}

}  // namespace

void parseMaster(const std::string& text, std::string& host, int& port, const std::string& flag) {
  const size_t colon = text.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == text.size())
    fail(flag + " '" + text + "': expected HOST:PORT (rank 0's address, e.g. 10.0.0.1:29500)");
  host = text.substr(0, colon);
  if (host.size() > 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  const std::string p = text.substr(colon + 1);
  if (p.find_first_not_of("0123456789") != std::string::npos || p.size() > 5 || std::stoi(p) < 1 || std::stoi(p) > 65535)
    fail(flag + " '" + text + "': the port must be a number from 1 to 65535");
  port = std::stoi(p);
}

struct ProcessGroup::Impl {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> pg;
  std::string who;  // "rank R of W" in messages
};

namespace {

// Waits for a collective; a failure (a rank gone, a timeout) becomes mocha::Error naming it.
void waitFor(const c10::intrusive_ptr<c10d::Work>& work, const std::string& who, const std::string& what, double timeout_s) {
  try {
    work->wait(millis(timeout_s));
  } catch (const std::exception& e) {
    fail("distributed training (" + who + "): " + what + " failed: " + firstLine(e) +
         " (another rank has stopped, crashed or cannot be reached; see its own message)");
  }
}

template <class F>
auto guarded(const std::string& who, const std::string& what, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    fail("distributed training (" + who + "): " + what + " failed: " + firstLine(e));
  }
}

}  // namespace

std::shared_ptr<ProcessGroup> ProcessGroup::connect(const DistributedOptions& o) {
  if (o.world_size < 1) fail("--world-size must be at least 1");
  if (o.rank < 0 || o.rank >= o.world_size)
    fail("--rank " + std::to_string(o.rank) + ": must be from 0 to " + std::to_string(o.world_size - 1) + " (--world-size " +
         std::to_string(o.world_size) + ")");
  if (!(o.timeout_s > 0)) fail("--dist-timeout must be positive");
  std::shared_ptr<ProcessGroup> g(new ProcessGroup());
  g->rank_ = o.rank;
  g->size_ = o.world_size;
  g->timeout_s_ = o.timeout_s;
  g->bucket_mb_ = o.bucket_mb;
  if (o.world_size == 1) return g;
  std::string host;
  int port = 0;
  parseMaster(o.master, host, port);
  g->impl_ = std::make_unique<Impl>();
  Impl& im = *g->impl_;
  im.who = "rank " + std::to_string(o.rank) + " of " + std::to_string(o.world_size);
  c10d::TCPStoreOptions so;
  so.port = uint16_t(port);
  so.isServer = o.rank == 0;
  so.numWorkers = size_t(o.world_size);
  so.waitWorkers = true;
  so.timeout = millis(o.timeout_s);
  try {
    im.store = c10::make_intrusive<c10d::TCPStore>(host, so);
  } catch (const std::exception& e) {
    fail("distributed training (" + im.who + "): the rendezvous at " + o.master + " failed: " + firstLine(e) +
         (o.rank == 0 ? " (is the port free? every rank must start within --dist-timeout)"
                      : " (is rank 0 running there, and the port open? every rank must start within --dist-timeout)"));
  }
  const std::string address = o.address.empty() ? localAddressTowards(host, port) : o.address;
  auto options = c10d::ProcessGroupGloo::Options::create(millis(o.timeout_s));
  options->threads = 2;
  try {
    options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname(address));
    im.pg = c10::make_intrusive<c10d::ProcessGroupGloo>(im.store, o.rank, o.world_size, options);
  } catch (const std::exception& e) {
    fail("distributed training (" + im.who + "): the rendezvous (Gloo's connections from " + address + ") failed: " + firstLine(e) +
         " (every rank must start within --dist-timeout, and reach the others' --address)");
  }
  return g;
}

ProcessGroup::~ProcessGroup() = default;

void ProcessGroup::abandon(const std::shared_ptr<ProcessGroup>& group) {
  if (group && group->distributed()) new std::shared_ptr<ProcessGroup>(group);  // never freed, on purpose
}

void ProcessGroup::allReduceSum(torch::Tensor& t, const std::string& what) {
  if (!distributed()) return;
  std::vector<torch::Tensor> one = {t};
  auto work = guarded(impl_->who, what, [&] { return impl_->pg->allreduce(one); });
  waitFor(work, impl_->who, what, timeout_s_);
}

torch::Tensor ProcessGroup::allGather(const torch::Tensor& t, const std::string& what) {
  if (!distributed()) return t;
  std::vector<torch::Tensor> in = {t.contiguous()};
  std::vector<std::vector<torch::Tensor>> out(1);
  for (int r = 0; r < size_; ++r) out[0].push_back(torch::empty_like(in[0]));
  auto work = guarded(impl_->who, what, [&] { return impl_->pg->allgather(out, in); });
  waitFor(work, impl_->who, what, timeout_s_);
  return torch::cat(out[0], 0);
}

void ProcessGroup::broadcast(const std::vector<torch::Tensor>& tensors, const std::string& what) {
  if (!distributed() || tensors.empty()) return;
  // One broadcast per type and device: the tensors end to end.
  torch::NoGradGuard ng;
  std::vector<bool> done(tensors.size(), false);
  for (size_t i = 0; i < tensors.size(); ++i) {
    if (done[i]) continue;
    std::vector<size_t> same;
    for (size_t k = i; k < tensors.size(); ++k)
      if (!done[k] && tensors[k].scalar_type() == tensors[i].scalar_type() && tensors[k].device() == tensors[i].device()) {
        same.push_back(k);
        done[k] = true;
      }
    std::vector<torch::Tensor> flat;
    for (size_t k : same) flat.push_back(tensors[k].detach().reshape(-1));
    std::vector<torch::Tensor> one = {torch::cat(flat)};
    c10d::BroadcastOptions bo;
    bo.rootRank = 0;
    auto work = guarded(impl_->who, what, [&] { return impl_->pg->broadcast(one, bo); });
    waitFor(work, impl_->who, what, timeout_s_);
    int64_t at = 0;
    for (size_t k : same) {
      auto& t = const_cast<torch::Tensor&>(tensors[k]);
      t.detach().copy_(one[0].narrow(0, at, t.numel()).view_as(t));
      at += t.numel();
    }
  }
}

std::string ProcessGroup::broadcastBytes(const std::string& bytes, const std::string& what) {
  if (!distributed()) return bytes;
  auto n = torch::tensor({int64_t(rank_ == 0 ? bytes.size() : 0)}, torch::kLong);
  broadcast({n}, what);
  const int64_t size = n.item<int64_t>();
  auto data = torch::zeros({std::max<int64_t>(1, size)}, torch::kUInt8);
  if (rank_ == 0 && size > 0) std::memcpy(data.data_ptr<uint8_t>(), bytes.data(), size_t(size));
  broadcast({data}, what);
  return std::string(reinterpret_cast<const char*>(data.data_ptr<uint8_t>()), size_t(size));
}

std::vector<std::string> ProcessGroup::allGatherBytes(const std::string& bytes, const std::string& what, double timeout_s) {
  if (!distributed()) return {bytes};
  const double wait = timeout_s > 0 ? timeout_s : timeout_s_;
  auto gather = [&](const torch::Tensor& t) {
    std::vector<torch::Tensor> in = {t};
    std::vector<std::vector<torch::Tensor>> out(1);
    for (int r = 0; r < size_; ++r) out[0].push_back(torch::empty_like(t));
    c10d::AllgatherOptions ao;
    ao.timeout = millis(wait);
    auto work = guarded(impl_->who, what, [&] { return impl_->pg->allgather(out, in, ao); });
    waitFor(work, impl_->who, what, wait);
    return out[0];
  };
  const auto sizes = gather(torch::tensor({int64_t(bytes.size())}, torch::kLong));
  int64_t longest = 1;
  for (const auto& s : sizes) longest = std::max(longest, s.item<int64_t>());
  auto mine = torch::zeros({longest}, torch::kUInt8);
  if (!bytes.empty()) std::memcpy(mine.data_ptr<uint8_t>(), bytes.data(), bytes.size());
  const auto all = gather(mine);
  std::vector<std::string> out;
  for (int r = 0; r < size_; ++r)
    out.emplace_back(reinterpret_cast<const char*>(all[size_t(r)].data_ptr<uint8_t>()), size_t(sizes[size_t(r)].item<int64_t>()));
  return out;
}

void ProcessGroup::barrier(const std::string& what, double timeout_s) {
  if (!distributed()) return;
  const double wait = timeout_s > 0 ? timeout_s : timeout_s_;
  c10d::BarrierOptions bo;
  bo.timeout = millis(wait);
  auto work = guarded(impl_->who, what, [&] { return impl_->pg->barrier(bo); });
  waitFor(work, impl_->who, what, wait);
}

void ProcessGroup::requireSame(const std::string& what, const std::string& value) {
  if (!distributed()) return;
  const auto all = allGatherBytes(value, "comparing the ranks' " + what);
  for (int r = 1; r < size_; ++r)
    if (all[size_t(r)] != all[0]) {
      auto cut = [](const std::string& s) { return s.size() > 400 ? s.substr(0, 400) + "..." : s; };
      fail("distributed training (" + impl_->who + "): rank " + std::to_string(r) + "'s " + what + " differs from rank 0's; every rank must run " +
           "the same mocha with the same flags and data (rank 0: " + cut(all[0]) + "; rank " + std::to_string(r) + ": " +
           cut(all[size_t(r)]) + ")");
    }
}

// ---------------------------------------------------------------------------------------------

struct GradientReducer::State {
  struct Bucket {
    std::vector<size_t> params;
    torch::Tensor flat;  // the bucket's gradients, end to end
    size_t pending = 0;  // gradients not yet copied in this backward pass
    c10::intrusive_ptr<c10d::Work> work;
  };
  std::shared_ptr<ProcessGroup> group;
  std::vector<torch::Tensor> params;
  std::vector<unsigned> hooks;
  std::vector<size_t> bucket_of;
  std::vector<int64_t> offset_of;
  std::vector<char> seen;
  std::vector<Bucket> buckets;
  size_t next_launch = 0;
  bool armed = false;
  std::mutex m;  // hooks may run on autograd's device threads

  void launchReady() {
    while (next_launch < buckets.size() && buckets[next_launch].pending == 0) {
      Bucket& b = buckets[next_launch++];
      b.flat.div_(double(group->size()));
      std::vector<torch::Tensor> t = {b.flat};
      b.work = guarded(group->impl()->who, "averaging the gradients", [&] { return group->impl()->pg->allreduce(t); });
    }
  }

  void onGradient(size_t i, const torch::Tensor& grad) {
    std::lock_guard<std::mutex> lock(m);
    if (!armed || seen[i]) return;
    seen[i] = 1;
    torch::NoGradGuard ng;
    Bucket& b = buckets[bucket_of[i]];
    b.flat.narrow(0, offset_of[i], params[i].numel()).copy_(grad.reshape(-1));
    --b.pending;
    launchReady();
  }
};

GradientReducer::GradientReducer(std::shared_ptr<ProcessGroup> group, std::vector<torch::Tensor> params, double bucket_mb)
    : s_(std::make_unique<State>()) {
  State& s = *s_;
  s.group = std::move(group);
  for (auto& p : params)
    if (p.requires_grad()) s.params.push_back(p);  // frozen ones never have a gradient
  const size_t n = s.params.size();
  s.bucket_of.assign(n, 0);
  s.offset_of.assign(n, 0);
  s.seen.assign(n, 0);
  if (!s.group->distributed()) return;
  // Buckets from the last parameter back, the first one small so that communication starts early.
  const double cap = std::max(0.001, bucket_mb) * 1024 * 1024;
  std::vector<std::vector<size_t>> groups;
  double bytes = 0;
  for (size_t k = n; k-- > 0;) {
    const double limit = groups.size() <= 1 ? cap / 4 : cap;
    if (groups.empty() || bytes >= limit || s.params[k].scalar_type() != s.params[groups.back().front()].scalar_type() ||
        s.params[k].device() != s.params[groups.back().front()].device()) {
      groups.emplace_back();
      bytes = 0;
    }
    groups.back().push_back(k);
    bytes += double(s.params[k].numel() * s.params[k].element_size());
  }
  for (auto& g : groups) {
    State::Bucket b;
    int64_t size = 0;
    for (size_t k : g) {
      s.bucket_of[k] = s.buckets.size();
      s.offset_of[k] = size;
      size += s.params[k].numel();
    }
    b.params = g;
    b.flat = torch::zeros({size}, s.params[g.front()].options().requires_grad(false));
    s.buckets.push_back(std::move(b));
  }
  State* st = s_.get();
  for (size_t i = 0; i < n; ++i)
    s.hooks.push_back(s.params[i].register_hook([st, i](const torch::Tensor& grad) { st->onGradient(i, grad); }));
}

GradientReducer::~GradientReducer() {
  if (!s_) return;
  for (size_t i = 0; i < s_->hooks.size(); ++i) s_->params[i].remove_hook(s_->hooks[i]);
}

size_t GradientReducer::buckets() const { return s_->buckets.size(); }

void GradientReducer::prepare() {
  State& s = *s_;
  if (!s.group->distributed()) return;
  std::lock_guard<std::mutex> lock(s.m);
  std::fill(s.seen.begin(), s.seen.end(), 0);
  for (auto& b : s.buckets) {
    b.pending = b.params.size();
    b.work.reset();
  }
  s.next_launch = 0;
  s.armed = true;
}

void GradientReducer::finish() {
  State& s = *s_;
  if (!s.group->distributed()) return;
  torch::NoGradGuard ng;
  {
    std::lock_guard<std::mutex> lock(s.m);
    // Parameters the backward pass did not reach contribute zero (on every rank the same
    // buckets then start in the same order).
    for (size_t b = s.next_launch; b < s.buckets.size(); ++b) {
      for (size_t k : s.buckets[b].params)
        if (!s.seen[k]) s.buckets[b].flat.narrow(0, s.offset_of[k], s.params[k].numel()).zero_();
      s.buckets[b].pending = 0;
    }
    s.launchReady();
    s.armed = false;
  }
  // Which parameters any rank reached: one that none did keeps its gradient as one process
  // would (undefined or zero), so that the optimiser treats it alike.
  auto reached = torch::empty({int64_t(s.params.size())}, torch::kFloat);
  for (size_t k = 0; k < s.params.size(); ++k) reached[int64_t(k)] = s.seen[k] ? 1.f : 0.f;
  std::vector<torch::Tensor> one = {reached};
  auto mask_work = guarded(s.group->impl()->who, "averaging the gradients", [&] { return s.group->impl()->pg->allreduce(one); });
  for (auto& b : s.buckets) waitFor(b.work, s.group->impl()->who, "averaging the gradients", s.group->timeoutSeconds());
  waitFor(mask_work, s.group->impl()->who, "averaging the gradients", s.group->timeoutSeconds());
  for (size_t k = 0; k < s.params.size(); ++k) {
    if (reached[int64_t(k)].item<float>() == 0.f) continue;
    torch::Tensor& p = s.params[k];
    auto mean = s.buckets[s.bucket_of[k]].flat.narrow(0, s.offset_of[k], p.numel()).view_as(p);
    if (p.grad().defined()) p.mutable_grad().copy_(mean);
    else p.mutable_grad() = mean.clone();
  }
}

}  // namespace mocha::train
