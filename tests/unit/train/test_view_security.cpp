// `phonemenet view` against a hostile user (issue 39): the real ViewServer on port 0 in a thread,
// spoken to over raw sockets. Files a crafted folder names outside itself (view.json with `..` or an
// absolute path, a symlinked speech.wav, a file or folder swapped for a symlink after the start), a
// foreign Host or Origin (DNS rebinding, other sites' pages), the token beyond loopback, slowloris,
// too many connections from one client, oversize requests and methods other than GET/HEAD; and the
// second campaign: multi-range requests, clients spread over 127.0.0.0/8, clients that never read,
// files too large to hold in memory, two Host headers, a symlink loop in view.json.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <nlohmann/json.hpp>
#include <poll.h>
#include <sys/socket.h>
#include <torch/torch.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include "datasets/rig.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/export/gltf.h"
#include "phonemenet/view/server.h"
#include "phonemenet/view/session.h"
#include "tests/support.h"

namespace phonemenet {

namespace test_view_security_detail {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

const BlendshapeRig& tiny_rig() {
  static const BlendshapeRig rig = BlendshapeRig::procedural({24, 24, 1.0});
  return rig;
}

/// A valid animation .glb (10 frames on the tiny rig).
void write_animation(const fs::path& path) {
  fs::create_directories(path.parent_path());
  write_glb(path.string(), tiny_rig(), torch::zeros({10, 52}));
}

/// An export folder: animation.glb and speech.wav (any bytes: the viewer serves it as it is).
void write_export(const fs::path& dir, const std::string& speech = "RIFF speech bytes") {
  write_animation(dir / "animation.glb");
  test::write_file((dir / "speech.wav").string(), speech);
}

/// An evaluation folder's view/: rig.glb, gt.json and view.json naming `weights` (and `rig`).
fs::path write_evaluation(const fs::path& dir, const std::string& weights,
                          const std::string& rig = "rig.glb") {
  const fs::path view = dir / "view";
  write_animation(view / "rig.glb");
  test::write_file((view / "gt.json").string(), "[[0]]");
  test::write_file((dir / "results.json").string(), "{}");
  const nlohmann::json j = {
      {"fps", 30}, {"rig", rig}, {"panels", {{{"name", "GT"}, {"weights", weights}, {"frames", 1}}}}};
  test::write_file((view / "view.json").string(), j.dump());
  return view;
}

/// A page folder with the two files the server needs.
std::string write_page(const fs::path& dir) {
  fs::create_directories(dir);
  test::write_file((dir / "index.html").string(), "<!doctype html><title>viewer</title>");
  test::write_file((dir / "viewer.js").string(), "// viewer");
  return dir.string();
}

/// A ViewServer serving in a thread while this lives.
class Running {
 public:
  Running(ViewSession session, ViewServerOptions options)
      : server_(std::make_unique<ViewServer>(std::move(session), options)),
        thread_([this] { server_->run(); }) {}
  ~Running() {
    server_->stop();
    thread_.join();
  }
  ViewServer& server() { return *server_; }
  int port() const { return server_->port(); }

 private:
  std::unique_ptr<ViewServer> server_;
  std::thread thread_;
};

ViewServerOptions options_for(const fs::path& page, const std::string& host = "127.0.0.1") {
  ViewServerOptions o;
  o.host = host;
  o.port = 0;
  o.page = write_page(page);
  return o;
}

/// A TCP connection to 127.0.0.1:port from `from` (another loopback address), with a receive buffer
/// of `rcvbuf` bytes when > 0 (-1 when refused).
int dial_from(int port, const std::string& from, int rcvbuf = 0) {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  if (rcvbuf > 0) ::setsockopt(s, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof(rcvbuf));
  sockaddr_in src{};
  src.sin_family = AF_INET;
  ::inet_pton(AF_INET, from.c_str(), &src.sin_addr);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  ::inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
  if (::bind(s, reinterpret_cast<sockaddr*>(&src), sizeof(src)) != 0 ||
      ::connect(s, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0) {
    ::close(s);
    return -1;
  }
  return s;
}

/// A TCP connection to 127.0.0.1:port (-1 when refused).
int dial(int port) {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  ::inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
  if (::connect(s, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0) {
    ::close(s);
    return -1;
  }
  return s;
}

bool send_all(int s, const std::string& data) {
  size_t off = 0;
  while (off < data.size()) {
    const ssize_t n = ::send(s, data.data() + off, data.size() - off, MSG_NOSIGNAL);
    if (n <= 0) return false;
    off += static_cast<size_t>(n);
  }
  return true;
}

/// What the server sends until it closes (or `timeout_ms` passes: then `closed` is false).
struct Reply {
  int status = 0;  ///< 0: no status line
  std::string head, body;
  bool closed = false;
};

Reply read_reply(int s, int timeout_ms) {
  std::string raw;
  Reply r;
  const auto until = Clock::now() + std::chrono::milliseconds(timeout_ms);
  while (Clock::now() < until) {
    pollfd p{s, POLLIN, 0};
    if (::poll(&p, 1, 100) <= 0) continue;
    char buf[8192];
    const ssize_t n = ::recv(s, buf, sizeof(buf), 0);
    if (n <= 0) {
      r.closed = true;
      break;
    }
    raw.append(buf, static_cast<size_t>(n));
  }
  if (raw.rfind("HTTP/1.1 ", 0) == 0 && raw.size() >= 12) r.status = std::atoi(raw.substr(9, 3).c_str());
  const size_t end = raw.find("\r\n\r\n");
  r.head = raw.substr(0, end);
  if (end != std::string::npos) r.body = raw.substr(end + 4);
  return r;
}

/// Sends `request` on a fresh connection and reads the reply.
Reply exchange(int port, const std::string& request, int timeout_ms = 10000) {
  const int s = dial(port);
  EXPECT_GE(s, 0) << "cannot connect to port " << port;
  if (s < 0) return {};
  send_all(s, request);
  Reply r = read_reply(s, timeout_ms);
  ::close(s);
  return r;
}

std::string request(const std::string& method, const std::string& path, const std::string& host,
                    const std::string& extra = "") {
  return method + " " + path + " HTTP/1.1\r\nHost: " + host + "\r\n" + extra + "Connection: close\r\n\r\n";
}

Reply get(int port, const std::string& path, const std::string& extra = "", const std::string& host = "",
          int timeout_ms = 10000) {
  return exchange(port,
                  request("GET", path, host.empty() ? "127.0.0.1:" + std::to_string(port) : host, extra),
                  timeout_ms);
}

/// What a connection receives until the server closes it (or `timeout_ms`): the head, and the body's
/// length only (a large body is counted, not kept).
struct Counted {
  int status = 0;
  std::string head;
  size_t body = 0;
  bool closed = false;
};

Counted read_counted(int s, int timeout_ms) {
  Counted c;
  std::string start;
  bool in_body = false;
  const auto until = Clock::now() + std::chrono::milliseconds(timeout_ms);
  std::vector<char> buf(1 << 16);
  while (Clock::now() < until) {
    pollfd p{s, POLLIN, 0};
    if (::poll(&p, 1, 100) <= 0) continue;
    const ssize_t n = ::recv(s, buf.data(), buf.size(), 0);
    if (n <= 0) {
      c.closed = true;
      break;
    }
    if (in_body) {
      c.body += static_cast<size_t>(n);
      continue;
    }
    start.append(buf.data(), static_cast<size_t>(n));
    if (const size_t end = start.find("\r\n\r\n"); end != std::string::npos) {
      c.head = start.substr(0, end);
      c.body = start.size() - end - 4;
      in_body = true;
    }
  }
  if (c.head.rfind("HTTP/1.1 ", 0) == 0 && c.head.size() >= 12)
    c.status = std::atoi(c.head.substr(9, 3).c_str());
  return c;
}

/// This process's peak resident memory (VmHWM), in bytes.
size_t peak_rss() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stoull(line.substr(6)) * 1024;
  return 0;
}

/// An export folder whose speech.wav is a sparse file of `size` bytes (no disk, no memory).
void write_big_export(const fs::path& dir, uintmax_t size) {
  write_export(dir);
  fs::resize_file(dir / "speech.wav", size);
}

std::string secret_text() {
  return "root:$6$secret-hash-of-the-outside-file:19000:0:99999:7:::\n";
}

TEST(ViewSecurity, ViewJsonNamesOnlyFilesInsideView) {
  test::TempDir tmp("view_json");
  const fs::path secret = tmp.path() / "secret.txt";
  test::write_file(secret.string(), secret_text());
  struct Case {
    std::string weights, rig, expect;
  };
  const std::vector<Case> bad = {
      {"../../../../etc/passwd", "rig.glb", "leaves view/"},
      {"/etc/passwd", "rig.glb", "an absolute path"},
      {secret.string(), "rig.glb", "an absolute path"},
      {"../results.json", "rig.glb", "leaves view/"},
      {"link.json", "rig.glb", "outside"},  // a symlink out of view/
      {"gt.json", "../../secret.glb", "leaves view/"},
  };
  int n = 0;
  for (const Case& c : bad) {
    const fs::path dir = tmp.path() / ("eval" + std::to_string(n++));
    const fs::path view = write_evaluation(dir, c.weights, c.rig);
    fs::create_symlink(secret, view / "link.json");
    const std::string key = c.rig == "rig.glb" ? "panels[0].weights" : "rig";
    const std::string value = c.rig == "rig.glb" ? c.weights : c.rig;
    try {
      build_view_session({dir.string()});
      ADD_FAILURE() << "view.json naming " << value << " as " << key << " was accepted";
    } catch (const DataError& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("view.json"), std::string::npos) << what;
      EXPECT_NE(what.find(key), std::string::npos) << what;
      EXPECT_NE(what.find(value), std::string::npos) << what;
      EXPECT_NE(what.find(c.expect), std::string::npos) << what;
    }
  }
  // Inside view/ (also by a detour that stays inside, and through a symlink that stays inside): served.
  const fs::path linked = tmp.path() / "linked";
  fs::create_symlink("gt.json", write_evaluation(linked, "alias.json") / "alias.json");
  EXPECT_EQ(build_view_session({linked.string()}).panels.at(0).weights,
            fs::canonical(linked / "view" / "gt.json").string());
  const fs::path dir = tmp.path() / "good";
  const fs::path view = write_evaluation(dir, "sub/../gt.json");
  fs::create_directories(view / "sub");
  ViewSession s = build_view_session({dir.string()});
  ASSERT_EQ(s.panels.size(), 1u);
  EXPECT_EQ(s.panels[0].weights, fs::canonical(view / "gt.json").string());
  EXPECT_EQ(s.panels[0].root, fs::canonical(dir).string());
  EXPECT_EQ(s.folders(), std::vector<std::string>{fs::canonical(dir).string()});
  Running r(std::move(s), options_for(tmp.path() / "page"));
  const Reply w = get(r.port(), "/files/0/weights");
  EXPECT_EQ(w.status, 200) << w.head;
  EXPECT_EQ(w.body, "[[0]]");
}

TEST(ViewSecurity, SymlinksLeavingTheFolderAreRefused) {
  test::TempDir tmp("view_links");
  const fs::path secret = tmp.path() / "outside" / "shadow";
  fs::create_directories(secret.parent_path());
  test::write_file(secret.string(), secret_text());

  // speech.wav -> a file outside the export folder.
  const fs::path out = tmp.path() / "out_link";
  write_export(out);
  fs::remove(out / "speech.wav");
  fs::create_symlink(secret, out / "speech.wav");
  PN_EXPECT_THROW_WITH(build_view_session({out.string()}), DataError, "speech.wav: resolves to");
  PN_EXPECT_THROW_WITH(build_view_session({(out / "animation.glb").string()}), DataError, "outside");

  // A subfolder of a folder of exports that is a symlink to an export elsewhere.
  const fs::path many = tmp.path() / "many";
  write_export(many / "A");
  write_export(tmp.path() / "elsewhere" / "B");
  fs::create_symlink(tmp.path() / "elsewhere" / "B", many / "B");
  PN_EXPECT_THROW_WITH(build_view_session({many.string()}), DataError, "outside");

  // speech.wav -> a file inside the folder: served, with that file's bytes.
  const fs::path in = tmp.path() / "in_link";
  write_export(in);
  fs::remove(in / "speech.wav");
  fs::create_directories(in / "audio");
  test::write_file((in / "audio" / "take.wav").string(), "RIFF the take");
  fs::create_symlink("audio/take.wav", in / "speech.wav");
  ViewSession s = build_view_session({in.string()});
  ASSERT_EQ(s.panels.size(), 1u);
  EXPECT_EQ(s.panels[0].wav, fs::canonical(in / "audio" / "take.wav").string());
  Running r(std::move(s), options_for(tmp.path() / "page"));
  const Reply w = get(r.port(), "/files/0/wav");
  EXPECT_EQ(w.status, 200) << w.head;
  EXPECT_EQ(w.body, "RIFF the take");
  EXPECT_EQ(get(r.port(), "/files/0/glb").body, test::read_file((in / "animation.glb").string()));
  EXPECT_EQ(get(r.port(), "/files/7/glb").status, 404);
  EXPECT_EQ(get(r.port(), "/files/99999999999999999999/glb").status, 404);
}

TEST(ViewSecurity, FilesSwappedForSymlinksAfterTheStartAreNotFollowed) {
  test::TempDir tmp("view_swap");
  const fs::path secret = tmp.path() / "outside" / "shadow";
  fs::create_directories(secret.parent_path());
  test::write_file(secret.string(), secret_text());
  const fs::path many = tmp.path() / "many";
  write_export(many / "A", "RIFF first take");
  Running r(build_view_session({many.string()}), options_for(tmp.path() / "page"));
  EXPECT_EQ(get(r.port(), "/files/0/wav").body, "RIFF first take");

  // The file becomes a symlink out of the folder.
  fs::remove(many / "A" / "speech.wav");
  fs::create_symlink(secret, many / "A" / "speech.wav");
  Reply w = get(r.port(), "/files/0/wav");
  EXPECT_EQ(w.status, 404) << w.head;
  EXPECT_EQ(w.body.find("secret-hash"), std::string::npos) << w.body;

  // Replaced by a regular file again (a re-export): served.
  fs::remove(many / "A" / "speech.wav");
  test::write_file((many / "A" / "speech.wav").string(), "RIFF second take");
  EXPECT_EQ(get(r.port(), "/files/0/wav").body, "RIFF second take");

  // The panel's folder becomes a symlink to another folder with the same file names.
  fs::create_directories(tmp.path() / "outside" / "A");
  test::write_file((tmp.path() / "outside" / "A" / "speech.wav").string(), secret_text());
  fs::rename(many / "A", many / "A_old");
  fs::create_symlink(tmp.path() / "outside" / "A", many / "A");
  w = get(r.port(), "/files/0/wav");
  EXPECT_EQ(w.status, 404) << w.head;
  EXPECT_EQ(w.body.find("secret-hash"), std::string::npos) << w.body;
}

TEST(ViewSecurity, HostAndOriginMustBeThisServers) {
  test::TempDir tmp("view_host");
  write_export(tmp.path() / "A");
  Running r(build_view_session({(tmp.path() / "A").string()}), options_for(tmp.path() / "page"));
  const std::string port = std::to_string(r.port());
  EXPECT_TRUE(r.server().loopback());
  EXPECT_EQ(r.server().token(), "");
  EXPECT_EQ(r.server().url(), "http://127.0.0.1:" + port + "/");
  for (const std::string& host : std::vector<std::string>{"127.0.0.1:" + port, "localhost:" + port,
                                                          "[::1]:" + port, "LocalHost:" + port}) {
    const Reply ok = get(r.port(), "/api/session", "", host);
    EXPECT_EQ(ok.status, 200) << host << "\n" << ok.head;
  }
  EXPECT_EQ(get(r.port(), "/", "", "127.0.0.1:" + port).status, 200);
  // DNS rebinding: the browser sends the attacker's name.
  for (const std::string& host : std::vector<std::string>{"evil.com:" + port, "evil.com", "127.0.0.1:1",
                                                          "127.0.0.1.evil.com:" + port}) {
    for (const std::string& path : std::vector<std::string>{"/", "/api/session", "/files/0/glb"}) {
      const Reply bad = get(r.port(), path, "", host);
      EXPECT_EQ(bad.status, 403) << host << " " << path << "\n" << bad.head;
      EXPECT_EQ(bad.body.find("\"panels\""), std::string::npos);
    }
  }
  EXPECT_EQ(exchange(r.port(), "GET /api/session HTTP/1.0\r\n\r\n").status, 403);  // no Host at all
  // Another site's page: its Origin (or Sec-Fetch-Site) on the API and the files.
  for (const std::string& path : std::vector<std::string>{"/api/session", "/files/0/glb", "/files/0/wav"}) {
    EXPECT_EQ(get(r.port(), path, "Origin: http://evil.com\r\n").status, 403) << path;
    EXPECT_EQ(get(r.port(), path, "Origin: null\r\n").status, 403) << path;
    EXPECT_EQ(get(r.port(), path, "Origin: http://127.0.0.1:1\r\n").status, 403) << path;
    EXPECT_EQ(get(r.port(), path, "Sec-Fetch-Site: cross-site\r\n").status, 403) << path;
    EXPECT_EQ(get(r.port(), path, "Origin: http://127.0.0.1:" + port + "\r\nSec-Fetch-Site: same-origin\r\n")
                  .status,
              200)
        << path;
  }
}

TEST(ViewSecurity, BeyondLoopbackEveryUrlNeedsTheToken) {
  test::TempDir tmp("view_token");
  write_export(tmp.path() / "A");
  Running r(build_view_session({(tmp.path() / "A").string()}), options_for(tmp.path() / "page", "0.0.0.0"));
  const std::string token = r.server().token();
  EXPECT_FALSE(r.server().loopback());
  ASSERT_TRUE(std::regex_match(token, std::regex("[0-9a-f]{32}"))) << token;
  EXPECT_NE(r.server().url().find(":" + std::to_string(r.port()) + "/" + token + "/"), std::string::npos)
      << r.server().url();
  for (const std::string& path : std::vector<std::string>{
           "/", "/index.html", "/viewer.js", "/api/session", "/files/0/glb", "/files/0/wav",
           "/00000000000000000000000000000000/api/session", "/" + token + "x/api/session",
           "/" + token.substr(0, 31) + "/api/session", "/api/session?token=" + token}) {
    const Reply bad = get(r.port(), path);
    EXPECT_EQ(bad.status, 403) << path << "\n" << bad.head;
  }
  const Reply page = get(r.port(), "/" + token + "/");
  EXPECT_EQ(page.status, 200) << page.head;
  EXPECT_NE(page.body.find("<title>viewer</title>"), std::string::npos);
  const Reply api = get(r.port(), "/" + token + "/api/session");
  EXPECT_EQ(api.status, 200) << api.head;
  EXPECT_NE(api.body.find("\"panels\""), std::string::npos);
  EXPECT_EQ(get(r.port(), "/" + token + "/files/0/glb").status, 200);
  const Reply redirect = get(r.port(), "/" + token);
  EXPECT_EQ(redirect.status, 302);
  EXPECT_NE(redirect.head.find("/" + token + "/"), std::string::npos) << redirect.head;
  // Two sessions: two tokens.
  Running other(build_view_session({(tmp.path() / "A").string()}),
                options_for(tmp.path() / "page2", "0.0.0.0"));
  EXPECT_NE(other.server().token(), token);
}

TEST(ViewSecurity, SlowClientsDoNotStopTheServer) {
  test::TempDir tmp("view_slow");
  write_export(tmp.path() / "A");
  Running r(build_view_session({(tmp.path() / "A").string()}), options_for(tmp.path() / "page"));
  // Slowloris: 12 connections that send a request line and then one header byte a second, forever.
  std::vector<int> slow;
  for (int k = 0; k < 12; ++k) {
    const int s = dial(r.port());
    ASSERT_GE(s, 0);
    send_all(s, "GET / HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(r.port()) + "\r\nX-Slow: ");
    slow.push_back(s);
  }
  std::atomic<bool> done{false};
  std::thread trickle([&] {
    const auto until = Clock::now() + std::chrono::seconds(40);
    while (!done && Clock::now() < until) {
      for (int s : slow) send_all(s, "a");
      for (int k = 0; k < 10 && !done; ++k) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  // A normal request is still answered (the deadline is generous: this is not about speed).
  const Reply ok = get(r.port(), "/api/session", "", "", 25000);
  done = true;
  trickle.join();
  for (int s : slow) ::close(s);
  EXPECT_EQ(ok.status, 200) << "a normal request was not answered while 12 clients trickled headers";
}

TEST(ViewSecurity, ATricklingRequestIsCutOffAtItsDeadline) {
  test::TempDir tmp("view_deadline");
  write_export(tmp.path() / "A");
  ViewServerOptions o = options_for(tmp.path() / "page");
  o.request_timeout_ms = 1500;
  Running r(build_view_session({(tmp.path() / "A").string()}), o);
  const int s = dial(r.port());
  ASSERT_GE(s, 0);
  send_all(s, "GET / HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(r.port()) + "\r\nX-Slow: ");
  // One byte every 200 ms (well within any per-read timeout) for up to 15 s: the server must close.
  bool closed = false;
  std::string got;
  const auto until = Clock::now() + std::chrono::seconds(15);
  while (!closed && Clock::now() < until) {
    send_all(s, "a");
    pollfd p{s, POLLIN, 0};
    if (::poll(&p, 1, 200) > 0) {
      char buf[4096];
      const ssize_t n = ::recv(s, buf, sizeof(buf), 0);
      if (n <= 0)
        closed = true;
      else
        got.append(buf, static_cast<size_t>(n));
    }
  }
  ::close(s);
  EXPECT_TRUE(closed) << "a request trickling its headers was never cut off";
  EXPECT_EQ(got.rfind("HTTP/1.1 408", 0), 0u) << got;
  EXPECT_EQ(get(r.port(), "/api/session").status, 200);
}

constexpr uintmax_t kBig = 256u << 20;  // a sparse speech.wav: 256 MiB

/// "GET path" for 127.0.0.1:port with `extra` headers.
std::string get_request(int port, const std::string& path, const std::string& extra = "") {
  return request("GET", path, "127.0.0.1:" + std::to_string(port), extra);
}

TEST(ViewSecurity, ConnectionsFromOneClientAreLimited) {
  // 127.0.0.1, .2, .3 (any local process can use them) are one client: this machine.
  test::TempDir tmp("view_per_client");
  write_big_export(tmp.path() / "A", kBig);
  ViewServerOptions o = options_for(tmp.path() / "page");
  o.max_connections_per_client = 3;
  o.write_timeout_ms = 60000;  // the held ones stay held
  Running r(build_view_session({(tmp.path() / "A").string()}), o);
  std::vector<int> held;
  for (const char* from : {"127.0.0.1", "127.0.0.2", "127.0.0.3"}) {
    held.push_back(dial_from(r.port(), from, 4096));
    ASSERT_GE(held.back(), 0) << from;
    send_all(held.back(), get_request(r.port(), "/files/0/wav"));  // and never read: each holds its slot
  }
  int status = 0;
  for (int tries = 0; tries < 25 && status != 503; ++tries) {  // until the three are being answered
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    const int s = dial_from(r.port(), "127.0.0.4");
    ASSERT_GE(s, 0);
    send_all(s, get_request(r.port(), "/api/session"));
    status = read_reply(s, 10000).status;
    ::close(s);
  }
  EXPECT_EQ(status, 503) << "a fourth connection from another loopback address was served";
  for (int s : held) ::close(s);
  status = 0;
  for (int tries = 0; tries < 25 && status != 200; ++tries) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    status = get(r.port(), "/api/session").status;
  }
  EXPECT_EQ(status, 200) << "the slots were not given back";
}

TEST(ViewSecurity, ConnectionsStillSendingHeadersGiveWay) {
  test::TempDir tmp("view_give_way");
  write_export(tmp.path() / "A");
  // Per client: three tricklers from this machine hold its three slots; a fourth, normal request
  // takes the oldest one's (cut off with 408) instead of getting 503.
  // All clients: at most two connections sending headers; a third cuts the oldest off.
  for (const bool per_client : {true, false}) {
    ViewServerOptions o = options_for(tmp.path() / (per_client ? "page1" : "page2"));
    o.request_timeout_ms = 60000;  // a trickler is never cut off by its own deadline here
    if (per_client)
      o.max_connections_per_client = 3;
    else
      o.max_receiving = 2;
    Running r(build_view_session({(tmp.path() / "A").string()}), o);
    std::vector<int> slow;
    for (int k = 0; k < (per_client ? 3 : 2); ++k) {
      slow.push_back(dial_from(r.port(), "127.0.0." + std::to_string(5 + k)));
      ASSERT_GE(slow.back(), 0);
      send_all(slow.back(), "GET / HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(r.port()) + "\r\n");
      std::this_thread::sleep_for(std::chrono::milliseconds(300));  // served in this order
    }
    const Reply ok = get(r.port(), "/api/session", "", "", 25000);
    EXPECT_EQ(ok.status, 200) << (per_client ? "per client: " : "all clients: ") << ok.head;
    const Reply cut = read_reply(slow.front(), 10000);
    EXPECT_EQ(cut.status, 408) << (per_client ? "per client: " : "all clients: ")
                               << "the oldest trickler was not cut off: " << cut.head;
    for (int s : slow) ::close(s);
  }
}

TEST(ViewSecurity, AClientThatDoesNotReadIsDropped) {
  test::TempDir tmp("view_no_read");
  write_big_export(tmp.path() / "A", kBig);
  ViewServerOptions o = options_for(tmp.path() / "page");
  o.threads = 2;
  o.write_timeout_ms = 1000;
  Running r(build_view_session({(tmp.path() / "A").string()}), o);
  // Two clients ask for the large file and never read: every thread is theirs until they are dropped.
  std::vector<int> held;
  for (int k = 0; k < 2; ++k) {
    held.push_back(dial_from(r.port(), "127.0.0.1", 4096));
    ASSERT_GE(held.back(), 0);
    send_all(held.back(), get_request(r.port(), "/files/0/wav"));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const Reply ok = get(r.port(), "/api/session", "", "", 30000);
  EXPECT_EQ(ok.status, 200) << "a normal request was not answered while two clients did not read";
  for (int s : held) {
    const Counted c = read_counted(s, 30000);
    EXPECT_EQ(c.status, 200) << c.head;
    EXPECT_TRUE(c.closed);
    EXPECT_LT(c.body, kBig) << "a client that did not read was kept until it took the whole file";
    ::close(s);
  }
}

TEST(ViewSecurity, LargeFilesAreStreamedInBoundedMemory) {
  test::TempDir tmp("view_big");
  write_big_export(tmp.path() / "A", kBig);
  Running r(build_view_session({(tmp.path() / "A").string()}), options_for(tmp.path() / "page"));
  { std::ofstream("/proc/self/clear_refs") << "5"; }  // resets VmHWM where the kernel allows it
  const size_t before = peak_rss();
  const int s = dial(r.port());
  ASSERT_GE(s, 0);
  send_all(s, get_request(r.port(), "/files/0/wav"));
  const Counted c = read_counted(s, 120000);
  ::close(s);
  const size_t after = peak_rss();
  EXPECT_EQ(c.status, 200) << c.head;
  EXPECT_NE(c.head.find("Content-Length: " + std::to_string(kBig)), std::string::npos) << c.head;
  EXPECT_EQ(c.body, kBig);
  ASSERT_GT(before, 0u);
  EXPECT_LT(after - before, size_t{64} << 20)
      << "serving a " << kBig << "-byte file raised the peak RSS from " << before << " to " << after;
  // HEAD: the length, no body.
  const Reply head =
      exchange(r.port(), request("HEAD", "/files/0/wav", "127.0.0.1:" + std::to_string(r.port())));
  EXPECT_EQ(head.status, 200) << head.head;
  EXPECT_NE(head.head.find("Content-Length: " + std::to_string(kBig)), std::string::npos) << head.head;
  EXPECT_EQ(head.body, "");
  // One range, streamed too: exact bytes of the .glb; the end of the large file; beyond the end: 416.
  const std::string glb = test::read_file((tmp.path() / "A" / "animation.glb").string());
  Reply part = get(r.port(), "/files/0/glb", "Range: bytes=4-11\r\n");
  EXPECT_EQ(part.status, 206) << part.head;
  EXPECT_EQ(part.body, glb.substr(4, 8));
  EXPECT_NE(part.head.find("Content-Range: bytes 4-11/" + std::to_string(glb.size())), std::string::npos)
      << part.head;
  part = get(r.port(), "/files/0/glb", "Range: bytes=-4\r\n");
  EXPECT_EQ(part.status, 206) << part.head;
  EXPECT_EQ(part.body, glb.substr(glb.size() - 4));
  part = get(r.port(), "/files/0/glb", "Range: bytes=0-\r\n");
  EXPECT_EQ(part.status, 206) << part.head;
  EXPECT_EQ(part.body, glb);
  part = get(r.port(), "/files/0/wav", "Range: bytes=" + std::to_string(kBig - 10) + "-\r\n");
  EXPECT_EQ(part.status, 206) << part.head;
  EXPECT_EQ(part.body, std::string(10, '\0'));
  for (const std::string& beyond : {std::to_string(glb.size()) + "-",
                                    std::to_string(glb.size() + 5) + "-" + std::to_string(glb.size() + 9)}) {
    part = get(r.port(), "/files/0/glb", "Range: bytes=" + beyond + "\r\n");
    EXPECT_EQ(part.status, 416) << beyond << "\n" << part.head;
    EXPECT_NE(part.head.find("Content-Range: bytes */" + std::to_string(glb.size())), std::string::npos)
        << part.head;
  }
}

TEST(ViewSecurity, MultiRangeRequestsAreRefused) {
  test::TempDir tmp("view_ranges");
  write_export(tmp.path() / "A");
  Running r(build_view_session({(tmp.path() / "A").string()}), options_for(tmp.path() / "page"));
  auto ranges = [](int n, const std::string& last = "") {
    std::string v = "Range: bytes=";
    for (int k = 0; k < n; ++k) v += k ? ",0-" : "0-";
    return v + last + "\r\n";
  };
  const std::vector<std::string> bad = {
      ranges(2),
      ranges(200),
      ranges(1500),
      ranges(2700),          // as many as one header line may hold (httplib: 8 KiB; a longer one is 400)
      ranges(1500, ",5-1"),  // not even httplib parses it (its partial ranges must not be applied)
      "Range: bytes=0-1, 3-4\r\n",
      "Range: bytes=abc\r\n",
      "Range: items=0-1\r\n",
      "Range: bytes=5-1\r\n",
      "Range: bytes=-0\r\n",
      "Range: bytes=0-1\r\nRange: bytes=2-3\r\n"};
  for (const std::string path : {"/files/0/glb", "/files/0/wav", "/api/session", "/"}) {
    for (const std::string& range : bad) {
      const Reply b = get(r.port(), path, range);
      const std::string what = path + " " + range.substr(0, 60);
      EXPECT_EQ(b.status, 416) << what << "\n" << b.head;
      EXPECT_EQ(b.head.find("multipart"), std::string::npos) << what << "\n" << b.head;
      EXPECT_LT(b.body.size(), 1000u) << what;
    }
  }
  // The server still answers, and one range of the page or the API is ignored (200, whole).
  EXPECT_EQ(get(r.port(), "/api/session").status, 200);
  const Reply api = get(r.port(), "/api/session", "Range: bytes=0-3\r\n");
  EXPECT_EQ(api.status, 200) << api.head;
  EXPECT_NE(api.body.find("\"panels\""), std::string::npos);
}

TEST(ViewSecurity, TwoHostHeadersAreRefused) {
  test::TempDir tmp("view_two_hosts");
  write_export(tmp.path() / "A");
  Running r(build_view_session({(tmp.path() / "A").string()}), options_for(tmp.path() / "page"));
  const std::string own = "127.0.0.1:" + std::to_string(r.port());
  for (const std::string& hosts :
       {"Host: " + own + "\r\nHost: evil.com\r\n", "Host: evil.com\r\nHost: " + own + "\r\n",
        "Host: " + own + "\r\nHost: " + own + "\r\n"}) {
    const Reply b = exchange(r.port(), "GET /api/session HTTP/1.1\r\n" + hosts + "Connection: close\r\n\r\n");
    EXPECT_EQ(b.status, 400) << hosts << b.head;
    EXPECT_EQ(b.body.find("\"panels\""), std::string::npos);
  }
  EXPECT_EQ(get(r.port(), "/api/session").status, 200);
}

TEST(ViewSecurity, ASymlinkLoopIsSaidToBeOne) {
  test::TempDir tmp("view_loop");
  const fs::path view = write_evaluation(tmp.path() / "eval", "loop.json");
  fs::create_symlink("loop.json", view / "loop.json");
  PN_EXPECT_THROW_WITH(build_view_session({(tmp.path() / "eval").string()}), DataError,
                       "panels[0].weights = 'loop.json': a symbolic link loop");
  const fs::path out = tmp.path() / "export";
  write_export(out);
  fs::remove(out / "speech.wav");
  fs::create_symlink("speech.wav", out / "speech.wav");
  PN_EXPECT_THROW_WITH(build_view_session({out.string()}), DataError, "speech.wav: a symbolic link loop");
}

TEST(ViewSecurity, OversizeRequestsAreRefused) {
  test::TempDir tmp("view_size");
  write_export(tmp.path() / "A");
  Running r(build_view_session({(tmp.path() / "A").string()}), options_for(tmp.path() / "page"));
  const std::string host = "127.0.0.1:" + std::to_string(r.port());
  std::string pad;
  for (int k = 0; k < 40; ++k) pad += "X-Pad-" + std::to_string(k) + ": " + std::string(1000, 'a') + "\r\n";
  Reply big = exchange(r.port(), request("GET", "/api/session", host, pad));
  EXPECT_EQ(big.status, 431) << big.head;
  big = exchange(r.port(), request("GET", "/api/session?" + std::string(20000, 'q'), host));
  EXPECT_EQ(big.status, 431) << big.head;
  for (const std::string& body :
       std::vector<std::string>{"Content-Length: 100000000\r\n", "Transfer-Encoding: chunked\r\n"}) {
    const Reply b = exchange(r.port(), request("GET", "/api/session", host, body));
    EXPECT_EQ(b.status, 413) << body << b.head;
  }
  // Just under the limits: served.
  EXPECT_EQ(exchange(r.port(), request("GET", "/api/session", host, pad.substr(0, 8000))).status, 200);
  EXPECT_EQ(exchange(r.port(), request("GET", "/api/session", host, "Content-Length: 0\r\n")).status, 200);
}

TEST(ViewSecurity, OnlyGetAndHead) {
  test::TempDir tmp("view_methods");
  write_export(tmp.path() / "A");
  Running r(build_view_session({(tmp.path() / "A").string()}), options_for(tmp.path() / "page"));
  const std::string host = "127.0.0.1:" + std::to_string(r.port());
  for (const char* method : {"POST", "PUT", "DELETE", "PATCH", "OPTIONS"}) {
    const Reply m = exchange(r.port(), request(method, "/api/session", host, "Content-Length: 0\r\n"));
    EXPECT_EQ(m.status, 405) << method << "\n" << m.head;
    EXPECT_NE(m.head.find("Allow: GET, HEAD"), std::string::npos) << m.head;
  }
  const Reply head = exchange(r.port(), request("HEAD", "/api/session", host));
  EXPECT_EQ(head.status, 200) << head.head;
  EXPECT_EQ(head.body, "");
}

TEST(ViewSecurity, TheCliWarnsWhatItExposesBeyondLoopback) {
  test::TempDir tmp("view_cli");
  write_export(tmp.path() / "A");
  const std::string out = tmp.file("out.txt"), err = tmp.file("err.txt");
  // The server runs for 3 s, then SIGTERM stops it.
  const std::string page = write_page(tmp.path() / "page");
  const std::string cmd = "PHONEMENET_VIEWER_DIR='" + page + "' timeout -s TERM 3 '" +
                          test::phonemenet_bin() + "' -q view '" + (tmp.path() / "A").string() +
                          "' --host 0.0.0.0 --port 0 > '" + out + "' 2> '" + err + "'";
  const int rc = std::system(cmd.c_str());
  (void)rc;
  const std::string o = test::read_file(out), e = test::read_file(err);
  std::smatch m;
  ASSERT_TRUE(std::regex_search(o, m, std::regex(R"("url":"http://[^"]+:[0-9]+/([0-9a-f]{32})/")")))
      << o << e;
  EXPECT_NE(e.find("--host 0.0.0.0 is not loopback"), std::string::npos) << e;
  EXPECT_NE(e.find(fs::canonical(tmp.path() / "A").string()), std::string::npos) << e;
  EXPECT_NE(e.find("any interface"), std::string::npos) << e;
}

}  // namespace test_view_security_detail

}  // namespace phonemenet
