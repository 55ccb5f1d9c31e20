// A UDP socket for the live protocols (POSIX): bound to a local address, sending to a peer,
// receiving with a timeout, so that a loop never blocks on a silent sender.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace mocha::live {

struct UdpAddress {
  std::string host = "127.0.0.1";  // an IPv4 address or a name ("localhost"); "0.0.0.0": every interface
  int port = 0;                    // 0 when binding: any free port
  std::string str() const;         // "127.0.0.1:39539"
};

// "vmc://HOST:PORT" (also "HOST:PORT"; the scheme is checked by the caller). False with `error`
// naming the part that is wrong (no port, a port outside 1-65535; `any_port`: 0-65535, 0 for an
// address to listen on at any free port).
bool parseUdpAddress(const std::string& text, UdpAddress& out, std::string& error, std::string* scheme = nullptr, bool any_port = false);

class UdpSocket {
 public:
  // Binds to `local` (port 0: any). Throws mocha::Error naming the address when it cannot.
  explicit UdpSocket(const UdpAddress& local);
  ~UdpSocket();
  UdpSocket(const UdpSocket&) = delete;
  UdpSocket& operator=(const UdpSocket&) = delete;

  int port() const;  // the bound port
  // Asks the system for a receive buffer of `bytes` (bursts wait there while the reader is busy);
  // it may grant less (Linux: net.core.rmem_max). Returns what it granted.
  size_t setReceiveBuffer(size_t bytes);
  // Sends one datagram; throws mocha::Error on a host that does not resolve or a send error.
  void sendTo(const UdpAddress& to, const void* data, size_t size);
  // One datagram into `buffer` (at most `capacity` bytes: longer ones are cut, `truncated` set);
  // waits at most `timeout_ms` (0: returns at once). Returns the bytes received, or -1 when
  // nothing came in time.
  long receive(void* buffer, size_t capacity, int timeout_ms, bool* truncated = nullptr);
  // Waits at most `timeout_ms` for a datagram on any of `sockets`; returns the index of one that
  // has one, or -1.
  static int waitAny(const std::vector<UdpSocket*>& sockets, int timeout_ms);

 private:
  int fd_ = -1;
};

}  // namespace mocha::live
