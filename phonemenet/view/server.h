#pragma once
/// The local web server of `phonemenet view`: the bundled page (built from phonemenet/view/web at
/// build time, three.js included: no network at run time), /api/session (ViewSession::to_json) and
/// each panel's files under /files/<k>/glb|wav|weights|rig. Binds to loopback unless told otherwise.
///
///   ViewServer s(build_view_session({"demo/S01", "demo/S02"}), ViewServerOptions());
///   std::cout << s.url();  s.run();  // until stop() or the process ends
#include <memory>
#include <string>

#include "phonemenet/view/session.h"

namespace phonemenet {

struct ViewServerOptions {
  std::string host = "127.0.0.1";
  int port = 8080;   ///< 0: any free port (port() tells which)
  std::string page;  ///< the built page folder ("" = find_viewer_page())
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
  std::string url() const;
  /// Serves until stop() (from another thread or a signal handler).
  void run();
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace phonemenet
