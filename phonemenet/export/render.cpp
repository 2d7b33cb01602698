#include "phonemenet/export/render.h"

#include <torch/torch.h>

#if PHONEMENET_HAVE_OSMESA
#include <GL/osmesa.h>
#include <dlfcn.h>
#include <unistd.h>
#endif

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <sstream>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {

namespace render_detail {

#if PHONEMENET_HAVE_OSMESA
// OSMesa and the GL entry points, resolved once with dlopen/OSMesaGetProcAddress so the library has no
// link-time dependency on OSMesa (a missing package is a clear run-time error instead).
struct Api {
  decltype(&::OSMesaCreateContextExt) CreateContextExt = nullptr;
  decltype(&::OSMesaMakeCurrent) MakeCurrent = nullptr;
  decltype(&::OSMesaDestroyContext) DestroyContext = nullptr;
  decltype(&::OSMesaPixelStore) PixelStore = nullptr;
  decltype(&::glViewport) Viewport = nullptr;
  decltype(&::glClearColor) ClearColor = nullptr;
  decltype(&::glClear) Clear = nullptr;
  decltype(&::glEnable) Enable = nullptr;
  decltype(&::glMatrixMode) MatrixMode = nullptr;
  decltype(&::glLoadIdentity) LoadIdentity = nullptr;
  decltype(&::glFrustum) Frustum = nullptr;
  decltype(&::glTranslated) Translated = nullptr;
  decltype(&::glLightfv) Lightfv = nullptr;
  decltype(&::glLightModelfv) LightModelfv = nullptr;
  decltype(&::glLightModeli) LightModeli = nullptr;
  decltype(&::glMaterialfv) Materialfv = nullptr;
  decltype(&::glMaterialf) Materialf = nullptr;
  decltype(&::glShadeModel) ShadeModel = nullptr;
  decltype(&::glEnableClientState) EnableClientState = nullptr;
  decltype(&::glVertexPointer) VertexPointer = nullptr;
  decltype(&::glNormalPointer) NormalPointer = nullptr;
  decltype(&::glDrawElements) DrawElements = nullptr;
  decltype(&::glFinish) Finish = nullptr;
  std::string error;
};

const Api& api() {
  static Api a;
  static std::once_flag once;
  std::call_once(once, [] {
    void* lib = nullptr;
    for (const char* name : {"libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"}) {
      if ((lib = dlopen(name, RTLD_NOW | RTLD_LOCAL))) break;
    }
    if (!lib) {
      a.error = "OSMesa (libOSMesa.so.8) is not available: apt-get install -y libosmesa6";
      return;
    }
    a.CreateContextExt = reinterpret_cast<decltype(a.CreateContextExt)>(dlsym(lib, "OSMesaCreateContextExt"));
    a.MakeCurrent = reinterpret_cast<decltype(a.MakeCurrent)>(dlsym(lib, "OSMesaMakeCurrent"));
    a.DestroyContext = reinterpret_cast<decltype(a.DestroyContext)>(dlsym(lib, "OSMesaDestroyContext"));
    a.PixelStore = reinterpret_cast<decltype(a.PixelStore)>(dlsym(lib, "OSMesaPixelStore"));
    auto proc = reinterpret_cast<decltype(&::OSMesaGetProcAddress)>(dlsym(lib, "OSMesaGetProcAddress"));
    if (!a.CreateContextExt || !a.MakeCurrent || !a.DestroyContext || !a.PixelStore || !proc) {
      a.error = "OSMesa library lacks the OSMesa entry points: apt-get install -y libosmesa6";
      return;
    }
    bool ok = true;
    auto load = [&](auto& fn, const char* name) {
      fn = reinterpret_cast<std::remove_reference_t<decltype(fn)>>(proc(name));
      ok = ok && fn;
    };
    load(a.Viewport, "glViewport");
    load(a.ClearColor, "glClearColor");
    load(a.Clear, "glClear");
    load(a.Enable, "glEnable");
    load(a.MatrixMode, "glMatrixMode");
    load(a.LoadIdentity, "glLoadIdentity");
    load(a.Frustum, "glFrustum");
    load(a.Translated, "glTranslated");
    load(a.Lightfv, "glLightfv");
    load(a.LightModelfv, "glLightModelfv");
    load(a.LightModeli, "glLightModeli");
    load(a.Materialfv, "glMaterialfv");
    load(a.Materialf, "glMaterialf");
    load(a.ShadeModel, "glShadeModel");
    load(a.EnableClientState, "glEnableClientState");
    load(a.VertexPointer, "glVertexPointer");
    load(a.NormalPointer, "glNormalPointer");
    load(a.DrawElements, "glDrawElements");
    load(a.Finish, "glFinish");
    if (!ok)
      a.error = "OSMesa does not provide the OpenGL 1.x entry points needed: apt-get install -y libosmesa6";
  });
  return a;
}
#endif

// Area-weighted vertex normals [V, 3] of vertices [V, 3] for triangles [Ft, 3].
torch::Tensor vertex_normals(const torch::Tensor& v, const torch::Tensor& tris) {
  torch::Tensor a = v.index_select(0, tris.select(1, 0));
  torch::Tensor b = v.index_select(0, tris.select(1, 1));
  torch::Tensor c = v.index_select(0, tris.select(1, 2));
  torch::Tensor n = torch::cross(b - a, c - a, 1);
  torch::Tensor vn = torch::zeros_like(v);
  vn.index_add_(0, tris.select(1, 0), n);
  vn.index_add_(0, tris.select(1, 1), n);
  vn.index_add_(0, tris.select(1, 2), n);
  return vn / vn.norm(2, 1, true).clamp_min(1e-12);
}

std::string phone_at(const std::vector<PhoneSpan>& phones, double t) {
  for (const PhoneSpan& p : phones) {
    if (t >= p.start && t < p.end) return p.phone;
  }
  return phones.empty() || t < phones.back().end ? "" : phones.back().phone;
}

std::string seconds_text(double s) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2fS", s);
  return buf;
}

void check_tracks(const std::vector<RenderTrack>& tracks) {
  if (tracks.empty()) throw DataError("render: no mesh sequence to render");
  for (const RenderTrack& t : tracks) {
    if (!t.vertices.defined() || t.vertices.dim() != 3 || t.vertices.size(2) != 3 || t.vertices.size(0) < 1) {
      throw DataError("render: track " + quote(t.label) + ": vertices must be [T, V, 3] with T >= 1");
    }
    if (!t.faces.defined() || t.faces.dim() != 2 || t.faces.size(0) == 0) {
      throw DataError("render: track " + quote(t.label) + " has no faces (a point cloud cannot be shaded)");
    }
  }
}

}  // namespace render_detail

torch::Tensor triangulate_faces(const torch::Tensor& faces) {
  if (!faces.defined() || faces.numel() == 0) return torch::zeros({0, 3}, torch::kInt64);
  if (faces.dim() != 2 || faces.size(1) < 3) throw DataError("faces must be [F, k] with k >= 3");
  torch::Tensor f = faces.to(torch::kInt64).contiguous();
  const int64_t F = f.size(0), k = f.size(1);
  const int64_t* p = f.data_ptr<int64_t>();
  std::vector<int64_t> out;
  out.reserve(static_cast<size_t>(F * (k - 2) * 3));
  for (int64_t i = 0; i < F; ++i) {
    const int64_t* row = p + i * k;
    int64_t n = 0;
    while (n < k && row[n] >= 0) ++n;
    for (int64_t j = 1; j + 1 < n; ++j) out.insert(out.end(), {row[0], row[j], row[j + 1]});
  }
  return torch::from_blob(out.data(), {static_cast<int64_t>(out.size() / 3), 3}, torch::kInt64).clone();
}

void check_osmesa_available() {
#if PHONEMENET_HAVE_OSMESA
  if (!render_detail::api().error.empty()) throw DataError(render_detail::api().error);
#else
  throw DataError(
      "phonemenet was built without OSMesa: apt-get install -y libosmesa6-dev, then re-run cmake");
#endif
}

std::string find_ffmpeg(const std::string& name) {
  namespace fs = std::filesystem;
  if (name.find('/') != std::string::npos) {
    if (fs::exists(name)) return name;
  } else if (const char* path = std::getenv("PATH")) {
    for (const std::string& dir : split(path, ':')) {
      if (dir.empty()) continue;
      fs::path candidate = fs::path(dir) / name;
      std::error_code ec;
      if (fs::is_regular_file(candidate, ec)) return candidate.string();
    }
  }
  throw DataError("ffmpeg not found on PATH (" + quote(name) + "): apt-get install -y ffmpeg");
}

struct MeshRenderer::State {
  int width = 0, height = 0;
  std::vector<uint8_t> buffer;  // RGBA
  std::vector<uint32_t> indices;
  torch::Tensor tris;
  double center[3] = {0, 0, 0}, distance = 1, near_plane = 0.1, far_plane = 10, half_height = 1;
#if PHONEMENET_HAVE_OSMESA
  OSMesaContext context = nullptr;
#endif
};

MeshRenderer::MeshRenderer(const torch::Tensor& faces, const torch::Tensor& framing, int width, int height)
    : state_(std::make_unique<State>()) {
  check_osmesa_available();
  if (width < 16 || height < 16 || width > 8192 || height > 8192) {
    throw DataError("render: image size " + std::to_string(width) + "x" + std::to_string(height) +
                    " outside [16, 8192]");
  }
  State& s = *state_;
  s.width = width, s.height = height;
  s.buffer.assign(static_cast<size_t>(width) * height * 4, 0);
  s.tris = triangulate_faces(faces);
  if (s.tris.size(0) == 0) throw DataError("render: the mesh has no faces to draw");
  s.indices.assign(s.tris.data_ptr<int64_t>(), s.tris.data_ptr<int64_t>() + s.tris.numel());
  torch::Tensor pts = framing.to(torch::kFloat64).reshape({-1, 3});
  if (pts.size(0) == 0) throw DataError("render: no framing points");
  torch::Tensor lo = std::get<0>(pts.min(0)), hi = std::get<0>(pts.max(0));
  const double half_fov = 9.0 * M_PI / 180.0;
  double ext[3];
  for (int i = 0; i < 3; ++i) {
    s.center[i] = 0.5 * (lo[i].item<double>() + hi[i].item<double>());
    ext[i] = std::max(hi[i].item<double>() - lo[i].item<double>(), 1e-6);
  }
  const double aspect = static_cast<double>(width) / height;
  const double half = 0.5 * std::max(ext[1], ext[0] / aspect) * 1.12;
  s.half_height = half;
  s.distance = half / std::tan(half_fov) + 0.5 * ext[2];
  s.near_plane = std::max(s.distance - 2.0 * std::max({ext[0], ext[1], ext[2]}), s.distance * 0.05);
  s.far_plane = s.distance + 2.0 * std::max({ext[0], ext[1], ext[2]});
#if PHONEMENET_HAVE_OSMESA
  const render_detail::Api& gl = render_detail::api();
  s.context = gl.CreateContextExt(OSMESA_RGBA, 24, 0, 0, nullptr);
  if (!s.context) throw DataError("render: OSMesaCreateContextExt failed");
#endif
}

MeshRenderer::~MeshRenderer() {
#if PHONEMENET_HAVE_OSMESA
  if (state_ && state_->context) render_detail::api().DestroyContext(state_->context);
#endif
}

Image MeshRenderer::render(const torch::Tensor& vertices) {
  State& s = *state_;
  torch::Tensor v = vertices.to(torch::kFloat32).contiguous();
  if (v.dim() != 2 || v.size(1) != 3) throw DataError("render: vertices must be [V, 3]");
  const int64_t max_index = s.tris.max().item<int64_t>();
  if (max_index >= v.size(0)) {
    throw DataError("render: faces use vertex " + std::to_string(max_index) + " but the mesh has " +
                    std::to_string(v.size(0)) + " vertices");
  }
  torch::Tensor n = render_detail::vertex_normals(v, s.tris).contiguous();
  Image img(s.width, s.height);
#if PHONEMENET_HAVE_OSMESA
  const render_detail::Api& gl = render_detail::api();
  if (!gl.MakeCurrent(s.context, s.buffer.data(), GL_UNSIGNED_BYTE, s.width, s.height)) {
    throw DataError("render: OSMesaMakeCurrent failed");
  }
  gl.PixelStore(OSMESA_Y_UP, 0);  // row 0 = top of the image
  gl.Viewport(0, 0, s.width, s.height);
  gl.ClearColor(0.16f, 0.17f, 0.19f, 1.0f);
  gl.Clear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
  gl.Enable(GL_DEPTH_TEST);
  gl.Enable(GL_LIGHTING);
  gl.Enable(GL_NORMALIZE);
  gl.ShadeModel(GL_SMOOTH);
  gl.MatrixMode(GL_PROJECTION);
  gl.LoadIdentity();
  const double aspect = static_cast<double>(s.width) / s.height;
  const double top = s.near_plane * std::tan(9.0 * M_PI / 180.0);
  gl.Frustum(-top * aspect, top * aspect, -top, top, s.near_plane, s.far_plane);
  gl.MatrixMode(GL_MODELVIEW);
  gl.LoadIdentity();
  // Lights in eye space (directional: w = 0, the vector points towards the light).
  const GLfloat key_pos[] = {0.5f, 0.6f, 1.0f, 0.0f}, key_col[] = {0.75f, 0.73f, 0.70f, 1.0f};
  const GLfloat fill_pos[] = {-0.8f, 0.1f, 0.6f, 0.0f}, fill_col[] = {0.30f, 0.32f, 0.36f, 1.0f};
  const GLfloat back_pos[] = {0.0f, 0.5f, -1.0f, 0.0f}, back_col[] = {0.15f, 0.15f, 0.15f, 1.0f};
  const GLfloat spec[] = {0.25f, 0.25f, 0.25f, 1.0f}, none[] = {0, 0, 0, 1};
  const GLfloat ambient[] = {0.16f, 0.16f, 0.17f, 1.0f};
  const GLenum lights[] = {GL_LIGHT0, GL_LIGHT1, GL_LIGHT2};
  const GLfloat* pos[] = {key_pos, fill_pos, back_pos};
  const GLfloat* col[] = {key_col, fill_col, back_col};
  for (int i = 0; i < 3; ++i) {
    gl.Enable(lights[i]);
    gl.Lightfv(lights[i], GL_POSITION, pos[i]);
    gl.Lightfv(lights[i], GL_DIFFUSE, col[i]);
    gl.Lightfv(lights[i], GL_SPECULAR, i == 0 ? spec : none);
  }
  gl.LightModelfv(GL_LIGHT_MODEL_AMBIENT, ambient);
  gl.LightModeli(GL_LIGHT_MODEL_TWO_SIDE, GL_TRUE);
  const GLfloat diffuse[] = {0.85f, 0.80f, 0.76f, 1.0f}, mat_spec[] = {0.3f, 0.3f, 0.3f, 1.0f};
  gl.Materialfv(GL_FRONT_AND_BACK, GL_AMBIENT_AND_DIFFUSE, diffuse);
  gl.Materialfv(GL_FRONT_AND_BACK, GL_SPECULAR, mat_spec);
  gl.Materialf(GL_FRONT_AND_BACK, GL_SHININESS, 24.0f);
  gl.Translated(-s.center[0], -s.center[1], -s.center[2] - s.distance);
  gl.EnableClientState(GL_VERTEX_ARRAY);
  gl.EnableClientState(GL_NORMAL_ARRAY);
  gl.VertexPointer(3, GL_FLOAT, 0, v.data_ptr<float>());
  gl.NormalPointer(GL_FLOAT, 0, n.data_ptr<float>());
  gl.DrawElements(GL_TRIANGLES, static_cast<GLsizei>(s.indices.size()), GL_UNSIGNED_INT, s.indices.data());
  gl.Finish();
  for (size_t i = 0, j = 0; i < img.rgb.size(); i += 3, j += 4) {
    img.rgb[i] = s.buffer[j], img.rgb[i + 1] = s.buffer[j + 1], img.rgb[i + 2] = s.buffer[j + 2];
  }
#endif
  return img;
}

int64_t render_video(const std::vector<RenderTrack>& tracks, const std::string& mp4_path,
                     const std::string& wav_path, const std::vector<PhoneSpan>& phones,
                     const RenderOptions& options) {
  render_detail::check_tracks(tracks);
  if (options.width % 2 || options.height % 2) throw DataError("render: width and height must be even");
  if (!(options.fps > 0)) throw DataError("render: fps must be > 0");
  const std::string ffmpeg = find_ffmpeg(options.ffmpeg);
  check_osmesa_available();
  if (!wav_path.empty() && !std::filesystem::exists(wav_path)) {
    throw DataError("render: audio file " + quote(wav_path) + " does not exist");
  }
  int64_t frames = tracks[0].vertices.size(0);
  for (const RenderTrack& t : tracks) frames = std::min(frames, t.vertices.size(0));
  std::vector<std::unique_ptr<MeshRenderer>> renderers;
  for (const RenderTrack& t : tracks) {
    renderers.push_back(std::make_unique<MeshRenderer>(
        t.faces, t.framing.defined() ? t.framing : t.vertices[0], options.width, options.height));
  }
  const int W = options.width * static_cast<int>(tracks.size()), H = options.height;
  check_output_path(mp4_path, "render --out");
  // ffmpeg writes a partial file beside the target, renamed into place only when every frame is in
  // (core/output.h): a killed render never leaves a short video under the final name, and a FIFO or
  // device given as the output is written into, never replaced.
  write_output_with(mp4_path, [&](const std::string& partial) {
    std::ostringstream cmd;
    cmd << shell_quote(ffmpeg) << " -y -loglevel error -f rawvideo -pix_fmt rgb24 -s " << W << "x" << H
        << " -r " << options.fps << " -i -";
    if (!wav_path.empty()) cmd << " -i " << shell_quote(wav_path);
    cmd << " -map 0:v" << (wav_path.empty() ? "" : " -map 1:a -c:a aac -b:a 128k")
        << " -c:v libx264 -preset veryfast -crf " << options.crf << " -pix_fmt yuv420p -movflags +faststart "
        << shell_quote(partial);
    auto previous = std::signal(SIGPIPE, SIG_IGN);
    FILE* pipe = popen(cmd.str().c_str(), "w");
    if (!pipe) {
      std::signal(SIGPIPE, previous);
      throw DataError("render: cannot start ffmpeg (" + ffmpeg + ")");
    }
    bool write_ok = true;
    const int scale = std::max(1, options.height / 240);
    try {
      for (int64_t f = 0; f < frames && write_ok; ++f) {
        Image frame(W, H);
        for (size_t k = 0; k < tracks.size(); ++k) {
          Image panel = renderers[k]->render(tracks[k].vertices[f]);
          if (options.overlay) {
            const double t = f / options.fps;
            draw_text(panel, 6 * scale, 6 * scale, tracks[k].label, scale, 240, 240, 240);
            if (k == 0) {
              std::string bottom = render_detail::seconds_text(t);
              std::string ph = render_detail::phone_at(phones, t);
              if (!ph.empty()) bottom = ph + "  " + bottom;
              draw_text(panel, 6 * scale, H - 6 * scale - text_height(scale), bottom, scale, 255, 220, 120);
            }
          }
          blit(frame, panel, static_cast<int>(k) * options.width, 0);
        }
        write_ok = std::fwrite(frame.rgb.data(), 1, frame.rgb.size(), pipe) == frame.rgb.size();
      }
    } catch (...) {
      pclose(pipe);
      std::signal(SIGPIPE, previous);
      throw;
    }
    const int status = pclose(pipe);
    std::signal(SIGPIPE, previous);
    if (!write_ok || status != 0) {
      throw DataError("render: ffmpeg failed writing " + quote(mp4_path) + " (exit status " +
                      std::to_string(status) + ")");
    }
  });
  return frames;
}

Image render_contact_sheet(const std::vector<RenderTrack>& tracks, const std::vector<PhoneSpan>& phones,
                           int keyframes, const RenderOptions& options) {
  render_detail::check_tracks(tracks);
  if (keyframes < 1) throw DataError("render: keyframes must be >= 1");
  int64_t frames = tracks[0].vertices.size(0);
  for (const RenderTrack& t : tracks) frames = std::min(frames, t.vertices.size(0));
  // Keyframes: the middle of non-silent phones spread over the utterance, or evenly spaced frames.
  std::vector<int64_t> picks;
  std::vector<std::string> names;
  std::vector<const PhoneSpan*> spoken;
  for (const PhoneSpan& p : phones) {
    std::string low = to_lower(p.phone);
    if (!(low.empty() || low == "sil" || low == "sp" || low == "spn" || low == "<eps>")) spoken.push_back(&p);
  }
  if (!spoken.empty()) {
    const size_t n = std::min<size_t>(keyframes, spoken.size());
    for (size_t i = 0; i < n; ++i) {
      const PhoneSpan& p = *spoken[n == 1 ? 0 : i * (spoken.size() - 1) / (n - 1)];
      const int64_t f = std::clamp<int64_t>(
          static_cast<int64_t>(std::floor(0.5 * (p.start + p.end) * options.fps)), 0, frames - 1);
      if (!picks.empty() && picks.back() == f) continue;
      picks.push_back(f);
      names.push_back(p.phone);
    }
  } else {
    const int64_t n = std::min<int64_t>(keyframes, frames);
    for (int64_t i = 0; i < n; ++i) {
      picks.push_back(n == 1 ? 0 : i * (frames - 1) / (n - 1));
      names.push_back("F" + std::to_string(picks.back()));
    }
  }
  const int tile = std::max(32, options.width / 2 / 2 * 2);
  const int scale = std::max(1, tile / 120);
  const int caption = text_height(scale + 1) + text_height(scale) + 12 * scale;
  int label_w = 0;
  if (tracks.size() > 1) {
    for (const RenderTrack& t : tracks) label_w = std::max(label_w, text_width(t.label, scale) + 8 * scale);
  }
  const int cols = static_cast<int>(picks.size());
  Image sheet(label_w + cols * tile, static_cast<int>(tracks.size()) * tile + caption, 245, 245, 245);
  for (size_t k = 0; k < tracks.size(); ++k) {
    MeshRenderer renderer(
        tracks[k].faces, tracks[k].framing.defined() ? tracks[k].framing : tracks[k].vertices[0], tile, tile);
    const int y = static_cast<int>(k) * tile;
    if (label_w) draw_text(sheet, 4 * scale, y + tile / 2, tracks[k].label, scale, 20, 20, 20);
    for (int c = 0; c < cols; ++c)
      blit(sheet, renderer.render(tracks[k].vertices[picks[c]]), label_w + c * tile, y);
  }
  const int ty = static_cast<int>(tracks.size()) * tile + 4 * scale;
  for (int c = 0; c < cols; ++c) {
    const int x = label_w + c * tile;
    const std::string t = render_detail::seconds_text(picks[c] / options.fps);
    draw_text(sheet, x + (tile - text_width(names[c], scale + 1)) / 2, ty, names[c], scale + 1, 20, 20, 120);
    draw_text(sheet, x + (tile - text_width(t, scale)) / 2, ty + text_height(scale + 1) + 4 * scale, t, scale,
              90, 90, 90);
  }
  return sheet;
}

}  // namespace phonemenet
