// `phonemenet view PATH... [--run DIR --text T [--subject S]...] [--port 8080] [--host H] [--print-session]`:
// serves the viewer page with every PATH as panels side by side (phonemenet/view/session.h); with --run
// and --text, the run's animation of the text for each --subject is synthesised first (into a
// temporary folder, removed when the server stops) and shown as more panels.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <cerrno>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "phonemenet/cli/cli.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/runtime.h"
#include "phonemenet/export/exporters.h"
#include "phonemenet/infer/synthesize.h"
#include "phonemenet/train/run_loader.h"
#include "phonemenet/view/server.h"
#include "phonemenet/view/session.h"

namespace phonemenet::cli {

namespace commands_view_detail {

namespace fs = std::filesystem;

struct ViewArgs {
  std::vector<std::string> paths, subjects;
  std::string run, text, host = "127.0.0.1", which = "best";
  int port = 8080;
  uint64_t seed = 0;
  bool print_session = false;
};

ViewServer* g_server = nullptr;
extern "C" void stop_view(int) {
  if (g_server) g_server->stop();
}

int run_view(const ViewArgs& a, const Context& ctx) {
  if (a.run.empty() != a.text.empty()) throw ConfigError("view: --run and --text go together");
  if (a.paths.empty() && a.run.empty())
    throw ConfigError(
        "view: give PATH... (export folders, .glb files, evaluation folders) and/or --run DIR --text T");
  ViewSession session;
  if (!a.paths.empty()) session = build_view_session(a.paths);
  std::unique_ptr<PrivateTempDir> tmp;
  if (!a.run.empty()) {
    RunConfig rc;
    rc.threads = ctx.threads;
    rc.seed = static_cast<int64_t>(a.seed);
    setup_runtime(rc);
    const LoadedRun run = load_run(a.run, "cpu", a.which);
    tmp = std::make_unique<PrivateTempDir>("phonemenet-view", "view --run");  // kept while the page serves
    const std::vector<SynthesizedPanel> made =
        synthesize_panels(run, a.text, a.subjects, a.seed, tmp->path());
    std::vector<std::string> dirs;
    for (const SynthesizedPanel& m : made) dirs.push_back(m.dir);
    ViewSession run_session = build_view_session(dirs);
    if (run_session.panels.size() != made.size())
      throw DataError("view: " + std::to_string(made.size()) + " synthesised folder(s) gave " +
                      std::to_string(run_session.panels.size()) + " panel(s)");
    for (size_t i = 0; i < made.size(); ++i) {
      ViewPanel& p = run_session.panels[i];
      p.subject = made[i].subject;
      p.name = fs::path(run.dir).parent_path().filename().string() + " " + p.name;
      p.source = a.run;
      session.panels.push_back(std::move(p));
    }
    if (session.title.empty()) session.title = "\"" + a.text + "\"";
    finish_view_session(session);
  }
  for (const auto& w : session.warnings) spdlog::warn("view: {}", w);
  if (a.print_session) {
    std::cout << session.to_json().dump(2) << "\n";
    return 0;
  }
  ViewServerOptions so;
  so.host = a.host;
  so.port = a.port;
  const std::vector<std::string> folders = session.folders();
  size_t files = 0;
  for (const auto& p : session.panels)
    for (const std::string* f : {&p.glb, &p.wav, &p.weights, &p.rig_glb}) files += f->empty() ? 0 : 1;
  ViewServer server(std::move(session), so);
  g_server = &server;
  std::signal(SIGINT, stop_view);
  std::signal(SIGTERM, stop_view);
  std::cout << nlohmann::json{{"url", server.url()}, {"port", server.port()}}.dump() << std::endl;
  if (!server.loopback()) {
    // Beyond this machine: say what is exposed, and to whom.
    std::string where, hosts;
    for (const auto& f : folders) where += (where.empty() ? "" : ", ") + f;
    for (const auto& h : server.allowed_hosts()) hosts += (hosts.empty() ? "" : ", ") + h;
    const bool every = a.host == "0.0.0.0" || a.host == "::" || a.host.empty();
    spdlog::warn(
        "view: --host {} is not loopback: {} file{} from {} (and the panels' names, paths and metrics) are "
        "served to anyone who can reach {} and has the URL above (it holds this session's token; keep it "
        "private). The default --host 127.0.0.1 keeps them on this machine.",
        a.host, files, files == 1 ? "" : "s", where.empty() ? "no folder" : where,
        every ? "this machine on any interface (" + hosts + ")" : hosts);
  }
  spdlog::info("view: open {} (Ctrl-C stops)", server.url());
  server.run();
  g_server = nullptr;
  return 0;
}

}  // namespace commands_view_detail

void add_view_commands(CLI::App& app, Context& ctx) {
  using namespace commands_view_detail;
  auto a = std::make_shared<ViewArgs>();
  CLI::App* view = app.add_subcommand("view", "Serve a page that plays animations side by side (browser)");
  view->add_option("paths", a->paths, "Export folders, .glb files, folders of exports, evaluation folders");
  view->add_option("--run", a->run, "A PhonemeNet run: animate --text with it (more panels)");
  view->add_option("--text", a->text, "The sentence for --run");
  view->add_option("--subject", a->subjects, "Subjects of --run, a panel each (default: the first)");
  view->add_option("--seed", a->seed, "Seed of --run's latent samples")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  view->add_option("--checkpoint", a->which, "best | last | a checkpoint file (--run)")
      ->capture_default_str();
  view->add_option("--port", a->port, "TCP port (0: any free one)")->capture_default_str();
  view->add_option("--host", a->host,
                   "Address to bind (0.0.0.0: every interface; beyond loopback the URL carries a token)")
      ->capture_default_str();
  view->add_flag("--print-session", a->print_session, "Print the panels as JSON and exit (no server)");
  view->callback([&ctx, a] { ctx.action = [&ctx, a] { return run_view(*a, ctx); }; });
}

}  // namespace phonemenet::cli
