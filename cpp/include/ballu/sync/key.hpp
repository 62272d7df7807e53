// The pre-shared key of a sync link: 32 random bytes, written as 64 hex digits in a file that only its owner can
// read. Both ends of a link (the robot and the workstation) hold the same file; the handshake
// (handshake.hpp) proves knowledge of it without sending it, and mixes it into the session keys.
//
// Why the checks are strict: the key is the link's only authentication. A key file other users can read (or
// that someone else owns and could rewrite) is a key an attacker may know, so load_psk() refuses it and says
// how to fix it instead of running with a weak link. The format is exact (64 hex digits and an optional
// newline) so that a truncated or mangled file is an error, not a different (weaker) key.
//
// Errors are setup errors: ballu::bus::Error (kPermission for mode/owner, kInvalidArgument for the format,
// kSystem for an unexpected OS error), each naming the file and the fix.
#pragma once

#include <array>
#include <cstdint>
#include <string>

namespace ballu::sync {

inline constexpr size_t kPskBytes = 32;

struct Psk {
  std::array<uint8_t, kPskBytes> bytes{};
};

// sodium_init() exactly once per process (thread-safe); throws ballu::bus::Error(kSystem) if it fails.
void ensure_sodium();

// Reads a key file: a regular file, mode 0600 or 0400 (no group/other bits, no execute/special bits), owned by
// the current user or root, holding exactly 64 hex digits and an optional '\n'.
Psk load_psk(const std::string& path);

// 32 bytes from randombytes_buf as 64 lowercase hex digits (no newline).
std::string generate_psk_hex();

// The inverse of generate_psk_hex() for in-memory use (tests, the daemon's --key-hex); throws
// ballu::bus::Error(kInvalidArgument) unless `hex` is exactly 64 hex digits.
Psk psk_from_hex(const std::string& hex);

}  // namespace ballu::sync
