// NPY and safetensors codecs: round trips, numpy interop both ways, and one FormatError
// (file + offset + offending value) per kind of bad input.
#include <torch/torch.h>

#include <cstdlib>
#include <filesystem>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/formats/safetensors.h"
#include "tests/support.h"

namespace phonemenet {
namespace tensor_io_test_detail {

// /usr/bin/python3 with numpy, or "" (tests that need it skip).
std::string python_with_numpy() {
  const std::string py = test::env_or("PHONEMENET_PYTHON", "/usr/bin/python3");
  if (!std::filesystem::exists(py)) return "";
  const std::string cmd = py + " -c 'import numpy' >/dev/null 2>&1";
  return std::system(cmd.c_str()) == 0 ? py : "";
}

// Runs `code` with python; returns the exit status.
int run_python(const std::string& py, const std::string& dir, const std::string& code) {
  const std::string script = dir + "/check.py";
  test::write_file(script, code);
  const std::string cmd = py + " " + script + " > " + dir + "/py.log 2>&1";
  const int rc = std::system(cmd.c_str());
  if (rc != 0) ADD_FAILURE() << "python failed:\n" << test::read_file(dir + "/py.log");
  return rc;
}

// A v1.0 .npy file with a hand-written header dict (padded to 64 bytes) and raw data.
std::string npy_bytes(const std::string& dict, const std::string& data, int major = 1) {
  const size_t prefix = major == 1 ? 10 : 12;
  std::string h = dict;
  const size_t total = (prefix + h.size() + 1 + 63) / 64 * 64;
  h.append(total - prefix - h.size() - 1, ' ');
  h.push_back('\n');
  std::string out("\x93NUMPY", 6);
  out.push_back(static_cast<char>(major));
  out.push_back('\0');
  for (size_t i = 0; i < (major == 1 ? 2u : 4u); ++i)
    out.push_back(static_cast<char>((h.size() >> (8 * i)) & 0xff));
  return out + h + data;
}

std::string le_u64(uint64_t v) {
  std::string out;
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
  return out;
}

// A safetensors file from a raw JSON header and raw data bytes.
std::string st_bytes(const std::string& header, const std::string& data) {
  return le_u64(header.size()) + header + data;
}

std::string floats(std::initializer_list<float> v) {
  return std::string(reinterpret_cast<const char*>(v.begin()), v.size() * sizeof(float));
}

}  // namespace tensor_io_test_detail

namespace ttd = tensor_io_test_detail;

// ------------------------------------------------------------------------------ NPY

TEST(Npy, RoundTripsEveryDtypeAndShape) {
  torch::manual_seed(0);
  const std::vector<torch::Tensor> cases = {
      torch::randn({3, 4}),
      torch::randn({2, 3, 5}, torch::kFloat64),
      torch::randint(-128, 127, {7}, torch::kInt8),
      torch::randint(-30000, 30000, {2, 2}, torch::kInt16),
      torch::randint(-100000, 100000, {5, 1}, torch::kInt32),
      torch::randint(-(1LL << 40), 1LL << 40, {3}, torch::kInt64),
      torch::randint(0, 255, {4, 4}, torch::kUInt8),
      torch::rand({6}) > 0.5,
      torch::tensor(3.5),        // 0-d
      torch::empty({0, 3}),      // empty
      torch::randn({4, 3}).t(),  // non-contiguous input
  };
  for (const auto& t : cases) {
    const std::string bytes = encode_npy(t);
    ASSERT_EQ(bytes.compare(0, 8, std::string("\x93NUMPY\x01\x00", 8)), 0);
    const size_t header_len =
        static_cast<unsigned char>(bytes[8]) | (static_cast<unsigned char>(bytes[9]) << 8);
    EXPECT_EQ((10 + header_len) % 64, 0u);
    EXPECT_EQ(bytes[10 + header_len - 1], '\n');
    const torch::Tensor back = parse_npy(bytes, "mem.npy");
    EXPECT_EQ(back.scalar_type(), t.scalar_type());
    EXPECT_EQ(back.sizes(), t.sizes());
    EXPECT_TRUE(back.is_contiguous());
    EXPECT_TRUE(torch::equal(back, t));
  }
}

TEST(Npy, ReadsVersion2And3Headers) {
  const std::string data = ttd::floats({1, 2, 3, 4, 5, 6});
  for (int major : {2, 3}) {
    const torch::Tensor t = parse_npy(
        ttd::npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", data, major), "v.npy");
    EXPECT_TRUE(torch::equal(t, torch::arange(1, 7, torch::kFloat32).reshape({2, 3}))) << major;
  }
}

TEST(Npy, BigEndianAndFortranOrderGiveCContiguousNativeTensors) {
  // Fortran order [2, 3] of values r*10+c: column-major bytes 0,10,1,11,2,12, big endian int16.
  std::string data;
  for (int v : {0, 10, 1, 11, 2, 12}) {
    data.push_back(static_cast<char>((v >> 8) & 0xff));
    data.push_back(static_cast<char>(v & 0xff));
  }
  const torch::Tensor t =
      parse_npy(ttd::npy_bytes("{'descr': '>i2', 'fortran_order': True, 'shape': (2, 3), }", data), "f.npy");
  EXPECT_EQ(t.scalar_type(), torch::kInt16);
  EXPECT_TRUE(t.is_contiguous());
  EXPECT_TRUE(torch::equal(t, torch::tensor({0, 1, 2, 10, 11, 12}, torch::kInt16).reshape({2, 3})));
}

TEST(Npy, BadInputNamesFileOffsetAndValue) {
  const std::string ok_dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }";
  const std::string two = ttd::floats({1, 2});
  PN_EXPECT_THROW_WITH(parse_npy("PK\x03\x04 not numpy", "a.npy"), FormatError, "a.npy@0: not an .npy file");
  std::string v9 = ttd::npy_bytes(ok_dict, two);
  v9[6] = 9;
  PN_EXPECT_THROW_WITH(parse_npy(v9, "b.npy"), FormatError, "b.npy@6: unsupported .npy version 9.0");
  std::string long_header = ttd::npy_bytes(ok_dict, two);
  long_header[9] = 0x70;  // header length 0x70xx > file size
  PN_EXPECT_THROW_WITH(parse_npy(long_header, "c.npy"), FormatError, "c.npy@8: header length");
  PN_EXPECT_THROW_WITH(
      parse_npy(ttd::npy_bytes("{'descr': '<c8', 'fortran_order': False, 'shape': (2,), }", two + two),
                "d.npy"),
      FormatError, "d.npy@21: unsupported dtype '<c8'");
  PN_EXPECT_THROW_WITH(
      parse_npy(ttd::npy_bytes("{'descr': [('x', '<f4')], 'fortran_order': False, 'shape': (2,), }", two),
                "e.npy"),
      FormatError, "e.npy@20: 'descr' must be a simple dtype string");
  PN_EXPECT_THROW_WITH(
      parse_npy(ttd::npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (2,), 'extra': 1}", two),
                "f.npy"),
      FormatError, "unknown header key 'extra'");
  PN_EXPECT_THROW_WITH(
      parse_npy(ttd::npy_bytes("{'descr': '<f4', 'fortran_order': maybe, 'shape': (2,), }", two), "g.npy"),
      FormatError, "g.npy@44: 'fortran_order' must be True or False, got 'maybe");
  PN_EXPECT_THROW_WITH(
      parse_npy(ttd::npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (-2,), }", two), "h.npy"),
      FormatError, "h.npy@61: shape entries must be non-negative integers, got '-2");
  PN_EXPECT_THROW_WITH(parse_npy(ttd::npy_bytes(ok_dict, ttd::floats({1})), "i.npy"), FormatError,
                       "i.npy@128: shape (2) of '<f4' needs 8 data bytes, file has 4");
  PN_EXPECT_THROW_WITH(
      parse_npy(ttd::npy_bytes(
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999, 99999999999), }", two),
                "j.npy"),
      FormatError, "needs more data bytes");
  PN_EXPECT_THROW_WITH(parse_npy(ttd::npy_bytes("{'descr': '|b1', 'fortran_order': False, 'shape': (2,), }",
                                                std::string("\x01\x07", 2)),
                                 "k.npy"),
                       FormatError, "k.npy@129: bool element 1 has byte value 7");
  PN_EXPECT_THROW_WITH(parse_npy(ttd::npy_bytes("{'descr': '<f4', 'shape': (2,), }", two), "l.npy"),
                       FormatError, "header lacks 'fortran_order'");
  PN_EXPECT_THROW_WITH(read_npy("/nonexistent/x.npy"), DataError, "/nonexistent/x.npy: cannot open file");
}

TEST(Npy, NumpyReadsOurFilesAndWeReadNumpys) {
  const std::string py = ttd::python_with_numpy();
  if (py.empty()) PN_SKIP_MISSING_DEPENDENCY("/usr/bin/python3 with numpy not available");
  test::TempDir dir("npy");
  write_npy(dir.file("f32.npy"), torch::arange(12, torch::kFloat32).reshape({3, 4}) / 4);
  write_npy(dir.file("i64.npy"), torch::arange(-3, 3, torch::kInt64));
  write_npy(dir.file("b.npy"), torch::tensor({true, false, true}));
  write_npy(dir.file("scalar.npy"), torch::tensor(2.5, torch::kFloat64));
  ASSERT_EQ(ttd::run_python(py, dir.path().string(), R"PY(
import numpy as np, sys, os
d = os.path.dirname(os.path.abspath(__file__))
a = np.load(os.path.join(d, 'f32.npy'))
assert a.dtype == np.float32 and a.shape == (3, 4), (a.dtype, a.shape)
assert (a == np.arange(12, dtype=np.float32).reshape(3, 4) / 4).all()
b = np.load(os.path.join(d, 'i64.npy')); assert b.dtype == np.int64 and list(b) == [-3, -2, -1, 0, 1, 2]
c = np.load(os.path.join(d, 'b.npy')); assert c.dtype == np.bool_ and list(c) == [True, False, True]
s = np.load(os.path.join(d, 'scalar.npy')); assert s.shape == () and s == 2.5
x = np.arange(24).reshape(2, 3, 4)
np.save(os.path.join(d, 'np_f64_be_fortran.npy'), np.asfortranarray(x.astype('>f8')))
np.save(os.path.join(d, 'np_i32_be.npy'), x.astype('>i4'))
np.save(os.path.join(d, 'np_u8.npy'), x.astype(np.uint8))
np.save(os.path.join(d, 'np_bool_f.npy'), np.asfortranarray(x % 3 == 0))
np.save(os.path.join(d, 'np_i8.npy'), (x - 12).astype(np.int8))
with open(os.path.join(d, 'np_v2.npy'), 'wb') as f:
    np.lib.format.write_array(f, x.astype('<i2'), version=(2, 0))
with open(os.path.join(d, 'np_v3.npy'), 'wb') as f:
    np.lib.format.write_array(f, x.astype('<f4'), version=(3, 0))
)PY"),
            0);
  const torch::Tensor x = torch::arange(24, torch::kInt64).reshape({2, 3, 4});
  auto check = [&](const std::string& file, torch::ScalarType dtype, const torch::Tensor& expected) {
    const torch::Tensor t = read_npy(dir.file(file));
    EXPECT_EQ(t.scalar_type(), dtype) << file;
    EXPECT_TRUE(t.is_contiguous()) << file;
    EXPECT_TRUE(torch::equal(t, expected.to(dtype))) << file;
  };
  check("np_f64_be_fortran.npy", torch::kFloat64, x);
  check("np_i32_be.npy", torch::kInt32, x);
  check("np_u8.npy", torch::kUInt8, x);
  check("np_bool_f.npy", torch::kBool, x.remainder(3) == 0);
  check("np_i8.npy", torch::kInt8, x - 12);
  check("np_v2.npy", torch::kInt16, x);
  check("np_v3.npy", torch::kFloat32, x);
}

// ------------------------------------------------------------------------------ safetensors

TEST(Safetensors, RoundTripKeepsOrderMetadataAndDtypes) {
  torch::manual_seed(1);
  const std::vector<std::pair<std::string, torch::Tensor>> tensors = {
      {"z.weight", torch::randn({3, 2})},
      {"a.bias", torch::randn({5}, torch::kFloat64)},
      {"m.half", torch::randn({2, 2}).to(torch::kFloat16)},
      {"m.bf16", torch::randn({4}).to(torch::kBFloat16)},
      {"ids", torch::arange(6, torch::kInt64).reshape({2, 3})},
      {"i32", torch::tensor({-1, 2}, torch::kInt32)},
      {"i16", torch::tensor({-7}, torch::kInt16)},
      {"i8", torch::tensor({-8, 9}, torch::kInt8)},
      {"u8", torch::tensor({200}, torch::kUInt8)},
      {"mask", torch::tensor({true, false, true})},
      {"empty", torch::empty({0, 4})},
      {"scalar", torch::tensor(1.5)},
  };
  const std::map<std::string, std::string> meta = {{"format", "pt"}, {"note", "unicode \xc3\xa9"}};
  const std::string bytes = encode_safetensors(tensors, meta);
  uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | static_cast<unsigned char>(bytes[static_cast<size_t>(i)]);
  EXPECT_EQ(n % 8, 0u);
  const SafetensorsFile f = parse_safetensors(bytes, "mem.safetensors");
  ASSERT_EQ(f.tensors.size(), tensors.size());
  for (size_t i = 0; i < tensors.size(); ++i) {
    EXPECT_EQ(f.tensors[i].first, tensors[i].first);
    EXPECT_EQ(f.tensors[i].second.scalar_type(), tensors[i].second.scalar_type()) << tensors[i].first;
    EXPECT_EQ(f.tensors[i].second.sizes(), tensors[i].second.sizes()) << tensors[i].first;
    EXPECT_TRUE(torch::equal(f.tensors[i].second, tensors[i].second)) << tensors[i].first;
  }
  EXPECT_EQ(f.metadata, meta);
  ASSERT_NE(f.find("ids"), nullptr);
  EXPECT_TRUE(torch::equal(*f.find("ids"), tensors[4].second));
  EXPECT_EQ(f.find("nope"), nullptr);
  EXPECT_THROW(encode_safetensors({{"a", torch::ones(1)}, {"a", torch::ones(1)}}), std::invalid_argument);
  EXPECT_THROW(encode_safetensors({{"c", torch::ones(1, torch::kComplexFloat)}}), std::invalid_argument);
}

TEST(Safetensors, PythonSeesTheLayout) {
  const std::string py = ttd::python_with_numpy();
  if (py.empty()) PN_SKIP_MISSING_DEPENDENCY("/usr/bin/python3 with numpy not available");
  test::TempDir dir("st");
  write_safetensors(dir.file("t.safetensors"),
                    {{"second", torch::arange(6, torch::kFloat32).reshape({2, 3})},
                     {"first", torch::tensor({7, -8}, torch::kInt64)}},
                    {{"k", "v"}});
  ASSERT_EQ(ttd::run_python(py, dir.path().string(), R"PY(
import json, os, struct, numpy as np
d = os.path.dirname(os.path.abspath(__file__))
b = open(os.path.join(d, 't.safetensors'), 'rb').read()
n, = struct.unpack('<Q', b[:8])
assert n % 8 == 0 and 8 + n <= len(b)
h = json.loads(b[8:8 + n])
assert list(h.keys()) == ['__metadata__', 'second', 'first'], list(h.keys())
assert h['__metadata__'] == {'k': 'v'}
s = h['second']; assert s['dtype'] == 'F32' and s['shape'] == [2, 3]
lo, hi = s['data_offsets']; x = np.frombuffer(b[8 + n + lo:8 + n + hi], '<f4').reshape(2, 3)
assert (x == np.arange(6).reshape(2, 3)).all()
f = h['first']; assert f['dtype'] == 'I64' and f['data_offsets'] == [24, 40]
assert list(np.frombuffer(b[8 + n + 24:8 + n + 40], '<i8')) == [7, -8]
assert len(b) == 8 + n + 40
try:
    import safetensors.numpy as stn
    t = stn.load_file(os.path.join(d, 't.safetensors')); assert (t['first'] == [7, -8]).all()
except ImportError:
    pass
)PY"),
            0);
}

TEST(Safetensors, BadInputNamesFileOffsetAndValue) {
  const std::string d8 = ttd::floats({1, 2});
  auto parse = [](const std::string& header, const std::string& data) {
    return parse_safetensors(ttd::st_bytes(header, data), "m.st");
  };
  PN_EXPECT_THROW_WITH(parse_safetensors("abc", "m.st"), FormatError, "m.st@0: file has 3 bytes");
  PN_EXPECT_THROW_WITH(parse_safetensors(ttd::le_u64(1000) + "{}", "m.st"), FormatError,
                       "m.st@0: header length 1000 is beyond the file size 10");
  PN_EXPECT_THROW_WITH(parse("[1, 2]", ""), FormatError,
                       "m.st@8: header must be a JSON object, got array '[1,2]'");
  PN_EXPECT_THROW_WITH(parse("{\"a\": ", ""), FormatError, "m.st@14: header is not valid JSON");
  // Found by fuzz_safetensors: a number that overflows a double is a FormatError too.
  PN_EXPECT_THROW_WITH(parse(R"({"__metadata__":{"k":2e829}})", ""), FormatError,
                       "m.st@8: header is not valid JSON (number overflow");
  const std::string a = R"({"dtype":"F32","shape":[2],"data_offsets":[0,8]})";
  PN_EXPECT_THROW_WITH(parse("{\"x\":" + a + ",\"x\":" + a + "}", d8), FormatError,
                       "m.st@62: duplicate JSON key 'x'");
  PN_EXPECT_THROW_WITH(parse(R"({"w":{"dtype":"F33","shape":[2],"data_offsets":[0,8]}})", d8), FormatError,
                       "m.st@9: tensor 'w': unknown dtype '\"F33\"'");
  PN_EXPECT_THROW_WITH(parse(R"({"w":{"dtype":"F32","shape":[2],"data_offsets":[0,16]}})", d8), FormatError,
                       "m.st@9: tensor 'w': data_offsets '[0,16]' outside the data section of 8 bytes");
  PN_EXPECT_THROW_WITH(parse(R"({"w":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", d8), FormatError,
                       "tensor 'w': data_offsets '[0,8]' span 8 bytes but shape '[3]' of F32 needs 12");
  PN_EXPECT_THROW_WITH(parse(R"({"w":{"dtype":"F32","shape":[-2],"data_offsets":[0,8]}})", d8), FormatError,
                       "tensor 'w': shape entries must be non-negative integers, got '[-2]'");
  PN_EXPECT_THROW_WITH(parse(R"({"w":{"dtype":"F32","shape":[2],"data_offsets":[8,0]}})", d8), FormatError,
                       "data_offsets '[8,0]' outside");
  PN_EXPECT_THROW_WITH(
      parse(
          R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"I8","shape":[4],"data_offsets":[4,8]}})",
          d8),
      FormatError, "tensor 'b': data_offsets [4, 8] overlap tensor 'a' [0, 8]");
  PN_EXPECT_THROW_WITH(parse(R"({"__metadata__":{"k":3}})", ""), FormatError,
                       "m.st@25: '__metadata__' value of 'k' must be a string, got '3'");
  PN_EXPECT_THROW_WITH(parse(R"({"w":{"dtype":"F32","shape":[2],"data_offsets":[0,8],"x":1}})", d8),
                       FormatError, "tensor 'w': unknown field 'x'");
  PN_EXPECT_THROW_WITH(
      parse(R"({"w":{"dtype":"BOOL","shape":[2],"data_offsets":[0,2]}})", std::string("\x01\x02", 2)),
      FormatError, "m.st@64: bool element 1 has byte value 2");
  PN_EXPECT_THROW_WITH(
      parse(R"({"w":{"dtype":"F32","shape":[4294967296,4294967296],"data_offsets":[0,8]}})", d8), FormatError,
      "needs more");
  PN_EXPECT_THROW_WITH(read_safetensors("/nonexistent/y.safetensors"), DataError, "cannot open file");
}

TEST(Safetensors, EmptyFileAndZeroLengthTensorsAreValid) {
  const SafetensorsFile f = parse_safetensors(ttd::st_bytes("{}      ", ""), "e.st");
  EXPECT_TRUE(f.tensors.empty());
  const SafetensorsFile g = parse_safetensors(
      ttd::st_bytes(
          R"({"a":{"dtype":"F32","shape":[0],"data_offsets":[0,0]},"b":{"dtype":"F32","shape":[0],"data_offsets":[0,0]}})",
          ""),
      "z.st");
  EXPECT_EQ(g.tensors.size(), 2u);
}

}  // namespace phonemenet
