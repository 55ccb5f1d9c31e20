#include "mocha/train/launch.h"

#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <thread>

#include "mocha/core/error.h"
#include "mocha/core/file.h"

namespace mocha::train {

namespace {

volatile sig_atomic_t g_forward = 0;
void onSignal(int) { g_forward = 1; }

int freeLoopbackPort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) fail("--nproc: cannot open a socket (" + std::string(std::strerror(errno)) + ")");
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof a;
  if (bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0) {
    close(fd);
    fail("--nproc: no free loopback port (" + std::string(std::strerror(errno)) + ")");
  }
  close(fd);
  return ntohs(a.sin_port);
}

std::string describe(int status) {
  if (WIFEXITED(status)) return "exited with status " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) return std::string("was killed by signal ") + std::to_string(WTERMSIG(status)) + " (" + strsignal(WTERMSIG(status)) + ")";
  return "stopped";
}

}  // namespace

std::vector<std::string> commandLineWithout(const std::string& flag) {
  const std::string raw = readFile("/proc/self/cmdline");
  std::vector<std::string> argv;
  for (size_t at = 0; at < raw.size();) {
    const size_t end = raw.find('\0', at);
    argv.push_back(raw.substr(at, end == std::string::npos ? std::string::npos : end - at));
    if (end == std::string::npos) break;
    at = end + 1;
  }
  std::vector<std::string> out;
  for (size_t i = 1; i < argv.size(); ++i) {
    if (argv[i] == flag) {
      ++i;  // and its value
      continue;
    }
    if (argv[i].rfind(flag + "=", 0) == 0) continue;
    out.push_back(argv[i]);
  }
  return out;
}

void launchLocalWorkers(const std::vector<std::string>& args, int nproc, double grace_s) {
  if (nproc < 1) fail("--nproc must be at least 1");
  const int port = freeLoopbackPort();
  std::vector<pid_t> pids(static_cast<size_t>(nproc), -1);
  struct sigaction sa {}, old_int {}, old_term {};
  sa.sa_handler = onSignal;
  sigemptyset(&sa.sa_mask);
  g_forward = 0;
  sigaction(SIGINT, &sa, &old_int);
  sigaction(SIGTERM, &sa, &old_term);
  std::fflush(stdout);
  std::fflush(stderr);
  // The workers' argv[0] is this program's path, so that ps and pkill -f name them as they
  // name this process.
  std::string self = "mocha";
  {
    char path[4096];
    const ssize_t n = readlink("/proc/self/exe", path, sizeof path - 1);
    if (n > 0) self.assign(path, size_t(n));
  }
  for (int r = 0; r < nproc; ++r) {
    std::vector<std::string> a = {self};
    a.insert(a.end(), args.begin(), args.end());
    for (const std::string& s : {std::string("--world-size"), std::to_string(nproc), std::string("--rank"), std::to_string(r),
                                 std::string("--master"), "127.0.0.1:" + std::to_string(port)})
      a.push_back(s);
    std::vector<char*> argv;
    for (auto& s : a) argv.push_back(s.data());
    argv.push_back(nullptr);
    const pid_t pid = fork();
    if (pid < 0) {
      for (pid_t p : pids)
        if (p > 0) kill(p, SIGKILL);
      fail("--nproc: cannot start worker " + std::to_string(r) + " (" + std::strerror(errno) + ")");
    }
    if (pid == 0) {
      sigaction(SIGINT, &old_int, nullptr);
      sigaction(SIGTERM, &old_term, nullptr);
      if (r > 0) {
        const int null = open("/dev/null", O_WRONLY);
        if (null >= 0) dup2(null, STDOUT_FILENO);
      }
      setenv(kLocalWorldEnv, std::to_string(nproc).c_str(), 1);
      execv("/proc/self/exe", argv.data());
      std::fprintf(stderr, "mocha: error: --nproc: cannot run worker %d (%s)\n", r, std::strerror(errno));
      _exit(127);
    }
    pids[static_cast<size_t>(r)] = pid;
  }
  // Wait for every worker; forward Ctrl-C; on the first failure stop the rest.
  int running = nproc, failed_rank = -1, failed_status = 0;
  bool forwarded = false;
  auto deadline = std::chrono::steady_clock::time_point::max();
  while (running > 0) {
    if (g_forward && !forwarded) {
      for (pid_t p : pids)
        if (p > 0) kill(p, SIGINT);
      forwarded = true;
    }
    int status = 0;
    const pid_t done = waitpid(-1, &status, WNOHANG);
    if (done > 0) {
      for (int r = 0; r < nproc; ++r)
        if (pids[static_cast<size_t>(r)] == done) {
          pids[static_cast<size_t>(r)] = -1;
          --running;
          const bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0;
          if (!ok && failed_rank < 0) {
            failed_rank = r;
            failed_status = status;
            for (pid_t p : pids)
              if (p > 0) kill(p, SIGINT);  // they checkpoint if they can
            deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(int64_t(grace_s * 1000));
          }
        }
      continue;
    }
    if (done < 0 && errno != EINTR) break;
    if (std::chrono::steady_clock::now() > deadline) {
      for (pid_t p : pids)
        if (p > 0) kill(p, SIGKILL);
      deadline = std::chrono::steady_clock::time_point::max();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  sigaction(SIGINT, &old_int, nullptr);
  sigaction(SIGTERM, &old_term, nullptr);
  if (failed_rank >= 0)
    fail("--nproc: worker " + std::to_string(failed_rank) + " of " + std::to_string(nproc) + " " + describe(failed_status) +
         "; the others were stopped (its own message is above)");
}

}  // namespace mocha::train
