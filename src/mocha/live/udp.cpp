#include "mocha/live/udp.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "mocha/core/error.h"

namespace mocha::live {

namespace {

sockaddr_in resolve(const UdpAddress& a) {
  sockaddr_in s{};
  s.sin_family = AF_INET;
  s.sin_port = htons(uint16_t(a.port));
  if (inet_pton(AF_INET, a.host.c_str(), &s.sin_addr) == 1) return s;
  addrinfo hints{}, *res = nullptr;
  hints.ai_family = AF_INET;
  hints.ai_socktype = SOCK_DGRAM;
  if (getaddrinfo(a.host.c_str(), nullptr, &hints, &res) != 0 || !res) fail("udp: host '" + a.host + "' does not resolve");
  s.sin_addr = reinterpret_cast<sockaddr_in*>(res->ai_addr)->sin_addr;
  freeaddrinfo(res);
  return s;
}

}  // namespace

std::string UdpAddress::str() const { return host + ":" + std::to_string(port); }

bool parseUdpAddress(const std::string& text, UdpAddress& out, std::string& error, std::string* scheme, bool any_port) {
  std::string rest = text;
  const size_t sep = text.find("://");
  if (sep != std::string::npos) {
    if (scheme) *scheme = text.substr(0, sep);
    rest = text.substr(sep + 3);
  } else if (scheme) {
    scheme->clear();
  }
  const size_t colon = rest.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == rest.size()) {
    error = "'" + text + "' has no HOST:PORT";
    return false;
  }
  const std::string port = rest.substr(colon + 1);
  const int lowest = any_port ? 0 : 1;
  if (port.size() > 5 || port.find_first_not_of("0123456789") != std::string::npos || std::stoi(port) < lowest || std::stoi(port) > 65535) {
    error = "'" + text + "': port '" + port + "' is not " + std::to_string(lowest) + "-65535";
    return false;
  }
  out.host = rest.substr(0, colon);
  out.port = std::stoi(port);
  return true;
}

UdpSocket::UdpSocket(const UdpAddress& local) {
  fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd_ < 0) fail(std::string("udp: no socket (") + std::strerror(errno) + ")");
  const sockaddr_in a = resolve(local);
  if (::bind(fd_, reinterpret_cast<const sockaddr*>(&a), sizeof a) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd_);
    fd_ = -1;
    fail("udp: cannot listen on " + local.str() + " (" + why + ")");
  }
}

UdpSocket::~UdpSocket() {
  if (fd_ >= 0) ::close(fd_);
}

int UdpSocket::port() const {
  sockaddr_in a{};
  socklen_t n = sizeof a;
  if (::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &n) != 0) return 0;
  return ntohs(a.sin_port);
}

void UdpSocket::sendTo(const UdpAddress& to, const void* data, size_t size) {
  const sockaddr_in a = resolve(to);
  if (::sendto(fd_, data, size, 0, reinterpret_cast<const sockaddr*>(&a), sizeof a) < 0)
    fail("udp: cannot send to " + to.str() + " (" + std::strerror(errno) + ")");
}

long UdpSocket::receive(void* buffer, size_t capacity, int timeout_ms, bool* truncated) {
  pollfd p{fd_, POLLIN, 0};
  const int r = ::poll(&p, 1, timeout_ms);
  if (r <= 0 || !(p.revents & POLLIN)) return -1;
  const ssize_t n = ::recv(fd_, buffer, capacity, MSG_TRUNC);
  if (n < 0) return -1;
  if (truncated) *truncated = size_t(n) > capacity;
  return long(std::min<size_t>(size_t(n), capacity));
}

size_t UdpSocket::setReceiveBuffer(size_t bytes) {
  int v = int(std::min<size_t>(bytes, 1u << 30));
  ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &v, sizeof v);
  socklen_t n = sizeof v;
  if (::getsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &v, &n) != 0) return 0;
  return size_t(v);
}

int UdpSocket::waitAny(const std::vector<UdpSocket*>& sockets, int timeout_ms) {
  std::vector<pollfd> p;
  for (const UdpSocket* s : sockets) p.push_back({s->fd_, POLLIN, 0});
  if (::poll(p.data(), nfds_t(p.size()), std::max(0, timeout_ms)) <= 0) return -1;
  for (size_t k = 0; k < p.size(); ++k)
    if (p[k].revents & POLLIN) return int(k);
  return -1;
}

}  // namespace mocha::live
