#pragma once
/// UDP datagrams (POSIX sockets), for Live Link streaming and its receiver.
///
///   UdpSender out("127.0.0.1:11111");          // HOST:PORT, names resolved once
///   out.send(bytes);
///   UdpReceiver in(0);                          // 0 = any free port, see port()
///   std::string d;
///   if (in.receive(&d, 500)) ...               // false after 500 ms without a datagram
#include <netdb.h>

#include <cstdint>
#include <memory>
#include <string>

namespace phonemenet {

/// The addresses to bind a passive socket of `socktype` (SOCK_DGRAM, SOCK_STREAM) to host:port,
/// freed with freeaddrinfo. DataError naming the host when it does not resolve. (UdpReceiver and the
/// TCP server of `phonemenet view`.)
using AddrInfoList = std::unique_ptr<addrinfo, void (*)(addrinfo*)>;
AddrInfoList resolve_passive(const std::string& host, int port, int socktype);

class UdpSender {
 public:
  /// "HOST:PORT" (IPv4/IPv6 literal or name; "[::1]:11111" for IPv6). ConfigError for a malformed
  /// address or a port outside 1..65535, DataError when the host does not resolve.
  explicit UdpSender(const std::string& address);
  ~UdpSender();
  UdpSender(const UdpSender&) = delete;
  UdpSender& operator=(const UdpSender&) = delete;
  /// Sends one datagram. DataError naming the address when the kernel refuses it.
  void send(const std::string& bytes);
  const std::string& address() const { return address_; }

 private:
  int fd_ = -1;
  std::string address_;
  std::string peer_;  // sockaddr bytes
};

class UdpReceiver {
 public:
  /// Binds `port` (0 = a free one) on `host` ("127.0.0.1" by default; "0.0.0.0" for every
  /// interface). DataError naming the port when it is in use or cannot be bound.
  explicit UdpReceiver(int port, const std::string& host = "127.0.0.1");
  ~UdpReceiver();
  UdpReceiver(const UdpReceiver&) = delete;
  UdpReceiver& operator=(const UdpReceiver&) = delete;
  /// The bound port.
  int port() const { return port_; }
  /// Waits up to `timeout_ms` (< 0: forever) for one datagram; false on timeout.
  bool receive(std::string* datagram, int timeout_ms);

 private:
  int fd_ = -1;
  int port_ = 0;
};

}  // namespace phonemenet
