// Live Link against hostile senders and names: Unreal's 774-byte packet limit, names that are not
// UTF-8 (escaped, counted as bad packets, never the end of `listen`), `listen` options that would wait
// forever.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <string>
#include <thread>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/udp.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/livelink.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

LiveLinkPacket packet(const std::string& subject) {
  LiveLinkPacket p;
  p.device_id = "phonemenet";
  p.subject = subject;
  p.frame = 7;
  p.values[static_cast<size_t>(arkit_index("jawOpen"))] = 0.5f;
  return p;
}

/// A packet whose device id is the bytes "\xff\xfe" + "v" (not UTF-8): encode refuses such names, so
/// the bytes are patched into a good packet (device id "dev" at bytes 5..7).
std::string non_utf8_packet() {
  LiveLinkPacket p = packet("S01");
  p.device_id = "dev";
  std::string b = encode_livelink_packet(p);
  b.replace(5, 3, "\xff\xfev");
  return b;
}

TEST(LiveLinkLimits, PacketsOverUnrealsLimitAreRefused) {
  EXPECT_EQ(kLiveLinkMaxPacketBytes, 774u);
  // 270 fixed bytes + "phonemenet" (10) + the subject: 494 bytes fit exactly.
  const std::string fits(494, 's'), over(495, 's');
  EXPECT_EQ(livelink_packet_bytes("phonemenet", fits), 774u);
  EXPECT_EQ(encode_livelink_packet(packet(fits)).size(), 774u);
  EXPECT_NO_THROW(check_livelink_names("phonemenet", fits));
  PN_EXPECT_THROW_WITH(
      check_livelink_names("phonemenet", over), DataError,
      "is 495 bytes (device id 10 bytes): its packets would be 775 bytes, more than the 774");
  PN_EXPECT_THROW_WITH(check_livelink_names("phonemenet", over), DataError, "at most 494 bytes");
  PN_EXPECT_THROW_WITH(check_livelink_names("phonemenet", over), DataError, "Live Link subject name 'sssss");
  PN_EXPECT_THROW_WITH(encode_livelink_packet(packet(std::string(1010, 'x'))), DataError,
                       "its packets would be 1290 bytes, more than the 774");
  // A name Unreal cannot read as UTF-8.
  PN_EXPECT_THROW_WITH(check_livelink_names("phonemenet", "S\xff"), DataError,
                       "Live Link subject name 'S\\xff' is not valid UTF-8");
  PN_EXPECT_THROW_WITH(encode_livelink_packet(packet("caf\xc3")), DataError, "'caf\\xc3' is not valid UTF-8");
  EXPECT_NO_THROW(check_livelink_names("phonemenet", "Zo\xc3\xab \xe2\x82\xac \xf0\x9f\x98\x80"));  // ë € 😀
}

TEST(LiveLinkLimits, InvalidUtf8IsEscapedByteForByte) {
  EXPECT_EQ(escape_invalid_utf8("plain"), "plain");
  EXPECT_EQ(escape_invalid_utf8("\xc3\xa9t\xc3\xa9"), "\xc3\xa9t\xc3\xa9");  // été stays
  EXPECT_EQ(escape_invalid_utf8("a\xff"
                                "b"),
            "a\\xff"
            "b");                                                              // stray byte
  EXPECT_EQ(escape_invalid_utf8("\xc0\xaf"), "\\xc0\\xaf");                    // overlong '/'
  EXPECT_EQ(escape_invalid_utf8("\xed\xa0\x80"), "\\xed\\xa0\\x80");           // a surrogate
  EXPECT_EQ(escape_invalid_utf8("\xf4\x90\x80\x80"), "\\xf4\\x90\\x80\\x80");  // past U+10FFFF
  EXPECT_EQ(escape_invalid_utf8("x\xe2\x82"), "x\\xe2\\x82");                  // cut sequence
  const LiveLinkPacket p = parse_livelink_packet(non_utf8_packet(), "p");
  EXPECT_EQ(p.device_id, "\xff\xfev") << "the parser keeps the bytes";
  EXPECT_EQ(livelink_text_problem(p), "the device id '\\xff\\xfev' is not UTF-8");
  EXPECT_EQ(livelink_text_problem(packet("S01")), "");
}

TEST(LiveLinkLimits, AStartPastTheBytesIsAFormatError) {
  const std::string good = encode_livelink_packet(packet("S01"));
  size_t used = 0;
  PN_EXPECT_THROW_WITH(parse_livelink_packet(good, "cap", good.size() + 5, &used), FormatError, "past the");
}

// A capture holding a packet with a non-UTF-8 device id, then a good one: the bad one is listed and
// counted, the good one still printed, and the summary comes out.
TEST(Listen, ANonUtf8PacketIsCountedAndListeningGoesOn) {
  test::TempDir dir("listen_utf8");
  const std::string cap = dir.file("capture.udp");
  test::write_file(cap, non_utf8_packet() + encode_livelink_packet(packet("S02")));
  const test::CliResult r = test::run_cli({"listen", "--file", cap});
  EXPECT_EQ(r.code, 1) << r.err;  // bad packets: exit 1, after the summary
  EXPECT_NE(r.err.find("the device id '\\xff\\xfev' is not UTF-8"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("1 packet(s) could not be decoded"), std::string::npos) << r.err;
  EXPECT_NE(r.out.find("\"subject\":\"S02\""), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("{\"summary\":{\"bad_packets\":1,\"packets\":1}}"), std::string::npos) << r.out;
}

// The same over UDP, as any host that reaches the port could send it: pairs (bad, good) until the
// listener has taken two datagrams; whichever two, one is bad and one good.
TEST(Listen, ANonUtf8DatagramDoesNotStopTheListener) {
  int port = 0;
  {
    UdpReceiver probe(0);
    port = probe.port();
  }
  std::atomic<bool> done{false};
  test::CliResult r;
  std::thread listener([&] {
    r = test::run_cli({"listen", "--port", std::to_string(port), "--count", "2", "--timeout", "20"});
    done = true;
  });
  UdpSender out("127.0.0.1:" + std::to_string(port));
  const std::string bad = non_utf8_packet(), good = encode_livelink_packet(packet("S02"));
  for (int i = 0; i < 400 && !done; ++i) {
    out.send(bad);
    out.send(good);
    std::this_thread::sleep_for(std::chrono::milliseconds(25));
  }
  listener.join();
  EXPECT_EQ(r.code, 1) << r.err;
  EXPECT_NE(r.out.find("{\"summary\":{\"bad_packets\":1,\"packets\":1}}"), std::string::npos)
      << r.out << r.err;
  EXPECT_NE(r.err.find("is not UTF-8"), std::string::npos) << r.err;
}

TEST(Listen, TimeoutsAndCountsMustBeFiniteAndNonNegative) {
  test::TempDir dir("listen_opts");
  const std::string empty = dir.file("empty.udp");
  test::write_file(empty, "");  // with --file the old code returned at once instead of waiting forever
  for (const std::string v : {"nan", "-1", "inf", "1e400", "abc"}) {
    const test::CliResult r = test::run_cli({"listen", "--file", empty, "--timeout", v});
    EXPECT_EQ(r.code, 2) << v << ": " << r.err;
    EXPECT_NE(r.err.find("--timeout"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("'" + v + "'"), std::string::npos) << r.err;
  }
  const test::CliResult c = test::run_cli({"listen", "--file", empty, "--count", "-1"});
  EXPECT_EQ(c.code, 2) << c.err;
  EXPECT_NE(c.err.find("expected a packet count >= 0"), std::string::npos) << c.err;
  const test::CliResult p = test::run_cli({"listen", "--file", empty, "--port", "70000"});
  EXPECT_EQ(p.code, 2) << p.err;
  const test::CliResult ok = test::run_cli({"listen", "--file", empty, "--timeout", "0.5", "--count", "0"});
  EXPECT_EQ(ok.code, 0) << ok.err;
}

}  // namespace
}  // namespace phonemenet
