// The key file: modes and owners refused with a message naming the file and the fix, the exact format, and
// generated keys.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <set>

#include "check.hpp"
#include "sync/common.hpp"

using namespace sync_test;
using ballu::bus::Error;
using ballu::bus::ErrorCode;

namespace {

const std::string kHex = "000102030405060708090a0b0c0d0e0f101112131415161718191A1B1C1D1E1F";

struct TempDir {
  std::filesystem::path path;
  TempDir() {
    char tmpl[] = "/tmp/ballu-sync-key-XXXXXX";
    path = ::mkdtemp(tmpl);
  }
  ~TempDir() { std::filesystem::remove_all(path); }
};

std::string write_key(const TempDir& dir, const std::string& name, const std::string& content, mode_t mode) {
  const std::string p = (dir.path / name).string();
  const int fd = ::open(p.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
  CHECK(fd >= 0);
  CHECK_EQ(::write(fd, content.data(), content.size()), static_cast<ssize_t>(content.size()));
  CHECK_EQ(::fchmod(fd, mode), 0);
  ::close(fd);
  return p;
}

// The message of load_psk(path)'s exception, checking its code; "" if it did not throw.
std::string refusal(const std::string& path, ErrorCode code) {
  try {
    (void)load_psk(path);
  } catch (const Error& e) {
    CHECK(e.code() == code);
    return e.what();
  }
  return "";
}

}  // namespace

TEST(mode_0600_and_0400_load) {
  TempDir dir;
  const Psk a = load_psk(write_key(dir, "a", kHex + "\n", 0600));
  CHECK_EQ(static_cast<int>(a.bytes[0]), 0x00);
  CHECK_EQ(static_cast<int>(a.bytes[26]), 0x1a);
  CHECK_EQ(static_cast<int>(a.bytes[31]), 0x1f);
  const Psk b = load_psk(write_key(dir, "b", kHex, 0400));  // no newline, read-only
  CHECK(a.bytes == b.bytes);
}

TEST(group_or_other_bits_are_refused_with_the_fix) {
  TempDir dir;
  const std::string p = write_key(dir, "k", kHex + "\n", 0644);
  const std::string m = refusal(p, ErrorCode::kPermission);
  CHECK(contains(m, p));
  CHECK(contains(m, "0644"));
  CHECK(contains(m, "chmod 600 " + p));
  for (const mode_t mode : {0640u, 0604u, 0660u, 0700u, 0610u, 04600u}) {
    CHECK(!refusal(write_key(dir, "m" + std::to_string(mode), kHex, mode), ErrorCode::kPermission).empty());
  }
}

TEST(a_file_of_another_user_is_refused) {
  if (::geteuid() != 0) return;  // only root can give a file away
  TempDir dir;
  const std::string p = write_key(dir, "k", kHex, 0600);
  CHECK_EQ(::chown(p.c_str(), 12345, 12345), 0);
  const std::string m = refusal(p, ErrorCode::kPermission);
  CHECK(contains(m, "uid 12345"));
  CHECK(contains(m, p));
}

TEST(format_is_exact) {
  TempDir dir;
  const std::vector<std::string> bad{kHex.substr(0, 63), kHex + "0", kHex + "\n\n", kHex + "\r\n", " " + kHex,
                                     kHex.substr(0, 62) + "g0", "", "\n", kHex.substr(0, 32) + "\n" + kHex.substr(32)};
  int i = 0;
  for (const auto& content : bad) {
    const std::string p = write_key(dir, "bad" + std::to_string(i++), content, 0600);
    const std::string m = refusal(p, ErrorCode::kInvalidArgument);
    CHECK(contains(m, p));
    CHECK(contains(m, "64 hex digits"));
    CHECK(contains(m, "openssl rand -hex 32"));
  }
  const std::string p = write_key(dir, "nonhex", kHex.substr(0, 10) + "x" + kHex.substr(11), 0600);
  CHECK(contains(refusal(p, ErrorCode::kInvalidArgument), "character 11 is not a hex digit"));
}

TEST(missing_file_and_directory_are_refused) {
  TempDir dir;
  const std::string missing = (dir.path / "nope").string();
  CHECK(contains(refusal(missing, ErrorCode::kInvalidArgument), "does not exist"));
  CHECK(contains(refusal(dir.path.string(), ErrorCode::kInvalidArgument), "not a regular file"));
}

TEST(generated_keys_are_random_hex_that_loads) {
  std::set<std::string> seen;
  for (int i = 0; i < 16; ++i) {
    const std::string hex = generate_psk_hex();
    CHECK_EQ(hex.size(), size_t{64});
    CHECK(hex.find_first_not_of("0123456789abcdef") == std::string::npos);
    seen.insert(hex);
    const Psk from_text = psk_from_hex(hex);
    TempDir dir;
    CHECK(load_psk(write_key(dir, "g", hex + "\n", 0600)).bytes == from_text.bytes);
  }
  CHECK_EQ(seen.size(), size_t{16});
  CHECK_THROWS_CODE(psk_from_hex("abc"), ErrorCode::kInvalidArgument);
}
