#pragma once
/// The local web server of `phonemenet view`: the bundled page (built from phonemenet/view/web at
/// build time, three.js included: no network at run time), /api/session (ViewSession::to_json) and
/// each panel's files under /files/<k>/glb|wav|weights|rig. Binds to loopback unless told otherwise.
///
///   ViewServer s(build_view_session({"demo/S01", "demo/S02"}), ViewServerOptions());
///   std::cout << s.url();  s.run();  // until stop() or the process ends
///
/// What it sends, and to whom:
/// - only the page's own files, the session JSON and the files the session resolved when it was built
///   (ViewPanel: canonical paths inside the folders given), by index. Each file is opened again per
///   request from its folder one component at a time without following symlinks, so a file swapped
///   for a symlink (or a folder for a link out) after the start is refused (404), not followed;
/// - only to requests whose Host names the bound address (127.0.0.1:PORT, localhost:PORT,
///   [::1]:PORT on loopback; the address given, or with 0.0.0.0 every local address and the host
///   name), and for /api/ and /files/ whose Origin, when sent, is that same origin and whose
///   Sec-Fetch-Site is not another site's: 403 otherwise (DNS rebinding, other sites' pages);
/// - on an address other than loopback, only under /<token>/ (token(): 128 random bits, hex): url()
///   carries it, everything else is 403;
/// - GET and HEAD only (405 otherwise), no request bodies (413), the request line and headers within
///   max_request_bytes (431) and within request_timeout_ms of the connection (408): one request per
///   connection, at most max_connections_per_client at once from one client (an IPv4 /24, an IPv6
///   /64; every loopback address, 127.0.0.0/8 and ::1, is one client): a new connection beyond it
///   takes the slot of that client's oldest connection still sending its headers (cut off, 408), or
///   gets 503 when all of them are being answered; at most max_receiving connections still sending
///   their headers from all clients (beyond it the oldest is cut off); `threads` connections served
///   at once and max_queued waiting (more are closed at once);
/// - files are streamed from the descriptor opened for the request (64 KiB at a time: memory per
///   request is bounded whatever the file's size), with at most one byte range (`Range: bytes=A-B`,
///   `A-`, `-N`: 206); a Range with several ranges or one that does not parse is 416 (never a
///   multipart response), one beyond the file 416 with `Content-Range: bytes */SIZE`; a client
///   that takes no bytes for write_timeout_ms is dropped; two Host headers are 400.
#include <cstddef>
#include <memory>
#include <string>
#include <vector>

#include "phonemenet/view/session.h"

namespace phonemenet {

struct ViewServerOptions {
  std::string host = "127.0.0.1";
  int port = 8080;                      ///< 0: any free port (port() tells which)
  std::string page;                     ///< the built page folder ("" = find_viewer_page())
  int request_timeout_ms = 10000;       ///< the request line and headers arrive within this
  int response_timeout_ms = 120000;     ///< one response is sent within this
  int write_timeout_ms = 5000;          ///< a client that takes no bytes for this long is dropped
  int max_connections_per_client = 16;  ///< connections served at once for one client address
  int max_receiving = 24;               ///< connections still sending their headers, all clients
  int threads = 32;                     ///< connections served at once
  int max_queued = 256;                 ///< connections waiting for a thread (more are closed)
  size_t max_request_bytes = 16384;     ///< the request line and headers
};

/// The built page: $PHONEMENET_VIEWER_DIR, else <this executable>/../share/phonemenet/viewer. DataError
/// saying how to build it when neither holds index.html and viewer.js.
std::string find_viewer_page();

class ViewServer {
 public:
  /// Binds at once: DataError "port in use" (naming host:port and the reason) before any page is served.
  ViewServer(ViewSession session, ViewServerOptions options);
  ~ViewServer();
  ViewServer(const ViewServer&) = delete;
  ViewServer& operator=(const ViewServer&) = delete;
  int port() const;
  /// The page's address: loopback as given ("http://127.0.0.1:PORT/"); otherwise the bound address
  /// (with 0.0.0.0: this machine's first address other than loopback) and the token:
  /// "http://192.168.1.5:PORT/<token>/".
  std::string url() const;
  /// Whether the bound address is loopback (no token needed).
  bool loopback() const;
  /// "" on loopback; else the 32 hex digits every URL starts with (/<token>/).
  const std::string& token() const;
  /// The Host values requests must carry (host:port), lower case.
  std::vector<std::string> allowed_hosts() const;
  /// Serves until stop() (from another thread or a signal handler).
  void run();
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace phonemenet
