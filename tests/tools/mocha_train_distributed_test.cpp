// mocha train on several processes as a user runs it: --nproc, and ranks started one by one.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <thread>

#include "data_fixtures.h"
#include "test_util.h"

namespace mocha {
namespace {

test::CommandResult run(const std::string& args) { return test::runCommand(std::string(MOCHA_TOOL_PATH) + " " + args); }
bool contains(const std::string& s, const std::string& needle) { return s.find(needle) != std::string::npos; }

// A dataset cache of the toy Bandai-like clips, made once.
const std::string& toyCache() {
  static const std::string path = [] {
    const std::string data = test::makeBandaiLikeDataset("toy", {"walk", "run"}, {"normal", "proud"}, 4, 60);
    const std::string dir = test::tempDir("cli-dist"), out = dir + "/toy.mdc";
    std::filesystem::create_directories(dir + "/chars");
    for (const char* s : {"normal", "proud"})
      std::ofstream(dir + "/chars/" + std::string(s) + ".json") << R"({"format": "mocha-character", "version": 1, "name": ")" << s
                                                                << R"(", "clips": {"dataset": "toy", "style": ")" << s << R"("}})";
    const test::CommandResult r = run("dataset build -q --data " + data + " --characters " + dir + "/chars -o " + out + " --fps 30 --window 16");
    EXPECT_EQ(r.code, 0) << r.output;
    return out;
  }();
  return path;
}

// Every logged loss of two losses.csv files agrees within 1e-4 (test_util.h), over `rows` rows.
void expectSameLosses(const std::string& a, const std::string& b, size_t rows) {
  const auto x = test::csvRows(a), y = test::csvRows(b);
  EXPECT_EQ(x.size(), rows + 1);
  test::expectCsvRowsNear(x, y, 1e-4);
}

size_t countOf(const std::string& s, const std::string& needle) {
  size_t n = 0;
  for (size_t at = s.find(needle); at != std::string::npos; at = s.find(needle, at + 1)) ++n;
  return n;
}

std::string textOf(const std::string& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

const std::string kStage1 = "train stage1 -q --config cpu --dropout 0 --steps 20 --log-every 1 --validate-every 0 --threads 1 ";

TEST(CliTrainDistributed, TwoRanksAtBatch8AreOneProcessAtBatch16) {
  const std::string dir = test::tempDir("cli-dist-same");
  test::CommandResult one = run(kStage1 + "--data " + toyCache() + " -o " + dir + "/one --batch 16");
  ASSERT_EQ(one.code, 0) << one.output;
  test::CommandResult two = run(kStage1 + "--data " + toyCache() + " -o " + dir + "/two --batch 8 --nproc 2");
  ASSERT_EQ(two.code, 0) << two.output;
  EXPECT_TRUE(contains(two.output, "2 ranks at batch 8: a global batch of 16")) << two.output;
  // Rank 0 alone writes and prints.
  EXPECT_EQ(countOf(two.output, "model: "), 1u) << two.output;
  expectSameLosses(dir + "/one/losses.csv", dir + "/two/losses.csv", 20);
  EXPECT_TRUE(std::filesystem::exists(dir + "/two/stage1.mocha"));
}

TEST(CliTrainDistributed, ACheckpointOfTwoRanksResumesOnOne) {
  const std::string dir = test::tempDir("cli-dist-resume");
  const std::string base = kStage1 + "--data " + toyCache() + " -o " + dir;
  test::CommandResult r = run(base + "/whole --batch 16");
  ASSERT_EQ(r.code, 0) << r.output;
  r = run(base + "/split --batch 8 --nproc 2 --stop-after 10");
  ASSERT_EQ(r.code, 0) << r.output;
  r = run(base + "/split --batch 16 --resume");
  ASSERT_EQ(r.code, 0) << r.output;
  expectSameLosses(dir + "/whole/losses.csv", dir + "/split/losses.csv", 20);
}

// Starts `args` in the background; returns its pid (output to `log`).
pid_t spawn(const std::string& args, const std::string& log) {
  const pid_t pid = fork();
  if (pid == 0) {
    const std::string cmd = std::string(MOCHA_TOOL_PATH) + " " + args + " > " + log + " 2>&1";
    execl("/bin/sh", "sh", "-c", ("exec " + cmd).c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  return pid;
}

// Waits up to `seconds` for `pid`; its exit status, or -1 when it is still running (then killed).
int waitFor(pid_t pid, double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  return -1;
}

int freePort() {
  // The launcher's own way is private; any port the kernel gives now will do.
  const test::CommandResult r = test::runCommand("python3 -c \"import socket; s=socket.socket(); s.bind(('127.0.0.1',0)); print(s.getsockname()[1])\"");
  return r.code == 0 ? std::atoi(r.output.c_str()) : 29517;
}

TEST(CliTrainDistributed, ARankThatDiesStopsTheOtherWithAMessage) {
  const std::string dir = test::tempDir("cli-dist-dead");
  const std::string master = "127.0.0.1:" + std::to_string(freePort());
  const std::string base = "train stage1 -q --config cpu --steps 100000 --validate-every 0 --threads 1 --batch 4 --data " + toyCache() +
                           " --world-size 2 --master " + master + " --dist-timeout 600 -o ";
  const pid_t r0 = spawn(base + dir + "/r0 --rank 0", dir + "/r0.log");
  const pid_t r1 = spawn(base + dir + "/r1 --rank 1", dir + "/r1.log");
  // Let them train a while, then rank 1 dies without a word.
  std::this_thread::sleep_for(std::chrono::seconds(8));
  kill(r1, SIGKILL);
  waitFor(r1, 10);
  const auto t0 = std::chrono::steady_clock::now();
  const int code = waitFor(r0, 60);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const std::string log = textOf(dir + "/r0.log");
  EXPECT_EQ(code, 1) << log;
  EXPECT_LT(seconds, 30.0) << "rank 0 waited for its timeout, not for the closed connection";
  EXPECT_TRUE(contains(log, "distributed training (rank 0 of 2)")) << log;
  EXPECT_TRUE(contains(log, "another rank has stopped")) << log;
}

TEST(CliTrainDistributed, CtrlCStopsEveryRankAfterTheSameStepWithACheckpoint) {
  const std::string dir = test::tempDir("cli-dist-int");
  const std::string base = "train stage1 --config cpu --steps 100000 --validate-every 0 --threads 1 --batch 4 --data " + toyCache() +
                           " -o " + dir + "/run --nproc 2";
  const pid_t launcher = spawn(base, dir + "/run.log");
  std::this_thread::sleep_for(std::chrono::seconds(10));
  kill(launcher, SIGINT);
  const int code = waitFor(launcher, 120);
  const std::string log = textOf(dir + "/run.log");
  EXPECT_EQ(code, 0) << log;
  EXPECT_EQ(countOf(log, "interrupted after "), 1u) << log;  // rank 0's report alone
  ASSERT_TRUE(std::filesystem::exists(dir + "/run/checkpoint.mck")) << log;
  // It goes on from there, on two ranks or one.
  test::CommandResult r = run("train stage1 -q --config cpu --steps 100000 --validate-every 0 --threads 1 --batch 8 --data " + toyCache() +
                              " -o " + dir + "/run --resume --stop-after 2");
  EXPECT_EQ(r.code, 0) << r.output;
}

TEST(CliTrainDistributed, ARankThatNeverComesAndMismatchedRanksAreRefused) {
  const std::string dir = test::tempDir("cli-dist-refuse");
  const std::string base = "train stage1 -q --config cpu --steps 5 --threads 1 --batch 4 --data " + toyCache();
  test::CommandResult r = run(base + " -o " + dir + "/a --world-size 2 --rank 0 --master 127.0.0.1:" + std::to_string(freePort()) +
                              " --dist-timeout 2");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "rendezvous")) << r.output;
  r = run(base + " -o " + dir + "/b --world-size 2 --rank 2");
  EXPECT_NE(r.code, 0);
  r = run(base + " -o " + dir + "/c --nproc 2 --world-size 2");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "--nproc starts the workers itself")) << r.output;
  // Ranks that disagree on their flags: named, on both.
  const std::string master = "127.0.0.1:" + std::to_string(freePort());
  const pid_t r1 = spawn(base + " -o " + dir + "/d1 --world-size 2 --rank 1 --lr 0.002 --dist-timeout 60 --master " + master, dir + "/d1.log");
  r = run(base + " -o " + dir + "/d0 --world-size 2 --rank 0 --dist-timeout 60 --master " + master);
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "rank 1's training settings differs from rank 0's")) << r.output;
  EXPECT_EQ(waitFor(r1, 30), 1) << textOf(dir + "/d1.log");
}

TEST(CliTrainDistributed, Stage2SpreadsCharactersOverRanks) {
  const std::string dir = test::tempDir("cli-dist-s2");
  test::CommandResult r = run("train stage1 -q --data " + toyCache() + " -o " + dir + "/s1 --steps 2 --batch 2 --threads 1 --validate-every 0");
  ASSERT_EQ(r.code, 0) << r.output;
  const std::string s2 = "train stage2 -q --data " + toyCache() + " --model " + dir + "/s1/stage1.mocha --steps 18 --batch 4 --threads 1 ";
  // Two characters on two ranks: one each, both in rank 0's bundle.
  r = run(s2 + "--character normal,proud -o " + dir + "/spread --nproc 2");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "character 'normal' (rank 0) added")) << r.output;
  EXPECT_TRUE(contains(r.output, "character 'proud' (rank 1) added")) << r.output;
  r = run("characters --model " + dir + "/spread/model.mocha");
  EXPECT_TRUE(contains(r.output, "normal") && contains(r.output, "proud")) << r.output;
  // One character on two ranks: its batch split (and resumable alone).
  r = run(s2 + "--character proud -o " + dir + "/batch --nproc 2 --stop-after 9");
  ASSERT_EQ(r.code, 0) << r.output;
  r = run(s2 + "--character proud -o " + dir + "/batch --resume");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "character 'proud' added")) << r.output;
}

}  // namespace
}  // namespace mocha
