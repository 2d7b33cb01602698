// The local web server of `phonemenet view` (see server.h). cpp-httplib (Debian's libcpp-httplib-dev).
#include "phonemenet/view/server.h"

#include <arpa/inet.h>
#include <httplib.h>
#include <netdb.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/udp.h"

namespace phonemenet {

namespace fs = std::filesystem;

namespace view_server_detail {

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

}  // namespace view_server_detail

std::string find_viewer_page() {
  using view_server_detail::page_ok;
  if (const char* env = std::getenv("PHONEMENET_VIEWER_DIR"); env && *env) {
    if (!page_ok(env))
      throw DataError(std::string("PHONEMENET_VIEWER_DIR=") + env + ": no index.html and viewer.js there");
    return fs::absolute(env).string();
  }
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const fs::path page = exe.parent_path().parent_path() / "share" / "phonemenet" / "viewer";
    if (page_ok(page)) return page.string();
    throw DataError("view: the viewer page was not built (expected " + page.string() +
                    "/index.html): it is bundled at build time with node and npm (apt install nodejs npm, "
                    "then cmake --preset release && cmake --build --preset release)");
  }
  throw DataError("view: cannot locate this executable to find the viewer page; set PHONEMENET_VIEWER_DIR");
}

struct ViewServer::Impl {
  ViewSession session;
  ViewServerOptions options;
  httplib::Server server;
  int port = 0;
  std::string session_json;
};

ViewServer::ViewServer(ViewSession session, ViewServerOptions options) : impl_(std::make_unique<Impl>()) {
  using namespace view_server_detail;
  Impl& m = *impl_;
  m.session = std::move(session);
  m.options = std::move(options);
  const std::string page = m.options.page.empty() ? find_viewer_page() : m.options.page;
  m.session_json = m.session.to_json().dump();
  // SO_REUSEADDR only: httplib's default adds SO_REUSEPORT, which lets a second server share the port.
  m.server.set_socket_options([](socket_t s) {
    int yes = 1;
    setsockopt(s, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  });
  for (const char* f : {"index.html", "viewer.js", "viewer.css", "manifest.json"}) {
    const std::string file = (fs::path(page) / f).string();
    const std::string route = std::string(f) == "index.html" ? "/" : std::string("/") + f;
    m.server.Get(route, [file](const httplib::Request&, httplib::Response& res) {
      if (!fs::is_regular_file(file)) {
        res.status = 404;
        return;
      }
      res.set_content(read_file_bytes(file), content_type(file));
    });
  }
  m.server.Get("/favicon.ico", [](const httplib::Request&, httplib::Response& res) { res.status = 204; });
  m.server.Get("/api/session", [&m](const httplib::Request&, httplib::Response& res) {
    res.set_content(m.session_json, "application/json");
  });
  m.server.Get(
      R"(/files/(\d+)/(glb|wav|weights|rig))", [&m](const httplib::Request& req, httplib::Response& res) {
        const size_t k = std::stoul(req.matches[1]);
        if (k >= m.session.panels.size()) {
          res.status = 404;
          return;
        }
        const ViewPanel& p = m.session.panels[k];
        const std::string what = req.matches[2];
        const std::string& file = what == "glb"       ? p.glb
                                  : what == "wav"     ? p.wav
                                  : what == "weights" ? p.weights
                                                      : p.rig_glb;
        if (file.empty() || !fs::is_regular_file(file)) {
          res.status = 404;
          res.set_content(file.empty() ? "no " + what + " for this panel" : file + ": gone", "text/plain");
          return;
        }
        res.set_content(read_file_bytes(file), content_type(file));
        res.set_header("Cache-Control", "no-store");
      });
  if (m.options.port < 0 || m.options.port > 65535)
    throw ConfigError("view: --port " + std::to_string(m.options.port) + ": expected 0..65535");
  if (m.options.port > 0) {
    probe_port(m.options.host, m.options.port);
    if (!m.server.bind_to_port(m.options.host, m.options.port))
      throw DataError("view: cannot listen on " + m.options.host + ":" + std::to_string(m.options.port));
    m.port = m.options.port;
  } else {
    m.port = m.server.bind_to_any_port(m.options.host);
    if (m.port <= 0) throw DataError("view: cannot listen on any port of " + m.options.host);
  }
}

ViewServer::~ViewServer() {
  if (impl_) impl_->server.stop();
}

int ViewServer::port() const {
  return impl_->port;
}

std::string ViewServer::url() const {
  const std::string& h = impl_->options.host;
  const std::string host = h == "0.0.0.0"                     ? "127.0.0.1"
                           : h.find(':') != std::string::npos ? "[" + h + "]"
                                                              : h;
  return "http://" + host + ":" + std::to_string(impl_->port) + "/";
}

void ViewServer::run() {
  impl_->server.listen_after_bind();
}

void ViewServer::stop() {
  impl_->server.stop();
}

}  // namespace phonemenet
