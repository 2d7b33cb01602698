// UDP datagrams (see udp.h).
#include "phonemenet/core/udp.h"

#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "phonemenet/core/errors.h"

namespace phonemenet {

UdpSender::UdpSender(const std::string& address) : address_(address) {
  std::string host, port;
  if (!address.empty() && address.front() == '[') {
    const size_t close = address.find(']');
    if (close == std::string::npos || close + 1 >= address.size() || address[close + 1] != ':')
      throw ConfigError("address " + quote(address) + ": expected [IPv6]:PORT");
    host = address.substr(1, close - 1);
    port = address.substr(close + 2);
  } else {
    const size_t colon = address.rfind(':');
    if (colon == std::string::npos || colon == 0)
      throw ConfigError("address " + quote(address) + ": expected HOST:PORT");
    host = address.substr(0, colon);
    port = address.substr(colon + 1);
  }
  char* end = nullptr;
  const long p = std::strtol(port.c_str(), &end, 10);
  if (port.empty() || *end != '\0' || p < 1 || p > 65535)
    throw ConfigError("address " + quote(address) + ": the port must be a number in 1..65535");
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_DGRAM;
  addrinfo* res = nullptr;
  const int rc = ::getaddrinfo(host.c_str(), port.c_str(), &hints, &res);
  if (rc != 0 || res == nullptr)
    throw DataError("address " + quote(address) + ": cannot resolve " + quote(host) + ": " +
                    ::gai_strerror(rc));
  fd_ = ::socket(res->ai_family, res->ai_socktype, res->ai_protocol);
  if (fd_ < 0) {
    ::freeaddrinfo(res);
    throw DataError("address " + quote(address) + ": cannot open a UDP socket: " + std::strerror(errno));
  }
  peer_.assign(reinterpret_cast<const char*>(res->ai_addr), res->ai_addrlen);
  ::freeaddrinfo(res);
}

UdpSender::~UdpSender() {
  if (fd_ >= 0) ::close(fd_);
}

void UdpSender::send(const std::string& bytes) {
  const ssize_t n =
      ::sendto(fd_, bytes.data(), bytes.size(), 0, reinterpret_cast<const sockaddr*>(peer_.data()),
               static_cast<socklen_t>(peer_.size()));
  // A receiver that is not (yet) listening makes the kernel report ECONNREFUSED on a later send:
  // UDP is fire-and-forget, as the app's stream is, so that is not an error.
  if (n < 0 && errno != ECONNREFUSED) throw DataError("sending to " + address_ + ": " + std::strerror(errno));
}

AddrInfoList resolve_passive(const std::string& host, int port, int socktype) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = socktype;
  hints.ai_flags = AI_PASSIVE;
  addrinfo* res = nullptr;
  const std::string ps = std::to_string(port);
  const int rc = ::getaddrinfo(host.c_str(), ps.c_str(), &hints, &res);
  if (rc != 0 || res == nullptr) throw DataError("cannot resolve " + quote(host) + ": " + ::gai_strerror(rc));
  return AddrInfoList(res, ::freeaddrinfo);
}

UdpReceiver::UdpReceiver(int port, const std::string& host) {
  if (port < 0 || port > 65535) throw ConfigError("port " + std::to_string(port) + " is outside 0..65535");
  const AddrInfoList list = resolve_passive(host, port, SOCK_DGRAM);
  const addrinfo* res = list.get();
  const std::string ps = std::to_string(port);
  fd_ = ::socket(res->ai_family, res->ai_socktype, res->ai_protocol);
  if (fd_ < 0 || ::bind(fd_, res->ai_addr, res->ai_addrlen) != 0) {
    const std::string why = std::strerror(errno);
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
    throw DataError(
        "cannot listen on UDP " + host + ":" + ps + ": " + why +
        (why.find("in use") != std::string::npos ? " (another program has the port; choose --port)" : ""));
  }
  sockaddr_storage bound{};
  socklen_t len = sizeof bound;
  ::getsockname(fd_, reinterpret_cast<sockaddr*>(&bound), &len);
  port_ = bound.ss_family == AF_INET6 ? ntohs(reinterpret_cast<sockaddr_in6*>(&bound)->sin6_port)
                                      : ntohs(reinterpret_cast<sockaddr_in*>(&bound)->sin_port);
}

UdpReceiver::~UdpReceiver() {
  if (fd_ >= 0) ::close(fd_);
}

bool UdpReceiver::receive(std::string* datagram, int timeout_ms) {
  pollfd p{fd_, POLLIN, 0};
  int rc = 0;
  do {
    rc = ::poll(&p, 1, timeout_ms);
  } while (rc < 0 && errno == EINTR);
  if (rc < 0) throw DataError("UDP port " + std::to_string(port_) + ": " + std::strerror(errno));
  if (rc == 0) return false;
  datagram->resize(65536);
  const ssize_t n = ::recv(fd_, datagram->data(), datagram->size(), 0);
  if (n < 0) throw DataError("UDP port " + std::to_string(port_) + ": " + std::strerror(errno));
  datagram->resize(static_cast<size_t>(n));
  return true;
}

}  // namespace phonemenet
