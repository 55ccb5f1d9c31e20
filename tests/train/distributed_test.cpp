#include "mocha/train/distributed.h"

#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <functional>
#include <thread>

#include "mocha/core/error.h"
#include "test_util.h"

namespace mocha::train {
namespace {

// A TCP port nobody listens on now (the kernel's pick).
int freePort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t len = sizeof a;
  getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  close(fd);
  return ntohs(a.sin_port);
}

DistributedOptions options(int rank, int world, int port, double timeout = 20) {
  DistributedOptions o;
  o.rank = rank;
  o.world_size = world;
  o.master = "127.0.0.1:" + std::to_string(port);
  o.timeout_s = timeout;
  return o;
}

// Runs `body(rank, group)` on `world` threads, one rank each; rethrows the first failure's text.
void onRanks(int world, const std::function<void(int, ProcessGroup&)>& body, double timeout = 20) {
  const int port = freePort();
  std::vector<std::string> errors(static_cast<size_t>(world));
  std::vector<std::thread> threads;
  for (int r = 0; r < world; ++r)
    threads.emplace_back([&, r] {
      try {
        auto g = ProcessGroup::connect(options(r, world, port, timeout));
        body(r, *g);
      } catch (const std::exception& e) {
        errors[size_t(r)] = e.what();
      }
    });
  for (auto& t : threads) t.join();
  for (int r = 0; r < world; ++r) EXPECT_EQ(errors[size_t(r)], "") << "rank " << r;
}

TEST(Distributed, MasterAddressesAreParsedOrRefused) {
  std::string host;
  int port = 0;
  parseMaster("10.0.0.1:29500", host, port);
  EXPECT_EQ(host, "10.0.0.1");
  EXPECT_EQ(port, 29500);
  parseMaster("[::1]:80", host, port);
  EXPECT_EQ(host, "::1");
  for (const char* bad : {"10.0.0.1", ":29500", "host:", "host:0", "host:65536", "host:12x"})
    EXPECT_THROW(parseMaster(bad, host, port), Error) << bad;
  EXPECT_THROW(ProcessGroup::connect(options(2, 2, 1)), Error);
  EXPECT_THROW(ProcessGroup::connect(options(0, 0, 1)), Error);
}

TEST(Distributed, AGroupOfOneNeedsNoSockets) {
  auto g = ProcessGroup::connect(options(0, 1, 1));
  EXPECT_FALSE(g->distributed());
  auto t = torch::ones({3});
  g->allReduceSum(t, "test");
  EXPECT_EQ(t.sum().item<float>(), 3.f);
  EXPECT_EQ(g->allGather(torch::ones({2, 2}), "test").size(0), 2);
  EXPECT_EQ(g->broadcastBytes("abc", "test"), "abc");
}

TEST(Distributed, CollectivesOnTwoRanks) {
  onRanks(2, [](int rank, ProcessGroup& g) {
    EXPECT_EQ(g.rank(), rank);
    EXPECT_EQ(g.size(), 2);
    auto t = torch::full({4}, float(rank + 1));
    g.allReduceSum(t, "sum");
    EXPECT_TRUE(torch::allclose(t, torch::full({4}, 3.f)));
    auto f = torch::full({2, 2}, float(rank + 7)), l = torch::full({3}, int64_t(rank + 1)), h = torch::full({1}, double(rank));
    g.broadcast({f, l, h}, "broadcast");
    EXPECT_TRUE(torch::equal(f, torch::full({2, 2}, 7.f)));
    EXPECT_TRUE(torch::equal(l, torch::full({3}, int64_t(1))));
    EXPECT_EQ(h.item<double>(), 0.0);
    auto all = g.allGather(torch::full({1, 3}, float(rank)), "gather");
    ASSERT_EQ(all.size(0), 2);
    EXPECT_EQ(all[0][0].item<float>(), 0.f);
    EXPECT_EQ(all[1][2].item<float>(), 1.f);
    EXPECT_EQ(g.broadcastBytes(rank == 0 ? std::string("from rank 0\0x", 13) : "", "bytes"), std::string("from rank 0\0x", 13));
    const auto bytes = g.allGatherBytes(std::string(size_t(rank * 1000 + 1), char('a' + rank)), "bytes");
    ASSERT_EQ(bytes.size(), 2u);
    EXPECT_EQ(bytes[0], "a");
    EXPECT_EQ(bytes[1], std::string(1001, 'b'));
    g.requireSame("settings", "same");
    g.barrier("barrier");
  });
}

TEST(Distributed, RanksWithOtherSettingsAreNamed) {
  onRanks(2, [](int rank, ProcessGroup& g) {
    try {
      g.requireSame("training settings", rank == 0 ? "--lr 0.001" : "--lr 0.002");
      ADD_FAILURE() << "no error on rank " << rank;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("rank 1's training settings differs from rank 0's"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("--lr 0.002"), std::string::npos) << e.what();
    }
  });
}

// A two-layer network with a parameter the loss never reaches.
struct Net : torch::nn::Module {
  torch::nn::Linear a{nullptr}, b{nullptr}, unused{nullptr};
  Net() {
    a = register_module("a", torch::nn::Linear(6, 300));
    b = register_module("b", torch::nn::Linear(300, 2));
    unused = register_module("unused", torch::nn::Linear(3, 3));
  }
  torch::Tensor forward(const torch::Tensor& x) { return b->forward(torch::tanh(a->forward(x))); }
};

TEST(Distributed, TheReducerAveragesGradientsAsOneProcessWithTheWholeBatch) {
  torch::manual_seed(5);
  auto x = torch::randn({16, 6}), y = torch::randn({16, 2});
  Net whole;
  ((whole.forward(x) - y).pow(2).mean()).backward();
  std::vector<torch::Tensor> expected;
  for (auto& p : whole.parameters()) expected.push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
  onRanks(2, [&](int rank, ProcessGroup& g) {
    auto group = std::shared_ptr<ProcessGroup>(&g, [](ProcessGroup*) {});
    Net net;
    {
      torch::NoGradGuard ng;
      auto src = whole.parameters(), dst = net.parameters();
      for (size_t i = 0; i < src.size(); ++i) dst[i].copy_(src[i]);
    }
    GradientReducer reducer(group, net.parameters(), 0.001);  // small buckets: several per pass
    EXPECT_GE(reducer.buckets(), 3u);
    for (int step = 0; step < 2; ++step) {  // the second pass reuses the buckets
      for (auto& p : net.parameters())
        if (p.grad().defined()) p.mutable_grad().zero_();
      reducer.prepare();
      auto part = torch::indexing::Slice(rank * 8, rank * 8 + 8);
      ((net.forward(x.index({part})) - y.index({part})).pow(2).mean()).backward();
      reducer.finish();
      auto got = net.parameters();
      for (size_t i = 0; i < got.size(); ++i)
        if (i < 4) {
          EXPECT_TRUE(torch::allclose(got[i].grad(), expected[i], 1e-5, 1e-6)) << "parameter " << i << " step " << step;
        }
      // No rank reached `unused`: no gradient, as in one process.
      EXPECT_FALSE(net.unused->weight.grad().defined());
    }
  });
}

TEST(Distributed, ARankThatDiesStopsTheOthersWithAMessage) {
  const int port = freePort();
  std::string error;
  double seconds = 0;
  std::thread dying([&] {
    auto g = ProcessGroup::connect(options(1, 2, port, 60));
    auto t = torch::ones({1});
    g->allReduceSum(t, "first");
    // Gone: its connections close with the group.
  });
  try {
    auto g = ProcessGroup::connect(options(0, 2, port, 60));
    auto t = torch::ones({1});
    g->allReduceSum(t, "first");
    dying.join();
    const auto t0 = std::chrono::steady_clock::now();
    try {
      g->allReduceSum(t, "the second sum");
    } catch (const Error& e) {
      error = e.what();
    }
    seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  } catch (const std::exception& e) {
    if (dying.joinable()) dying.join();
    FAIL() << e.what();
  }
  EXPECT_NE(error.find("rank 0 of 2"), std::string::npos) << error;
  EXPECT_NE(error.find("the second sum"), std::string::npos) << error;
  EXPECT_LT(seconds, 30.0) << "detected only by the timeout";
}

TEST(Distributed, ARankThatNeverComesTimesOutTheRendezvous) {
  const auto t0 = std::chrono::steady_clock::now();
  try {
    ProcessGroup::connect(options(0, 2, freePort(), 2));
    FAIL() << "joined without rank 1";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("rendezvous"), std::string::npos) << e.what();
  }
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 20.0);
}

}  // namespace
}  // namespace mocha::train
