// The local web server of `phonemenet view` (see server.h). cpp-httplib (Debian's libcpp-httplib-dev)
// parses requests and routes them; the connection around each request is ours: a stream with
// deadlines and a size budget, one request per connection, a per-client limit and a bounded pool.
#include "phonemenet/view/server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <httplib.h>
#include <ifaddrs.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <functional>
#include <list>
#include <map>
#include <mutex>
#include <set>
#include <thread>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/process.h"
#include "phonemenet/core/udp.h"

namespace phonemenet {

namespace fs = std::filesystem;

namespace view_server_detail {

using Clock = std::chrono::steady_clock;

bool page_ok(const fs::path& dir) {
  return fs::is_regular_file(dir / "index.html") && fs::is_regular_file(dir / "viewer.js");
}

/// Binds a TCP socket to host:port the way the server will, to get the reason when it cannot.
void probe_port(const std::string& host, int port) {
  const AddrInfoList list = resolve_passive(host, port, SOCK_STREAM);
  const std::string service = std::to_string(port);
  std::string why;
  for (const addrinfo* a = list.get(); a; a = a->ai_next) {
    const int s = ::socket(a->ai_family, a->ai_socktype, a->ai_protocol);
    if (s < 0) continue;
    int yes = 1;
    setsockopt(s, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
    const int rc = ::bind(s, a->ai_addr, a->ai_addrlen);
    const int err = errno;
    ::close(s);
    if (rc == 0) return;
    why = err == EADDRINUSE
              ? "the port is in use (another `phonemenet view`? give --port N, or --port 0 for any free one)"
              : std::strerror(err);
  }
  throw DataError("view: cannot listen on " + host + ":" + service + ": " +
                  (why.empty() ? "no address" : why));
}

std::string content_type(const std::string& path) {
  const std::string ext = fs::path(path).extension().string();
  if (ext == ".html") return "text/html; charset=utf-8";
  if (ext == ".js") return "text/javascript; charset=utf-8";
  if (ext == ".css") return "text/css; charset=utf-8";
  if (ext == ".json") return "application/json";
  if (ext == ".glb") return "model/gltf-binary";
  if (ext == ".wav") return "audio/wav";
  return "application/octet-stream";
}

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool starts_with(const std::string& s, const std::string& prefix) {
  return s.compare(0, prefix.size(), prefix) == 0;
}

/// The numeric address of `sa` ("1.2.3.4", "::1"; an IPv4-mapped IPv6 address as IPv4; no scope).
std::string numeric_host(const sockaddr* sa, socklen_t len) {
  char host[NI_MAXHOST] = {0};
  if (::getnameinfo(sa, len, host, sizeof(host), nullptr, 0, NI_NUMERICHOST) != 0) return "";
  std::string h = host;
  if (const size_t pct = h.find('%'); pct != std::string::npos) h.resize(pct);
  if (starts_with(h, "::ffff:") && h.find('.') != std::string::npos) h = h.substr(7);
  return h;
}

bool is_loopback(const sockaddr* sa) {
  if (sa->sa_family == AF_INET)
    return (ntohl(reinterpret_cast<const sockaddr_in*>(sa)->sin_addr.s_addr) >> 24) == 127;
  if (sa->sa_family == AF_INET6) {
    const in6_addr& a = reinterpret_cast<const sockaddr_in6*>(sa)->sin6_addr;
    return IN6_IS_ADDR_LOOPBACK(&a) || (IN6_IS_ADDR_V4MAPPED(&a) && a.s6_addr[12] == 127);
  }
  return false;
}

bool is_wildcard(const std::string& host) {
  return host.empty() || host == "0.0.0.0" || host == "::";
}

/// "host:port" as a Host header gives it (IPv6 in brackets), lower case.
std::string host_port(const std::string& host, int port) {
  const std::string h = host.find(':') != std::string::npos && host.front() != '[' ? "[" + host + "]" : host;
  return lower(h) + ":" + std::to_string(port);
}

/// This machine's interface addresses (numeric), loopback ones last.
std::vector<std::string> interface_addresses() {
  std::vector<std::string> out, loop;
  ifaddrs* list = nullptr;
  if (::getifaddrs(&list) != 0) return out;
  for (const ifaddrs* a = list; a; a = a->ifa_next) {
    if (!a->ifa_addr || (a->ifa_addr->sa_family != AF_INET && a->ifa_addr->sa_family != AF_INET6)) continue;
    const socklen_t len = a->ifa_addr->sa_family == AF_INET ? sizeof(sockaddr_in) : sizeof(sockaddr_in6);
    const std::string h = numeric_host(a->ifa_addr, len);
    if (h.empty()) continue;
    auto& dst = is_loopback(a->ifa_addr) ? loop : out;
    if (std::find(dst.begin(), dst.end(), h) == dst.end()) dst.push_back(h);
  }
  ::freeifaddrs(list);
  // IPv4 first (the address a URL is likeliest to work with), then IPv6.
  std::stable_partition(out.begin(), out.end(),
                        [](const std::string& h) { return h.find(':') == std::string::npos; });
  out.insert(out.end(), loop.begin(), loop.end());
  return out;
}

/// 128 bits from /dev/urandom, as 32 hex digits.
std::string random_token() {
  std::ifstream in("/dev/urandom", std::ios::binary);
  unsigned char b[16];
  if (!in.read(reinterpret_cast<char*>(b), sizeof(b)))
    throw DataError("view: cannot read /dev/urandom for the session token");
  static const char* hex = "0123456789abcdef";
  std::string t;
  for (unsigned char c : b) {
    t += hex[c >> 4];
    t += hex[c & 15];
  }
  return t;
}

const char* reason(int status) {
  switch (status) {
    case 400:
      return "Bad Request";
    case 403:
      return "Forbidden";
    case 404:
      return "Not Found";
    case 405:
      return "Method Not Allowed";
    case 408:
      return "Request Timeout";
    case 413:
      return "Payload Too Large";
    case 414:
      return "URI Too Long";
    case 416:
      return "Range Not Satisfiable";
    case 431:
      return "Request Header Fields Too Large";
    case 500:
      return "Internal Server Error";
    case 503:
      return "Service Unavailable";
    default:
      return "Error";
  }
}

/// The headers every response carries.
const httplib::Headers& security_headers() {
  static const httplib::Headers h = {{"X-Content-Type-Options", "nosniff"},
                                     {"Referrer-Policy", "no-referrer"},
                                     {"X-Frame-Options", "DENY"},
                                     {"Cache-Control", "no-store"}};
  return h;
}

/// One request's connection: reads within a deadline and a byte budget (or until cut()), writes
/// within a deadline and with progress at least every `write_timeout` (else the client is dropped),
/// and gives up at once when the server stops.
class GuardedStream final : public httplib::Stream {
 public:
  GuardedStream(int sock, Clock::time_point read_deadline, Clock::time_point write_deadline,
                std::chrono::milliseconds write_timeout, size_t budget, const std::atomic<bool>& stopping)
      : sock_(sock),
        read_deadline_(read_deadline),
        write_deadline_(write_deadline),
        write_timeout_(write_timeout),
        budget_(budget),
        stopping_(stopping) {}

  bool is_readable() const override { return off_ < len_ || wait(POLLIN, read_deadline_); }
  bool is_writable() const override { return wait(POLLOUT, write_until()); }
  /// Ends the reading at once (another connection takes this one's slot): the request gets 408.
  void cut() { cut_ = true; }

  ssize_t read(char* ptr, size_t size) override {
    if (off_ == len_) {
      if (budget_ == 0) {
        too_big_ = true;
        return -1;
      }
      if (!wait(POLLIN, read_deadline_)) return -1;
      ssize_t r;
      do r = ::recv(sock_, buf_, std::min(sizeof(buf_), budget_), 0);
      while (r < 0 && errno == EINTR);
      if (r <= 0) return r;
      budget_ -= static_cast<size_t>(r);
      off_ = 0;
      len_ = static_cast<size_t>(r);
    }
    const size_t n = std::min(size, len_ - off_);
    std::memcpy(ptr, buf_ + off_, n);
    off_ += n;
    return static_cast<ssize_t>(n);
  }

  /// All of `size` bytes or -1: httplib takes any other count as success. Never blocks in send (a
  /// client that does not read would hold the thread): waits for room, at most write_timeout_ each.
  ssize_t write(const char* ptr, size_t size) override {
    size_t off = 0;
    while (off < size) {
      if (!wait(POLLOUT, write_until())) return -1;
      const ssize_t r =
          ::send(sock_, ptr + off, std::min<size_t>(size - off, 65536), MSG_NOSIGNAL | MSG_DONTWAIT);
      if (r < 0 && (errno == EINTR || errno == EAGAIN || errno == EWOULDBLOCK)) continue;
      if (r <= 0) return -1;
      off += static_cast<size_t>(r);
      written_ += static_cast<size_t>(r);
    }
    return static_cast<ssize_t>(size);
  }
  using httplib::Stream::write;

  void get_remote_ip_and_port(std::string& ip, int& port) const override { address(true, ip, port); }
  void get_local_ip_and_port(std::string& ip, int& port) const override { address(false, ip, port); }
  int socket() const override { return sock_; }

  bool timed_out() const { return timed_out_; }
  bool too_big() const { return too_big_; }
  size_t written() const { return written_; }

 private:
  Clock::time_point write_until() const { return std::min(write_deadline_, Clock::now() + write_timeout_); }
  /// Waits for `events` until `deadline` (false after it, when the server stops, or, reading, when cut).
  bool wait(short events, Clock::time_point deadline) const {
    for (;;) {
      if (stopping_) return false;
      if (events == POLLIN && cut_) {
        timed_out_ = true;
        return false;
      }
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
      if (left <= 0) {
        if (events == POLLIN) timed_out_ = true;  // a write that stalls is dropped, not answered 408
        return false;
      }
      pollfd p{sock_, events, 0};
      const int rc = ::poll(&p, 1, static_cast<int>(std::min<long long>(left, 200)));
      if (rc > 0) return true;  // ready, or an error / hang-up the next call reports
      if (rc < 0 && errno != EINTR) return false;
    }
  }
  void address(bool remote, std::string& ip, int& port) const {
    sockaddr_storage ss{};
    socklen_t len = sizeof(ss);
    const int rc = remote ? ::getpeername(sock_, reinterpret_cast<sockaddr*>(&ss), &len)
                          : ::getsockname(sock_, reinterpret_cast<sockaddr*>(&ss), &len);
    ip.clear();
    port = -1;
    if (rc != 0) return;
    ip = numeric_host(reinterpret_cast<sockaddr*>(&ss), len);
    port = ss.ss_family == AF_INET ? ntohs(reinterpret_cast<sockaddr_in*>(&ss)->sin_port)
                                   : ntohs(reinterpret_cast<sockaddr_in6*>(&ss)->sin6_port);
  }

  int sock_;
  Clock::time_point read_deadline_, write_deadline_;
  std::chrono::milliseconds write_timeout_;
  size_t budget_;
  const std::atomic<bool>& stopping_;
  char buf_[4096];
  size_t off_ = 0, len_ = 0, written_ = 0;
  mutable bool timed_out_ = false;
  bool too_big_ = false;
  std::atomic<bool> cut_{false};
};

/// The Range header of the request this thread serves, parsed by us (httplib's own ranges are cleared
/// before routing, so that it never slices or builds a multipart response).
struct ByteRange {
  bool present = false;  ///< a Range header came
  bool bad = false;      ///< several ranges, or one that does not parse: 416
  long long first = -1,
            last = -1;  ///< bytes=first-last; first -1: the last `last` bytes; last -1: to the end
};

thread_local bool t_reject = false;              // the pool is full: close the connection at once
thread_local GuardedStream* t_stream = nullptr;  // the connection this thread serves
thread_local bool t_parsed = false;              // its request line and headers were parsed (setup ran)
thread_local ByteRange t_range;                  // its Range header

/// `Range: bytes=A-B`, `bytes=A-`, `bytes=-N` (one range, digits only, spaces around allowed).
ByteRange parse_byte_range(const std::string& value) {
  ByteRange r;
  r.present = true;
  r.bad = true;
  auto trim = [](std::string t) {
    while (!t.empty() && (t.front() == ' ' || t.front() == '\t')) t.erase(t.begin());
    while (!t.empty() && (t.back() == ' ' || t.back() == '\t')) t.pop_back();
    return t;
  };
  const std::string v = trim(value);
  if (v.compare(0, 6, "bytes=") != 0 || v.find(',') != std::string::npos) return r;
  const std::string spec = trim(v.substr(6));
  const size_t dash = spec.find('-');
  if (dash == std::string::npos) return r;
  auto number = [](const std::string& t, long long* out) {
    if (t.empty() || t.size() > 18) return false;
    for (char c : t)
      if (c < '0' || c > '9') return false;
    *out = std::stoll(t);
    return true;
  };
  const std::string a = trim(spec.substr(0, dash)), b = trim(spec.substr(dash + 1));
  if (a.empty()) {
    if (!number(b, &r.last) || r.last == 0) return r;  // bytes=-N: the last N bytes
  } else {
    if (!number(a, &r.first)) return r;
    if (!b.empty() && (!number(b, &r.last) || r.last < r.first)) return r;
  }
  r.bad = false;
  return r;
}

/// Who a connection is for the per-client limit: its IPv4 /24 or IPv6 /64 (an IPv4-mapped address
/// as IPv4); every loopback address (127.0.0.0/8, ::1) is one client, this machine.
std::string client_key(int sock) {
  sockaddr_storage ss{};
  socklen_t len = sizeof(ss);
  if (::getpeername(sock, reinterpret_cast<sockaddr*>(&ss), &len) != 0) return "?";
  const sockaddr* sa = reinterpret_cast<const sockaddr*>(&ss);
  if (is_loopback(sa)) return "this machine (loopback)";
  uint32_t v4 = 0;
  bool ipv4 = false;
  if (ss.ss_family == AF_INET) {
    v4 = ntohl(reinterpret_cast<const sockaddr_in*>(sa)->sin_addr.s_addr);
    ipv4 = true;
  } else if (ss.ss_family == AF_INET6) {
    const in6_addr& a = reinterpret_cast<const sockaddr_in6*>(sa)->sin6_addr;
    if (IN6_IS_ADDR_V4MAPPED(&a)) {
      v4 = (uint32_t{a.s6_addr[12]} << 24) | (uint32_t{a.s6_addr[13]} << 16) | (uint32_t{a.s6_addr[14]} << 8);
      ipv4 = true;
    } else {
      char buf[64];
      std::snprintf(buf, sizeof(buf), "%x:%x:%x:%x::/64", (a.s6_addr[0] << 8) | a.s6_addr[1],
                    (a.s6_addr[2] << 8) | a.s6_addr[3], (a.s6_addr[4] << 8) | a.s6_addr[5],
                    (a.s6_addr[6] << 8) | a.s6_addr[7]);
      return buf;
    }
  }
  if (!ipv4) return "?";
  return std::to_string(v4 >> 24) + "." + std::to_string((v4 >> 16) & 255) + "." +
         std::to_string((v4 >> 8) & 255) + ".0/24";
}

/// Writes a whole response (status line, headers, a short text body) without httplib.
void write_plain(GuardedStream& strm, int status, const std::string& body) {
  std::string r = "HTTP/1.1 " + std::to_string(status) + " " + reason(status) + "\r\n";
  r += "Content-Type: text/plain; charset=utf-8\r\nContent-Length: " + std::to_string(body.size()) +
       "\r\nConnection: close\r\n";
  for (const auto& [k, v] : security_headers()) r += k + ": " + v + "\r\n";
  r += "\r\n" + body;
  size_t off = 0;
  while (off < r.size()) {
    const ssize_t n = strm.write(r.data() + off, r.size() - off);
    if (n <= 0) return;
    off += static_cast<size_t>(n);
  }
}

/// Closes after the response: our side first, then what the client still sends is read (up to
/// 64 KiB or `linger_ms`), so that the kernel does not answer unread bytes with a reset that
/// discards the response before the client has read it.
void close_gently(int sock, const std::atomic<bool>& stopping, int linger_ms) {
  ::shutdown(sock, SHUT_WR);
  const auto until = Clock::now() + std::chrono::milliseconds(linger_ms);
  char buf[4096];
  size_t drained = 0;
  while (!stopping && drained < 65536 && Clock::now() < until) {
    pollfd p{sock, POLLIN, 0};
    if (::poll(&p, 1, std::min(linger_ms, 100)) <= 0) continue;
    const ssize_t n = ::recv(sock, buf, sizeof(buf), 0);
    if (n <= 0) break;
    drained += static_cast<size_t>(n);
  }
  ::close(sock);
}

/// A fixed pool of threads with a bounded queue: a connection beyond it is closed at once (in the
/// accepting thread), so that a flood neither grows memory nor delays the connections already queued.
class BoundedPool final : public httplib::TaskQueue {
 public:
  BoundedPool(size_t threads, size_t max_queued, std::function<void()> idle)
      : max_queued_(max_queued), idle_(std::move(idle)) {
    for (size_t k = 0; k < threads; ++k) threads_.emplace_back([this] { work(); });
  }
  void enqueue(std::function<void()> fn) override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!shutdown_ && jobs_.size() < max_queued_) {
        jobs_.push_back(std::move(fn));
        cond_.notify_one();
        return;
      }
    }
    t_reject = true;
    fn();
    t_reject = false;
  }
  void shutdown() override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      shutdown_ = true;
    }
    cond_.notify_all();
    for (auto& t : threads_) t.join();
    threads_.clear();
  }
  void on_idle() override { idle_(); }

 private:
  void work() {
    for (;;) {
      std::function<void()> fn;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        cond_.wait(lock, [this] { return shutdown_ || !jobs_.empty(); });
        if (jobs_.empty()) return;
        fn = std::move(jobs_.front());
        jobs_.pop_front();
      }
      fn();
    }
  }
  size_t max_queued_;
  std::function<void()> idle_;
  std::vector<std::thread> threads_;
  std::deque<std::function<void()>> jobs_;
  std::mutex mutex_;
  std::condition_variable cond_;
  bool shutdown_ = false;
};

/// httplib's server with our connection handling (one request per connection, see GuardedStream).
class GuardedServer final : public httplib::Server {
 public:
  explicit GuardedServer(const ViewServerOptions& o) : options_(o) {
    new_task_queue = [this] {
      // Called every idle interval of the accept loop: a stop() that came before the loop ran ends it.
      return new BoundedPool(static_cast<size_t>(options_.threads), static_cast<size_t>(options_.max_queued),
                             [this] {
                               if (stopping) stop();
                             });
    };
    set_idle_interval(0, 200000);
  }
  std::atomic<bool> stopping{false};

 private:
  /// A connection being served: its client, and whether it holds a slot of that client's count.
  struct Slot {
    std::string client;
    GuardedStream* strm = nullptr;
    bool counted = false;
  };

  /// Takes this connection's headers off the receiving list (they arrived, or it ends). Under mutex_.
  void done_receiving(Slot* slot) { receiving_.remove(slot); }

  /// Cuts `victim` (still receiving its headers) off: it gets 408. Under mutex_.
  void cut(Slot* victim) {
    victim->strm->cut();
    receiving_.remove(victim);
  }

  bool process_and_close_socket(socket_t sock) override {
    if (t_reject || stopping) {
      ::close(sock);
      return false;
    }
    const auto start = Clock::now();
    const auto read_deadline = start + std::chrono::milliseconds(options_.request_timeout_ms);
    GuardedStream strm(
        sock, read_deadline, read_deadline + std::chrono::milliseconds(options_.response_timeout_ms),
        std::chrono::milliseconds(options_.write_timeout_ms), options_.max_request_bytes, stopping);
    Slot slot;
    slot.client = client_key(sock);
    slot.strm = &strm;
    bool over = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      int& n = active_[slot.client];
      if (n >= options_.max_connections_per_client) {
        // The client's oldest connection still sending its headers gives its slot to this one
        // (a trickler cannot lock its own machine's browser out); none: 503.
        Slot* victim = nullptr;
        for (Slot* s : receiving_)
          if (s->client == slot.client) {
            victim = s;
            break;
          }
        if (victim) {
          cut(victim);
          victim->counted = false;
          --n;
        } else {
          over = true;
        }
      }
      if (!over) {
        ++n;
        slot.counted = true;
        // Too many connections sending headers, from all clients: the oldest is cut off.
        if (receiving_.size() >= static_cast<size_t>(options_.max_receiving)) cut(receiving_.front());
        receiving_.push_back(&slot);
      }
    }
    bool ok = false;
    if (over) {
      write_plain(strm, 503,
                  "503: too many connections from " + slot.client + " at once (at most " +
                      std::to_string(options_.max_connections_per_client) + ")\n");
    } else {
      t_stream = &strm;
      t_parsed = false;
      t_range = ByteRange();
      bool closed = false;
      ok = process_request(strm, /*close_connection=*/true, closed, [this, &slot](httplib::Request& req) {
        {
          std::lock_guard<std::mutex> lock(mutex_);
          done_receiving(&slot);
        }
        t_parsed = true;
        // Ranges are ours (one at most, see ByteRange): httplib never sees any.
        if (req.has_header("Range")) t_range = parse_byte_range(req.get_header_value("Range"));
        req.ranges.clear();
      });
      t_stream = nullptr;
      if (strm.written() == 0 && strm.timed_out())
        write_plain(strm, 408, "408: the request did not arrive in time\n");
      else if (strm.written() == 0 && strm.too_big())
        write_plain(strm, 431, "431: the request line and headers are too long\n");
      std::lock_guard<std::mutex> lock(mutex_);
      done_receiving(&slot);
      if (slot.counted && --active_[slot.client] <= 0) active_.erase(slot.client);
    }
    close_gently(sock, stopping, over ? 100 : 500);  // a refused client gets less of our time
    return ok;
  }

  ViewServerOptions options_;
  std::mutex mutex_;
  std::map<std::string, int> active_;  // connections holding a slot, per client (client_key)
  std::list<Slot*> receiving_;         // connections still sending their headers, oldest first
};

/// The file `file` (canonical, inside the canonical folder `root`) opened from `root` one component
/// at a time, following no symlink: its descriptor (and `size`) if it is still a regular file. -1 (and
/// `why`) when any component is gone or now a symlink, or the file is no longer a regular file.
int open_inside(const std::string& root, const std::string& file, size_t* size, std::string* why) {
  const fs::path rel = fs::path(file).lexically_relative(root);
  std::vector<std::string> parts;
  for (const auto& c : rel) parts.push_back(c.string());
  if (root.empty() || parts.empty() || parts.front() == ".." || rel.is_absolute()) {
    *why = "not inside the folder given";
    return -1;
  }
  int dir = ::open(root.c_str(), O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
  for (size_t k = 0; dir >= 0 && k + 1 < parts.size(); ++k) {
    const int next = ::openat(dir, parts[k].c_str(), O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
    ::close(dir);
    dir = next;
  }
  if (dir < 0) {
    *why = "a folder on its way is gone or now a symlink (not followed)";
    return -1;
  }
  const int fd =
      ::openat(dir, parts.back().c_str(), O_RDONLY | O_NOFOLLOW | O_CLOEXEC | O_NONBLOCK | O_NOCTTY);
  const int err = errno;
  ::close(dir);
  if (fd < 0) {
    *why = err == ELOOP ? "now a symlink (not followed)" : "gone";
    return -1;
  }
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    *why = "no longer a regular file";
    return -1;
  }
  *size = static_cast<size_t>(st.st_size);
  return fd;
}

/// A descriptor closed when the last response part holding it is gone.
struct OpenFile {
  explicit OpenFile(int f) : fd(f) {}
  ~OpenFile() { ::close(fd); }
  OpenFile(const OpenFile&) = delete;
  OpenFile& operator=(const OpenFile&) = delete;
  int fd;
};

/// Streams bytes [first, first + length) of `fd`: 64 KiB at a time read with pread as the client
/// takes them (memory per request is bounded whatever the file's size). A file that shrinks under
/// the response ends it (the client sees a short body).
void stream_file(httplib::Response& res, int fd, size_t first, size_t length, const std::string& type) {
  auto file = std::make_shared<OpenFile>(fd);
  if (length == 0) {
    res.set_content("", type);
    return;
  }
  res.set_content_provider(length, type, [file, first](size_t offset, size_t want, httplib::DataSink& sink) {
    std::vector<char> buf(std::min<size_t>(want, 65536));
    ssize_t n;
    do n = ::pread(file->fd, buf.data(), buf.size(), static_cast<off_t>(first + offset));
    while (n < 0 && errno == EINTR);
    return n > 0 && sink.write(buf.data(), static_cast<size_t>(n));
  });
}

using HandlerResponse = httplib::Server::HandlerResponse;

HandlerResponse refuse(httplib::Response& res, int status, const std::string& body) {
  res.status = status;
  res.set_content(body, "text/plain; charset=utf-8");
  return HandlerResponse::Handled;
}

}  // namespace view_server_detail

std::string find_viewer_page() {
  using view_server_detail::page_ok;
  if (const char* env = std::getenv("PHONEMENET_VIEWER_DIR"); env && *env) {
    if (!page_ok(env))
      throw DataError(std::string("PHONEMENET_VIEWER_DIR=") + env + ": no index.html and viewer.js there");
    return fs::absolute(env).string();
  }
  fs::path exe;
  try {
    exe = executable_path();
  } catch (const DataError& e) {
    throw DataError(std::string("view: cannot locate this executable to find the viewer page (") + e.what() +
                    "); set PHONEMENET_VIEWER_DIR");
  }
  const fs::path page = exe.parent_path().parent_path() / "share" / "phonemenet" / "viewer";
  if (page_ok(page)) return page.string();
  throw DataError("view: the viewer page was not built (expected " + page.string() +
                  "/index.html): it is bundled at build time with node and npm (apt install nodejs npm, "
                  "then cmake --preset release && cmake --build --preset release)");
}

struct ViewServer::Impl {
  ViewSession session;
  ViewServerOptions options;
  std::unique_ptr<view_server_detail::GuardedServer> server;
  int port = 0;
  std::string session_json;
  bool loopback = true;
  std::string token, base;  // base: "" on loopback, else "/<token>"
  std::set<std::string> hosts;
  std::string url_host;
};

ViewServer::ViewServer(ViewSession session, ViewServerOptions options) : impl_(std::make_unique<Impl>()) {
  using namespace view_server_detail;
  Impl& m = *impl_;
  m.session = std::move(session);
  m.options = std::move(options);
  const ViewServerOptions& o = m.options;
  if (o.port < 0 || o.port > 65535)
    throw ConfigError("view: --port " + std::to_string(o.port) + ": expected 0..65535");
  if (o.request_timeout_ms <= 0 || o.response_timeout_ms <= 0 || o.write_timeout_ms <= 0 ||
      o.max_connections_per_client <= 0 || o.max_receiving <= 0 || o.threads <= 0 || o.max_queued < 0 ||
      o.max_request_bytes < 256)
    throw ConfigError(
        "view: the server's limits must be positive (timeouts, connections, threads, request bytes)");
  const std::string page = o.page.empty() ? find_viewer_page() : o.page;
  m.session_json = m.session.to_json().dump();

  // Loopback when every address the host names is; then no token is needed.
  m.loopback = !is_wildcard(o.host);
  std::vector<std::string> resolved;
  if (m.loopback) {
    try {
      const AddrInfoList list = resolve_passive(o.host, 0, SOCK_STREAM);
      for (const addrinfo* a = list.get(); a; a = a->ai_next) {
        m.loopback = m.loopback && is_loopback(a->ai_addr);
        resolved.push_back(numeric_host(a->ai_addr, a->ai_addrlen));
      }
    } catch (const DataError& e) {
      throw DataError("view: --host " + o.host + ": " + e.what());
    }
  }
  if (!m.loopback) {
    m.token = random_token();
    m.base = "/" + m.token;
  }

  m.server = std::make_unique<GuardedServer>(o);
  httplib::Server& svr = *m.server;
  // SO_REUSEADDR only: httplib's default adds SO_REUSEPORT, which lets a second server share the port.
  svr.set_socket_options([](socket_t s) {
    int yes = 1;
    setsockopt(s, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  });
  svr.set_default_headers(security_headers());
  svr.set_payload_max_length(0);
  svr.set_keep_alive_max_count(1);

  svr.set_pre_routing_handler([&m](const httplib::Request& req, httplib::Response& res) {
    if (req.get_header_value_count("Host") > 1)
      return refuse(res, 400, "400: two Host headers (which one is meant is ambiguous)\n");
    const std::string host = lower(req.get_header_value("Host"));
    if (!m.hosts.count(host))
      return refuse(res, 403,
                    "403: " + (host.empty() ? std::string("no Host header") : "Host " + quote(host, 80)) +
                        ": not this viewer's address\n");
    if (req.method != "GET" && req.method != "HEAD") {
      res.set_header("Allow", "GET, HEAD");
      return refuse(res, 405, "405: only GET and HEAD\n");
    }
    if (req.has_header("Transfer-Encoding") ||
        (req.has_header("Content-Length") && req.get_header_value("Content-Length") != "0"))
      return refuse(res, 413, "413: no request bodies here\n");
    if (req.get_header_value_count("Range") > 1 || t_range.bad)
      return refuse(res, 416,
                    "416: one byte range at most (Range: bytes=A-B, bytes=A- or bytes=-N), not " +
                        quote(req.get_header_value("Range"), 80) + "\n");
    std::string path = req.path;
    if (path == "/favicon.ico") {  // browsers ask at the root, without the token: nothing there
      res.status = 204;
      return HandlerResponse::Handled;
    }
    if (!m.base.empty()) {
      // Every URL starts with /<token>/ (compared in constant time).
      unsigned diff = path.size() < m.base.size() ? 1u : 0u;
      for (size_t k = 0; k < m.base.size(); ++k)
        diff |= static_cast<unsigned>(static_cast<unsigned char>(k < path.size() ? path[k] : 0) ^
                                      static_cast<unsigned char>(m.base[k]));
      if (diff != 0 || (path.size() > m.base.size() && path[m.base.size()] != '/'))
        return refuse(res, 403,
                      "403: open the URL `phonemenet view` printed (it holds the session's token)\n");
      if (path.size() == m.base.size()) {
        res.set_redirect(m.base + "/");
        return HandlerResponse::Handled;
      }
      path = path.substr(m.base.size());
    }
    if (starts_with(path, "/api/") || starts_with(path, "/files/")) {
      const std::string origin = lower(req.get_header_value("Origin"));
      if (req.has_header("Origin") && origin != "http://" + host)
        return refuse(res, 403, "403: a request from another origin\n");
      const std::string site = lower(req.get_header_value("Sec-Fetch-Site"));
      if (!site.empty() && site != "same-origin" && site != "none")
        return refuse(res, 403, "403: a request from another site\n");
    }
    return HandlerResponse::Unhandled;
  });
  svr.set_error_handler(
      httplib::Server::HandlerWithResponse([](const httplib::Request&, httplib::Response& res) {
        if (!t_parsed) {
          // Refused while parsing (a bad request line, a Range httplib cannot parse, ...): the ranges
          // it parsed so far must not be applied to this body (Unhandled: it applies none).
          if (t_stream && t_stream->timed_out()) res.status = 408;
          if (t_stream && t_stream->too_big()) res.status = 431;
          const std::string body = std::to_string(res.status) + ": " + reason(res.status) + "\n";
          res.set_content(body, "text/plain; charset=utf-8");
          res.set_header("Content-Length", std::to_string(body.size()));
          return HandlerResponse::Unhandled;
        }
        if (t_stream && t_stream->timed_out()) {
          res.status = 408;
          res.body.clear();
        } else if (t_stream && t_stream->too_big()) {
          res.status = 431;
          res.body.clear();
        }
        if (res.body.empty())
          res.set_content(std::to_string(res.status) + ": " + reason(res.status) + "\n",
                          "text/plain; charset=utf-8");
        return HandlerResponse::Handled;
      }));
  svr.set_exception_handler([](const httplib::Request&, httplib::Response& res, std::exception_ptr) {
    res.status = 500;
    res.set_content("500: the server failed on this request\n", "text/plain; charset=utf-8");
  });

  for (const char* f : {"index.html", "viewer.js", "viewer.css", "manifest.json"}) {
    const std::string file = (fs::path(page) / f).string();
    const std::string route = m.base + (std::string(f) == "index.html" ? "/" : std::string("/") + f);
    svr.Get(route, [file](const httplib::Request&, httplib::Response& res) {
      if (!fs::is_regular_file(file)) {
        res.status = 404;
        return;
      }
      res.set_content(read_file_bytes(file), content_type(file));
    });
  }
  svr.Get(m.base + "/api/session", [&m](const httplib::Request&, httplib::Response& res) {
    res.set_content(m.session_json, "application/json");
  });
  svr.Get(m.base + R"(/files/(\d{1,9})/(glb|wav|weights|rig))",
          [&m](const httplib::Request& req, httplib::Response& res) {
            const size_t k = std::stoul(req.matches[1]);
            const std::string what = req.matches[2];
            const std::string id = "files/" + std::to_string(k) + "/" + what;
            if (k >= m.session.panels.size()) {
              refuse(res, 404, "404: no panel " + std::to_string(k) + "\n");
              return;
            }
            const ViewPanel& p = m.session.panels[k];
            const std::string& file = what == "glb"       ? p.glb
                                      : what == "wav"     ? p.wav
                                      : what == "weights" ? p.weights
                                                          : p.rig_glb;
            if (file.empty()) {
              refuse(res, 404, "404: no " + what + " for this panel\n");
              return;
            }
            std::string why;
            size_t size = 0;
            const int fd = open_inside(p.root, file, &size, &why);
            if (fd < 0) {
              refuse(res, 404, "404: " + id + ": " + why + "\n");
              return;
            }
            res.set_header("Accept-Ranges", "bytes");
            if (!t_range.present) {
              stream_file(res, fd, 0, size, content_type(file));
              return;
            }
            // One range (parse_byte_range), against the file as it is now.
            const long long n = static_cast<long long>(size);
            long long first = t_range.first, last = t_range.last;
            if (first < 0) {
              first = std::max(0LL, n - last);
              last = n - 1;
            } else if (last < 0 || last >= n) {
              last = n - 1;
            }
            if (first >= n) {
              ::close(fd);
              res.set_header("Content-Range", "bytes */" + std::to_string(size));
              refuse(res, 416, "416: " + id + " has " + std::to_string(size) + " bytes\n");
              return;
            }
            res.status = 206;
            res.set_header("Content-Range", "bytes " + std::to_string(first) + "-" + std::to_string(last) +
                                                "/" + std::to_string(size));
            stream_file(res, fd, static_cast<size_t>(first), static_cast<size_t>(last - first + 1),
                        content_type(file));
          });

  if (o.port > 0) {
    probe_port(o.host, o.port);
    if (!svr.bind_to_port(o.host, o.port))
      throw DataError("view: cannot listen on " + o.host + ":" + std::to_string(o.port));
    m.port = o.port;
  } else {
    m.port = svr.bind_to_any_port(o.host);
    if (m.port <= 0) throw DataError("view: cannot listen on any port of " + o.host);
  }

  // The Host values that name this server, and the address url() gives.
  auto allow = [&m](const std::string& h) {
    if (h.empty()) return;
    m.hosts.insert(host_port(h, m.port));
    if (m.port == 80)
      m.hosts.insert(lower(h.find(':') != std::string::npos && h.front() != '[' ? "[" + h + "]" : h));
  };
  if (!is_wildcard(o.host)) allow(o.host);
  for (const auto& r : resolved) allow(r);
  if (m.loopback || is_wildcard(o.host))
    for (const char* h : {"127.0.0.1", "localhost", "::1"}) allow(h);
  m.url_host = o.host;
  if (is_wildcard(o.host)) {
    const std::vector<std::string> addrs = interface_addresses();
    for (const auto& a : addrs) allow(a);
    char name[256] = {0};
    if (::gethostname(name, sizeof(name) - 1) == 0) allow(name);
    m.url_host = "127.0.0.1";
    for (const auto& a : addrs)
      if (a != "127.0.0.1" && a != "::1" && !starts_with(a, "fe80:") && !starts_with(a, "127.")) {
        m.url_host = a;
        break;
      }
  }
}

ViewServer::~ViewServer() {
  if (impl_ && impl_->server) {
    impl_->server->stopping = true;
    impl_->server->stop();
  }
}

int ViewServer::port() const {
  return impl_->port;
}

std::string ViewServer::url() const {
  const std::string& h = impl_->url_host;
  const std::string host = h.find(':') != std::string::npos && h.front() != '[' ? "[" + h + "]" : h;
  return "http://" + host + ":" + std::to_string(impl_->port) + impl_->base + "/";
}

bool ViewServer::loopback() const {
  return impl_->loopback;
}

const std::string& ViewServer::token() const {
  return impl_->token;
}

std::vector<std::string> ViewServer::allowed_hosts() const {
  return {impl_->hosts.begin(), impl_->hosts.end()};
}

void ViewServer::run() {
  if (!impl_->server->stopping) impl_->server->listen_after_bind();
}

void ViewServer::stop() {
  impl_->server->stopping = true;
  impl_->server->stop();
}

}  // namespace phonemenet
