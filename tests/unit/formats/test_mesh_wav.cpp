// Mesh (OBJ/PLY/OFF) and WAV codecs: exact vertex order, round trips, bad input.
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/mesh.h"
#include "phonemenet/formats/wav.h"
#include "tests/support.h"

namespace phonemenet {
namespace mesh_wav_test_detail {

//   v3 (0,1,0) ---- v4 (1,1,0) ---- v5 (2,1,0)
//    |       f0       |       f1       |
//   v0 (0,0,0) ---- v1 (1,0,0) ---- v2 (2,0,0)
torch::Tensor quad_vertices() {
  return torch::tensor(
             {0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 2.f, 0.f, 0.f, 0.f, 1.f, 0.f, 1.f, 1.f, 0.f, 2.f, 1.f, 0.f})
      .reshape({6, 3});
}

torch::Tensor faces(std::initializer_list<int64_t> v, int64_t k) {
  return torch::tensor(std::vector<int64_t>(v), torch::kInt64).reshape({-1, k});
}

}  // namespace mesh_wav_test_detail

namespace mwd = mesh_wav_test_detail;

// ------------------------------------------------------------------------------ mesh

TEST(Mesh, ObjWithTextureSeamKeepsFileVertexOrder) {
  const Mesh m = read_mesh(test::test_data("mesh/quad_seam.obj"));
  EXPECT_TRUE(torch::equal(m.vertices, mwd::quad_vertices()));
  EXPECT_TRUE(torch::equal(m.faces, mwd::faces({4, 3, 0, 1, 1, 2, 5, 4}, 4)));
  const Mesh t = read_mesh(test::test_data("mesh/quad_seam.obj"), /*triangulate=*/true);
  EXPECT_TRUE(torch::equal(t.vertices, mwd::quad_vertices()));
  EXPECT_TRUE(torch::equal(t.faces, mwd::faces({4, 3, 0, 4, 0, 1, 1, 2, 5, 1, 5, 4}, 3)));
}

TEST(Mesh, OffAndPlyThroughOpenMeshKeepOrder) {
  const Mesh off = read_mesh(test::test_data("mesh/quad.off"));
  EXPECT_TRUE(torch::equal(off.vertices, mwd::quad_vertices()));
  EXPECT_TRUE(torch::equal(off.faces, mwd::faces({4, 3, 0, 1, 1, 2, 5, 4}, 4)));
  // Mixed quads and a triangle: k = 4, the triangle padded with -1.
  const Mesh ply = read_mesh(test::test_data("mesh/quad_ascii.ply"));
  ASSERT_EQ(ply.vertices.size(0), 7);
  EXPECT_TRUE(torch::equal(ply.vertices.slice(0, 0, 6), mwd::quad_vertices()));
  EXPECT_TRUE(torch::equal(ply.vertices[6], torch::tensor({1.5f, 2.f, 0.25f})));
  EXPECT_TRUE(torch::equal(ply.faces, mwd::faces({0, 1, 4, 3, 1, 2, 5, 4, 4, 5, 6, -1}, 4)));
  const Mesh tri = read_mesh(test::test_data("mesh/quad_ascii.ply"), true);
  EXPECT_EQ(tri.faces.sizes(), (std::vector<int64_t>{5, 3}));
}

TEST(Mesh, NonManifoldInputIsNeitherDroppedNorDuplicated) {
  // Three triangles on one edge (v0-v1): half-edge meshes refuse the third face or split vertices.
  const std::string off = "OFF\n5 3 0\n0 0 0\n1 0 0\n0 1 0\n0 -1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n3 0 1 4\n";
  const Mesh m = parse_mesh(off, "off", "nm.off");
  EXPECT_EQ(m.vertices.size(0), 5);
  EXPECT_TRUE(torch::equal(m.faces, mwd::faces({0, 1, 2, 0, 1, 3, 0, 1, 4}, 3)));
  const std::string obj =
      "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 2 5\nf -5 -4 -1\n";
  const Mesh o = parse_mesh(obj, "obj", "nm.obj");
  EXPECT_TRUE(torch::equal(o.faces, mwd::faces({0, 1, 2, 0, 1, 3, 0, 1, 4, 0, 1, 4}, 3)));
}

TEST(Mesh, IctNeutralVertexOrderMatchesVLines) {
  const std::string dir = test::ict_facekit_dir();
  if (dir.empty()) GTEST_SKIP() << "ICT-FaceKit not present";
  const std::string path = dir + "/generic_neutral_mesh.obj";
  std::ifstream in(path);
  std::string line;
  std::vector<float> expected;
  int64_t face_lines = 0;
  while (std::getline(in, line)) {
    if (line.rfind("v ", 0) == 0) {
      std::istringstream ss(line.substr(2));
      float x = 0, y = 0, z = 0;
      ss >> x >> y >> z;
      expected.insert(expected.end(), {x, y, z});
    } else if (line.rfind("f ", 0) == 0) {
      ++face_lines;
    }
  }
  const Mesh m = read_mesh(path);
  ASSERT_EQ(m.vertices.size(0), static_cast<int64_t>(expected.size() / 3));
  EXPECT_EQ(m.vertices.size(0), 26719);
  EXPECT_EQ(m.faces.size(0), face_lines);
  EXPECT_TRUE(torch::equal(m.vertices, torch::tensor(expected).reshape({-1, 3})));
  check_vertex_count(m, 26719, path);
  EXPECT_GE(m.faces.min().item<int64_t>(), -1);
  EXPECT_LT(m.faces.max().item<int64_t>(), 26719);
}

TEST(Mesh, ObjAndPlyRoundTripAndSequences) {
  torch::manual_seed(3);
  test::TempDir dir("mesh");
  const torch::Tensor v = torch::randn({6, 3}) * 1000;
  const torch::Tensor f = mwd::faces({0, 1, 4, 3, 1, 2, 5, -1}, 4);
  for (const std::string ext : {"obj", "ply"}) {
    write_mesh(dir.file("m." + ext), v, f);
    const Mesh back = read_mesh(dir.file("m." + ext));
    EXPECT_TRUE(torch::equal(back.vertices, v)) << ext;  // shortest round-trip text / raw floats
    EXPECT_TRUE(torch::equal(back.faces, f)) << ext;
    write_mesh(dir.file("points." + ext), v, torch::Tensor());
    EXPECT_EQ(read_mesh(dir.file("points." + ext)).faces.size(0), 0) << ext;
  }
  const torch::Tensor frames = torch::randn({3, 6, 3});
  write_mesh_sequence(dir.file("seq"), frames, f);
  for (int t = 0; t < 3; ++t) {
    const std::string p = dir.file("seq/frame_0000" + std::to_string(t) + ".obj");
    EXPECT_TRUE(torch::equal(read_mesh(p).vertices, frames[t])) << p;
  }
  EXPECT_FALSE(std::filesystem::exists(dir.file("seq/frame_00003.obj")));
  write_mesh_sequence(dir.file("seqply"), frames, f, "ply");
  EXPECT_TRUE(std::filesystem::exists(dir.file("seqply/frame_00002.ply")));
}

TEST(Mesh, BadInputNamesFileLineAndValue) {
  PN_EXPECT_THROW_WITH(read_mesh("/nonexistent/a.obj"), DataError, "/nonexistent/a.obj: cannot open file");
  PN_EXPECT_THROW_WITH(parse_mesh("# nothing\n\n", "obj", "e.obj"), FormatError,
                       "e.obj: mesh has no vertices");
  PN_EXPECT_THROW_WITH(parse_mesh("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", "obj", "r.obj"), FormatError,
                       "r.obj:4: face 0: vertex index 7 out of range (3 vertices, 1-based)");
  PN_EXPECT_THROW_WITH(parse_mesh("v 0 0 0\nv 1 nan 0\n", "obj", "n.obj"), FormatError,
                       "n.obj:2: vertex 1 has a non-finite coordinate 'nan'");
  PN_EXPECT_THROW_WITH(parse_mesh("v 0 0 0\nv 1 inf 0\n", "obj", "i.obj"), FormatError,
                       "i.obj:2: vertex 1 has a non-finite coordinate 'inf'");
  PN_EXPECT_THROW_WITH(parse_mesh("v 0 0 0\nv 1 x2 0\n", "obj", "x.obj"), FormatError,
                       "x.obj:2: vertex 1: expected a number, got 'x2'");
  PN_EXPECT_THROW_WITH(parse_mesh("v 0 0\n", "obj", "s.obj"), FormatError,
                       "s.obj:1: vertex needs 3 coordinates (optionally w or r g b), got 'v 0 0'");
  PN_EXPECT_THROW_WITH(parse_mesh("v 0 0 0\nf 1 -2 1\n", "obj", "m.obj"), FormatError,
                       "m.obj:2: face: relative vertex index '-2' points before the first vertex");
  PN_EXPECT_THROW_WITH(parse_mesh("v 0 0 0\nf 1 0 1\n", "obj", "z.obj"), FormatError,
                       "z.obj:2: face: expected a vertex index (1-based, or negative), got '0'");
  PN_EXPECT_THROW_WITH(parse_mesh("v 0 0 0\nf 1 1\n", "obj", "t.obj"), FormatError,
                       "t.obj:2: face needs at least 3 vertices, got 'f 1 1'");
  PN_EXPECT_THROW_WITH(parse_mesh("v 0 0 0\ncurv 0 1 1 2\n", "obj", "c.obj"), FormatError,
                       "c.obj:2: unsupported OBJ statement 'curv'");
  PN_EXPECT_THROW_WITH(parse_mesh("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n", "off", "r.off"), FormatError,
                       "r.off:6: face 0: vertex index 5 out of range (3 vertices)");
  PN_EXPECT_THROW_WITH(parse_mesh("OFF\n2 0 0\n0 0 0\n1 nan 0\n", "off", "n.off"), FormatError,
                       "n.off:4: vertex 1 has a non-finite coordinate 'nan'");
  PN_EXPECT_THROW_WITH(parse_mesh("OFF\n0 0 0\n", "off", "e.off"), FormatError,
                       "e.off: mesh has no vertices");
  PN_EXPECT_THROW_WITH(parse_mesh("this is not a mesh", "ply", "g.ply"), FormatError,
                       "g.ply:1: not a PLY file: expected 'ply' ... 'end_header', got 'this is not a mesh'");
  PN_EXPECT_THROW_WITH(parse_mesh("OFF\n2000000000 0 0\n0 0 0\n", "off", "h.off"), FormatError,
                       "h.off:2: header declares 2000000000 vertices and 0 faces but only 2 lines follow");
  PN_EXPECT_THROW_WITH(parse_mesh("OFF\n2 0 0\n0 0 0\n1 0 0\n3 0 1 1\n", "off", "t.off"), FormatError,
                       "t.off:5: unexpected data after the last face: '3'");
  PN_EXPECT_THROW_WITH(
      parse_mesh("OFF\n1 1 0\n0 0 0\n2 0 0\n", "off", "k.off"), FormatError,
      "k.off:4: face 0: expected a vertex count >= 3 followed by that many indices, got '2'");
  PN_EXPECT_THROW_WITH(parse_mesh("COFFEE\n", "off", "m.off"), FormatError,
                       "m.off:1: expected 'OFF' header, got 'COFFEE'");
  const std::string ply_head =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n";
  PN_EXPECT_THROW_WITH(parse_mesh(ply_head + "3 0 1", "ply", "c.ply"), FormatError,
                       "c.ply: malformed or truncated PLY data");
  PN_EXPECT_THROW_WITH(
      parse_mesh("ply\nformat ascii 1.0\nelement vertex 1\nproperty flA 0 x\nend_header\n0\n", "ply",
                 "p.ply"),
      FormatError, "p.ply:4: malformed PLY header line 'property flA 0 x'");
  PN_EXPECT_THROW_WITH(parse_mesh(ply_head.substr(0, ply_head.size() - 6), "ply", "d.ply"), FormatError,
                       "d.ply: OpenMesh cannot read this ply data");
  PN_EXPECT_THROW_WITH(parse_mesh(ply_head + "3 0 1 3\n", "ply", "r.ply"), FormatError,
                       "r.ply: face 0: vertex index 3 out of range (3 vertices)");
  PN_EXPECT_THROW_WITH(
      parse_mesh("ply\nformat ascii 1.0\nelement vertex 2000000000\nproperty float x\nproperty float y\n"
                 "property float z\nend_header\n0 0 0\n",
                 "ply", "h.ply"),
      FormatError,
      "h.ply:3: element 'vertex': count '2000000000' is not a non-negative integer the data can hold");
  PN_EXPECT_THROW_WITH(parse_mesh("v 0 0 0\n", "stl", "a.stl"), FormatError,
                       "a.stl: unknown mesh format 'stl'");
  PN_EXPECT_THROW_WITH(read_mesh("x.fbx"), FormatError, "x.fbx: unknown mesh extension 'fbx'");
}

TEST(Mesh, OpenMeshPrintsNothing) {
  // OpenMesh's omerr()/omlog() would otherwise complain on stderr about bad or truncated files.
  const std::string ply =
      "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "property float z\nend_header\n\x01\x02";
  testing::internal::CaptureStderr();
  testing::internal::CaptureStdout();
  EXPECT_THROW(parse_mesh(ply, "ply", "short.ply"), FormatError);
  EXPECT_EQ(testing::internal::GetCapturedStdout(), "");
  EXPECT_EQ(testing::internal::GetCapturedStderr(), "");
}

TEST(Mesh, VertexCountAndWriterChecksThrowDataError) {
  const Mesh m = read_mesh(test::test_data("mesh/quad.off"));
  check_vertex_count(m, 6, "quad.off");
  PN_EXPECT_THROW_WITH(check_vertex_count(m, 26719, "quad.off"), DataError,
                       "quad.off: mesh has 6 vertices, expected 26719");
  test::TempDir dir("meshbad");
  PN_EXPECT_THROW_WITH(write_mesh(dir.file("a.obj"), torch::zeros({4, 2}), {}), DataError,
                       "vertices must be a floating [V, 3] tensor");
  PN_EXPECT_THROW_WITH(write_mesh(dir.file("a.obj"), torch::zeros({4, 3}), mwd::faces({0, 1, 9}, 3)),
                       DataError, "face 0 has vertex index 9 out of range (4 vertices)");
  PN_EXPECT_THROW_WITH(write_mesh(dir.file("a.obj"), torch::full({4, 3}, NAN), {}), DataError,
                       "vertex 0 has a non-finite coordinate");
  PN_EXPECT_THROW_WITH(write_mesh(dir.file("a.stl"), torch::zeros({4, 3}), {}), DataError,
                       "cannot write mesh format 'stl'");
}

// ------------------------------------------------------------------------------ WAV

TEST(Wav, RoundTripsMonoStereoAndEncodings) {
  test::TempDir dir("wav");
  const int64_t n = 1000;
  const torch::Tensor t = torch::arange(n, torch::kFloat32) / 16000;
  const torch::Tensor stereo =
      torch::stack({torch::sin(2 * M_PI * 440 * t) * 0.5, torch::cos(2 * M_PI * 220 * t) * 0.9});
  struct Case {
    WavEncoding enc;
    double tol;
  };
  for (const Case& c : {Case{WavEncoding::kPcm16, 2.0 / 32768}, Case{WavEncoding::kPcm24, 2.0 / 8388608},
                        Case{WavEncoding::kFloat32, 0.0}}) {
    for (int channels : {1, 2}) {
      Audio a;
      a.samples = stereo.slice(0, 0, channels);
      a.sample_rate = 16000;
      const std::string path = dir.file("a.wav");
      write_wav(path, a, c.enc);
      const Audio b = read_wav(path);
      EXPECT_EQ(b.sample_rate, 16000);
      ASSERT_EQ(b.samples.sizes(), a.samples.sizes());
      EXPECT_LE((b.samples - a.samples).abs().max().item<double>(), c.tol + 1e-9) << channels;
      const Audio from_bytes = parse_wav(test::read_file(path), "mem.wav");
      EXPECT_TRUE(torch::equal(from_bytes.samples, b.samples));
    }
  }
  // PCM clips to [-1, 1]; the sample rate is kept (no resampling).
  Audio loud;
  loud.samples = torch::tensor({{2.f, -3.f, 0.25f}});
  loud.sample_rate = 44100;
  write_wav(dir.file("loud.wav"), loud);
  const Audio l = read_wav(dir.file("loud.wav"));
  EXPECT_EQ(l.sample_rate, 44100);
  EXPECT_NEAR(l.samples[0][0].item<float>(), 1.f, 1e-4);
  EXPECT_NEAR(l.samples[0][1].item<float>(), -1.f, 1e-4);
  EXPECT_NEAR(l.samples[0][2].item<float>(), 0.25f, 1e-4);
}

TEST(Wav, BadInputNamesFileAndLibsndfileMessage) {
  PN_EXPECT_THROW_WITH(parse_wav("RIFF\x10\0\0\0WAVEjunk", "j.wav"), FormatError,
                       "j.wav: not readable audio: libsndfile: ");
  PN_EXPECT_THROW_WITH(parse_wav(std::string("RIFF\x10\0\0\0WAVEjunk", 16), "j16.wav"), FormatError,
                       "j16.wav: bad WAV header: no fmt chunk (libsndfile: ");
  PN_EXPECT_THROW_WITH(parse_wav("", "empty.wav"), FormatError,
                       "empty.wav: not readable audio: libsndfile: ");
  PN_EXPECT_THROW_WITH(read_wav("/nonexistent/a.wav"), DataError, "/nonexistent/a.wav: cannot open file");
  test::TempDir dir("wavbad");
  Audio a;
  a.samples = torch::zeros({1, 10});
  a.sample_rate = 0;
  PN_EXPECT_THROW_WITH(write_wav(dir.file("a.wav"), a), DataError, "invalid sample rate 0");
  a.sample_rate = 16000;
  a.samples = torch::zeros({10});
  PN_EXPECT_THROW_WITH(write_wav(dir.file("a.wav"), a), DataError, "must be a floating [C, N] tensor");
  a.samples = torch::full({1, 4}, NAN);
  PN_EXPECT_THROW_WITH(write_wav(dir.file("a.wav"), a, WavEncoding::kFloat32), DataError, "NaN or Inf");
  a.samples = torch::zeros({1, 4});
  PN_EXPECT_THROW_WITH(write_wav("/nonexistent/dir/a.wav", a), DataError,
                       "/nonexistent/dir/a.wav: cannot write WAV: libsndfile: ");
  // A chunk length of 0xFFFFFFF8 (found by fuzz_wav) once wrapped the header walk to a standstill.
  std::string wrap("RIFF\xff\xff\0\0WAVE", 12);
  wrap += std::string("\0\0\0\0\xf8\xff\xff\xff", 8) + std::string(16, '\xff');
  PN_EXPECT_THROW_WITH(parse_wav(wrap, "wrap.wav"), FormatError, "wrap.wav: ");
  // A header field libsndfile only calls "SF_INFO struct incomplete" is named, with its offset.
  write_wav(dir.file("r.wav"), a);
  std::string r0 = test::read_file(dir.file("r.wav"));
  const size_t fmt = r0.find("fmt ");
  ASSERT_NE(fmt, std::string::npos);
  std::memset(&r0[fmt + 12], 0, 4);  // sample rate
  PN_EXPECT_THROW_WITH(
      parse_wav(r0, "r0.wav"), FormatError,
      "r0.wav: bad WAV header: fmt chunk at byte " + std::to_string(fmt) + ": sample rate 0 Hz");
  // A float WAV holding NaN names the sample.
  write_wav(dir.file("f.wav"), a, WavEncoding::kFloat32);
  std::string bytes = test::read_file(dir.file("f.wav"));
  const float nan = NAN;
  std::memcpy(&bytes[bytes.size() - 8], &nan, 4);
  PN_EXPECT_THROW_WITH(parse_wav(bytes, "nan.wav"), FormatError,
                       "nan.wav: sample 2 of channel 0 is not finite");
}

}  // namespace phonemenet
