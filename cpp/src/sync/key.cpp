#include "ballu/sync/key.hpp"

#include <fcntl.h>
#include <sodium.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <optional>

#include "ballu/bus/error.hpp"

namespace ballu::sync {
namespace {

using bus::Error;
using bus::ErrorCode;

std::string fix_hint(const std::string& path) {
  return "create a new key with: (umask 077; openssl rand -hex 32 > " + path +
         ") and copy the same file to the other end of the link";
}

std::string octal_mode(mode_t mode) {
  char buf[8];
  std::snprintf(buf, sizeof buf, "%04o", static_cast<unsigned>(mode & 07777));
  return buf;
}

std::optional<uint8_t> hex_value(char c) {
  if (c >= '0' && c <= '9') return static_cast<uint8_t>(c - '0');
  if (c >= 'a' && c <= 'f') return static_cast<uint8_t>(c - 'a' + 10);
  if (c >= 'A' && c <= 'F') return static_cast<uint8_t>(c - 'A' + 10);
  return std::nullopt;
}

// Parses exactly 64 hex digits; on failure returns a description of the first problem.
std::optional<std::string> parse_hex(const std::string& hex, Psk& out) {
  if (hex.size() != 2 * kPskBytes) {
    return "expected 64 hex digits, got " + std::to_string(hex.size()) + " characters";
  }
  for (size_t i = 0; i < kPskBytes; ++i) {
    const auto hi = hex_value(hex[2 * i]);
    const auto lo = hex_value(hex[2 * i + 1]);
    if (!hi || !lo) {
      const size_t at = hi ? 2 * i + 1 : 2 * i;
      return "character " + std::to_string(at + 1) + " is not a hex digit";
    }
    out.bytes[i] = static_cast<uint8_t>((*hi << 4) | *lo);
  }
  return std::nullopt;
}

}  // namespace

void ensure_sodium() {
  static const int rc = sodium_init();  // 0: initialised now, 1: already; -1: failure
  if (rc < 0) throw Error(ErrorCode::kSystem, "libsodium failed to initialise (sodium_init() returned -1)");
}

Psk psk_from_hex(const std::string& hex) {
  Psk psk;
  if (const auto why = parse_hex(hex, psk)) {
    throw Error(ErrorCode::kInvalidArgument, "bad pre-shared key: " + *why);
  }
  return psk;
}

std::string generate_psk_hex() {
  ensure_sodium();
  std::array<uint8_t, kPskBytes> bytes{};
  randombytes_buf(bytes.data(), bytes.size());
  std::array<char, 2 * kPskBytes + 1> hex{};
  sodium_bin2hex(hex.data(), hex.size(), bytes.data(), bytes.size());
  sodium_memzero(bytes.data(), bytes.size());
  std::string out(hex.data(), 2 * kPskBytes);
  sodium_memzero(hex.data(), hex.size());
  return out;
}

Psk load_psk(const std::string& path) {
  const std::string what = "key file " + path;
  // O_NONBLOCK: a FIFO at the path must not hang us before fstat() says it is not a regular file. The checks
  // are made on the opened descriptor (fstat), so the file cannot be swapped between check and read.
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK | O_NOCTTY);
  if (fd < 0) {
    const int err = errno;
    if (err == ENOENT) throw Error(ErrorCode::kInvalidArgument, what + " does not exist; " + fix_hint(path));
    if (err == EACCES) {
      throw Error(ErrorCode::kPermission, what + ": permission denied; run the daemon as the key's owner");
    }
    throw Error(ErrorCode::kSystem, what + ": cannot open: " + std::strerror(err));
  }
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0) throw Error(ErrorCode::kSystem, what + ": fstat failed: " + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) {
    throw Error(ErrorCode::kInvalidArgument, what + " is not a regular file; " + fix_hint(path));
  }
  const uid_t me = ::geteuid();
  if (st.st_uid != me && st.st_uid != 0) {
    throw Error(ErrorCode::kPermission, what + " is owned by uid " + std::to_string(st.st_uid) +
                                            ", not by this user (uid " + std::to_string(me) +
                                            ") or root; run: chown " + std::to_string(me) + " " + path);
  }
  const mode_t perm = st.st_mode & 07777;
  if (perm != 0600 && perm != 0400) {
    throw Error(ErrorCode::kPermission, what + " has mode " + octal_mode(perm) +
                                            "; a pre-shared key must be readable by its owner only (0600 or "
                                            "0400); run: chmod 600 " + path);
  }
  constexpr size_t kMaxFileBytes = 2 * kPskBytes + 1;
  if (st.st_size < 0 || static_cast<uint64_t>(st.st_size) > kMaxFileBytes) {
    throw Error(ErrorCode::kInvalidArgument, what + ": expected 64 hex digits and an optional newline, but the file "
                                                    "has " + std::to_string(st.st_size) + " bytes; " + fix_hint(path));
  }
  std::array<char, kMaxFileBytes + 1> buf{};  // +1: notices a file that grew after fstat
  size_t got = 0;
  while (got < buf.size()) {
    const ssize_t n = ::read(fd, buf.data() + got, buf.size() - got);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw Error(ErrorCode::kSystem, what + ": read failed: " + std::strerror(errno));
    }
    if (n == 0) break;
    got += static_cast<size_t>(n);
  }
  std::string text(buf.data(), got);
  sodium_memzero(buf.data(), buf.size());
  if (got > kMaxFileBytes) {
    throw Error(ErrorCode::kInvalidArgument, what + ": expected 64 hex digits and an optional newline, but the file "
                                                    "is longer; " + fix_hint(path));
  }
  if (!text.empty() && text.back() == '\n') text.pop_back();
  Psk psk;
  const auto why = parse_hex(text, psk);
  sodium_memzero(text.data(), text.size());
  if (why) {
    throw Error(ErrorCode::kInvalidArgument, what + ": expected 64 hex digits and an optional newline: " + *why +
                                                 "; " + fix_hint(path));
  }
  return psk;
}

}  // namespace ballu::sync
