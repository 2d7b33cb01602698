// The procedural head: a lofted skin surface (rings of superellipse cross-sections from the
// crown to the neck) sculpted with compact bumps (nose, brows, eye sockets, cheekbones, lips,
// chin, ears), a mouth slit (the lip line is duplicated so the jaw can open a gap), eyeballs
// seen through almond-shaped lid openings, a mouth cavity and a tongue. The 52 ARKit shapes
// are smooth compact displacement fields placed on this anatomy. Units: centimetres, y up,
// the face looks along +z, +x is the subject's left (as in ICT-FaceKit).
#include <torch/torch.h>

#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "datasets/rig.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/arkit.h"

namespace phonemenet {

namespace procedural_rig_detail {

constexpr double kPi = 3.14159265358979323846;

// Landmarks of the face (cm).
constexpr double kMouthY = -4.6;     // lip line
constexpr double kMouthHalfW = 2.5;  // half width of the mouth slit
constexpr double kEyeX = 3.2;        // eye centres at (+-kEyeX, kEyeY)
constexpr double kEyeY = 1.6;
constexpr double kEyeHalfW = 1.5;  // almond lid opening
constexpr double kEyeHalfHUp = 0.72;
constexpr double kEyeHalfHDown = 0.55;
constexpr double kEyeRadius = 1.6;
constexpr double kHingeY = 0.3;  // jaw hinge axis (parallel to x)
constexpr double kHingeZ = -1.0;
constexpr double kJawAngle = 0.36;  // radians at jawOpen = 1 (about 4 cm at the chin)

enum Part { kSkin = 0, kEyeLeft = 1, kEyeRight = 2, kTongue = 3, kCavity = 4 };

struct Vert {
  double x = 0, y = 0, z = 0;
  int part = kSkin;
  double phi = 0;         // skin azimuth (0 = front)
  bool lower = false;     // lower-lip copy of a slit vertex
  bool slit = false;      // on the mouth slit (the upper-lip vertex or its lower-lip copy)
  bool lip_line = false;  // on the lip-line ring, in front
  double carve = 0;       // skin pushed back inside a lid opening (blink restores it)
  double window = 0;      // 0..1 inside an eye opening
  double ring_t = 0;      // profile parameter
};

double sstep(double e0, double e1, double x) {
  double t = (x - e0) / (e1 - e0);
  t = t < 0 ? 0 : (t > 1 ? 1 : t);
  return t * t * (3 - 2 * t);
}

// Compact smooth bump: 1 at the centre, 0 outside the ellipse of radii (rx, ry).
double kern(double dx, double rx, double dy, double ry) {
  const double d2 = (dx / rx) * (dx / rx) + (dy / ry) * (dy / ry);
  return d2 < 1 ? (1 - d2) * (1 - d2) : 0;
}

double spow(double v, double p) {
  return v < 0 ? -std::pow(-v, p) : std::pow(v, p);
}

// Profile keypoints: y, half width W, front depth F, back depth B.
struct Profile {
  std::vector<std::array<double, 4>> keys;
  Profile() {
    for (double deg : {0.0, 18.0, 36.0, 54.0, 72.0}) {
      const double th = deg * kPi / 180, s = std::sin(th);
      keys.push_back({1.5 + 9.6 * std::cos(th), 8.0 * s, 9.0 * s, 10.0 * s});
    }
    const std::array<double, 4> rest[] = {
        {2.0, 8.0, 9.0, 10.0},  {-1.0, 7.6, 9.1, 9.7}, {-4.0, 6.9, 9.2, 8.8},  {-6.5, 5.9, 9.0, 7.6},
        {-8.5, 4.4, 8.5, 6.4},  {-9.6, 3.2, 7.4, 5.9}, {-10.2, 4.4, 5.9, 5.6}, {-10.8, 5.0, 4.9, 5.5},
        {-13.0, 5.1, 4.8, 5.5}, {-18.0, 5.3, 4.9, 5.7}};
    for (const auto& k : rest) keys.push_back(k);
  }
  double t_max() const { return static_cast<double>(keys.size() - 1); }
  std::array<double, 4> at(double t) const {
    const int n = static_cast<int>(keys.size());
    int i = static_cast<int>(std::floor(t));
    if (i >= n - 1) i = n - 2;
    if (i < 0) i = 0;
    const double u = t - i;
    const auto& p0 = keys[std::max(i - 1, 0)];
    const auto& p1 = keys[i];
    const auto& p2 = keys[i + 1];
    const auto& p3 = keys[std::min(i + 2, n - 1)];
    std::array<double, 4> r{};
    for (int c = 0; c < 4; ++c) {
      r[c] = 0.5 * ((2 * p1[c]) + (-p0[c] + p2[c]) * u + (2 * p0[c] - 5 * p1[c] + 4 * p2[c] - p3[c]) * u * u +
                    (-p0[c] + 3 * p1[c] - 3 * p2[c] + p3[c]) * u * u * u);
      if (c > 0 && r[c] < 0) r[c] = 0;
    }
    return r;
  }
  // Parameter where the profile reaches height y (y decreases with t).
  double t_of_y(double y) const {
    double lo = 0, hi = t_max();
    for (int it = 0; it < 80; ++it) {
      const double mid = 0.5 * (lo + hi);
      (at(mid)[0] > y ? lo : hi) = mid;
    }
    return 0.5 * (lo + hi);
  }
};

// Nose ridge height and width at height y.
double nose_height(double y) {
  return 2.6 * std::pow(sstep(2.8, -1.6, y), 1.3) * (1 - sstep(-1.7, -2.7, y));
}
double nose_width(double y) {
  return 2 * (0.55 + 0.45 * sstep(1.5, -1.8, y));
}

// Frontal relief added to z (neutral geometry only).
double face_relief(double x, double y) {
  const double ax = std::abs(x);
  double dz = 0;
  dz += -1.1 * kern(ax - kEyeX, 2.6, y - 1.5, 2.0);             // eye sockets
  dz += 0.6 * kern(ax - 3.0, 3.2, y - 3.3, 1.2);                // brow ridge
  dz += nose_height(y) * kern(x, nose_width(y), 0, 1);          // nose ridge and tip
  dz += 0.7 * kern(ax - 1.2, 1.0, y + 2.1, 0.8);                // alar wings
  dz += 0.5 * kern(ax - 3.9, 2.5, y + 0.2, 2.2);                // cheekbones
  dz += 0.6 * kern(x, 3.5, y + 3.9, 1.3);                       // upper lip body
  dz += 0.55 * kern(x, 3.0, y + 5.2, 0.95);                     // lower lip body
  dz += -0.25 * kern(x, 3.2, y - kMouthY, 0.35);                // lip line crease
  dz += -0.35 * kern(ax - kMouthHalfW, 0.8, y - kMouthY, 0.8);  // mouth corners
  dz += -0.35 * kern(x, 3.0, y + 6.1, 0.8);                     // mentolabial sulcus
  dz += 0.5 * kern(x, 3.0, y + 7.6, 1.7);                       // chin
  return dz;
}

// Eye-opening weight (1 inside the almond, 0 outside) for the eye on side `sx` (+1 left).
double eye_window(double x, double y, double sx) {
  const double dx = (x - sx * kEyeX) / kEyeHalfW;
  const double dy = (y - kEyeY) / (y > kEyeY ? kEyeHalfHUp : kEyeHalfHDown);
  return 1 - sstep(0.55, 1.0, dx * dx + dy * dy);
}

// Base skin point at profile parameter t and azimuth phi, with frontal relief and ears.
std::array<double, 3> skin_point(const Profile& prof, double t, double phi) {
  const auto p = prof.at(t);
  const double s = std::sin(phi), c = std::cos(phi);
  const double n = c >= 0 ? 2.6 : 2.0;
  double x = p[1] * spow(s, 2 / n);
  const double z0 = (c >= 0 ? p[2] : p[3]) * spow(c, 2 / n);
  const double y = p[0];
  const double front = sstep(0.15, 0.5, c);
  double z = z0 + front * face_relief(x, y);
  // Ears: outward bumps on the sides, a little behind the middle.
  const double side = sstep(0.75, 0.95, std::abs(s));
  x += (s >= 0 ? 1 : -1) * side * 1.3 * kern(y - 0.3, 2.8, z0 + 0.8, 1.6);
  return {x, y, z};
}

double azimuth(int64_t j, int64_t segments) {
  const double s = 2.0 * static_cast<double>(j) / static_cast<double>(segments) - 1.0;  // -1..1, 0 = front
  const double a = 0.45;
  return kPi * s * (a + (1 - a) * s * s);
}

struct Head {
  std::vector<Vert> verts;
  std::vector<std::array<int64_t, 3>> tris;
};

// An ellipsoid (UV sphere) of `rings` x `segs` around `axis` ('z' = poles on z).
void add_ellipsoid(Head& h, int part, std::array<double, 3> c, std::array<double, 3> r, int rings, int segs) {
  const int64_t base = static_cast<int64_t>(h.verts.size());
  // Pole at +z (front) first, then rings, then the pole at -z.
  auto push = [&](double ux, double uy, double uz) {
    Vert v;
    v.x = c[0] + r[0] * ux;
    v.y = c[1] + r[1] * uy;
    v.z = c[2] + r[2] * uz;
    v.part = part;
    h.verts.push_back(v);
  };
  push(0, 0, 1);
  for (int i = 1; i < rings; ++i) {
    const double th = kPi * i / rings;
    for (int j = 0; j < segs; ++j) {
      const double ph = 2 * kPi * j / segs;
      push(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
    }
  }
  push(0, 0, -1);
  const int64_t last = static_cast<int64_t>(h.verts.size()) - 1;
  auto ring_v = [&](int i, int j) { return base + 1 + (i - 1) * segs + ((j % segs) + segs) % segs; };
  for (int j = 0; j < segs; ++j) h.tris.push_back({base, ring_v(1, j), ring_v(1, j + 1)});
  for (int i = 1; i < rings - 1; ++i)
    for (int j = 0; j < segs; ++j) {
      h.tris.push_back({ring_v(i, j), ring_v(i + 1, j), ring_v(i + 1, j + 1)});
      h.tris.push_back({ring_v(i, j), ring_v(i + 1, j + 1), ring_v(i, j + 1)});
    }
  for (int j = 0; j < segs; ++j) h.tris.push_back({last, ring_v(rings - 1, j + 1), ring_v(rings - 1, j)});
}

Head build_head(int64_t rings, int64_t segments) {
  const Profile prof;
  // Ring parameters: equal steps of density-weighted arc length of the (y, F) profile.
  const int kSamples = 4000;
  std::vector<double> ts(kSamples + 1), acc(kSamples + 1, 0.0);
  for (int i = 0; i <= kSamples; ++i) ts[i] = prof.t_max() * i / kSamples;
  for (int i = 1; i <= kSamples; ++i) {
    const auto a = prof.at(ts[i - 1]), b = prof.at(ts[i]);
    const double len = std::hypot(b[0] - a[0], b[2] - a[2]);
    const double ym = 0.5 * (a[0] + b[0]);
    const double density =
        1.0 + 2.0 * sstep(-12.0, -10.0, ym) * (1 - sstep(4.0, 6.0, ym)) - 0.4 * (1 - sstep(-14, -12, ym));
    acc[i] = acc[i - 1] + len * density;
  }
  std::vector<double> ring_t(rings);
  for (int64_t r = 0; r < rings; ++r) {
    const double target = acc.back() * static_cast<double>(r) / static_cast<double>(rings - 1);
    int i = 0;
    while (i < kSamples && acc[i + 1] < target) ++i;
    const double f = acc[i + 1] > acc[i] ? (target - acc[i]) / (acc[i + 1] - acc[i]) : 0;
    ring_t[r] = ts[i] + f * (ts[std::min(i + 1, kSamples)] - ts[i]);
  }
  // Snap one ring exactly onto the lip line and one onto the eye line.
  auto snap = [&](double y) {
    const double t = prof.t_of_y(y);
    int64_t best = 1;
    for (int64_t r = 1; r + 1 < rings; ++r)
      if (std::abs(ring_t[r] - t) < std::abs(ring_t[best] - t)) best = r;
    ring_t[best] = t;
    return best;
  };
  const int64_t mouth_ring = snap(kMouthY);
  snap(kEyeY);

  Head h;
  // Crown pole, then rings of `segments` vertices.
  {
    Vert v;
    const auto p = skin_point(prof, 0, 0);
    v.x = p[0], v.y = p[1], v.z = p[2];
    h.verts.push_back(v);
  }
  std::vector<std::vector<int64_t>> ring_ids(rings), lower_ids(rings);
  for (int64_t r = 1; r < rings; ++r) {
    for (int64_t j = 0; j < segments; ++j) {
      const double phi = azimuth(j, segments);
      const auto p = skin_point(prof, ring_t[r], phi);
      Vert v;
      v.x = p[0], v.y = p[1], v.z = p[2];
      v.phi = phi;
      v.ring_t = ring_t[r];
      ring_ids[r].push_back(static_cast<int64_t>(h.verts.size()));
      h.verts.push_back(v);
    }
    lower_ids[r] = ring_ids[r];
  }
  // Mouth slit: duplicate the lip-line vertices strictly inside the mouth; the faces below use them.
  for (int64_t j = 0; j < segments; ++j) {
    const int64_t id = ring_ids[mouth_ring][j];
    if (std::cos(h.verts[id].phi) > 0) h.verts[id].lip_line = true;
    if (std::abs(h.verts[id].x) < kMouthHalfW - 0.05 && std::cos(h.verts[id].phi) > 0) {
      h.verts[id].slit = true;
      Vert v = h.verts[id];
      v.lower = true;
      lower_ids[mouth_ring][j] = static_cast<int64_t>(h.verts.size());
      h.verts.push_back(v);
    }
  }
  for (int64_t j = 0; j < segments; ++j) {
    const int64_t j1 = (j + 1) % segments;
    h.tris.push_back({0, ring_ids[1][j1], ring_ids[1][j]});
  }
  for (int64_t r = 1; r + 1 < rings; ++r)
    for (int64_t j = 0; j < segments; ++j) {
      const int64_t j1 = (j + 1) % segments;
      const int64_t a = lower_ids[r][j], b = lower_ids[r][j1], c = ring_ids[r + 1][j1],
                    d = ring_ids[r + 1][j];
      h.tris.push_back({a, b, c});
      h.tris.push_back({a, c, d});
    }
  // Eye openings: carve the skin back inside the almonds so the eyeballs show through.
  for (auto& v : h.verts) {
    if (v.part != kSkin || std::cos(v.phi) <= 0) continue;
    const double w = std::max(eye_window(v.x, v.y, 1), eye_window(v.x, v.y, -1));
    v.window = w;
    v.carve = 0.9 * w;
    v.z -= v.carve;
  }
  // Eyeballs: front just behind the uncarved lid surface at the eye centre.
  const double te = prof.t_of_y(kEyeY);
  double lo = 0, hi = kPi / 2;  // azimuth whose x is kEyeX
  for (int it = 0; it < 80; ++it) {
    const double mid = 0.5 * (lo + hi);
    (skin_point(prof, te, mid)[0] < kEyeX ? lo : hi) = mid;
  }
  const double lid_z = skin_point(prof, te, lo)[2];
  const double eye_cz = lid_z - 0.1 - kEyeRadius;
  add_ellipsoid(h, kEyeLeft, {kEyeX, kEyeY, eye_cz}, {kEyeRadius, kEyeRadius, kEyeRadius}, 10, 14);
  add_ellipsoid(h, kEyeRight, {-kEyeX, kEyeY, eye_cz}, {kEyeRadius, kEyeRadius, kEyeRadius}, 10, 14);
  // Mouth cavity and tongue behind the lips.
  add_ellipsoid(h, kCavity, {0, kMouthY - 0.3, 6.3}, {3.2, 1.9, 2.6}, 9, 16);
  add_ellipsoid(h, kTongue, {0, kMouthY - 1.1, 6.6}, {1.6, 0.55, 2.0}, 7, 12);
  return h;
}

// Per-vertex weights shared by several shapes.
struct Weights {
  double front = 0;  // skin facing forward
  double upper_lip = 0, lower_lip = 0, mouth = 0, chin_lower = 0;
  double jaw = 0;
  bool lower_side = false;
};

Weights weights_of(const Vert& v) {
  Weights w;
  if (v.part == kSkin) w.front = sstep(0.15, 0.5, std::cos(v.phi));
  w.lower_side = v.lower || v.y < kMouthY - 1e-9;
  const double m = 1 - sstep(kMouthHalfW - 0.5, kMouthHalfW + 0.9, std::abs(v.x));
  if (v.part == kSkin) {
    w.upper_lip = w.lower_side ? 0 : w.front * m * (1 - sstep(0.0, 1.4, v.y - kMouthY));
    w.lower_lip = w.lower_side ? w.front * m * (1 - sstep(0.0, 1.4, kMouthY - v.y)) : 0;
    w.chin_lower = w.lower_side ? w.front * m * (1 - sstep(0.0, 2.8, kMouthY - v.y)) : 0;
    w.mouth = w.front * (1 - sstep(kMouthHalfW, kMouthHalfW + 1.6, std::abs(v.x))) *
              (1 - sstep(1.0, 2.0, std::abs(v.y - kMouthY)));
    const double base = sstep(kMouthY + 0.8, kMouthY - 1.6, v.y);
    const double jaw = base + m * ((w.lower_side ? 1.0 : 0.0) - base);
    w.jaw = jaw * sstep(-2.5, 0.5, v.z) * sstep(-14.0, -10.5, v.y);
  } else if (v.part == kTongue) {
    w.jaw = 1;
  } else if (v.part == kCavity) {
    w.jaw = sstep(kMouthY, kMouthY - 1.2, v.y);
  }
  return w;
}

using D3 = std::array<double, 3>;

// Displacement of vertex v under shape `k` (canonical ARKit index) at weight 1.
D3 shape_delta(int k, const Vert& v, const Weights& w, const D3& eye_centre_l, const D3& eye_centre_r) {
  const std::string& name = arkit_names()[k];
  const bool left_shape = name.size() > 4 && name.compare(name.size() - 4, 4, "Left") == 0;
  const double sx = left_shape ? 1.0 : -1.0;  // side of a Left/Right shape (+x = subject's left)
  const bool skin = v.part == kSkin;
  const double f = w.front;
  D3 d{0, 0, 0};
  auto add = [&](double s, double dx, double dy, double dz) {
    d[0] += s * dx;
    d[1] += s * dy;
    d[2] += s * dz;
  };
  const double side = sstep(-0.6 * sx, 0.6 * sx, v.x);  // 1 on the shape's side of the face
  const double ex = sx * kEyeX;
  const int eye_part = left_shape ? kEyeLeft : kEyeRight;
  auto rotate_eye = [&](double yaw, double pitch) {  // rotate the eyeball about its centre
    if (v.part != eye_part) return;
    const D3& c = left_shape ? eye_centre_l : eye_centre_r;
    const double px = v.x - c[0], py = v.y - c[1], pz = v.z - c[2];
    const double x1 = std::cos(yaw) * px + std::sin(yaw) * pz, z1 = -std::sin(yaw) * px + std::cos(yaw) * pz;
    const double y2 = std::cos(pitch) * py - std::sin(pitch) * z1,
                 z2 = std::sin(pitch) * py + std::cos(pitch) * z1;
    add(1, x1 - px, y2 - py, z2 - pz);
  };
  const double upper_lid =
      skin ? f * kern(v.x - ex, 2.0, v.y - (kEyeY + 0.55), 0.9) * (v.y >= kEyeY - 0.2) : 0;
  const double lower_lid =
      skin ? f * kern(v.x - ex, 1.8, v.y - (kEyeY - 0.5), 0.8) * (v.y <= kEyeY + 0.2) : 0;
  const double window = skin && (v.x * sx > 0) ? v.window : 0;
  const double corner = skin ? f * kern(v.x - sx * kMouthHalfW, 1.8, v.y - kMouthY, 1.8) : 0;
  const double lips = w.upper_lip + w.lower_lip;

  if (name.rfind("eyeBlink", 0) == 0) {
    add(window, 0, 0, 1.2);  // undo the 0.9 carve and cover the eyeball
    add(upper_lid, 0, -0.2, 0.05);
  } else if (name.rfind("eyeLookDown", 0) == 0) {
    rotate_eye(0, 0.3);
    add(upper_lid, 0, -0.1, 0);
  } else if (name.rfind("eyeLookUp", 0) == 0) {
    rotate_eye(0, -0.3);
    add(upper_lid, 0, 0.1, 0);
  } else if (name.rfind("eyeLookIn", 0) == 0) {
    rotate_eye(-sx * 0.35, 0);  // towards the nose
  } else if (name.rfind("eyeLookOut", 0) == 0) {
    rotate_eye(sx * 0.35, 0);
  } else if (name.rfind("eyeSquint", 0) == 0) {
    add(lower_lid, 0, 0.3, 0.1);
    add(skin ? f * kern(v.x - sx * 3.7, 2.4, v.y + 0.3, 1.8) : 0, 0, 0.15, 0.05);
  } else if (name.rfind("eyeWide", 0) == 0) {
    add(upper_lid, 0, 0.25, 0.05);
    add(window * (v.y > kEyeY), 0, 0.1, -0.15);
  } else if (name == "jawForward") {
    add(w.jaw, 0, 0, 0.7);
  } else if (name == "jawLeft") {
    add(w.jaw, 0.9, 0, 0);
  } else if (name == "jawRight") {
    add(w.jaw, -0.9, 0, 0);
  } else if (name == "jawOpen") {
    const double a = kJawAngle * w.jaw;
    const double py = v.y - kHingeY, pz = v.z - kHingeZ;
    add(1, 0, std::cos(a) * py - std::sin(a) * pz - py, std::sin(a) * py + std::cos(a) * pz - pz);
  } else if (name == "mouthClose") {
    add(w.upper_lip, 0, -0.45, 0);
    add(w.lower_lip, 0, 0.75, 0.05);
  } else if (name == "mouthFunnel") {
    add(lips, -0.35 * v.x / kMouthHalfW, 0, 0.55);
    add(w.upper_lip, 0, 0.25, 0);
    add(w.lower_lip, 0, -0.3, 0);
  } else if (name == "mouthPucker") {
    add(lips, -0.55 * v.x / kMouthHalfW, 0, 0.8);
    add(w.upper_lip, 0, -0.05, 0);
    add(w.lower_lip, 0, 0.05, 0);
  } else if (name == "mouthLeft") {
    add(w.mouth, 0.7, 0, 0);
  } else if (name == "mouthRight") {
    add(w.mouth, -0.7, 0, 0);
  } else if (name.rfind("mouthSmile", 0) == 0) {
    add(corner, sx * 0.6, 0.8, -0.3);
  } else if (name.rfind("mouthFrown", 0) == 0) {
    add(corner, sx * 0.1, -0.5, 0);
  } else if (name.rfind("mouthDimple", 0) == 0) {
    add(corner, sx * 0.3, 0, -0.35);
  } else if (name.rfind("mouthStretch", 0) == 0) {
    add(corner, sx * 0.6, -0.15, -0.1);
  } else if (name == "mouthRollLower") {
    add(w.lower_lip, 0, 0.25, -0.5);
  } else if (name == "mouthRollUpper") {
    add(w.upper_lip, 0, -0.2, -0.5);
  } else if (name == "mouthShrugLower") {
    add(w.chin_lower, 0, 0.35, 0.15);
  } else if (name == "mouthShrugUpper") {
    add(w.upper_lip, 0, 0.3, 0.1);
  } else if (name.rfind("mouthPress", 0) == 0) {
    add(side * w.upper_lip, 0, -0.1, -0.2);
    add(side * w.lower_lip, 0, 0.12, -0.2);
  } else if (name.rfind("mouthLowerDown", 0) == 0) {
    add(side * w.lower_lip, 0, -0.5, 0.05);
  } else if (name.rfind("mouthUpperUp", 0) == 0) {
    add(side * w.upper_lip, 0, 0.5, 0.05);
  } else if (name.rfind("browDown", 0) == 0) {
    add(skin ? f * kern(v.x - sx * 3.0, 2.6, v.y - 3.3, 1.3) : 0, -sx * 0.15, -0.45, 0.1);
  } else if (name == "browInnerUp") {
    const double inner =
        skin ? f * (kern(v.x - 1.3, 1.3, v.y - 3.1, 1.2) + kern(v.x + 1.3, 1.3, v.y - 3.1, 1.2)) : 0;
    add(inner, 0, 0.6, 0);
  } else if (name.rfind("browOuterUp", 0) == 0) {
    add(skin ? f * kern(v.x - sx * 4.3, 1.8, v.y - 3.2, 1.3) : 0, 0, 0.55, 0);
  } else if (name == "cheekPuff") {
    const double puff =
        skin ? f * (kern(v.x - 3.7, 2.4, v.y + 3.6, 2.8) + kern(v.x + 3.7, 2.4, v.y + 3.6, 2.8)) : 0;
    add(puff, 0.8 * std::sin(v.phi), 0, 0.8 * std::cos(v.phi));
  } else if (name.rfind("cheekSquint", 0) == 0) {
    add(skin ? f * kern(v.x - sx * 3.7, 2.4, v.y + 0.3, 1.8) : 0, 0, 0.35, 0.1);
  } else if (name.rfind("noseSneer", 0) == 0) {
    add(skin ? f * kern(v.x - sx * 1.1, 1.3, v.y + 1.6, 1.5) : 0, 0, 0.35, 0.05);
  } else if (name == "tongueOut") {
    if (v.part == kTongue) add(sstep(4.6, 8.6, v.z), 0, 0.2, 3.0);
  }
  return d;
}

}  // namespace procedural_rig_detail

BlendshapeRig BlendshapeRig::procedural(const ProceduralRigOptions& options) {
  namespace pd = procedural_rig_detail;
  if (options.rings < 24)
    throw ConfigError("procedural rig: rings must be >= 24, got " + std::to_string(options.rings));
  if (options.segments < 24 || options.segments % 2 != 0)
    throw ConfigError("procedural rig: segments must be even and >= 24, got " +
                      std::to_string(options.segments));
  if (!(options.scale > 0) || !std::isfinite(options.scale))
    throw ConfigError("procedural rig: scale must be > 0, got " + std::to_string(options.scale));
  const pd::Head head = pd::build_head(options.rings, options.segments);
  const int64_t V = static_cast<int64_t>(head.verts.size());
  const double s = options.scale;

  pd::D3 eye_l{0, 0, 0}, eye_r{0, 0, 0};
  int64_t nl = 0, nr = 0;
  for (const auto& v : head.verts) {
    if (v.part == pd::kEyeLeft) eye_l = {eye_l[0] + v.x, eye_l[1] + v.y, eye_l[2] + v.z}, ++nl;
    if (v.part == pd::kEyeRight) eye_r = {eye_r[0] + v.x, eye_r[1] + v.y, eye_r[2] + v.z}, ++nr;
  }
  for (int c = 0; c < 3; ++c) eye_l[c] /= static_cast<double>(nl), eye_r[c] /= static_cast<double>(nr);

  torch::Tensor neutral = torch::empty({V, 3}, torch::kFloat32);
  auto nacc = neutral.accessor<float, 2>();
  std::vector<pd::Weights> w(V);
  for (int64_t i = 0; i < V; ++i) {
    const auto& v = head.verts[i];
    nacc[i][0] = static_cast<float>(s * v.x);
    nacc[i][1] = static_cast<float>(s * v.y);
    nacc[i][2] = static_cast<float>(s * v.z);
    w[i] = pd::weights_of(v);
  }
  torch::Tensor faces = torch::empty({static_cast<int64_t>(head.tris.size()), 3}, torch::kInt64);
  auto facc = faces.accessor<int64_t, 2>();
  for (size_t f = 0; f < head.tris.size(); ++f)
    for (int c = 0; c < 3; ++c) facc[static_cast<int64_t>(f)][c] = head.tris[f][c];

  // Regions (full-mesh indices).
  RegionMap regions;
  for (int64_t i = 0; i < V; ++i) {
    const auto& v = head.verts[i];
    const bool skin = v.part == pd::kSkin;
    const bool front = skin && std::cos(v.phi) > 0.3;
    if (skin && (w[i].upper_lip > 0.3 || w[i].lower_lip > 0.3)) regions["lips"].push_back(i);
    if (front && v.y > 0.4 && v.z > 0) regions["upper_face"].push_back(i);
    if (front && v.y < -1.5 && v.y > -10.5 && v.z > 0) regions["lower_face"].push_back(i);
    if (front && v.y > -10.5 && v.z > 0) regions["face"].push_back(i);
    if (front && pd::nose_height(v.y) > 0.4 && std::abs(v.x) < 0.6 * pd::nose_width(v.y))
      regions["nose"].push_back(i);
    const bool eye_l = v.part == pd::kEyeLeft || (skin && v.window > 0.3 && v.x > 0);
    const bool eye_r = v.part == pd::kEyeRight || (skin && v.window > 0.3 && v.x < 0);
    if (eye_l) regions["eye_left"].push_back(i);
    if (eye_r) regions["eye_right"].push_back(i);
    if (eye_l || eye_r) regions["eyes"].push_back(i);
    if (v.part == pd::kEyeLeft || v.part == pd::kEyeRight) regions["eyeballs"].push_back(i);
    if (v.part == pd::kTongue) regions["tongue"].push_back(i);
    if (v.part == pd::kTongue || v.part == pd::kCavity) regions["mouth_interior"].push_back(i);
    if (skin && v.z < -3.0 && v.y >= -14.0) regions["back_head"].push_back(i);
    if (skin && v.y < -14.0) regions["neck"].push_back(i);
    // Lip-sync sets (evaluation/lipsync.h): the central half of the slit, both copies.
    if (skin && v.slit && std::abs(v.x) < 0.5 * pd::kMouthHalfW)
      regions[v.lower ? "lip_inner_lower" : "lip_inner_upper"].push_back(i);
  }
  // Mouth corners: the lip-line vertex just past each end of the slit (+x = the head's left).
  for (const double side : {1.0, -1.0}) {
    int64_t corner = -1;
    for (int64_t i = 0; i < V; ++i) {
      const auto& v = head.verts[i];
      if (v.part != pd::kSkin || !v.lip_line || v.slit || side * v.x <= 0) continue;
      if (corner < 0 || std::abs(v.x) < std::abs(head.verts[corner].x)) corner = i;
    }
    if (corner >= 0) regions[side > 0 ? "mouth_corner_left" : "mouth_corner_right"].push_back(corner);
  }
  // Mask: everything but the back of the head and the lower neck.
  std::vector<bool> excluded(V, false);
  for (const char* r : {"back_head", "neck"})
    for (int64_t i : regions[r]) excluded[i] = true;
  std::vector<int64_t> mask_list;
  for (int64_t i = 0; i < V; ++i)
    if (!excluded[i]) mask_list.push_back(i);
  const int64_t Vm = static_cast<int64_t>(mask_list.size());

  torch::Tensor basis = torch::zeros({kArkitCount, Vm * 3}, torch::kFloat32);
  auto bacc = basis.accessor<float, 2>();
  for (int k = 0; k < kArkitCount; ++k)
    for (int64_t m = 0; m < Vm; ++m) {
      const int64_t i = mask_list[m];
      const pd::D3 d = pd::shape_delta(k, head.verts[i], w[i], eye_l, eye_r);
      for (int c = 0; c < 3; ++c) bacc[k][m * 3 + c] = static_cast<float>(s * d[c]);
    }
  BlendshapeRig rig = from_parts("procedural", neutral, faces, torch::tensor(mask_list, torch::kInt64), basis,
                                 std::vector<bool>(kArkitCount, true), std::move(regions));
  rig.set_units("cm");
  return rig;
}

}  // namespace phonemenet
